"""The lower computer's side of the link as a pure state machine (docs/protocol.md 3.1-3.5).

No sockets and no clock of its own: the caller hands in received datagrams with their source
address and the time, and once per period the measured legs. Per period the caller does::

    setpoint = rules.period(measured_length, measured_rate)   # decide on what arrived
    transport.send(rules.state(now_ns, measured_length, measured_rate, wrench, sample))
    ... servo follows setpoint.at(t); rules.receive(...) on each datagram, then
    switch = rules.switch()   # not None: switch.setpoint from substep switch.substep on

A command is *accepted* by :meth:`LowerRules.receive` only if it answers the newest State
(older, duplicated, reordered, corrupted, wrong-session and foreign datagrams are dropped and
counted by reason). A RUN command is *applied* within the period, from the first servo
substep that starts after it arrived (:meth:`LowerRules.switch`, which the caller asks after
each datagram before it runs the period's substeps); one that arrived after the period's
last substep started is *late* (its period ran without it: counted as missed) and is applied
by the next :meth:`LowerRules.period`, as are HOLD commands and everything while E-stopped.
A caller that does not ask :meth:`LowerRules.switch` applies every command at the next
boundary (one period later). After ``timeout_periods`` periods in a row without one the
drive holds the pose measured then by a ramp to rest, and stays held until the upper
computer re-arms. An E-stop is honoured at once from the first CRC-valid datagram of the
peer that carries it (the drives stop from the substep after its arrival: switch).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

from app.link.errors import DatagramError, LinkConfigError, Reason
from app.link.protocol import (
    COMMAND_MODE_OFFSET,
    Command,
    DriveState,
    Fault,
    Flag,
    Kind,
    Mode,
    State,
    Vec6,
    check_frame,
    decode_command,
    encode_state,
)

Address = tuple[str, int]
APPLY_AT = ("arrival", "boundary")  # when a RUN command takes effect (LowerConfig.apply_at)
ZERO6: Vec6 = (0.0,) * 6  # type: ignore[assignment]


def _finite6(name: str, value) -> Vec6:
    vec = tuple(float(v) for v in value)
    if len(vec) != 6 or not all(math.isfinite(v) for v in vec):
        raise LinkConfigError(f"{name} must be six finite numbers, got {value!r}")
    return vec  # type: ignore[return-value]


@dataclass(frozen=True)
class LegLimits:
    """What the lower computer accepts as a RUN reference: stroke ``[length_min, length_max]``
    per leg [m], ``|rate| <= rate_max`` [m/s], ``|accel| <= accel_max`` [m/s^2]."""

    length_min: Vec6
    length_max: Vec6
    rate_max: float
    accel_max: float

    def __post_init__(self):
        lo = _finite6("length_min", self.length_min)
        hi = _finite6("length_max", self.length_max)
        object.__setattr__(self, "length_min", lo)
        object.__setattr__(self, "length_max", hi)
        if not all(a < b for a, b in zip(lo, hi, strict=True)):
            raise LinkConfigError("length_min must be below length_max on every leg")
        for name in ("rate_max", "accel_max"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise LinkConfigError(f"{name} must be a positive finite number, got {v!r}")

    def violation(self, command: Command) -> str | None:
        """Why ``command``'s references are outside the limits, or None."""
        for i, length in enumerate(command.length_ref):
            if not self.length_min[i] <= length <= self.length_max[i]:
                return f"leg {i + 1} length {length} m outside the stroke"
        if max(abs(v) for v in command.rate_ref) > self.rate_max:
            return f"a rate beyond {self.rate_max} m/s"
        if max(abs(a) for a in command.accel_ref) > self.accel_max:
            return f"an acceleration beyond {self.accel_max} m/s^2"
        return None


def check_address(name: str, address) -> Address:
    """An (IPv4 host, port) pair, validated."""
    if (
        not isinstance(address, tuple)
        or len(address) != 2
        or not isinstance(address[0], str)
        or isinstance(address[1], bool)
        or not isinstance(address[1], int)
        or not 0 <= address[1] <= 65535
    ):
        raise LinkConfigError(f"{name} must be (host, port), got {address!r}")
    return address


