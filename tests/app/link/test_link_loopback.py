"""The link end to end over real loopback UDP at 200 Hz: a scripted lower side (its legs a
stand-in that follows the applied set-point, for these tests only) and a scripted upper side,
directly or through the impairment proxy. In every case the lower side checks each command it
applies against the bytes the upper side really sent: ``violations`` must stay empty.

The machine is shared and loaded: the assertions are the rules' invariants and counts, not
timings (those are in benchmarks/link_rtt.py).
"""

import random
import sys
import time
from pathlib import Path

import pytest

from app.link.impaired import Impairment
from app.link.protocol import Command, DriveState, Mode, encode_command
from app.link.udp import UdpTransport

sys.path.insert(0, str(Path(__file__).resolve().parent))
from linkbench import T, direct_pair, proxied_pair, stop_all


def _run(lower, upper, seconds):
    lower.start()
    upper.start()
    time.sleep(seconds)


def _wait_for(condition, timeout=8.0):
    """Poll ``condition`` until true or ``timeout`` [s] (the shared machine can stall a side
    for tens of ms at a time; liveness is waited for, never assumed from a fixed sleep)."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.02)
    return condition()


def _runs_after(lower, t_ns):
    return sum(1 for t, s, _, seq in list(lower.log) if t > t_ns and s is DriveState.RUN and seq)


def _jumps(lower, hold_only=False):
    """Set-point discontinuities from one period's end to the next one's start [m] (the
    stand-in legs follow the set-point, so a jump of the set-point would be one of the legs)."""
    out = []
    log = lower.log[: len(lower.ends)]
    for i in range(1, len(log)):
        (_, s0, _, _), (t1, s1, l1, _) = log[i - 1], log[i]
        if hold_only and not (s1 is DriveState.HOLD and s0 is DriveState.RUN):
            continue
        end = lower.ends[i - 1]
        out.append((t1, max(abs(a - b) for a, b in zip(end, l1, strict=True))))
    return out


@pytest.mark.parametrize(
    ("impairment", "seed"),
    [
        (Impairment(loss=0.01, jitter_ms=1.0, duplicate=0.02, reorder=0.02, corrupt=0.02), 1),
        (Impairment(loss=0.10, jitter_ms=1.0), 2),
    ],
    ids=["1pct-loss-1ms-jitter-dup-reorder-corrupt", "10pct-loss"],
)
def test_through_the_proxy_no_bad_command_is_ever_applied(impairment, seed):
    lower, upper, proxy = proxied_pair(impairment, seed=seed)
    try:
        _run(lower, upper, 1.0)
        assert _wait_for(lambda: lower.rules.counts().applied >= 200)
    finally:
        stop_all(upper, lower)
        proxy.close()
    assert lower.violations == []
    counts, log = lower.rules.counts(), lower.log
    assert {s for _, s, _, _ in log} <= {DriveState.INIT, DriveState.RUN, DriveState.HOLD}
    # each hold starts exactly at the measured pose; elsewhere no step beyond the ARM tolerance
    assert all(j < 1e-12 for _, j in _jumps(lower, hold_only=True))
    assert max(j for _, j in _jumps(lower)) <= 1e-3
    down = proxy.counts()["down"]
    assert down["lost"] > 0
    frame_drops = sum(counts.dropped_by(r) for r in ("crc", "magic", "version", "kind"))
    assert frame_drops <= down["corrupted"]  # the only garbage here is the proxy's
    if impairment.corrupt:
        assert frame_drops > 0 and counts.dropped_by("duplicate") + counts.dropped_by("stale") > 0


def test_a_200_ms_outage_holds_both_sides_then_resumes_from_the_measured_pose():
    """Both sides are held before the outage ends and nothing is applied during it; the
    operator re-arms after it and the run resumes from the held pose. (The exact 3- and
    20-period thresholds are tested on a scripted clock in test_link_*_rules.py; on this shared
    machine a thread can be late by more than a period.)"""
    lower, upper, proxy = proxied_pair(Impairment(), seed=3)
    upper_faulted_at = None
    try:
        _run(lower, upper, 0.6)
        t_out = time.monotonic_ns()
        proxy.set_impairment(Impairment(loss=1.0))
        while time.monotonic_ns() - t_out < 200_000_000:
            if upper_faulted_at is None and upper.rules.fault is not None:
                upper_faulted_at = time.monotonic_ns()
            time.sleep(0.001)
        t_back = time.monotonic_ns()
        proxy.set_impairment(Impairment())
        assert _wait_for(lambda: _runs_after(lower, t_back) > 40)
    finally:
        stop_all(upper, lower)
        proxy.close()
    assert lower.violations == []
    assert upper_faulted_at is not None and upper.rules.counts().timeouts >= 1
    log = lower.log
    during = [e for e in log if t_out + 3 * T * 1e9 < e[0] < t_back]
    assert during and all(seq == 0 for _, _, _, seq in during)  # nothing applied in the outage
    assert during[-1][1] is DriveState.HOLD  # held before the outage ended
    i_hold = log.index(during[-1])
    while log[i_hold - 1][1] is DriveState.HOLD:
        i_hold -= 1
    assert lower.ends[i_hold - 1] == log[i_hold][2]  # the hold began at the measured pose
    # re-armed by the operator after the outage; resumed from the held pose, no jump
    assert any(t > t_back for t, _ in upper.arms)
    i_run = next(i for i in range(i_hold, len(log)) if log[i][1] is DriveState.RUN)
    assert log[i_run][0] > t_back
    held = lower.ends[i_run - 1]
    assert max(abs(a - b) for a, b in zip(log[i_run][2], held, strict=True)) <= 1e-3
    assert max(j for _, j in _jumps(lower)) <= 1e-3
    assert sum(1 for _, s, _, _ in log[i_run:] if s is DriveState.RUN) > 40


def test_a_restarted_peer_is_detected_by_its_session_on_both_sides():
    lower, upper = direct_pair()
    upper_port, lower_port = upper.transport.address[1], lower.transport.address[1]
    parts = [lower, upper]
    try:
        _run(lower, upper, 0.5)
        stop_all(upper)  # the upper computer restarts on the same port
        t_restart = time.monotonic_ns()
        second = type(upper)(
            UdpTransport(("127.0.0.1", upper_port)),
            ("127.0.0.1", lower_port),
            lower.sent_by_upper,
        )
        parts.append(second)
        second.start()
        assert _wait_for(lambda: _runs_after(lower, t_restart) > 20)
        assert lower.rules.counts().peer_restarts == 1
        assert lower.rules.peer_session == second.rules.session
        assert second.arms and lower.rules.drive_state is DriveState.RUN
        stop_all(lower)  # the lower computer restarts on the same port
        again = type(lower)(UdpTransport(("127.0.0.1", lower_port)), ("127.0.0.1", upper_port))
        again.sent_by_upper = lower.sent_by_upper
        parts.append(again)
        arms_before = len(second.arms)
        again.start()
        assert _wait_for(lambda: again.rules.counts().applied > 20)
    finally:
        stop_all(*parts)
    counts = second.rules.counts()
    assert counts.lower_restarts == 1  # (the latched fault is the first cause: the timeout)
    assert len(second.arms) > arms_before and again.rules.counts().applied > 20
    assert lower.violations == [] and again.violations == []
    after = [s for t, s, _, _ in lower.log if t > t_restart]
    i_hold = after.index(DriveState.HOLD)  # held between the two upper sessions ...
    assert DriveState.RUN in after[i_hold:]  # ... until the new one armed


def test_garbage_replayed_and_spoofed_datagrams_are_never_applied():
    lower, upper = direct_pair()
    rng = random.Random(5)
    sent = {"stranger": 0}
    try:
        _run(lower, upper, 0.3)
        with UdpTransport() as stranger:
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
                size = rng.choice([0, 1, 16, 187, 188, 189, 204, 300])
                garbage = rng.randbytes(size)
                stranger.send(garbage, to=lower.transport.address)
                upper.raw_send(garbage)  # from the upper's own address
                old = upper.sent.get(rng.randrange(1, upper.rules.counts().commands + 1))
                if old is not None:
                    upper.raw_send(old)  # a replay, from the upper's own address
                spoof = Command(  # a well-formed, current command from the wrong address
                    session=upper.rules.session,
                    sequence=upper.rules.counts().commands + 1,
                    echo=lower.rules.newest_state,
                    lower_session=lower.rules.session,
                    timestamp_ns=0,
                    length_ref=(0.7,) * 6,
                    rate_ref=(0.0,) * 6,
                    accel_ref=(0.0,) * 6,
                    mode=Mode.RUN,
                )
                stranger.send(encode_command(spoof), to=lower.transport.address)
                sent["stranger"] += 2
                time.sleep(0.002)
            time.sleep(0.05)
        assert _wait_for(lambda: lower.rules.counts().applied > 50)
    finally:
        stop_all(upper, lower)
    assert lower.violations == []
    counts = lower.rules.counts()
    assert lower.transport.foreign >= sent["stranger"] - 4  # all but those in flight at the end
    assert counts.dropped_by("stale") + counts.dropped_by("duplicate") > 50
    assert counts.dropped_by("size") > 50 and counts.dropped_by("magic") > 5
    assert all(max(lg) < 0.68 for _, _, lg, _ in lower.log)  # the spoofed 0.7 m never reached
