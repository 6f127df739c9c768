"""Acceptance of the link with the real robot simulation behind it: ``stewart-dock lower-sim``
in a subprocess, the upper computer's loop (DockingLoop over RemoteLower) in this process, real
UDP sockets on loopback, directly or through ``stewart-dock link-proxy`` in its own process.

The docking run is a short one that reaches contact and docks (lowersim_harness.SHORT_DOCKING:
9.5 s of sim time, at real time over the link; the full run is 23 s). Every applied command is
audited against the bytes the upper really sent (lower-sim --audit).
"""

import sys
import time
from pathlib import Path

import numpy as np
import pytest

from app.link.protocol import Fault
from app.link.realtime import freeze_heap, realtime
from app.link.remote_lower import RemoteLower
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from app.upper.world import Misalignment
from robot.geometry import StewartGeometry

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lowersim_harness import (
    MISALIGNMENT,
    RT,
    SHORT_DOCKING,
    SHORT_DOCKING_S,
    LowerSimChild,
    ProxyChild,
    audit_violations,
    free_port,
    recording,
)

pytestmark = pytest.mark.slow

GEOMETRY = StewartGeometry()
CONFIG = LoopConfig(
    scenario="docking",
    scenario_args=SHORT_DOCKING,
    misalignment=Misalignment.parse(MISALIGNMENT),
)
TICKS = round(SHORT_DOCKING_S / CONFIG.control_dt)


def _ticks(loop, n, on_tick=None):
    records = []
    for _ in range(n):
        loop.tick()
        records.append(loop.record)
        if on_tick is not None:
            on_tick(loop)
    return records


@pytest.fixture(scope="module")
def embedded():
    """The same short docking run on the embedded lower computer: its peak contact force."""
    loop = DockingLoop(CONFIG)
    loop.submit(Command.make("run"))
    records = _ticks(loop, TICKS)
    assert loop.phase.value == "docked"
    return max(r.contact_force_max for r in records)


class Over:
    """One run over the link: lower-sim (through a proxy if ``impairment``), the loop here."""

    def __init__(
        self, tmp_path, scenario="docking", config=CONFIG, apply_at="arrival", **impairment
    ):
        self.upper_port, self.lower_port = free_port(), free_port()
        self.proxy = None
        target = self.lower_port
        peer = self.upper_port
        if impairment:
            up_side, low_side = free_port(), free_port()
            peer, target = low_side, up_side
        self.lower = LowerSimChild(self.lower_port, peer, tmp_path / "audit", scenario, apply_at)
        if impairment:
            self.proxy = ProxyChild(
                up_side, low_side, self.lower_port, self.upper_port, seed=7, **impairment
            )
        self._rt = realtime(RT)
        self.scheduling = self._rt.__enter__()
        self.remote = RemoteLower.connect(
            ("127.0.0.1", target), ("127.0.0.1", self.upper_port), GEOMETRY, n_sub=config.n_sub
        )
        self.sent = recording(self.remote)
        self.loop = DockingLoop(config, lower=self.remote)
        freeze_heap()  # as the experiments and the runtime do over the link

    def run(self, n, on_tick=None):
        self.loop.submit(Command.make("run"))
        return _ticks(self.loop, n, on_tick)

    def finish(self):
        self.remote.close()
        self._rt.__exit__(None, None, None)
        counts = self.lower.finish()
        if self.proxy is not None:
            self.proxy.stop()
        assert audit_violations(counts["applied_log"], self.sent) == []
        assert counts["applied"] == len(counts["applied_log"]) > 0, counts["line"]
        return counts

    def kill(self):
        for child in (self.proxy, self.lower):
            if child is not None and child.proc.poll() is None:
                child.proc.kill()


# runs of a test that a process stall may end (a link timeout or a lower hold where the link
# loses too little for either): CI's 2-core machines stalled one such run in each of its last
# two runs of this file, once two runs in a row
STALL_ATTEMPTS = 3


def _docked_like(counts, embedded_peak):
    assert counts["phase"] == "docked", counts["line"]
    assert abs(counts["peak_contact_n"] - embedded_peak) <= 0.10 * embedded_peak, (
        counts["peak_contact_n"],
        embedded_peak,
    )


