"""The upper computer's rules: the watchdog, restarts, sequence gaps, RTT, arming."""

import pytest

from app.link.errors import LinkConfigError, LinkError, Reason
from app.link.protocol import (
    DriveState,
    Flag,
    Mode,
    State,
    decode_command,
    encode_state,
)
from app.link.upper_rules import UpperConfig, UpperRules

LOWER = ("127.0.0.1", 40010)
T_NS = 5_000_000
L = (0.6,) * 6
Z = (0.0,) * 6


def _state(seq, session=77, drive=DriveState.INIT, echo=0, rtt=0, length=L):
    return encode_state(
        State(
            session=session,
            sequence=seq,
            timestamp_ns=seq * T_NS,
            leg_length=length,
            leg_rate=Z,
            wrench=Z,
            applied_echo=echo,
            rtt_us=rtt,
            drive_state=drive,
        )
    )


def _rules():
    return UpperRules(UpperConfig(lower=LOWER), session=5)


def test_one_command_per_state_echoing_it_and_addressed_to_its_session():
    r = _rules()
    assert r.command(0, L, Z, Z) is None  # nothing to answer yet
    assert r.receive(_state(1), LOWER, 0) is None
    cmd = decode_command(r.command(10, (0.7,) * 6, Z, Z))
    assert (cmd.echo, cmd.lower_session, cmd.session, cmd.sequence) == (1, 77, 5, 1)
    assert cmd.mode is Mode.HOLD and cmd.length_ref == L  # not armed: HOLD at the measured pose
    assert r.command(20, L, Z, Z) is None  # answered already


def test_arming_sends_run_with_arm_until_the_lower_reports_run():
    r = _rules()
    r.receive(_state(1), LOWER, 0)
    r.arm(1000)
    first = decode_command(r.command(1000, L, (0.01,) * 6, Z))
    assert first.mode is Mode.RUN and Flag.ARM in first.flags and first.rate_ref == (0.01,) * 6
    r.receive(_state(2, drive=DriveState.INIT), LOWER, T_NS)
    assert Flag.ARM in decode_command(r.command(T_NS, L, Z, Z)).flags
    r.receive(_state(3, drive=DriveState.RUN, echo=1), LOWER, 2 * T_NS)
    assert decode_command(r.command(2 * T_NS, L, Z, Z)).flags == Flag(0)
    # the lower computer falls back to HOLD on its own: this side faults and holds too
    r.receive(_state(4, drive=DriveState.HOLD, echo=3), LOWER, 3 * T_NS)
    assert r.fault == "lower_hold" and not r.armed
    assert decode_command(r.command(3 * T_NS, (0.7,) * 6, Z, Z)).mode is Mode.HOLD


def test_no_state_for_three_periods_faults_and_holds_until_re_armed():
    r = _rules()
    r.receive(_state(1, drive=DriveState.RUN), LOWER, 0)
    r.arm(0)
    assert r.poll(3 * T_NS - 1) is None
    assert r.poll(3 * T_NS) == "link_timeout" and r.counts().timeouts == 1
    with pytest.raises(LinkError, match="no State"):
        r.arm(3 * T_NS)
    r.receive(_state(2, drive=DriveState.RUN, echo=1), LOWER, 4 * T_NS)
    assert decode_command(r.command(4 * T_NS, (0.7,) * 6, Z, Z)).mode is Mode.HOLD
    assert r.fault == "link_timeout"  # latched, though States came back
    r.arm(4 * T_NS + 10)
    r.receive(_state(3, drive=DriveState.RUN, echo=2), LOWER, 5 * T_NS)
    assert decode_command(r.command(5 * T_NS, (0.7,) * 6, Z, Z)).mode is Mode.RUN
    counts = r.counts()
    assert counts.late == 1  # State 2 came 4 periods after State 1


