"""The runtime loop: exact time, commands at tick boundaries, bumpless tuning, faults that hold."""

from dataclasses import replace

import numpy as np
import pytest

from app.upper.loop import DockingLoop, LoopConfig, LoopError
from app.upper.messages import Command
from robot.sensor import SensorSample


def _run(loop, ticks):
    out = []
    for _ in range(ticks):
        loop.tick()
        out.append(loop.record)
    return out


def test_control_period_must_be_a_whole_number_of_plant_steps():
    with pytest.raises(LoopError):
        LoopConfig(control_dt=0.005, plant_dt=0.0015)
    with pytest.raises(LoopError):
        LoopConfig(motion="pid")
    assert LoopConfig().n_sub == 5


def test_sim_time_is_exact_and_paused_loop_does_not_advance():
    loop = DockingLoop(LoopConfig())
    assert loop.tick() is False and loop.t == 0.0
    loop.submit(Command.make("step", ticks=3))
    _run(loop, 5)
    assert loop.tick_count == 3 and loop.t == 3 * 0.005
    assert loop.plant.time == pytest.approx(loop.t, abs=1e-12)


def test_commands_apply_at_the_next_tick_boundary_not_before():
    loop = DockingLoop(LoopConfig())
    loop.submit(Command.make("run"))
    _run(loop, 2)
    loop.submit(Command.make("admittance", beta=1.5))
    assert loop.admittance_params.beta == 1.2  # queued, not applied
    loop.tick()
    assert loop.admittance_params.beta == 1.5


def test_refused_command_changes_nothing_and_is_reported():
    loop = DockingLoop(LoopConfig())
    before = loop.admittance_params
    for bad in (
        Command.make("admittance", beta=2.0),
        Command.make("admittance", gamma=float("nan")),
        Command.make("admittance", M_D=(-1, 5, 5, 0.6, 0.6, 0.6)),
        Command.make("arsmc", m_min=200.0),
        Command.make("filter", cutoff_hz=150.0),
        Command.make("warp", speed=9),
    ):
        loop.submit(bad)
        loop.tick()
        assert loop.last_refusal.startswith(bad.kind)
        assert loop.admittance_params is before


def test_gain_change_under_load_is_bumpless():
    """Retuning K_Pc and beta while 20 N acts keeps x_e and the leg forces continuous."""
    loop = DockingLoop(LoopConfig(sensor_noise=False))
    loop.submit(Command.make("run"))
    _run(loop, 60)  # the sensor is tared at rest during the first 0.2 s
    loop.submit(Command.make("inject", profile="step", wrench=(0, 0, 20.0, 0, 0, 0)))
    recs = _run(loop, 400)
    loop.submit(Command.make("admittance", K_Pc=(4, 4, 4, 8, 8, 8), beta=1.4))
    recs += _run(loop, 40)
    z = np.array([r.x_e[2] for r in recs])
    u = np.array([r.leg_forces for r in recs])
    dz = np.abs(np.diff(z))
    du = np.abs(np.diff(u, axis=0)).max(axis=1)
    # the first step under the new gains is of the size of the steps before it (no jump);
    # the offset then accelerates smoothly toward its new static value
    assert dz[399] <= 2.0 * dz[380:399].max()
    assert du[399] <= 2.0 * du[380:399].max() + 0.5
    # and the new stiffness is what the offset now heads for: 20 N / (4 N/mm) = 5 mm
    recs += _run(loop, 1200)
    assert recs[-1].x_e[2] == pytest.approx(5e-3, rel=0.05)


def test_estop_latches_holds_and_clear_resumes_from_the_measured_pose():
    loop = DockingLoop(LoopConfig(sensor_noise=False))
    loop.submit(Command.make("run"))
    _run(loop, 60)
    loop.submit(Command.make("inject", profile="step", wrench=(0, 0, 20.0, 0, 0, 0)))
    _run(loop, 200)
    loop.submit(Command.make("estop"))
    loop.tick()
    assert loop.run_state == "estop" and "estop" in loop.faults
    held = loop.plant.face_pose()[0].copy()
    loop.submit(Command.make("run"))  # run does not clear an E-stop
    _run(loop, 200)
    assert loop.run_state == "estop"
    assert np.linalg.norm(loop.plant.face_pose()[0] - held) < 2e-4  # holds despite 20 N
    t_plant, bias = loop.plant.time, loop.sensing.state.bias.copy()
    loop.submit(Command.make("clear_estop"))
    loop.tick()
    assert loop.run_state == "paused" and loop.faults == []
    # the robot is not teleported and the sensor is not re-tared where it stands (it might be
    # in contact): the plant's clock and the tare carry on
    assert loop.plant.time == t_plant and np.array_equal(loop.sensing.state.bias, bias)
    assert np.allclose(loop.scenario.start_face_pose[:3], loop.plant.face_pose()[0], atol=1e-9)
    loop.submit(Command.make("run"))
    _run(loop, 10)
    assert loop.run_state == "running"