@dataclass(frozen=True)
class LowerConfig:
    """The lower computer's link parameters.

    ``peer``: the only source address accepted; ``period`` [s]; ``timeout_periods``: missed
    periods in a row before the hold (20 = 100 ms); ``hold_ramp`` [s], an integer multiple of
    the period: time to bring the measured rate to rest; ``arm_tolerance`` [m]: how far an
    arming command's lengths may be from the hold set-point; ``substeps``: the servo's
    cycles per period (5: 1 kHz), the instants a command can take effect at; ``apply_at``:
    "arrival" (a RUN command from the first substep after its arrival, docs/protocol.md
    1.1) or "boundary" (every command from the next boundary, the protocol's first timing:
    one period later; only an E-stop within the period).
    """

    peer: Address
    limits: LegLimits
    period: float = 0.005
    timeout_periods: int = 20
    hold_ramp: float = 0.1
    arm_tolerance: float = 1e-3
    substeps: int = 5
    apply_at: str = "arrival"

    def __post_init__(self):
        check_address("peer", self.peer)
        if self.apply_at not in APPLY_AT:
            raise LinkConfigError(f"apply_at must be one of {APPLY_AT}, got {self.apply_at!r}")
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, int):
            raise LinkConfigError("substeps must be an integer")
        if self.substeps < 1:
            raise LinkConfigError(f"substeps must be >= 1, got {self.substeps}")
        if not isinstance(self.limits, LegLimits):
            raise LinkConfigError("limits must be a LegLimits")
        if not (math.isfinite(self.period) and self.period > 0):
            raise LinkConfigError(f"period must be positive, got {self.period}")
        if isinstance(self.timeout_periods, bool) or not isinstance(self.timeout_periods, int):
            raise LinkConfigError("timeout_periods must be an integer")
        if self.timeout_periods < 1:
            raise LinkConfigError(f"timeout_periods must be >= 1, got {self.timeout_periods}")
        ratio = self.hold_ramp / self.period
        if not (self.hold_ramp > 0 and abs(ratio - round(ratio)) < 1e-9):
            raise LinkConfigError("hold_ramp must be a positive integer multiple of the period")
        if not (math.isfinite(self.arm_tolerance) and self.arm_tolerance > 0):
            raise LinkConfigError(f"arm_tolerance must be positive, got {self.arm_tolerance}")


@dataclass(frozen=True)
class Setpoint:
    """What the servo follows for one period: ``length`` [m], ``rate`` [m/s] at its start and
    ``accel`` [m/s^2] through it; ``command`` is the command applied, None if none was."""

    drive_state: DriveState
    length: Vec6
    rate: Vec6
    accel: Vec6
    command: Command | None = None

    def at(self, t: float) -> tuple[Vec6, Vec6]:
        """Length [m] and rate [m/s] ``t`` [s] into the period."""
        length = tuple(
            x + v * t + 0.5 * a * t * t
            for x, v, a in zip(self.length, self.rate, self.accel, strict=True)
        )
        rate = tuple(v + a * t for v, a in zip(self.rate, self.accel, strict=True))
        return length, rate  # type: ignore[return-value]


@dataclass(frozen=True)
class Switch:
    """A set-point that takes effect within the current period: from servo substep
    ``substep`` (0 .. substeps - 1) to the period's end the servo follows ``setpoint``, whose
    references run from the period's start (``setpoint.at(substep * period / substeps)`` is
    its value at the switch)."""

    substep: int
    setpoint: Setpoint


@dataclass(frozen=True)
class LowerCounts:
    """The lower computer's link counters since start."""

    received: int
    accepted: int
    applied: int
    dropped: tuple[tuple[str, int], ...]
    missed: int
    timeouts: int
    holds: int
    peer_restarts: int
    estops: int
    late: int  # commands that arrived after their period's last substep started (in missed)

    def dropped_by(self, reason: Reason | str) -> int:
        return dict(self.dropped).get(Reason(reason).value, 0)

    @property
    def dropped_total(self) -> int:
        return sum(n for _, n in self.dropped)


