"""The lower computer's acceptance rules, datagram by datagram, with a scripted clock."""

import itertools

import pytest

from app.link.errors import LinkConfigError, Reason
from app.link.lower_rules import LegLimits, LowerConfig, LowerRules
from app.link.protocol import (
    NO_FLAGS,
    Command,
    DriveState,
    Fault,
    Flag,
    Mode,
    decode_state,
    encode_command,
)

UPPER = ("127.0.0.1", 40001)
LIMITS = LegLimits((0.4,) * 6, (0.8,) * 6, rate_max=0.1, accel_max=2.0)
T_NS = 5_000_000
HOME = (0.6,) * 6
ZERO = (0.0,) * 6


class Bench:
    """A lower computer driven period by period; its legs follow the set-point exactly (a
    stand-in leg model for these tests only)."""

    def __init__(self, **config):
        self.rules = LowerRules(LowerConfig(peer=UPPER, limits=LIMITS, **config), session=77)
        self.now = 0
        self.length, self.rate = HOME, ZERO
        self.upper_seq = 0
        self.setpoints = []
        self.tick()

    def tick(self, periods=1):
        """Period boundary: decide, move the legs through the period's set-point, send State."""
        sp = self.rules.period(self.length, self.rate, periods)
        self.setpoints.append(sp)
        self.state = decode_state(self.rules.state(self.now, self.length, self.rate, ZERO))
        self.length, self.rate = sp.at(0.005)
        self.now += T_NS
        return sp

    def command(self, mode=Mode.RUN, flags=NO_FLAGS, length=None, rate=ZERO, **over):
        self.upper_seq += 1
        fields = dict(
            session=over.pop("session", 5),
            sequence=self.upper_seq,
            echo=self.state.sequence,
            lower_session=77,
            timestamp_ns=self.now,
            length_ref=length if length is not None else self.setpoints[-1].length,
            rate_ref=rate,
            accel_ref=ZERO,
            mode=mode,
            flags=flags,
        )
        fields.update(over)
        return encode_command(Command(**fields))

    def send(self, data, source=UPPER):
        return self.rules.receive(data, source, self.now - T_NS // 2)

    def arm(self):
        assert self.send(self.command(flags=Flag.ARM)) is None
        assert self.tick().drive_state is DriveState.RUN


def test_init_holds_until_armed_then_follows_commands_answering_the_newest_state():
    b = Bench()
    assert b.rules.drive_state is DriveState.INIT and b.setpoints[-1].length == HOME
    assert b.send(b.command()) is Reason.REFUSED  # RUN without ARM
    b.tick()
    b.arm()
    target = (0.601,) * 6
    assert b.send(b.command(length=target, rate=(0.01,) * 6)) is None
    sp = b.tick()
    assert sp.length == target and sp.command.echo == b.state.sequence - 1
    assert b.state.applied_echo == sp.command.echo and b.state.drive_state is DriveState.RUN
    assert b.rules.counts().applied == 2


def test_older_duplicate_reordered_and_second_answers_are_dropped_and_counted():
    b = Bench()
    b.arm()
    first = b.command()
    assert b.send(first) is None
    assert b.send(first) is Reason.DUPLICATE
    b.upper_seq -= 2  # an earlier sequence number answering the same State
    assert b.send(b.command()) is Reason.REORDERED
    b.upper_seq += 5
    assert b.send(b.command()) is Reason.EXTRA
    b.tick()
    assert b.send(first) is Reason.STALE  # it answers the State before the newest
    assert b.send(b.command(echo=b.state.sequence + 1)) is Reason.ECHO
    counts = b.rules.counts()
    for reason in (Reason.DUPLICATE, Reason.REORDERED, Reason.EXTRA, Reason.STALE, Reason.ECHO):
        assert counts.dropped_by(reason) == 1
    assert counts.applied == 2  # the arming command and ``first``


def test_foreign_garbage_corrupted_and_misaddressed_datagrams_are_never_applied():
    b = Bench()
    b.arm()
    good = b.command(length=(0.61,) * 6)
    assert b.send(good, source=("127.0.0.1", 40002)) is Reason.SOURCE
    assert b.send(good, source=("127.0.0.2", 40001)) is Reason.SOURCE
    assert b.send(b"\x00" * 188) is Reason.MAGIC
    assert b.send(b"hello") is Reason.SIZE
    flipped = bytearray(good)
    flipped[40] ^= 4
    assert b.send(bytes(flipped)) is Reason.CRC
    assert b.send(b.command(lower_session=78)) is Reason.SESSION
    assert b.send(b.command(length=(0.9,) * 6)) is Reason.RANGE
    assert b.send(b.command(rate=(0.2,) * 6)) is Reason.RANGE
    assert b.send("a string") is Reason.SIZE and b.send(None) is Reason.SIZE
    assert b.send(good, source=None) is Reason.SOURCE
    assert b.send(good, source="127.0.0.1:40001") is Reason.SOURCE
    sp = b.tick()
    assert sp.command is None and sp.length != (0.61,) * 6
    assert b.rules.counts().dropped_total == 12 and b.state.rejected == 12


def test_missing_commands_coast_then_hold_by_a_ramp_from_the_measured_pose():
    b = Bench()
    b.arm()
    v = (0.02, -0.01, 0.0, 0.01, 0.03, -0.02)
    assert b.send(b.command(rate=v)) is None
    run = b.tick()
    for i in range(1, 20):  # 19 missed periods: coasting at the last rate
        sp = b.tick()
        assert sp.drive_state is DriveState.RUN and sp.command is None
        assert sp.rate == pytest.approx(v) and sp.length == pytest.approx(
            [x + r * 0.005 * i for x, r in zip(run.length, v, strict=True)]
        )
    measured_l, measured_v = b.length, b.rate
    hold = b.tick()  # the 20th: hold, from the measured pose and rate
    assert hold.drive_state is DriveState.HOLD and b.state.fault_bits & Fault.LINK_TIMEOUT
    assert hold.length == measured_l and hold.rate == measured_v
    ramp = [hold] + [b.tick() for _ in range(25)]
    for a, nxt in itertools.pairwise(ramp):  # continuous: no jump anywhere
        end_l, end_v = a.at(0.005)
        assert nxt.length == pytest.approx(end_l, abs=1e-15)
        assert nxt.rate == pytest.approx(end_v, abs=1e-15)
    assert ramp[20].rate == ZERO and ramp[-1].length == ramp[20].length  # at rest after 0.1 s
    assert ramp[-1].length == pytest.approx(
        [x + r * 0.05 for x, r in zip(measured_l, v, strict=True)]
    )
    counts = b.rules.counts()
    assert (counts.missed, counts.timeouts, counts.holds) == (25 + 20, 1, 1)
    # commands resume: still held until re-armed, and only at the held pose
    assert b.send(b.command(length=ramp[-1].length)) is Reason.REFUSED
    b.tick()
    assert b.send(b.command(flags=Flag.ARM, length=run.length)) is Reason.REFUSED
    b.tick()
    assert b.send(b.command(flags=Flag.ARM, length=b.setpoints[-1].length)) is None
    assert b.tick().drive_state is DriveState.RUN and b.state.fault_bits == 0


def test_the_timeout_is_configurable():
    b = Bench(timeout_periods=3)
    b.arm()
    assert [b.tick().drive_state for _ in range(3)] == [DriveState.RUN] * 2 + [DriveState.HOLD]


def test_skipped_periods_count_as_missed_so_the_timeout_is_one_of_time():
    b = Bench()
    b.arm()
    assert [b.tick(periods=5).drive_state for _ in range(4)] == [DriveState.RUN] * 3 + [
        DriveState.HOLD
    ]
    assert b.rules.counts().missed == 20
    with pytest.raises(LinkConfigError):
        b.tick(periods=0)


def test_upper_hold_holds_at_the_measured_pose():
    b = Bench()
    b.arm()
    b.send(b.command(mode=Mode.HOLD, length=(0.7,) * 6))
    sp = b.tick()
    assert sp.drive_state is DriveState.HOLD and sp.length == HOME
    assert b.state.fault_bits & Fault.UPPER_HOLD


@pytest.mark.parametrize(
    ("spoil", "reason"),
    [
        (dict(lower_session=12345), Reason.SESSION),  # another lower session
        (dict(session=999), None),  # the first upper session seen
        (dict(echo=0), Reason.STALE),
        (dict(echo=10**6), Reason.ECHO),  # a State never sent
        (dict(rate_ref=(0.0, 0.0, 9.0, 0.0, 0.0, 0.0)), None),  # beyond the limits: still a stop
    ],
)
def test_estop_is_honoured_from_the_first_datagram_carrying_it_even_before_arming(spoil, reason):
    b = Bench()
    data = b.command(mode=Mode.ESTOP, **spoil)
    assert b.send(data) is reason  # counted under its other reason, if any ...
    assert b.rules.drive_state is DriveState.ESTOP  # ... and honoured at once
    assert b.rules.counts().estops == 1
    sp = b.tick()
    assert sp.drive_state is DriveState.ESTOP and sp.rate == ZERO
    assert b.state.fault_bits & Fault.ESTOP_LATCHED
    assert b.send(b.command(flags=Flag.ARM)) is Reason.REFUSED
    b.tick()
    assert b.send(b.command(mode=Mode.HOLD, flags=Flag.CLEAR_ESTOP)) is None
    assert b.tick().drive_state is DriveState.HOLD
    b.arm()


def test_estop_is_not_honoured_from_a_corrupted_or_foreign_datagram():
    b = Bench()
    b.arm()
    data = bytearray(b.command(mode=Mode.ESTOP))
    assert b.send(bytes(data), source=("127.0.0.1", 1)) is Reason.SOURCE
    data[100] ^= 1
    assert b.send(bytes(data)) is Reason.CRC
    assert b.rules.drive_state is DriveState.RUN


def test_a_new_upper_session_is_a_restart_the_drive_holds_and_waits_for_arm():
    b = Bench()
    b.arm()
    b.upper_seq = 0  # the restarted upper computer counts from 1 again
    assert b.send(b.command(session=6)) is None
    sp = b.tick()
    assert sp.drive_state is DriveState.HOLD and b.state.fault_bits & Fault.PEER_RESTART
    assert b.rules.counts().peer_restarts == 1 and b.state.peer_session == 6
    assert b.send(b.command(session=6)) is Reason.REFUSED
    b.tick()
    assert b.send(b.command(session=6, flags=Flag.ARM)) is None
    assert b.tick().drive_state is DriveState.RUN


def test_a_restart_holds_even_when_the_new_session_s_first_answer_is_not_accepted():
    b = Bench()
    b.arm()
    assert b.send(b.command()) is None  # the old upper answered the newest State ...
    assert b.send(b.command(session=6, sequence=1)) is Reason.EXTRA  # ... the new one too
    assert b.rules.counts().peer_restarts == 1
    assert b.tick().drive_state is DriveState.HOLD  # held, not driven by either
    assert b.send(b.command(session=6, sequence=2)) is Reason.REFUSED  # RUN without ARM
    b.tick()
    assert b.rules.drive_state is DriveState.HOLD


def test_bad_configuration_is_refused():
    with pytest.raises(LinkConfigError):
        LegLimits((0.8,) * 6, (0.4,) * 6, 0.1, 1.0)
    with pytest.raises(LinkConfigError):
        LegLimits((0.4,) * 6, (0.8,) * 5, 0.1, 1.0)
    with pytest.raises(LinkConfigError):
        LegLimits((0.4,) * 6, (0.8,) * 6, float("nan"), 1.0)
    with pytest.raises(LinkConfigError):
        LowerConfig(peer=UPPER, limits=LIMITS, timeout_periods=0)
    with pytest.raises(LinkConfigError):
        LowerConfig(peer=UPPER, limits=LIMITS, hold_ramp=0.0123)
    with pytest.raises(LinkConfigError):
        LowerConfig(peer=("127.0.0.1", 70000), limits=LIMITS)
    with pytest.raises(LinkConfigError):
        LowerRules(LowerConfig(peer=UPPER, limits=LIMITS), session=0)
    rules = LowerRules(LowerConfig(peer=UPPER, limits=LIMITS), session=1)
    with pytest.raises(LinkConfigError):
        rules.period((float("nan"),) * 6, ZERO)


def test_a_drive_stop_latches_estop_with_its_bits_until_clear_estop():
    b = Bench()
    b.arm()
    b.rules.drive_stop(1 << 16)
    sp = b.tick()
    assert sp.drive_state is DriveState.ESTOP and b.state.drive_state is DriveState.ESTOP
    assert b.state.fault_bits & (1 << 16) and b.state.fault_bits & Fault.ESTOP_LATCHED
    assert b.send(b.command(flags=Flag.ARM)) is Reason.REFUSED  # RUN refused while stopped
    assert b.send(b.command(mode=Mode.HOLD, flags=Flag.CLEAR_ESTOP)) is None
    assert b.tick().drive_state is DriveState.HOLD
    assert b.state.fault_bits == 0  # the drive's bits clear with the E-stop
    with pytest.raises(LinkConfigError):
        b.rules.drive_stop(Fault.LINK_TIMEOUT)  # a link bit is not the drive's to set
