"""The console's runtime (the loop in its thread) driving lower-sim over the link: ticks
paced by the lower computer's States (app/link/link_pacer.py), a pause held by the link's
keeper without the lower computer timing out, Run resuming from the measured pose."""

import sys
import time
from pathlib import Path

import pytest

from app.link.robot_options import RobotOptions
from app.upper.loop import LoopConfig
from app.upper.messages import Command
from app.upper.runtime import Runtime

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lowersim_harness import LowerSimChild, free_port

pytestmark = pytest.mark.slow


def _sim_time_over(rt, seconds):
    t0, w0 = rt.loop.t, time.monotonic()
    time.sleep(seconds)
    return rt.loop.t - t0, time.monotonic() - w0


def test_the_runtime_runs_at_the_lower_computers_pace_and_a_pause_holds_it(tmp_path):
    upper, lower = free_port(), free_port()
    child = LowerSimChild(lower, upper, scenario="hold")
    robot = RobotOptions("udp", ("127.0.0.1", lower), ("127.0.0.1", upper))
    rt = None
    try:
        rt = Runtime(LoopConfig(scenario="hold"), robot=robot)
        rt.start()
        rt.submit(Command.make("run"))
        time.sleep(0.5)
        sim, wall = _sim_time_over(rt, 1.0)
        assert 0.7 * wall < sim <= 1.05 * wall + 0.01  # real time: one tick per State
        assert rt.loop.lower.measure().drive == "run"
        rt.submit(Command.make("pause"))
        time.sleep(0.2)
        paused_at = rt.loop.t
        time.sleep(0.5)  # 100 periods: the keeper answers, the lower computer never times out
        assert rt.loop.t == paused_at
        assert rt.loop.lower.measure().drive == "hold"
        rt.submit(Command.make("run"))
        time.sleep(0.5)
        assert rt.loop.t > paused_at + 0.3
        why = (rt.loop.faults, rt.loop.lower.status(), rt.loop.lower.counts())
        assert rt.loop.lower.measure().drive == "run", why
        status = rt.loop.lower.status()
        assert status.kind == "udp" and status.fault is None
        assert not [f for f in rt.loop.faults if f.startswith("link_")]
    finally:
        if rt is not None:
            rt.stop()
        counts = child.finish()
    assert counts["timeouts"] == 0 and counts["holds"] == 1, counts["line"]  # the pause's hold
