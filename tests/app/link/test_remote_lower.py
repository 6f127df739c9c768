"""RemoteLower, the LowerComputer across UDP, against the scripted lower side of linkbench
(real loopback sockets, 200 Hz; its legs follow the applied set-point exactly, which is all
these tests need: the link's behaviour, not the robot's)."""

import sys
import time
from pathlib import Path

import numpy as np
import pytest

from app.link.protocol import DriveState, decode_command, new_session_id
from app.link.realtime import realtime
from app.link.remote_lower import RemoteLower, RemoteLowerError
from app.link.udp import UdpTransport
from app.link.udp_lower import UdpLowerComputer
from app.link.upper_rules import UpperConfig, UpperRules
from app.lower.interface import LegCommand, LowerError
from robot.geometry import StewartGeometry
from robot.kinematics import inverse_kinematics

sys.path.insert(0, str(Path(__file__).resolve().parent))
from linkbench import ScriptedLower, stop_all

GEOMETRY = StewartGeometry()
HOME = tuple(float(v) for v in GEOMETRY.home_leg_lengths)
ZERO = np.zeros(6)
# compiled (or loaded) at import: a first call inside a test holds the GIL long enough to
# starve the scripted lower side's thread into its timeout
inverse_kinematics(GEOMETRY, GEOMETRY.home_position, np.eye(3))


@pytest.fixture
def pair():
    with realtime(10):  # both sides (the lower's thread inherits it): see app/link/realtime.py
        yield from _pair()


def _pair():
    upper_transport = UdpTransport()
    lower = ScriptedLower(UdpTransport(), upper_transport.address, length=HOME)
    lower.start()
    upper_transport.peer = lower.transport.address
    # a 100 ms watchdog: these tests are of the link's behaviour, not of its 15 ms watchdog
    # (tested on a scripted clock), and a thread of this loaded machine can stall for that
    config = UpperConfig(lower=lower.transport.address, timeout_periods=20)
    rules = UpperRules(config, new_session_id(), 0)
    sent = lower.sent_by_upper.setdefault(rules.session, {})
    send = upper_transport.send

    def recording_send(data, to=None):  # what the lower side checks each applied command by
        sent[decode_command(data).sequence] = data
        return send(data, to)

    upper_transport.send = recording_send
    remote = RemoteLower(UdpLowerComputer(upper_transport, rules), GEOMETRY)
    yield lower, remote
    remote.close()
    stop_all(lower)


def _run(remote, lengths, periods):
    m = None
    for _ in range(periods):
        m = remote.period(LegCommand(lengths, ZERO, ZERO), None)
    return m


def test_the_pose_is_the_forward_kinematics_of_the_measured_legs(pair):
    lower, remote = pair
    m = remote.measure()
    assert np.allclose(m.p, GEOMETRY.home_position, atol=1e-9)
    assert np.allclose(m.R, np.eye(3), atol=1e-9)
    assert m.sim is None and m.drive == "init" and m.faults == ()
    # a tilted, shifted pose: commanded as legs, read back as a pose
    Rx = np.array([[1, 0, 0], [0, np.cos(0.01), -np.sin(0.01)], [0, np.sin(0.01), np.cos(0.01)]])
    p = GEOMETRY.home_position + np.array([0.002, -0.001, 0.003])
    target = inverse_kinematics(GEOMETRY, p, Rx)
    step = (np.asarray(target) - np.asarray(HOME)) / 200  # 0.1 mm per period at most: ARM-able
    for k in range(1, 201):
        m = remote.period(LegCommand(np.asarray(HOME) + k * step, ZERO, ZERO), None)
    m = _run(remote, target, 5)
    assert m.drive == "run"
    assert np.allclose(m.leg_lengths, target, atol=1e-12)
    assert np.allclose(m.p, p, atol=1e-9) and np.allclose(m.R, Rx, atol=1e-9)
    assert lower.violations == []


def test_the_first_run_period_arms_and_the_lower_follows(pair):
    lower, remote = pair
    m = _run(remote, HOME, 10)
    assert m.drive == "run" and lower.rules.drive_state is DriveState.RUN
    s = remote.status()
    assert s.kind == "udp" and s.peer.endswith(f":{lower.transport.address[1]}")
    assert s.sent >= 10 and s.received >= 10 and s.fault is None
    assert 0 < s.rtt_p50_ms <= s.rtt_p99_ms
    assert lower.rules.counts().applied >= 5