def test_sequence_gaps_duplicates_reordering_and_rtt():
    r = _rules()
    r.receive(_state(1), LOWER, 0)
    assert r.receive(_state(5, echo=1, rtt=700), LOWER, T_NS) is None
    assert r.receive(_state(5, echo=1, rtt=700), LOWER, T_NS) is Reason.DUPLICATE
    assert r.receive(_state(3), LOWER, T_NS) is Reason.REORDERED
    assert r.receive(_state(6, echo=1, rtt=900), LOWER, 2 * T_NS) is None  # echo did not advance
    assert r.receive(_state(7, echo=6, rtt=650), LOWER, 3 * T_NS) is None
    assert r.receive(_state(8), ("127.0.0.1", 1), 3 * T_NS) is Reason.SOURCE
    assert r.receive(b"\x00" * 204, LOWER, 3 * T_NS) is Reason.MAGIC
    assert r.receive(12, LOWER, 3 * T_NS) is Reason.SIZE
    assert r.receive(_state(8), ["127.0.0.1", 40010], 3 * T_NS) is Reason.SOURCE
    c = r.counts()
    assert (c.lost, c.rtt_us, c.accepted, c.received) == (3, (700, 650), 4, 10)


def test_a_lower_restart_is_detected_by_its_session_and_the_old_session_is_retired():
    r = _rules()
    r.receive(_state(10, drive=DriveState.RUN), LOWER, 0)
    r.arm(0)
    assert r.receive(_state(1, session=88), LOWER, T_NS) is None
    assert r.fault == "lower_restart" and r.counts().lower_restarts == 1 and not r.armed
    cmd = decode_command(r.command(T_NS, L, Z, Z))
    assert (cmd.lower_session, cmd.echo, cmd.mode) == (88, 1, Mode.HOLD)
    assert r.receive(_state(11, session=77), LOWER, T_NS) is Reason.SESSION  # a replay
    assert r.counts().lost == 0


def test_estop_goes_out_at_once_before_any_state_and_for_an_answered_state():
    r = _rules()
    first = decode_command(r.command(0, L, Z, Z, estop=True))
    assert (first.mode, first.echo, first.sequence) == (Mode.ESTOP, 0, 1)
    r.receive(_state(1, drive=DriveState.RUN), LOWER, 0)
    assert decode_command(r.command(1, L, Z, Z)).echo == 1
    again = decode_command(r.command(2, (0.7,) * 6, Z, Z, estop=True))
    assert (again.mode, again.echo, again.lower_session, again.length_ref) == (
        Mode.ESTOP,
        1,
        77,
        L,
    )
    assert r.counts().estops == 2


def test_estop_and_its_clearing():
    r = _rules()
    r.receive(_state(1, drive=DriveState.RUN), LOWER, 0)
    assert decode_command(r.command(0, (0.7,) * 6, Z, Z, estop=True)).mode is Mode.ESTOP
    r.receive(_state(2, drive=DriveState.ESTOP), LOWER, T_NS)
    with pytest.raises(LinkError, match="E-stop"):
        r.arm(T_NS)
    r.clear_estop()
    cmd = decode_command(r.command(T_NS, L, Z, Z))
    assert cmd.mode is Mode.HOLD and cmd.flags == Flag.CLEAR_ESTOP


def test_bad_configuration_is_refused():
    for bad in (dict(timeout_periods=0), dict(period=-1.0), dict(late_slack=5.0)):
        with pytest.raises(LinkConfigError):
            UpperConfig(lower=LOWER, **bad)
    with pytest.raises(LinkConfigError):
        UpperConfig(lower="127.0.0.1:5")
    with pytest.raises(LinkConfigError):
        UpperRules(UpperConfig(lower=LOWER), session=2**32)


def test_commands_validate_their_references():
    r = _rules()
    r.receive(_state(1, drive=DriveState.RUN), LOWER, 0)
    r.arm(0)
    with pytest.raises(LinkError):
        r.command(0, (float("nan"),) * 6, Z, Z)
    assert r.counts().commands == 0  # the refused command used no sequence number
    cmd = decode_command(r.command(0, L, (0.01,) * 6, Z))
    assert (cmd.sequence, cmd.mode, cmd.rate_ref) == (1, Mode.RUN, (0.01,) * 6)