def test_bad_sensor_data_holds_and_faults_never_reads_as_zero_force():
    loop = DockingLoop(LoopConfig(sensor_noise=False))
    loop.submit(Command.make("run"))
    _run(loop, 100)
    good_read = loop.sensor.read

    def nan_read(plant):
        s = good_read(plant)
        return SensorSample(s.seq, s.time, np.full(6, np.nan), s.saturated)

    loop.sensor.read = nan_read
    x_e_before = loop.record.x_e.copy()
    _run(loop, 2)
    assert "sensor_non_finite" in loop.faults and loop.run_state == "fault"
    pose = loop.plant.face_pose()[0].copy()
    _run(loop, 100)  # keeps holding: the plant is stepped, the robot does not move
    assert np.linalg.norm(loop.plant.face_pose()[0] - pose) < 1e-4
    assert np.array_equal(loop.record.x_e, x_e_before)


def test_headless_runs_with_the_same_inputs_are_identical():
    def run():
        loop = DockingLoop(LoopConfig(scenario="tracking", seed=3))
        loop.submit(Command.make("run"))
        return np.array([np.r_[r.face_actual, r.leg_forces, r.x_e] for r in _run(loop, 300)])

    assert np.array_equal(run(), run())


def test_fused_sensing_and_admittance_leave_the_loop_as_the_two_calls(monkeypatch):
    """The loop's compiled sensing + FVDAC call (control/sensed_admittance.py) against the
    two calls it replaces, over the tare, the approach, a gain change ramped in and the first
    contacts: every tick record, the plant state and both controller states equal to the bit."""
    import app.upper.loop as loop_module

    def run():
        loop = DockingLoop(LoopConfig(scenario="docking"))
        loop.submit(Command.make("run"))
        records = []
        for k in range(1300):
            if k == 400:
                loop.submit(Command.make("admittance", beta=1.3, K_Dc=(6, 6, 6, 12, 12, 12)))
            loop.tick()
            records.append(loop.record)
        return records, loop

    fused, fused_loop = run()
    monkeypatch.setattr(loop_module, "sense_and_admit", lambda p, c, *a: (p.step(*a), None))
    plain, plain_loop = run()
    assert fused_loop.phase.value != "approach"  # the run reached the pins
    for a, b in zip(fused, plain, strict=True):
        for name, x, y in zip(a._fields, a, b, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"t = {a.t}: {name}")
    for x, y in zip(fused_loop.plant.snapshot(), plain_loop.plant.snapshot(), strict=True):
        np.testing.assert_array_equal(x, y)
    assert fused_loop.admittance.params.beta == plain_loop.admittance.params.beta == 1.3
    for x, y in zip(fused_loop.admittance.state.law, plain_loop.admittance.state.law, strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(fused_loop.sensing.state, plain_loop.sensing.state, strict=True):
        assert x == y if not isinstance(x, np.ndarray) else np.array_equal(x, y)


def test_filter_and_gravity_compensation_survive_a_scenario_change_and_a_reset():
    """Tuned like every other parameter: a new scenario or a reset starts a fresh filter and a
    fresh tare, at the operator's cutoff and compensation, and the new cutoff's filter acts:
    a step of the raw wrench through 20 Hz reaches less of its value after 5 ms than at 80."""
    loop = DockingLoop(LoopConfig())
    loop.apply(Command.make("filter", cutoff_hz=20.0))
    loop.apply(Command.make("gravity_compensation", enabled=False))
    for change in (Command.make("scenario", name="response"), Command.make("reset")):
        loop.apply(change)
        assert loop.sensing.params.cutoff_hz == 20.0
        assert loop.sensing.params.gravity_compensation is False
        assert loop.sensing.taring  # the tare starts afresh at rest
    from control.sensing import SensingPipeline

    def first_rise(cutoff):
        pipe = SensingPipeline(replace(loop.sensing.params, cutoff_hz=cutoff))
        step = np.array([10.0, 0, 0, 0, 0, 0])
        outs = [pipe.step(step * (k > 0), k, np.eye(3)) for k in range(3)]  # 0, then the step
        return float(outs[-1].filtered[0])

    assert first_rise(20.0) < first_rise(80.0)
