"""The upper/lower computer boundary (app/lower/interface.py): the loop drives its lower
computer only through LegCommand / Measured, the embedded one measures what forward
kinematics of its legs gives, refuses bad input, honours hold and E-stop, and its faults and a
link's latch in the loop."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.lower.embedded import EmbeddedLower
from app.lower.interface import LegCommand, LinkStatus, LowerError
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from app.upper.world import DockingCell
from robot.geometry import StewartGeometry
from robot.kinematics import forward_kinematics

ROOT = Path(__file__).resolve().parents[2]
G = StewartGeometry()
ZERO = np.zeros(6)


def _lower(config: LoopConfig) -> EmbeddedLower:
    cell = DockingCell(geometry=G, misalignment=config.misalignment)
    return EmbeddedLower(cell, config.plant_dt, config.n_sub, seed=config.seed)


def test_the_upper_computer_runs_the_same_with_a_lower_computer_it_was_handed():
    """The default (built from the config) and an EmbeddedLower passed in: every record and
    the plant state equal to the bit over an approach into the pins with a push."""
    config = LoopConfig(scenario="docking", seed=4)
    loops = [DockingLoop(config), DockingLoop(config, lower=_lower(config))]
    for loop in loops:
        loop.submit(Command.make("run"))
    for k in range(700):
        if k == 300:
            for loop in loops:
                loop.submit(Command.make("inject", profile="step", wrench=(0, 0, 8.0, 0, 0, 0)))
        for loop in loops:
            loop.tick()
        a, b = (loop.record for loop in loops)
        for name, x, y in zip(a._fields, a, b, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"t = {a.t}: {name}")
    for x, y in zip(*(loop.plant.snapshot() for loop in loops), strict=True):
        np.testing.assert_array_equal(x, y)
    assert loops[0].faults == loops[1].faults == []


def test_the_upper_computer_module_imports_nothing_of_the_plant():
    script = (
        "import json, sys; import app.upper.loop; print(json.dumps([m for m in sys.modules if m in "
        "('robot.plant', 'robot.contact', 'robot.nominal', 'robot.closed_chain', "
        "'app.lower.embedded', 'app.lower.substep_kernel', 'pinocchio')]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_the_measured_pose_is_the_forward_kinematics_of_the_measured_legs():
    loop = DockingLoop(LoopConfig(scenario="tracking"))
    loop.submit(Command.make("run"))
    loop.submit(Command.make("inject", profile="step", wrench=(5.0, 0, 20.0, 0, 1.0, 0)))
    for _ in range(400):  # moving: the admittance follows the push
        loop.tick()
    m = loop.measured
    assert np.abs(m.leg_rates).max() > 1e-4  # not at rest
    p, R = forward_kinematics(G, m.leg_lengths)  # from home, not from the answer
    np.testing.assert_allclose(p, m.p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(R, m.R, rtol=0, atol=1e-9)
    assert np.linalg.norm(m.p - G.home_position) > 1e-4  # away from the starting guess


def test_bad_input_is_refused_and_changes_nothing():
    lower = _lower(LoopConfig())
    before = lower.plant.snapshot()
    legs = lower.measure().leg_lengths
    for bad in (
        lambda: lower.period("run", None),
        lambda: lower.period(LegCommand(legs, ZERO, ZERO), np.zeros((4, 6))),
        lambda: lower.period(LegCommand(legs, ZERO, ZERO), np.zeros((5, 6), dtype=np.float32)),
        lambda: LegCommand(legs[:5], ZERO, ZERO),
        lambda: LegCommand(legs, ZERO, ["a"] * 6),
        lambda: LegCommand(legs, ZERO, ZERO, mode="fast"),
        lambda: lower.configure(motion="torque"),
        lambda: lower.configure(arsmc={"c": 20}),
        lambda: LinkStatus(kind="serial"),
        lambda: LinkStatus(late=-1),
    ):
        with pytest.raises(LowerError):
            bad()
    for x, y in zip(before, lower.plant.snapshot(), strict=True):
        np.testing.assert_array_equal(x, y)
    assert lower.faults == [] and lower.drive == "run" and lower.motion == "arsmc"


def test_a_non_finite_reference_is_the_output_gates_to_refuse():
    lower = _lower(LoopConfig())
    legs = np.array(lower.measure().leg_lengths)
    legs[2] = np.nan
    m = lower.period(LegCommand(legs, ZERO, ZERO), None)
    assert m.faults == ("gate_non_finite",)
    assert np.all(np.isfinite(m.leg_lengths)) and np.abs(m.leg_rates).max() < 1e-2


def test_estop_holds_the_legs_measured_then_until_cleared_and_armed():
    lower = _lower(LoopConfig(sensor_noise=False))
    start = np.array(lower.measure().leg_lengths)
    for k in range(20):  # every leg out at 10 mm/s for 0.1 s
        m = lower.period(LegCommand(start + 0.01 * k * 0.005, np.full(6, 0.01), ZERO), None)
    assert m.drive == "run" and np.all(m.leg_lengths > start + 5e-4)
    at_estop = np.array(m.leg_lengths)
    far = LegCommand(start + 0.003, ZERO, ZERO)
    m = lower.period(LegCommand(start + 0.003, ZERO, ZERO, mode="estop"), None)
    for _ in range(200):  # 1 s: the references (3 mm out) are ignored, RUN does not re-arm
        m = lower.period(far, None)
    assert m.drive == "estop"
    assert np.abs(m.leg_lengths - at_estop).max() < 5e-4  # stopped within 0.5 mm
    with pytest.raises(LowerError):
        lower.arm()
    lower.clear()
    assert lower.measure().drive == "hold"
    held = np.array(lower.measure().leg_lengths)
    for _ in range(20):
        m = lower.period(far, None)
    assert m.drive == "hold" and np.abs(m.leg_lengths - held).max() < 1e-4
    lower.arm()
    for _ in range(200):
        m = lower.period(far, None)
    assert m.drive == "run" and np.abs(m.leg_lengths - (start + 0.003)).max() < 2e-4
    assert m.faults == ()


class _LinkLower(EmbeddedLower):
    """The embedded lower computer behind a link whose fault the test sets (cleared, as a
    link's, by clear())."""

    link_fault: str | None = None

    def status(self) -> LinkStatus:
        return LinkStatus(kind="udp", peer="127.0.0.1:1", fault=self.link_fault)

    def clear(self) -> None:
        self.link_fault = None
        super().clear()


def test_a_link_fault_latches_holds_and_clear_estop_re_arms_the_lower_computer():
    config = LoopConfig(scenario="tracking", sensor_noise=False)
    lower = _LinkLower(DockingCell(geometry=G, misalignment=config.misalignment))
    loop = DockingLoop(config, lower=lower)
    loop.submit(Command.make("run"))
    for _ in range(50):
        loop.tick()
    lower.link_fault = "timeout"
    loop.tick()
    assert loop.faults == ["link_timeout"] and loop.run_state == "fault"
    held = loop.record.face_actual.copy()
    for _ in range(100):
        loop.tick()
    assert np.abs(loop.record.face_actual[:3] - held[:3]).max() < 1e-4
    loop.submit(Command.make("clear_estop"))
    loop.tick()
    assert loop.faults == [] and loop.run_state == "paused" and lower.drive == "run"
    loop.submit(Command.make("run"))
    for _ in range(10):
        loop.tick()
    assert loop.faults == [] and loop.run_state == "running"


def test_a_gate_fault_of_the_lower_computer_latches_in_the_loop_and_clears_with_it():
    loop = DockingLoop(LoopConfig(scenario="hold", sensor_noise=False))
    loop.submit(Command.make("run"))
    for _ in range(20):
        loop.tick()
    loop.lower._batched_substeps = lambda *a: (0, None)  # the general path, where it fails
    good = loop.lower._motion_step
    loop.lower._motion_step = lambda *a: good(*a) * 1e6  # far past the force limit
    loop.tick()
    assert loop.faults == ["gate_force"] and loop.run_state == "fault"
    assert loop.measured.faults == ("gate_force",)
    for _ in range(100):  # the last-resort hold keeps it still
        loop.tick()
    loop.lower._motion_step = good
    loop.submit(Command.make("clear_estop"))
    loop.tick()
    assert loop.faults == [] and loop.measured.faults == () and loop.run_state == "paused"


class _NoResetLower(EmbeddedLower):
    """A lower computer that, like a real robot, cannot be reset once it runs."""

    def reset(self, p, R) -> None:
        if getattr(self, "running", False):
            raise LowerError("a real robot cannot be reset")
        super().reset(p, R)


def test_a_lower_computer_that_cannot_be_reset_starts_where_the_robot_stands():
    config = LoopConfig(scenario="hold", sensor_noise=False)
    lower = _NoResetLower(DockingCell(geometry=G, misalignment=config.misalignment))
    lower.reset(G.home_position + np.array([0.004, -0.003, 0.002]), np.eye(3))
    lower.running = True
    loop = DockingLoop(config, lower=lower)  # "hold": holds the measured pose
    start = loop.scenario.start_face_pose
    face = loop.measured.p + G.face_in_platform
    np.testing.assert_allclose(start[:3], face, atol=1e-9)
    loop.submit(Command.make("run"))
    for _ in range(100):
        loop.tick()
    assert loop.faults == [] and np.abs(loop.record.face_actual[:3] - face).max() < 1e-4
    before = (loop.scenario, loop.tick_count)
    with pytest.raises(ValueError, match=r"stands .* mm"):
        loop.load_scenario("docking")  # 4 mm off its start: refused, nothing changed
    assert (loop.scenario, loop.tick_count) == before and loop.lower.drive == "run"


def test_a_link_fault_already_named_link_is_latched_under_its_own_name():
    """UpperRules names its watchdog trip ``link_timeout``: latched as that, not link_link_."""
    config = LoopConfig(scenario="tracking", sensor_noise=False)
    lower = _LinkLower(DockingCell(geometry=G, misalignment=config.misalignment))
    loop = DockingLoop(config, lower=lower)
    loop.submit(Command.make("run"))
    for _ in range(10):
        loop.tick()
    lower.link_fault = "link_timeout"
    loop.tick()
    assert loop.faults == ["link_timeout"] and loop.run_state == "fault"