def test_a_docking_run_over_the_link_docks_like_the_embedded_one(tmp_path, embedded):
    for attempt in range(STALL_ATTEMPTS):
        (tmp_path / f"attempt{attempt}").mkdir()
        run = Over(tmp_path / f"attempt{attempt}")
        try:
            records = run.run(TICKS)
            status = run.remote.status()
            counts = run.finish()
        finally:
            run.kill()
        # with nothing lost on loopback, a link timeout (3 periods without a State) or a lower
        # hold (20 without a command) is this shared machine stalling a process (lower-sim
        # then serves most periods late: 1354 of 2055 in one CI run, beside a chromium
        # benchmark), not the link; that run is done again, up to STALL_ATTEMPTS runs, the
        # last judged in full
        if status.fault not in ("link_timeout", "lower_hold"):
            break
    assert counts["phase"] == "docked", (counts["line"], run.loop.faults, status)
    _docked_like(counts, embedded)
    assert status.kind == "udp" and status.fault is None and status.rtt_p99_ms > 0
    assert not [f for f in run.loop.faults if f.startswith("link_")]
    # nothing dropped but a command that came after the next State (late, on a loaded machine)
    assert counts["timeouts"] == 0 and set(counts["dropped"]) <= {"stale"}
    # the legs followed the references the upper computed (a round trip of link delay)
    ref = np.array([r.leg_reference for r in records])
    legs = np.array([r.leg_lengths for r in records])
    assert np.abs(legs[2:] - ref[:-2]).max() < 2e-3


@pytest.mark.parametrize(
    "impairment",
    [dict(loss=0.01, jitter_ms=1.0), dict(loss=0.10, jitter_ms=1.0)],
    ids=["1pct-loss-1ms-jitter", "10pct-loss"],
)
def test_through_the_proxy_it_docks_or_holds_safely(tmp_path, embedded, impairment):
    # lower-sim applies each command from the next boundary here (--apply-at boundary, one
    # period of delay): with the proxy's 1 ms of jitter on a ~2.5 ms round trip many commands
    # arrive in a period's 4th millisecond, and a 3-4 ms delay makes the admittance loop
    # unstable in free space (sensor_saturated in the approach; docs/lower_sim.md, "Latency");
    # the rules under loss and jitter are what this test is about
    for attempt in range(STALL_ATTEMPTS):
        (tmp_path / f"attempt{attempt}").mkdir()
        run = Over(tmp_path / f"attempt{attempt}", apply_at="boundary", **impairment)
        try:
            run.run(TICKS)
            status = run.remote.status()
            counts = run.finish()
        finally:
            run.kill()
        # at 1 % loss three States lost in a row (the upper's 15 ms watchdog) come once in
        # ~1e6 periods, twenty commands in a row (the lower's hold) never: a link timeout or
        # a lower hold there is this shared machine stalling a process (seen in CI's run:
        # lower-sim skipped 104 periods), not the impairment; that run is done again, up to
        # STALL_ATTEMPTS runs, and the last is judged in full
        stalled = impairment["loss"] <= 0.01 and status.fault in ("link_timeout", "lower_hold")
        if not stalled:
            break
    assert counts["dropped"].get("crc", 0) == 0  # no corruption asked for, none seen
    if impairment["loss"] <= 0.01 and not counts["dropped"].get("range"):
        assert counts["phase"] == "docked", (counts["line"], run.loop.faults, status)
        _docked_like(counts, embedded)
    elif counts["phase"] != "docked":
        # 10 %, or 1 % when a lost State's extra period of delay met the contact and the
        # force loop asked for leg rates beyond the legs' (refused by lower-sim as "range",
        # where the embedded gate latches gate_speed): a safe hold, and a fault says why
        refused = counts["dropped"].get("range", 0)
        assert status.fault is not None or counts["holds"] > 0 or refused, counts["line"]
        assert counts["peak_contact_n"] < 200.0  # never a rigid collision
    assert counts["missed"] > 0 and counts["received"] > counts["applied"]


def _link_faulted(loop) -> bool:
    return any(f.startswith("link_") for f in loop.faults)


def _clear_at_rest(loop) -> None:
    """The operator: wait for the robot to rest, clear (re-arms from the measured pose)."""
    deadline = time.monotonic() + 5.0
    _ticks(loop, 20)
    while not loop.at_rest() and time.monotonic() < deadline:
        _ticks(loop, 10)
    loop.clear_estop()


