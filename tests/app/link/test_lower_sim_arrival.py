"""lower-sim applies a command from the first 1 ms substep that starts after it arrived, within
the period of the State it answers (docs/protocol.md 1): ``stewart-dock lower-sim`` in a
subprocess (--audit), the upper computer's loop over RemoteLower in the test's thread, real
UDP on loopback, both at SCHED_FIFO where allowed (as tests/app/link/test_lower_sim.py)."""

import math
import sys
import time
from pathlib import Path

import pytest

from app.link.protocol import decode_command
from app.link.realtime import freeze_heap, realtime
from app.link.remote_lower import RemoteLower
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from robot.geometry import StewartGeometry

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lowersim_harness import RT, LowerSimChild, audit_violations, free_port, recording

pytestmark = pytest.mark.slow
N_SUB = 5


def test_each_command_drives_its_own_period_from_the_substep_after_its_arrival(tmp_path):
    upper, lower = free_port(), free_port()
    child = LowerSimChild(lower, upper, tmp_path / "audit", scenario="hold")
    remote = None
    try:
        with realtime(RT):
            remote = RemoteLower.connect(
                ("127.0.0.1", lower), ("127.0.0.1", upper), StewartGeometry()
            )
            sent = recording(remote)
            lead = {}  # echo -> the answer's send time after that State's timestamp [ns]
            send = remote.link.transport.send

            def timed_send(data, to=None):
                cmd, newest = decode_command(data), remote.rules.newest
                if newest is not None and cmd.echo == newest.sequence:
                    lead[cmd.echo] = time.monotonic_ns() - newest.timestamp_ns
                return send(data, to)

            remote.link.transport.send = timed_send
            loop = DockingLoop(LoopConfig(scenario="hold"), lower=remote)
            freeze_heap()
            loop.submit(Command.make("run"))
            for _ in range(300):
                loop.tick()
            why = (loop.faults, remote.status())
            assert remote.measure().drive == "run", why
    finally:
        if remote is not None:
            remote.close()
        counts = child.finish()
    applied = counts["applied_log"]
    assert audit_violations(applied, sent) == []
    within = [row for row in applied if row[5] < N_SUB]
    for _session, _seq, echo, _newest, _crc, substep, rtt_us in applied:
        # the lower computer timed the arrival no earlier than the upper sent it (one clock)
        assert rtt_us * 1000 + 1000 >= lead[echo]
        # the first substep starting at or after the arrival, or the next boundary (N_SUB)
        first = min(N_SUB, math.ceil(rtt_us / 1000))
        assert first <= substep <= min(N_SUB, math.ceil((rtt_us + 1) / 1000)), (rtt_us, substep)
    assert len(within) >= 0.5 * len(applied) > 100, counts["line"]
    # each late one (applied from the next boundary) was counted late and missed (the late
    # ones also count the keeper's HOLD answers while the loop was being built)
    assert len(applied) - len(within) <= counts["late"] <= counts["missed"], counts["line"]