def test_reset_and_configure_are_refused_and_change_nothing(pair):
    lower, remote = pair
    _run(remote, HOME, 5)
    before = lower.rules.counts().applied
    with pytest.raises(RemoteLowerError, match="where it is"):
        remote.reset(GEOMETRY.home_position + np.array([0.0, 0.0, 0.01]), np.eye(3))
    with pytest.raises(LowerError, match="lower-sim --controller"):
        remote.configure(motion="position")
    remote.reset(GEOMETRY.home_position, np.eye(3))  # where it is, at rest: nothing to do
    remote.configure(motion="arsmc")  # the servo it was said to run: nothing changes
    m = _run(remote, HOME, 5)
    assert m.drive == "run" and remote.status().fault is None
    assert lower.rules.counts().applied >= before + 3


def test_an_injected_wrench_is_refused_as_a_link_fault_until_the_operator_rearms(pair):
    lower, remote = pair
    _run(remote, HOME, 5)
    injected = np.zeros((remote.n_sub, 6))
    injected[:, 2] = 20.0
    remote.period(LegCommand(HOME, ZERO, ZERO), injected)
    assert remote.status().fault == "injection_refused"
    m = _run(remote, HOME, 5)  # HOLD answers: the lower holds, nothing more is applied
    assert m.drive == "hold" and lower.rules.drive_state is DriveState.HOLD
    applied = lower.rules.counts().applied
    _run(remote, HOME, 5)
    assert lower.rules.counts().applied == applied
    remote.arm()
    m = _run(remote, m.leg_lengths, 5)
    assert remote.status().fault is None and m.drive == "run"


def test_the_keeper_holds_the_lower_while_the_loop_pauses_and_the_run_rearms(pair):
    lower, remote = pair
    _run(remote, HOME, 10)
    time.sleep(0.3)  # 60 periods without a call: beyond the lower's 20-period timeout
    c = lower.rules.counts()
    assert c.timeouts == 0  # answered (HOLD) by the keeper, never timed out
    assert lower.rules.drive_state is DriveState.HOLD
    m = _run(remote, HOME, 10)
    assert m.drive == "run" and remote.status().fault is None
    assert lower.violations == []


def test_no_lower_computer_is_a_clear_error():
    silent = UdpTransport()
    transport = UdpTransport(peer=silent.address)
    rules = UpperRules(UpperConfig(lower=silent.address), new_session_id(), 0)
    try:
        with pytest.raises(RemoteLowerError, match="no State from the lower computer"):
            RemoteLower(UdpLowerComputer(transport, rules), GEOMETRY, connect_timeout=0.2)
    finally:
        silent.close()


def test_an_estop_latches_at_once_and_clear_then_arm_resumes_from_the_measured_pose(pair):
    lower, remote = pair
    _run(remote, HOME, 5)
    m = remote.period(LegCommand(HOME, ZERO, ZERO, mode="estop"), None)
    m = remote.period(LegCommand(HOME, ZERO, ZERO, mode="estop"), None)
    assert m.drive == "estop" and lower.rules.drive_state is DriveState.ESTOP
    with pytest.raises(RemoteLowerError, match="E-stop"):
        remote.arm()  # refused while E-stopped
    remote.clear()  # HOLD + CLEAR_ESTOP until the lower computer holds
    assert remote.measure().drive == "hold"
    remote.arm()
    m = _run(remote, remote.measure().leg_lengths, 5)
    assert m.drive == "run" and remote.status().fault is None
    assert lower.violations == []


def _trip(remote):
    with remote._lock:  # (the keeper thread uses the rules too)
        remote.rules.poll(remote.rules.last_state_ns + 10**9)


def test_a_watchdog_trip_before_the_first_arm_is_cleared_by_it(pair):
    _, remote = pair
    _trip(remote)  # as if the loop had taken a second to build
    assert remote.rules.fault == "link_timeout"
    m = _run(remote, HOME, 10)
    assert m.drive == "run" and remote.status().fault is None
    _trip(remote)  # once armed, a trip latches until the operator re-arms
    m = _run(remote, HOME, 10)
    assert m.drive == "hold" and remote.status().fault == "link_timeout"


def test_a_non_finite_reference_is_a_lower_error_and_nothing_is_sent(pair):
    """The loop catches LowerError (a fault, then a hold); a link error escaping period()
    would end the tick. A NaN reference cannot be encoded: refused before the socket."""
    lower, remote = pair
    _run(remote, HOME, 5)
    before = lower.rules.counts().applied
    bad = np.array(HOME)
    bad[2] = np.nan
    with pytest.raises(LowerError, match="command not sent"):
        remote.period(LegCommand(bad, ZERO, ZERO), None)
    m = _run(remote, HOME, 5)  # the link goes on
    assert m.drive == "run"
    assert lower.rules.counts().applied >= before + 3
    assert all(np.all(np.isfinite(end)) for end in lower.ends)
