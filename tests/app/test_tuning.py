"""Live tuning maths: paper units in, SI out; the ramp's end points are the old and new laws."""

import numpy as np
import pytest

from app.upper.tuning import blended_admittance, merged_admittance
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


def test_a_gain_changed_again_mid_ramp_continues_from_where_the_law_is():
    """A slider drag sends one value after another: each ramp starts from the coefficients
    the law uses now, so K_Dc moves by at most one ramp increment per tick, never jumps."""
    from app.upper.loop import DockingLoop, LoopConfig
    from app.upper.messages import Command
    from app.upper.tuning import GAIN_RAMP_TICKS

    loop = DockingLoop(LoopConfig())
    loop.submit(Command.make("run"))
    for _ in range(50):
        loop.tick()
    k_dc = []
    for k in range(3 * GAIN_RAMP_TICKS):
        if k in (0, 10, 12):  # 5 -> 50, then 20 at 10 ticks, then 30 two ticks later
            value = {0: 50.0, 10: 20.0, 12: 30.0}[k]
            loop.submit(Command.make("admittance", K_Dc=(value, 5, 5, 10, 10, 10)))
        loop.tick()
        k_dc.append(float(loop.admittance.params.K_Dc[0]) / 1000.0)  # [N*s^g/mm]
    steps = np.abs(np.diff([5.0, *k_dc]))
    assert k_dc[-1] == pytest.approx(30.0)
    assert steps.max() <= 45.0 / GAIN_RAMP_TICKS + 1e-9  # the first ramp's increment
