"""The experiments end to end: files written, and the physics they must show."""

import csv
import json

import numpy as np
import pytest

from app.cli import main
from app.experiments import docking, tracking
from app.experiments.link_summary import link_block
from app.lower.interface import LinkStatus
from app.upper.world import Misalignment


def test_tracking_arsmc_beats_the_inverse_dynamics_baseline_by_40_percent():
    sm, _ = tracking.simulate("arsmc", seed=1, progress=False)
    idc, _ = tracking.simulate("inverse-dynamics", seed=1, progress=False)
    assert sm["faults"] == [] and idc["faults"] == []
    # FVDAC moved the face ~2.5 mm (20 N on 8 N/mm), the error is a fraction of that
    assert sm["peak_z_offset_mm"] == pytest.approx(2.5, rel=0.25)
    assert sm["peak_tracking_error_mm"] <= 0.6 * idc["peak_tracking_error_mm"]
    # the inertia estimate no longer random-walks between its bounds (issue 17: was ~50 %)
    assert sm["inertia_at_bound_pct"] <= 5.0


@pytest.mark.slow
def test_adaptation_settles_near_the_true_inertia_on_the_exciting_trajectory():
    """+50 % payload, the leg-space exciting trajectory: the estimate over the last quarter
    is within 20 % of the plant's own leg-space inertia diagonal on every leg."""
    from app.experiments import adaptation

    r = adaptation.simulate("exciting", "arsmc", 50.0, seed=0)
    assert r["faults"] == []
    assert np.all(np.abs(r["inertia_relative_error_pct"]) <= 20.0), r


def test_default_docking_docks_under_the_force_limit(tmp_path):
    summary = docking.run(tmp_path, progress=False)
    assert summary["docked"] and not summary["rigid_collision"]
    assert 5.0 < summary["peak_contact_force_n"] < 100.0  # tens of N, as in the paper
    assert 12.0 < summary["time_to_dock_s"] < 25.0
    data = json.loads((tmp_path / "summary.json").read_text())
    for key in (
        "docked",
        "rigid_collision",
        "peak_contact_force_n",
        "time_to_dock_s",
        "sim_time_s",
        "wall_time_s",
    ):
        assert key in data
    assert data["link"] == link_block(LinkStatus())  # the embedded lower computer, no link
    assert data["link"]["kind"] == "embedded" and data["link"]["dropped"] == {}
    with (tmp_path / "timeseries.csv").open() as fh:
        header = next(csv.reader(fh))
    assert header[0] == "t [s]" and "contact X [N]" in header and "alpha X" in header
    assert (tmp_path / "wrench_pose.png").stat().st_size > 10_000
    assert (tmp_path / "alpha_damping_x.png").stat().st_size > 10_000


@pytest.mark.slow
@pytest.mark.parametrize(
    "corner",
    ["3,3,0.5,0.5,0.5", "-3,-3,-0.5,-0.5,-0.5", "3,-3,-0.5,0.5,-0.5", "-3,3,0.5,-0.5,0.5"],
)
def test_docking_works_across_the_capture_range(corner):
    summary, *_ = docking.simulate(misalignment=Misalignment.parse(corner), progress=False)
    assert summary["docked"], summary
    assert summary["peak_contact_force_n"] < 200.0


def test_compliance_off_jams_the_pins(tmp_path):
    """Following the plan alone, the pins jam in their lead-ins: the lateral pin forces are
    several times the compliant run's and the segments never seat. (With the paper's ARSMC
    gains the servo itself is soft, ~80 N/mm, so the jam stays below the 200 N limit.)"""
    on, *_ = docking.simulate(compliance=True, progress=False)
    off, *_ = docking.simulate(compliance=False, progress=False)
    assert on["docked"] and not off["docked"]
    assert off["peak_pin_lateral_force_n"] > 3.0 * on["peak_pin_lateral_force_n"]
    assert off["peak_contact_force_n"] > 1.5 * on["peak_contact_force_n"]


def test_cli_admittance_step_writes_its_files(tmp_path):
    code = main(
        [
            "experiment",
            "admittance-step",
            "--axis",
            "z",
            "--wrench",
            "20",
            "--order",
            "fractional",
            "--damping",
            "fixed",
            "--duration",
            "4",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["final_value"] == pytest.approx(20.0 / 8000.0)
    assert summary["overshoot_pct"] < 30.0
    assert summary["link"] is None  # the law alone: no lower computer


@pytest.mark.parametrize("damping", ["variable", "fixed"])
def test_response_honours_the_alpha_form_and_the_damping(damping):
    """The whole-robot step (20 N on Z, integer order): Eq. 9's alpha = tanh(Q^T Q) is 1 for
    20 N, so variable damping vanishes (undamped: ~100 % overshoot at half the 5 s period of
    sqrt(K_P / M_D)); the normalised form gives
    alpha_z = tanh((20 N / 20 N)^2) = 0.76 and keeps a quarter of K_Dc; fixed damping keeps
    K_Dc whatever alpha says, so both forms give the same trajectory."""
    from app.experiments import response
    from control.step_metrics import overshoot_pct

    out = {}
    for form in ("paper", "normalised"):
        t, y, records, loop = response.run_case(
            2, 20.0, "integer", damping, 0, 3.5, 0.5, progress=False, alpha_form=form
        )
        assert loop.admittance_params.alpha_form == form
        late = t > 2.0  # the sensed wrench has settled on the step
        alpha = np.array([r.alpha[2] for r in records])[late]
        k_d = np.array([r.damping[2] for r in records])[late]
        k_dc = loop.admittance_params.K_Dc[2]
        out[form] = overshoot_pct(y[t >= 0.5], 20.0 / loop.admittance_params.K_Pc[2]), y
        if damping == "fixed":  # K_D = K_Dc; alpha is not evaluated (recorded as 0)
            assert k_d == pytest.approx(k_dc, rel=1e-12)
            continue
        if form == "paper":
            assert alpha == pytest.approx(1.0, abs=1e-9)
        else:
            assert alpha == pytest.approx(np.tanh(1.0), abs=0.05)  # the sensed force ~20 N
        assert k_d == pytest.approx((1.0 - alpha) * k_dc, rel=1e-9, abs=1e-9)
    if damping == "variable":
        assert out["paper"][0] > 90.0 and out["normalised"][0] < 0.9 * out["paper"][0]
    else:
        np.testing.assert_array_equal(out["paper"][1], out["normalised"][1])
