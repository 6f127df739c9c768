"""The console's default runtime over the link: the loop in its own process (ProcessRuntime)
owns the RemoteLower and its socket, against a real lower-sim subprocess on loopback.

The link line's status reaches the parent through the snapshots; an E-stop reaches lower-sim;
lower-sim's death latches ``link_timeout`` and a clear is refused with the reason; with
lower-sim back the clear re-arms and the run resumes; a SIGKILLed loop process is found dead by
the supervisor (and a SIGSTOPped one found hung and killed), and a restart opens a fresh socket
on the same --listen address, a new upper session lower-sim counts. The console's command line
ends its loop process on SIGTERM and frees the port: a new console binds it at once; with no
lower computer answering it exits 2 with the reason."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.link.robot_options import RobotOptions
from app.upper.loop import LoopConfig
from app.upper.messages import Command
from app.upper.runtime import ProcessRuntime

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lowersim_harness import ROOT, LowerSimChild, free_port

pytestmark = pytest.mark.slow


def _wait(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


def udp_owners(port: int) -> set[int]:
    """The pids holding a UDP socket bound to ``port`` (from /proc/net/udp and each
    process's file descriptors)."""
    inodes = set()
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if int(fields[1].split(":")[1], 16) == port:
            inodes.add(f"socket:[{fields[9]}]")
    owners = set()
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for fd in (proc / "fd").iterdir():
                if os.readlink(fd) in inodes:
                    owners.add(int(proc.name))
                    break
        except OSError:  # gone, or not ours to read
            continue
    return owners


def _running_clean(rt, tries: int = 4) -> int:
    """Run until the loop runs with no fault latched; link faults this loaded machine causes
    first (a stall past the 15 ms watchdog) are cleared the operator's way and counted."""
    for cleared in range(tries):
        rt.submit(Command.make("run"))
        time.sleep(0.4)
        snap = rt.latest()
        if snap.run_state == "running" and not snap.faults and snap.link.fault is None:
            return cleared
        _wait(lambda: rt.latest().run_state in ("fault", "estop"), 5, "the fault latched")
        rt.submit(Command.make("clear_estop"))
        _wait(lambda: rt.latest().run_state == "paused", 10, "the clear")
    pytest.fail(f"no clean run in {tries} tries: {rt.latest().faults}")


def test_the_loop_process_drives_lower_sim_and_is_restarted_onto_the_same_address():
    upper, lower_port = free_port(), free_port()
    lower = LowerSimChild(lower_port, upper, scenario="hold")
    robot = RobotOptions("udp", ("127.0.0.1", lower_port), ("127.0.0.1", upper))
    rt = ProcessRuntime(LoopConfig(scenario="hold"), robot=robot)
    try:
        rt.start()
        assert udp_owners(upper) == {rt.pid}  # the loop process binds --listen, not the parent
        spurious = _running_clean(rt)
        snap = rt.latest()
        assert snap.link.kind == "udp" and snap.link.peer == f"127.0.0.1:{lower_port}"
        t0, w0 = snap.t, time.monotonic()
        first = snap.link.rtt_p50_ms, snap.link.rtt_p99_ms
        assert 0.0 < first[0] <= first[1] < 50.0  # [ms], loopback
        _wait(lambda: (rt.latest().link.rtt_p50_ms, rt.latest().link.rtt_p99_ms) != first, 5,
              "the RTT to move")  # fmt: skip
        time.sleep(1.0)
        snap = rt.latest()
        wall = time.monotonic() - w0
        assert 0.7 * wall < snap.t - t0 <= 1.05 * wall + 0.02  # one tick per State: real time
        assert snap.lateness_p99_ms > 0.0  # ticks late after their State's arrival, measured

        rt.submit(Command.make("estop"))  # down at once; lower-sim's States then say ESTOP
        _wait(lambda: "link_lower_estop" in rt.latest().faults, 5, "lower-sim in ESTOP")
        assert rt.latest().run_state == "estop" and rt.latest().link.fault == "lower_estop"
        rt.submit(Command.make("clear_estop"))  # HOLD + CLEAR_ESTOP until lower-sim holds
        _wait(lambda: rt.latest().run_state == "paused", 10, "the E-stop cleared")
        _running_clean(rt)

        lower.proc.kill()  # lower-sim dies: no State comes any more
        died = time.monotonic()
        _wait(lambda: "link_timeout" in rt.latest().faults, 5, "link_timeout latched")
        print(f"link_timeout latched {time.monotonic() - died:.3f} s after lower-sim died; "
              f"{spurious} spurious link faults cleared before")  # fmt: skip
        lower.stop()
        assert rt.latest().link.fault == "link_timeout" and rt.latest().run_state == "fault"
        rt.submit(Command.make("clear_estop"))  # needs States from the lower computer
        _wait(lambda: "no State from the lower computer" in rt.latest().last_refusal, 5,
              "the clear refused with the reason")  # fmt: skip
        assert rt.latest().run_state == "fault"  # nothing changed: still holding

        lower = LowerSimChild(lower_port, upper, scenario="hold")  # back, a new session
        received = rt.latest().link.received
        _wait(lambda: rt.latest().link.received > received + 5, 10, "States again")
        rt.submit(Command.make("clear_estop"))
        _wait(lambda: rt.latest().run_state == "paused", 10, "the clear once it is back")
        _running_clean(rt)
        t1 = rt.latest().t
        _wait(lambda: rt.latest().t > t1 + 0.3, 5, "the run resumed")

        old = rt.pid
        os.kill(old, signal.SIGKILL)
        _wait(lambda: rt.health().state == "exited", 5, "the dead loop process found")
        assert "SIGKILL" in rt.health().reason and "loop_down" in rt.latest().faults
        rt.restart()  # a fresh loop process, a fresh socket on the same --listen address
        assert rt.pid != old and udp_owners(upper) == {rt.pid}
        _running_clean(rt)
        t2 = rt.latest().t
        _wait(lambda: rt.latest().t > t2 + 0.3, 5, "the restarted loop running")
        assert rt.latest().link.peer == f"127.0.0.1:{lower_port}"

        hung = rt.pid
        os.kill(hung, signal.SIGSTOP)  # a hung loop process: no heartbeat, killed when found
        _wait(lambda: rt.health().state == "hung", 10, "the hung loop process found")
        rt.restart()
        assert rt.pid != hung and udp_owners(upper) == {rt.pid}
        _running_clean(rt)
        t3 = rt.latest().t
        _wait(lambda: rt.latest().t > t3 + 0.3, 5, "running after the hung one")
    finally:
        rt.stop()
        counts = lower.finish()
    assert counts["peer_restarts"] >= 2, counts["line"]  # each new upper session, told apart


def _console(argv) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "console", "--port", "0", *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 300.0  # a cold start compiles every kernel
    while True:
        line = proc.stdout.readline()
        if "stewart-dock console: http" in line:
            return proc
        if (not line and proc.poll() is not None) or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the console did not serve: {proc.communicate()[1][-2000:]}")


def test_sigterm_ends_the_consoles_loop_process_and_frees_the_port_for_the_next():
    upper, lower_port = free_port(), free_port()
    lower = LowerSimChild(lower_port, upper, scenario="hold")
    argv = ["--robot", "udp", "--lower", f"127.0.0.1:{lower_port}", "--listen",
            f"127.0.0.1:{upper}"]  # fmt: skip
    procs = []
    try:
        for _ in range(2):  # the second starts at once on the same --listen port
            proc = _console(argv)
            procs.append(proc)
            owners = udp_owners(upper)
            assert len(owners) == 1 and proc.pid not in owners  # the loop process holds it
            (child,) = owners
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(60) == 0
            _wait(lambda c=child: not Path(f"/proc/{c}").exists(), 10, "the loop process gone")
            assert udp_owners(upper) == set()
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
            proc.communicate()
        counts = lower.finish()
    assert counts["peer_restarts"] >= 1, counts["line"]


def test_no_lower_computer_answering_the_loop_process_ends_the_console_with_exit_2():
    upper, lower_port = free_port(), free_port()  # nothing listens on lower_port
    argv = ["console", "--port", "0", "--robot", "udp", "--lower", f"127.0.0.1:{lower_port}",
            "--listen", f"127.0.0.1:{upper}"]  # fmt: skip
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert f"no State from the lower computer at 127.0.0.1:{lower_port}" in done.stderr
    assert "stewart-dock console: http" not in done.stdout  # never served
    assert udp_owners(upper) == set()
