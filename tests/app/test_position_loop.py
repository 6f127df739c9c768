"""The position servo in the loop: the compiled substep (app/lower/gated_position.py inside
app/lower/substep_kernel.py) against the general path it short-cuts, and what the stiff servo does
to a docking run without compliance."""

import numpy as np
import pytest

from app.lower.gated_arsmc import OK
from app.lower.gated_position import gated_position
from app.lower.safety import GateLimits, SafetyParams, gate_violation, substep_violation
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from app.upper.world import Misalignment
from control.errors import ControlError
from control.position_servo import (
    PositionServoParams,
    PositionServoState,
    kernel_gains,
    position_step,
)
from robot.geometry import StewartGeometry

G = StewartGeometry()
LIM = GateLimits.for_geometry(G, SafetyParams())
PARAMS = PositionServoParams(inertia=73.0, force_limit=0.9 * LIM.max_force)
DT = 1e-3


def _general(x, x_dot, l_d, ld_dot, u_ff, integral):
    if substep_violation(LIM, x, x_dot, None, l_d, ld_dot) is not None:
        return None
    try:
        u, state, e = position_step(
            PARAMS, PositionServoState(integral), x, x_dot, l_d, ld_dot, u_ff, DT
        )
    except ControlError:
        return None
    if gate_violation(LIM, u, l_d, ld_dot) is not None:
        return None
    return u, e, state.integral


def test_fused_answer_equals_the_general_path():
    """It answers OK exactly where the general path lets the forces through, with its forces,
    error and integral to the bit (the servo saturates below the gate's limit here, so its
    forces always pass; a bad leg or reference does not)."""
    rng = np.random.default_rng(7)
    mid, half = 0.5 * (LIM.length_min + LIM.length_max), 0.5 * (LIM.length_max - LIM.length_min)
    counts = {"ok": 0, "refused": 0}
    gains = np.array(kernel_gains(PARAMS, DT))
    for _ in range(4000):
        x = mid + half * rng.uniform(-1.05, 1.05, 6)
        l_d = x + rng.normal(scale=2e-3, size=6)
        x_dot = LIM.max_speed * rng.uniform(-1.05, 1.05, 6)
        ld_dot = x_dot + rng.normal(scale=0.01, size=6)
        args = [x, x_dot, l_d, ld_dot, rng.normal(scale=300, size=6), rng.normal(0, 1e-4, 6)]
        if rng.random() < 0.1:
            args[int(rng.integers(6))][int(rng.integers(6))] = rng.choice([np.nan, np.inf])
        out = [np.full(6, -1.0) for _ in range(3)]
        status = gated_position(LIM._bounds, *args[:4], args[4], args[5], np.zeros(6), gains, *out)
        ref = _general(*args)
        assert (status == OK) == (ref is not None)
        if ref is None:
            counts["refused"] += 1
            continue
        counts["ok"] += 1
        for got, want in zip(out, ref, strict=True):
            np.testing.assert_array_equal(got, want)
    assert counts["ok"] > 1000 and counts["refused"] > 1000, counts


def test_loop_with_and_without_the_batched_path_runs_the_same():
    """A docking run without compliance under the position servo (approach, then the pins in
    their lead-ins), batched and general substep by substep: the same plant states, servo
    integral and records to the bit."""
    cfg = LoopConfig(scenario="docking", motion="position", compliance=False)
    loops = [DockingLoop(cfg) for _ in range(2)]
    loops[1].lower._batched_substeps = lambda *a: (0, None)
    for loop in loops:
        loop.submit(Command.make("run"))
    for _ in range(round(9.5 / 0.005)):
        for loop in loops:
            loop.tick()
    assert loops[0].record.contact_force_max > 0.0  # in contact
    a, b = (loop.plant.snapshot() for loop in loops)
    for name in a._fields:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(
        loops[0].position.state.integral, loops[1].position.state.integral
    )
    assert np.any(loops[0].position.state.integral != 0.0)  # the servo did integrate
    assert loops[0].faults == loops[1].faults == []
    ra, rb = (loop.record for loop in loops)
    for name in ra._fields:
        va, vb = getattr(ra, name), getattr(rb, name)
        if isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb, err_msg=name)
        else:
            assert va == vb, name


def test_commissioned_gains_are_designed_for_the_legs_effective_inertia():
    loop = DockingLoop(LoopConfig(motion="position"))
    inertia = loop.nominal.leg_dynamics(G.home_position, np.eye(3)).inertia
    p = loop.position.params
    assert p.inertia == pytest.approx(np.mean(np.diag(inertia)), rel=1e-12)
    assert 60.0 < p.inertia < 90.0  # ~73 kg per leg: platform, legs and the 52.68 kg segment
    assert p.force_limit == G.max_leg_force and p.stable_at(loop.config.plant_dt)


@pytest.mark.slow
def test_compliance_off_under_the_position_servo_is_a_rigid_collision():
    """Following the plan under a stiff servo with integral action, the jammed pins load up
    until the 200 N rigid-collision limit: the loop holds and backs off, nothing docks."""
    from app.experiments import docking

    off, *_ = docking.simulate(
        compliance=False, motion="position", misalignment=Misalignment(), progress=False
    )
    assert off["rigid_collision"] and not off["docked"]
    assert off["peak_contact_force_n"] >= 200.0
    assert off["faults"] == ["rigid_collision"]
