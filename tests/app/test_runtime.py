"""The runtime the console drives: same trajectory as a headless loop, in a thread or a process."""

import time

import numpy as np
import pytest

from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from app.upper.runtime import ProcessRuntime, Runtime, loop_params


def _wait(predicate, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.01)
    raise AssertionError("condition not reached in time")


def _headless(config, ticks):
    loop = DockingLoop(config)
    loop.submit(Command.make("step", ticks=ticks))
    for _ in range(ticks):
        loop.tick()
    return loop.record


def test_threaded_runtime_reproduces_the_headless_loop_exactly():
    config = LoopConfig(scenario="tracking", seed=7)
    reference = _headless(config, 400)
    rt = Runtime(config, speed=0.0)  # as fast as it can: sim time stays exact anyway
    rt.start()
    try:
        rt.submit(Command.make("step", ticks=400))
        _wait(lambda: rt.latest().tick == 400)
        time.sleep(0.05)
        assert rt.latest().tick == 400  # stepping stops at 400: the loop is paused
    finally:
        rt.stop()
    rec = rt.loop.record
    assert rec.t == reference.t
    assert np.array_equal(rec.face_actual, reference.face_actual)
    assert np.array_equal(rec.leg_forces, reference.leg_forces)
    assert np.array_equal(rec.x_e, reference.x_e)
    assert rt.latest().face_pose == tuple(float(v) for v in reference.face_actual)


def test_snapshot_reports_parameters_in_paper_units():
    rt = Runtime(LoopConfig())
    params = dict(loop_params(rt.loop))
    assert params["admittance.M_D"] == pytest.approx((5, 5, 5, 0.6, 0.6, 0.6))
    assert params["admittance.K_Pc"] == pytest.approx((8,) * 6)
    assert params["arsmc.k"] == pytest.approx(2.0) and params["arsmc.upsilon"] == pytest.approx(0.5)
    rt.submit(Command.make("admittance", K_Pc=(6, 6, 6, 8, 8, 8)))
    snap = rt.step_once()
    assert dict(snap.params)["admittance.K_Pc"] == pytest.approx((6, 6, 6, 8, 8, 8))
    # the loop stores SI: 6 N/mm = 6000 N/m
    assert rt.loop.admittance_params.K_Pc[0] == pytest.approx(6000.0)


def test_process_runtime_has_the_same_interface_and_trajectory():
    config = LoopConfig(scenario="tracking", seed=7)
    reference = _headless(config, 200)
    rt = ProcessRuntime(config, speed=0.0)
    rt.start()
    try:
        rt.submit(Command.make("step", ticks=200))
        _wait(lambda: rt.latest().tick == 200)
        snap = rt.latest()
    finally:
        rt.stop()
    assert snap.t == reference.t
    assert snap.face_pose == tuple(float(v) for v in reference.face_actual)
    assert snap.leg_forces == tuple(float(v) for v in reference.leg_forces)
    p, _ = rt.fixed_face_pose()
    assert np.allclose(p, DockingLoop(config).fixed_face[0])