def test_a_200_ms_outage_holds_both_sides_and_the_operator_resumes_from_the_measured_pose(
    tmp_path,
):
    run = Over(tmp_path, scenario="docking", loss=0.0)
    seen, spurious = {}, 0

    def outage(loop):
        now = time.monotonic_ns()
        if "stopped" not in seen:
            run.proxy.pause()  # the proxy drops nothing: it stops; datagrams wait, then go stale
            seen["stopped"] = now
        if "resumed" not in seen and now - seen["stopped"] > 200e6:
            run.proxy.resume()
            seen["resumed"] = now
        if "fault" not in seen and _link_faulted(loop):
            seen["fault"] = (now, run.remote.rules.last_state_ns)

    try:
        run.loop.submit(Command.make("run"))
        calm = 0
        while calm < 200:  # 1 s running without a link fault before the outage
            _ticks(run.loop, 1)
            calm += 1
            if _link_faulted(run.loop):  # a watchdog trip of a starved process: clear, on
                spurious += 1
                assert spurious <= 3, (run.loop.faults, run.remote.status())
                _clear_at_rest(run.loop)
                run.loop.submit(Command.make("run"))
                calm = 0
        records = _ticks(run.loop, 80, outage)
        while "resumed" not in seen:
            records += _ticks(run.loop, 5, outage)
        assert "fault" in seen
        fault_ns, last_state_ns = seen["fault"]
        # the upper computer held within 3 periods of its last State (+ one exchange's wait)
        assert fault_ns - last_state_ns <= (3 + 1.5) * 5e6 + 2e6
        held = _ticks(run.loop, 40)  # both sides hold
        lower_state = run.remote.rules.newest
        assert lower_state.fault_bits & Fault.LINK_TIMEOUT  # the lower computer held too
        _clear_at_rest(run.loop)  # the operator: clear and re-arm, from the measured pose
        measured = run.loop.measured.leg_lengths.copy()
        resumed = run.run(200)
        counts = run.finish()
    finally:
        run.kill()
    assert run.remote.measure().drive == "run" and run.remote.status().fault is None
    ref = np.array([r.leg_reference for r in resumed])
    assert np.abs(ref[0] - measured).max() < 1e-3  # resumed where the robot was: no jump
    assert np.abs(np.diff(ref, axis=0)).max() < 2e-4  # and smoothly (0.2 mm per period)
    assert counts["timeouts"] >= 1 and counts["holds"] >= 1
    assert counts["dropped"].get("stale", 0) > 0  # the commands queued in the outage
    held_ref = np.array([r.leg_reference for r in records[-5:] + held])
    assert np.abs(np.diff(held_ref, axis=0)).max() < 2e-4  # held without a jump


def test_a_restarted_lower_sim_is_detected_by_its_session_id(tmp_path):
    config = LoopConfig(scenario="hold")
    run = Over(tmp_path, scenario="hold", config=config)
    try:
        run.run(100)
        first = run.remote.rules.newest.session
        run.lower.stop()
        run.lower = LowerSimChild(run.lower_port, run.upper_port, tmp_path / "audit2", "hold")
        _ticks(run.loop, 100)
        counts = run.remote.counts()
        assert counts.lower_restarts == 1
        assert run.remote.rules.newest.session != first
        assert run.remote.measure().drive == "init"  # the new one waits for an explicit arm
        assert any(f.startswith("link_") for f in run.loop.faults)
        run.loop.clear_estop()
        run.run(60)
        assert run.remote.measure().drive == "run"
        run.finish()
    finally:
        run.kill()


def test_an_estop_over_the_link_stops_lower_sim_and_the_operators_clear_rearms_it(tmp_path):
    config = LoopConfig(scenario="hold")
    run = Over(tmp_path, scenario="hold", config=config)
    try:
        run.run(60)
        assert run.remote.measure().drive == "run"
        run.loop.submit(Command.make("estop"))
        _ticks(run.loop, 3)
        assert run.remote.measure().drive == "estop" and run.loop.run_state == "estop"
        _ticks(run.loop, 40)
        run.loop.clear_estop()  # HOLD + CLEAR_ESTOP, then ARM from the measured pose
        assert run.remote.measure().drive == "hold"
        run.run(60)
        assert run.remote.measure().drive == "run" and run.remote.status().fault is None
        counts = run.finish()
    finally:
        run.kill()
    assert counts["line"].count("E-stops 1")
