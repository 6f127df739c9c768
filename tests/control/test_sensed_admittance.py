"""control/sensed_admittance.py: the compiled sensing + admittance tick equals the two
functions it fuses, to the bit, and refuses what they refuse with the same reasons."""

from __future__ import annotations

import numpy as np
import pytest

from control import sensing
from control.admittance import (
    DOCKING_COMPLIANCE,
    AdmittanceController,
    AdmittanceParams,
    admittance_step,
    initial_admittance_state,
    retune_state,
)
from control.errors import SensorDataError
from control.rotations import rpy_to_matrix
from control.sensed_admittance import fusable, sense_and_admit, sensed_admittance_step

H = 0.005
PARAMS = sensing.SensingParams(
    load_mass=52.68,
    load_com=(0.02, 0.45, -0.08),
    r_sensor_to_face=(0.01, 0.95, -0.12),
    fs_hz=200.0,
    frozen_ticks=3,
    saturation=(1500.0,) * 3 + (400.0,) * 3,
)


def _samples(rng: np.random.Generator, n: int):
    """n (reading (6,) read-only, R (3, 3)) pairs: the load's gravity in a slowly tilting
    orientation plus a contact-like wrench of tens of N and noise."""
    out = []
    for k in range(n):
        R = rpy_to_matrix(*(0.02 * np.sin(0.01 * k + np.array([0.0, 1.0, 2.0]))))
        f = 20.0 * np.tanh(0.02 * k - 2.0) * np.array([0.3, -1.0, 0.5])
        g = PARAMS.gravity_wrench(R)
        x = g + np.r_[f, np.cross([0.0, 0.9, -0.1], f)] + rng.normal(scale=0.2, size=6)
        x.setflags(write=False)
        out.append((x, R))
    return out


def _assert_same(a, b):
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(a, b)
    elif isinstance(a, tuple):
        assert type(a) is type(b) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_same(x, y)
    else:
        assert a == b


@pytest.mark.parametrize(
    "damping, mask, gravity",
    [
        ("variable", DOCKING_COMPLIANCE, True),
        ("variable", (True,) * 6, True),
        ("fixed", DOCKING_COMPLIANCE, True),
        ("variable", DOCKING_COMPLIANCE, False),
    ],
)
def test_fused_tick_equals_sensing_then_admittance(damping, mask, gravity):
    """400 ticks through a tare, a force ramp and a retune that stiffens an axis while it is
    displaced (a release ramp: the two functions take over, then the compiled call again):
    outputs and states equal those of sensing_step then admittance_step, bit for bit."""
    params = AdmittanceParams.paper_defaults(damping=damping, compliant=mask)
    model = sensing.sensing_model(
        sensing.SensingParams(**{**PARAMS.__dict__, "gravity_compensation": gravity})
    )
    s_ref = s_new = sensing.start_tare(model, sensing.initial_state())
    a_ref = a_new = initial_admittance_state(params, H)
    fused_ticks = 0
    for k, (x, R) in enumerate(_samples(np.random.default_rng(3), 400)):
        if k == 250:  # stiffen X while displaced: a release ramp of 0.5 s follows
            stiff = params.replace(compliant=(False, *mask[1:]))
            a_ref, a_new = retune_state(params, stiff, a_ref), retune_state(params, stiff, a_new)
            params = stiff
        fused_ticks += fusable(params, s_new, a_new)
        s_out, s_ref = sensing.sensing_step(model, s_ref, x, float(k), R)
        a_ref, a_out = admittance_step(params, a_ref, s_out.q_i, H)
        got = sensed_admittance_step(model, s_new, x, float(k), R, params, a_new, H)
        _assert_same(got, (s_out, s_ref, a_out, a_ref))
        s_new, a_new = got[1], got[3]
    assert 200 < fused_ticks < 400  # both paths ran


@pytest.mark.parametrize("bad", ["non_finite", "stale", "frozen", "saturated"])
def test_a_bad_sample_is_refused_with_its_reason_and_nothing_advances(bad):
    model = sensing.sensing_model(PARAMS)
    params = AdmittanceParams.paper_defaults(compliant=DOCKING_COMPLIANCE)
    pipeline, controller = sensing.SensingPipeline(PARAMS), AdmittanceController(params, H)
    samples = _samples(np.random.default_rng(5), 3)
    for k, (x, R) in enumerate(samples[:2]):
        sense_and_admit(pipeline, controller, x, float(k), R)
    s_before, a_before = pipeline.state, controller.state
    x, R = samples[2]
    stamp = 2.0
    if bad == "non_finite":
        x = np.r_[np.nan, x[1:]]
    elif bad == "stale":
        stamp = 1.0
    elif bad == "frozen":
        pipeline.state = s_before = s_before._replace(repeats=2, last_bytes=x.tobytes())
    else:
        x = np.r_[x[:5], 400.0]
    with pytest.raises(SensorDataError) as fused_error:
        sense_and_admit(pipeline, controller, x, stamp, R)
    with pytest.raises(SensorDataError) as plain_error:
        sensing.sensing_step(model, s_before, x, stamp, R)
    assert fused_error.value.reason == plain_error.value.reason == bad
    assert pipeline.state is s_before and controller.state is a_before


def test_pending_parameters_leave_the_admittance_step_to_the_caller():
    """With a retune queued, only the sensing runs: the controller's own step() applies the
    new parameters first (bumpless), as it always does."""
    params = AdmittanceParams.paper_defaults(compliant=DOCKING_COMPLIANCE)
    pipeline, controller = sensing.SensingPipeline(PARAMS), AdmittanceController(params, H)
    (x0, R0), (x1, R1) = _samples(np.random.default_rng(6), 2)
    sense_and_admit(pipeline, controller, x0, 0.0, R0)
    controller.retune(params.replace(damping="fixed"))
    a_before = controller.state
    s_out, a_out = sense_and_admit(pipeline, controller, x1, 1.0, R1)
    assert a_out is None and controller.state is a_before and controller.pending is not None
    assert controller.step(s_out.q_i).K_D is controller.params.K_Dc
