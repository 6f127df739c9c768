"""The loop's supervisor (issue 13 items 3 and 7): a killed or hung loop is seen within a few
periods, latched as a fault the operator sees, every command is refused with a reason, the
console restarts a clean loop, and a loop process never outlives its console."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from app.upper.loop import LoopConfig
from app.upper.messages import Command, Snapshot
from app.upper.runtime import ProcessRuntime, Runtime
from app.upper.supervisor import (
    LOOP_DOWN_FAULT,
    LoopDown,
    LoopHealth,
    SupervisorPolicy,
    Verdict,
    Watchdog,
    describe_exit,
    down_snapshot,
)


def _until(predicate, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:  # a zombie (exited, not yet reaped by its parent) is gone too
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_the_verdict_latches_the_first_loss_until_a_restart():
    seen = []
    v = Verdict(on_down=seen.append)
    assert not v.health.down and v.set("running").state == "running"
    v.set("exited", "killed by SIGKILL")
    v.set("hung", "later")  # latched: the first verdict stands
    assert v.health.state == "exited" and v.health.reason == "killed by SIGKILL"
    assert [h.state for h in seen] == ["exited"] and v.losses == 1
    assert "refused" in v.health.refusal("estop") and "Restart loop" in v.health.refusal("x")
    v.set("starting")
    assert v.health.down and "restarting" in v.health.refusal("run")
    v.set("running")
    assert not v.health.down


def test_the_down_snapshot_reports_the_fault_and_keeps_the_rest():
    last = Snapshot(tick=7, t=0.035, run_state="running", faults=("estop",))
    snap = down_snapshot(last, LoopHealth("exited", "killed by SIGKILL"))
    assert snap.run_state == "fault" and snap.faults == ("estop", LOOP_DOWN_FAULT)
    assert snap.tick == 7 and "killed by SIGKILL" in snap.last_refusal
    assert down_snapshot(snap, LoopHealth("hung", "x")).faults.count(LOOP_DOWN_FAULT) == 1


def test_the_watchdog_measures_silence_since_the_heartbeat_last_changed():
    now = [0.0]
    w = Watchdog(clock=lambda: now[0])
    w.saw(1)
    now[0] = 0.3
    w.saw(1)  # the same heartbeat again is no beat
    assert w.silence() == pytest.approx(0.3)
    w.saw(2)
    assert w.silence() == 0.0


def test_policy_and_exit_descriptions():
    for bad in (0.0, -1.0, float("nan"), float("inf"), True, "1"):
        with pytest.raises(ValueError):
            SupervisorPolicy(hang_after_s=bad)
    assert describe_exit(-9) == "killed by SIGKILL" and describe_exit(3) == "exit code 3"


def test_a_loop_thread_that_raises_is_down_until_restarted():
    rt = Runtime(LoopConfig(scenario="hold"), speed=0.0, policy=SupervisorPolicy(poll_s=0.01))

    def broken():
        raise FloatingPointError("a bug in a tick")

    rt.loop.tick = broken
    rt.start()
    try:
        assert _until(lambda: rt.health().state == "exited", 5.0)
        assert "FloatingPointError" in rt.health().reason
        with pytest.raises(LoopDown, match="refused"):
            rt.submit(Command.make("run"))
        snap = rt.latest()
        assert snap.run_state == "fault" and LOOP_DOWN_FAULT in snap.faults
        rt.restart()  # a clean loop: a new DockingLoop, its own tick
        assert rt.health().state == "running"
        rt.submit(Command.make("step", ticks=3))
        assert _until(lambda: rt.latest().tick == 3, 10.0)
        with pytest.raises(LoopDown, match="nothing to restart"):
            rt.restart()
    finally:
        rt.stop()


@pytest.fixture(scope="module")
def isolated():
    rt = ProcessRuntime(LoopConfig(scenario="hold"), speed=1.0)
    rt.start()
    yield rt
    rt.stop()


def test_a_killed_loop_process_is_latched_refused_and_restarted(isolated):
    rt = isolated
    pid = rt.pid
    assert rt.health().state == "running"
    beat = rt.latest().heartbeat
    assert _until(lambda: rt.latest().heartbeat > beat)  # paused, it still beats
    os.kill(pid, signal.SIGKILL)
    t0 = time.monotonic()
    assert _until(lambda: rt.health().state == "exited", 5.0)
    detected = time.monotonic() - t0
    assert detected < 3.0  # its exit wakes the supervisor (figures: benchmarks/hostile_clients)
    assert "SIGKILL" in rt.health().reason
    for kind in ("estop", "pause", "run"):
        with pytest.raises(LoopDown, match=f"{kind} refused: the loop exited"):
            rt.submit(Command.make(kind))
    snap = rt.latest()
    assert snap.run_state == "fault" and LOOP_DOWN_FAULT in snap.faults
    rt.restart()
    assert rt.health().state == "running" and rt.pid != pid and _gone(pid)
    rt.submit(Command.make("step", ticks=2))
    assert _until(lambda: rt.latest().tick == 2, 10.0)
    assert rt.latest().run_state == "paused"


def test_a_hung_loop_process_is_found_killed_and_latched(isolated):
    rt = isolated
    pid = rt.pid
    os.kill(pid, signal.SIGSTOP)  # alive, but not a single beat more
    t0 = time.monotonic()
    try:
        assert _until(lambda: rt.health().state == "hung", 5.0)
        detected = time.monotonic() - t0
    finally:
        if not _gone(pid):
            os.kill(pid, signal.SIGCONT)
    # silence counts from the last beat, which came up to a period (5 ms) and the pipe's
    # delivery before the SIGSTOP that t0 follows
    assert rt.policy.hang_after_s - 0.05 <= detected < rt.policy.hang_after_s + 3.0
    assert _until(lambda: _gone(pid), 5.0)  # a hung loop is not left to wake up later
    with pytest.raises(LoopDown, match="hung"):
        rt.submit(Command.make("run"))
    rt.restart()
    assert rt.health().state == "running"


_ORPHAN = textwrap.dedent(
    """
    import os, sys
    from app.upper.loop import LoopConfig
    from app.upper.runtime import ProcessRuntime
    rt = ProcessRuntime(LoopConfig(scenario="hold"), speed=1.0)
    rt.start()
    print(rt.pid, flush=True)
    sys.stdin.readline()
    os._exit(3)  # a crash: no finally, no atexit, nothing stops the child
    """
)


def test_a_loop_process_whose_parent_crashed_stops_by_itself():
    parent = subprocess.Popen(
        [sys.executable, "-c", _ORPHAN],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        child = int(parent.stdout.readline())
        assert not _gone(child)
        parent.stdin.write("\n")
        parent.stdin.flush()
        assert parent.wait(30) == 3
        assert _until(lambda: _gone(child), 5.0)
    finally:
        parent.kill()


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except FileNotFoundError:
        return []


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_the_console_ends_its_loop_process_on_every_stop_signal(sig):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "console", "--isolate", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,  # our own process group: a terminal's Ctrl-C reaches both
    )
    try:
        line = ""
        deadline = time.monotonic() + 90.0
        while "stewart-dock console:" not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read()
        loops = [p for p in _children(proc.pid) if "spawn" in _cmdline(p)]
        assert len(loops) == 1
        t0 = time.monotonic()
        if sig == signal.SIGINT:  # Ctrl-C goes to the whole foreground group
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        proc.wait(10)
        elapsed = time.monotonic() - t0
        assert _until(lambda: _gone(loops[0]), 5.0)
        err = proc.stderr.read()
        assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
        assert elapsed < 5.0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline") as f:
            return f.read().replace("\0", " ")
    except FileNotFoundError:
        return ""