@dataclass
class _Hold:
    """A ramp to rest from the measured length ``origin`` and rate ``rate`` (mutable, internal)."""

    origin: Vec6
    rate: Vec6
    index: int = 0


@dataclass
class LowerRules:
    """The lower computer's acceptance rules; ``session`` is its own session id."""

    config: LowerConfig
    session: int
    drive_state: DriveState = DriveState.INIT
    fault_bits: int = 0
    _newest: int = 0  # sequence of the newest State sent
    _sent_ns: int = 0  # when it was sent
    _peer_session: int = 0
    _last_sequence: int = 0
    _answered: int = 0  # the State the pending command answers
    _pending: Command | None = None
    _pending_rtt_us: int = 0
    _pending_substep: int = 0  # the first substep that starts after the pending one arrived
    _estop_substep: int | None = None  # the same for an E-stop latched since the boundary
    _switched: bool = False  # a command took effect within the current period
    _applied_echo: int = 0
    _rtt_us: int = 0
    _missed_row: int = 0
    _last: Setpoint | None = None
    _hold: _Hold | None = None
    _restart_hold: bool = False  # a peer restart seen while running: hold at the boundary
    _counts: Counter = field(default_factory=Counter)
    _dropped: Counter = field(default_factory=Counter)

    def __post_init__(self):
        if not isinstance(self.config, LowerConfig):
            raise LinkConfigError("config must be a LowerConfig")
        if isinstance(self.session, bool) or not isinstance(self.session, int):
            raise LinkConfigError("session must be an integer")
        if not 0 < self.session <= 0xFFFFFFFF:
            raise LinkConfigError(f"session must be a non-zero u32, got {self.session}")

    # -- the State going up -------------------------------------------------------------
    def state(self, now_ns: int, leg_length, leg_rate, wrench, wrench_sample: int = 0) -> bytes:
        """The next State datagram (it becomes the newest one a command may answer)."""
        state = State(
            session=self.session,
            sequence=self._newest + 1,
            timestamp_ns=now_ns,
            leg_length=leg_length,
            leg_rate=leg_rate,
            wrench=wrench,
            wrench_sample=wrench_sample,
            applied_echo=self._applied_echo,
            rtt_us=min(self._rtt_us, 0xFFFFFFFF),
            missed=self._counts["missed"],
            rejected=sum(self._dropped.values()),
            fault_bits=self.fault_bits,
            peer_session=self._peer_session,
            drive_state=self.drive_state,
        )
        data = encode_state(state)
        self._newest = state.sequence
        self._sent_ns = now_ns
        return data

    # -- datagrams coming down ----------------------------------------------------------
    def receive(self, data: bytes, source: Address, now_ns: int) -> Reason | None:
        """Check one datagram; None if accepted, else the drop reason. An E-stop is honoured
        even when its datagram is then dropped for another reason: read ``drive_state``."""
        self._counts["received"] += 1
        try:
            if not isinstance(data, bytes | bytearray | memoryview):
                raise DatagramError(Reason.SIZE, f"not a datagram: {type(data).__name__}")
            self._check(bytes(data), source, now_ns)
        except DatagramError as err:
            self._dropped[err.reason.value] += 1
            return err.reason
        return None

    def _check(self, data: bytes, source: Address, now_ns: int) -> None:
        if not isinstance(source, tuple) or source != tuple(self.config.peer):
            raise DatagramError(Reason.SOURCE, f"{source} is not the peer {self.config.peer}")
        check_frame(data, Kind.COMMAND)
        if data[COMMAND_MODE_OFFSET] == Mode.ESTOP:
            if self.drive_state is not DriveState.ESTOP:
                self._estop_substep = self.arrival_substep(now_ns)
            self._enter_estop()
        cmd = decode_command(data)
        if cmd.lower_session != self.session:
            raise DatagramError(Reason.SESSION, f"addressed to lower session {cmd.lower_session}")
        if self._newest == 0 or cmd.echo > self._newest:
            raise DatagramError(Reason.ECHO, f"echoes State {cmd.echo}, newest is {self._newest}")
        if cmd.echo < self._newest:
            raise DatagramError(Reason.STALE, f"echoes State {cmd.echo}, newest is {self._newest}")
        if cmd.session != self._peer_session:
            if self._peer_session:
                self._peer_restart()
            self._peer_session = cmd.session
            self._last_sequence = 0
        if cmd.sequence <= self._last_sequence:
            reason = Reason.DUPLICATE if cmd.sequence == self._last_sequence else Reason.REORDERED
            raise DatagramError(reason, f"sequence {cmd.sequence}, seen {self._last_sequence}")
        if self._answered == self._newest:
            raise DatagramError(Reason.EXTRA, f"State {cmd.echo} was answered already")
        if cmd.mode is Mode.RUN:
            why = self.config.limits.violation(cmd)
            if why:
                self.fault_bits |= Fault.COMMAND_REFUSED
                raise DatagramError(Reason.RANGE, why)
        self._allowed(cmd)
        self._pending = cmd
        self._answered = self._newest
        self._last_sequence = cmd.sequence
        self._pending_rtt_us = max(0, now_ns - self._sent_ns) // 1000
        self._pending_substep = self.arrival_substep(now_ns)
        self._counts["accepted"] += 1

    def _allowed(self, cmd: Command) -> None:
        state = self.drive_state
        if state is DriveState.ESTOP:
            if cmd.mode is Mode.ESTOP:
                return
            if cmd.mode is Mode.HOLD and Flag.CLEAR_ESTOP in cmd.flags:
                return
            raise DatagramError(Reason.REFUSED, "E-stop latched: only HOLD + CLEAR_ESTOP")
        if state in (DriveState.INIT, DriveState.HOLD) and cmd.mode is Mode.RUN:
            if Flag.ARM not in cmd.flags:
                raise DatagramError(Reason.REFUSED, f"{state.name}: RUN needs ARM")
            held = self._last.length if self._last is not None else None
            tol = self.config.arm_tolerance
            if held is None or any(
                abs(a - b) > tol for a, b in zip(cmd.length_ref, held, strict=True)
            ):
                self.fault_bits |= Fault.COMMAND_REFUSED
                raise DatagramError(Reason.REFUSED, f"ARM farther than {tol} m from the held pose")

    def _enter_estop(self) -> None:
        if self.drive_state is not DriveState.ESTOP:
            self._counts["estops"] += 1
            self.drive_state = DriveState.ESTOP
            self._hold = None  # the E-stop set-point is taken at the next period
            self._pending = None
        self.fault_bits |= Fault.ESTOP_LATCHED

    def drive_stop(self, fault_bits: int) -> None:
        """The drive stopped itself (its own fault reaction): enter ESTOP at once with the
        drive-specific ``fault_bits`` (bits 16..31) set; released, like an E-stop, only by
        HOLD + CLEAR_ESTOP (the bits then clear)."""
        if isinstance(fault_bits, bool) or not isinstance(fault_bits, int):
            raise LinkConfigError(f"fault_bits must be an integer, got {fault_bits!r}")
        if not fault_bits or fault_bits & 0xFFFF or fault_bits >> 32:
            raise LinkConfigError(f"drive fault bits are bits 16..31, got {fault_bits:#x}")
        self._enter_estop()
        self.fault_bits |= fault_bits

    def _peer_restart(self) -> None:
        self._counts["peer_restarts"] += 1
        self.fault_bits |= Fault.PEER_RESTART
        if self.drive_state is DriveState.RUN:
            self._restart_hold = True
        self._pending = None

    def arrival_substep(self, now_ns: int) -> int:
        """The first servo substep of the current period that starts at or after ``now_ns``
        [ns] (substep i starts i * period / substeps after the newest State was sent);
        ``substeps`` when none does (the next boundary)."""
        n, period_ns = self.config.substeps, round(self.config.period * 1e9)
        offset = max(0, now_ns - self._sent_ns)
        return min(n, -(-offset * n // period_ns))

    def substep_start_ns(self, substep: int) -> int:
        """When servo substep ``substep`` of the current period starts [ns] (the clock of
        :meth:`state`): ``substep * period / substeps`` after the newest State was sent."""
        period_ns = round(self.config.period * 1e9)
        return self._sent_ns + substep * period_ns // self.config.substeps

    def switch(self) -> Switch | None:
        """What arrived since the boundary that takes effect within this period, once:
        an E-stop latched since then (the E-stop set-point from the substep after its
        arrival), or else an accepted RUN command that arrived before the period's last
        substep started, applied now from the substep after its arrival (counted applied,
        its set-point the one the next boundary continues from). None otherwise: nothing
        arrived, or it takes effect at the next :meth:`period` (a late command, a HOLD, any
        command while E-stopped or after a peer restart). Ask it after each datagram, before
        the period's substeps from the arrival on are run."""
        n = self.config.substeps
        if self.drive_state is DriveState.ESTOP:
            j, self._estop_substep = self._estop_substep, None
            if j is None or j >= n:
                return None
            last = self._last.length if self._last is not None else ZERO6
            return Switch(j, Setpoint(DriveState.ESTOP, last, ZERO6, ZERO6, None))
        cmd = self._pending
        if (
            cmd is None
            or self.config.apply_at == "boundary"
            or cmd.mode is not Mode.RUN
            or self._restart_hold
            or self._pending_substep >= n
        ):
            return None
        self._pending = None
        self._switched = True
        sp = self._applied_period(cmd, None, None)
        self._last = sp
        return Switch(self._pending_substep, sp)

    # -- the period boundary --------------------------------------------------------------
    def period(self, measured_length, measured_rate, periods: int = 1) -> Setpoint:
        """Apply the command accepted during the last period, or count a miss; the set-point
        the servo follows for the coming period. ``periods``: boundaries since the previous
        call (more than 1 when the caller was late and skipped some): each skipped one counts
        as missed, so the timeout is one of time, not of calls."""
        length = _finite6("measured_length", measured_length)
        rate = _finite6("measured_rate", measured_rate)
        if isinstance(periods, bool) or not isinstance(periods, int) or periods < 1:
            raise LinkConfigError(f"periods must be an integer >= 1, got {periods!r}")
        if periods > 1 and self._newest:
            self._counts["missed"] += periods - 1
            self._missed_row += periods - 1
        cmd, self._pending = self._pending, None
        restart_hold, self._restart_hold = self._restart_hold, False
        switched, self._switched = self._switched, False  # the period had its command
        self._estop_substep = None
        arrival = self.config.apply_at == "arrival"
        if arrival and cmd is not None and self._pending_substep >= self.config.substeps:
            self._counts["late"] += 1  # its period ran without it; applied from now on
            self._counts["missed"] += 1
        if self.drive_state is DriveState.ESTOP:
            sp = self._estop_period(cmd, length, rate, switched)
        elif restart_hold and self.drive_state is DriveState.RUN:
            if cmd is not None:
                self._mark_applied(cmd)
            elif self._newest and not switched:
                self._count_miss()
            sp = self._begin_hold(length, rate, DriveState.HOLD, cmd)
        elif cmd is None:
            sp = self._coast() if switched else self._missed_period(length, rate)
        else:
            sp = self._applied_period(cmd, length, rate)
        self._last = sp
        return sp

    def _estop_period(self, cmd, length, rate, switched: bool) -> Setpoint:
        if cmd is not None and cmd.mode is Mode.HOLD and Flag.CLEAR_ESTOP in cmd.flags:
            self._mark_applied(cmd)
            self.fault_bits &= ~int(Fault.ESTOP_LATCHED) & 0xFFFF
            return self._begin_hold(length, rate, DriveState.HOLD, cmd)
        if cmd is not None:
            self._mark_applied(cmd)
        elif self._newest and not switched:
            self._count_miss()
        if self._last is None or self._last.drive_state is not DriveState.ESTOP:
            return Setpoint(DriveState.ESTOP, length, ZERO6, ZERO6, None)
        return Setpoint(DriveState.ESTOP, self._last.length, ZERO6, ZERO6, None)

    def _count_miss(self) -> None:
        self._counts["missed"] += 1
        self._missed_row += 1

    def _missed_period(self, length, rate) -> Setpoint:
        if self._newest:
            self._count_miss()
        if self.drive_state is DriveState.RUN:
            if self._missed_row >= self.config.timeout_periods:
                self._counts["timeouts"] += 1
                self.fault_bits |= Fault.LINK_TIMEOUT
                return self._begin_hold(length, rate, DriveState.HOLD, None)
            return self._coast()
        if self._hold is None:  # INIT: the pose measured at start
            return self._begin_hold(length, rate, self.drive_state, None, count=False)
        return self._ramp(None)

    def _applied_period(self, cmd: Command, length, rate) -> Setpoint:
        self._mark_applied(cmd)
        state = self.drive_state
        if cmd.mode is Mode.RUN:  # RUN, or an ARM checked on receipt
            if state is not DriveState.RUN:
                self.fault_bits = 0
            self.drive_state = DriveState.RUN
            self._hold = None
            self._counts["applied"] += 1
            return Setpoint(DriveState.RUN, cmd.length_ref, cmd.rate_ref, cmd.accel_ref, cmd)
        if state is DriveState.RUN:  # HOLD commanded
            self.fault_bits |= Fault.UPPER_HOLD
            return self._begin_hold(length, rate, DriveState.HOLD, cmd)
        if self._hold is None:
            return self._begin_hold(length, rate, state, cmd, count=False)
        return self._ramp(cmd)

    def _mark_applied(self, cmd: Command) -> None:
        self._missed_row = 0
        self._applied_echo = cmd.echo
        self._rtt_us = self._pending_rtt_us

    def _coast(self) -> Setpoint:
        last = self._last
        t = self.config.period
        length, rate = last.at(t)
        return Setpoint(DriveState.RUN, length, rate, ZERO6, None)

    def _begin_hold(self, length, rate, state, cmd, count: bool = True) -> Setpoint:
        if count:
            self._counts["holds"] += 1
        self.drive_state = state
        self._hold = _Hold(origin=length, rate=rate)
        return self._ramp(cmd)

    def _ramp(self, cmd: Command | None) -> Setpoint:
        """The hold set-point: l_m + v_m t - v_m t^2 / (2 T_r) until T_r, then at rest."""
        hold = self._hold
        t_r = self.config.hold_ramp
        t = hold.index * self.config.period
        hold.index += 1
        if t < t_r - 1e-12:
            length = tuple(
                x + v * t - v * t * t / (2 * t_r)
                for x, v in zip(hold.origin, hold.rate, strict=True)
            )
            rate = tuple(v * (1.0 - t / t_r) for v in hold.rate)
            accel = tuple(-v / t_r for v in hold.rate)
        else:
            length = tuple(x + v * t_r / 2 for x, v in zip(hold.origin, hold.rate, strict=True))
            rate = accel = ZERO6
        return Setpoint(self.drive_state, length, rate, accel, cmd)  # type: ignore[arg-type]

    # -- reading ------------------------------------------------------------------------
    @property
    def newest_state(self) -> int:
        return self._newest

    @property
    def applied_rtt_us(self) -> int:
        """The last applied command's arrival after the State it answers was sent [us]."""
        return self._rtt_us

    @property
    def peer_session(self) -> int:
        return self._peer_session

    def counts(self) -> LowerCounts:
        c = self._counts
        return LowerCounts(
            received=c["received"],
            accepted=c["accepted"],
            applied=c["applied"],
            dropped=tuple(sorted(self._dropped.items())),
            missed=c["missed"],
            timeouts=c["timeouts"],
            holds=c["holds"],
            peer_restarts=c["peer_restarts"],
            estops=c["estops"],
            late=c["late"],
        )
