"""Live tuning maths: paper units in, SI out; the ramp's end points are the old and new laws."""

import numpy as np
import pytest

from app.tuning import blended_admittance, merged_admittance
from control.admittance import AdmittanceParams
from control.errors import ParameterError

BASE = AdmittanceParams.paper_defaults()


def test_merge_converts_paper_units_once_and_keeps_the_rest():
    new = merged_admittance(BASE, {"K_Pc": (4, 4, 4, 8, 8, 8), "mask": (True,) * 3 + (False,) * 3})
    assert new.K_Pc[0] == pytest.approx(4000.0)  # 4 N/mm = 4000 N/m
    assert new.K_Pc[3] == pytest.approx(8.0 * 180.0 / np.pi)  # 8 N*m/deg in N*m/rad
    assert np.allclose(new.M_D, BASE.M_D) and new.beta == BASE.beta
    assert new.compliant == (True, True, True, False, False, False)


@pytest.mark.parametrize(
    ("args", "error"),
    [({"beta": 2.0}, ParameterError), ({"gamma": 0.0}, ParameterError), ({"zeta": 1}, ValueError)],
)
def test_merge_refuses_bad_values(args, error):
    with pytest.raises(error):
        merged_admittance(BASE, args)


def test_blend_end_points_and_midpoint():
    new = merged_admittance(BASE, {"K_Pc": (4, 4, 4, 8, 8, 8), "beta": 1.4})
    assert np.allclose(blended_admittance(BASE, new, 0.0).K_Pc, BASE.K_Pc)
    assert np.allclose(blended_admittance(BASE, new, 1.0).K_Pc, new.K_Pc)
    mid = blended_admittance(BASE, new, 0.5)
    assert np.allclose(mid.K_Pc, 0.5 * (BASE.K_Pc + new.K_Pc))
    assert mid.beta == pytest.approx(1.3)
