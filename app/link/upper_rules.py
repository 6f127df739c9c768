"""The upper computer's side of the link as a pure state machine (docs/protocol.md 3.5-3.6).

No sockets and no clock of its own: the caller hands in received datagrams with their source
address and the time [ns], polls the watchdog, and asks for the Command answering the newest
State::

    reason = rules.receive(data, source, now_ns)      # each datagram from the lower side
    rules.poll(now_ns)                                # the watchdog, at least once a period
    data = rules.command(now_ns, length, rate, accel) # None if no new State to answer

States are accepted only from the configured lower address, well formed, of the bound lower
session and newer than the newest one; sequence gaps count as lost States. No State for
``timeout_periods`` periods (3, 15 ms), a lower restart (a new session id), or a lower
computer that reports HOLD while this side runs, faults the link: from then on every command
is HOLD, at the pose measured in the newest State, until :meth:`UpperRules.arm` succeeds. The
round-trip time is read from each State whose ``applied_echo`` advanced.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field

from app.link.errors import DatagramError, LinkConfigError, LinkError, Reason
from app.link.lower_rules import ZERO6, Address, check_address
from app.link.protocol import (
    NO_FLAGS,
    Command,
    DriveState,
    Flag,
    Mode,
    State,
    decode_state,
    encode_command,
)


@dataclass(frozen=True)
class UpperConfig:
    """The upper computer's link parameters: ``lower`` the only source accepted; ``period`` [s];
    ``timeout_periods`` without a State before the link faults; ``late_slack``: a State is late
    when it follows the previous one by more than ``(1 + late_slack) * period``; ``rtt_window``
    RTT samples kept."""

    lower: Address
    period: float = 0.005
    timeout_periods: int = 3
    late_slack: float = 0.5
    rtt_window: int = 4000

    def __post_init__(self):
        check_address("lower", self.lower)
        if not (math.isfinite(self.period) and self.period > 0):
            raise LinkConfigError(f"period must be positive, got {self.period}")
        for name in ("timeout_periods", "rtt_window"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise LinkConfigError(f"{name} must be an integer >= 1, got {v!r}")
        if not (math.isfinite(self.late_slack) and 0 <= self.late_slack < self.timeout_periods):
            raise LinkConfigError(
                f"late_slack must be in [0, timeout_periods), got {self.late_slack}"
            )


@dataclass(frozen=True)
class UpperCounts:
    """The upper computer's link counters since start; ``rtt_us`` the last RTT samples [us]."""

    received: int
    accepted: int
    dropped: tuple[tuple[str, int], ...]
    lost: int
    late: int
    timeouts: int
    lower_restarts: int
    lower_holds: int
    commands: int
    estops: int
    rtt_us: tuple[int, ...]

    def dropped_by(self, reason: Reason | str) -> int:
        return dict(self.dropped).get(Reason(reason).value, 0)


@dataclass
class UpperRules:
    """The upper computer's acceptance rules and command builder; ``session`` its own id,
    ``start_ns`` [ns] the clock at start (the heartbeat counts periods from it)."""

    config: UpperConfig
    session: int
    start_ns: int = 0
    fault: str | None = None
    armed: bool = False
    _newest: State | None = None
    _rx_ns: int | None = None
    _answered: int = 0
    _sequence: int = 0
    _lower_session: int = 0
    _retired: set = field(default_factory=set)
    _arming: bool = False  # ARM sent until the lower reports RUN
    _arm_echo: int = 0
    _clear_estop: bool = False
    _rtt: deque = field(default_factory=deque)
    _counts: Counter = field(default_factory=Counter)
    _dropped: Counter = field(default_factory=Counter)

    def __post_init__(self):
        if not isinstance(self.config, UpperConfig):
            raise LinkConfigError("config must be an UpperConfig")
        if isinstance(self.session, bool) or not isinstance(self.session, int):
            raise LinkConfigError("session must be an integer")
        if not 0 < self.session <= 0xFFFFFFFF:
            raise LinkConfigError(f"session must be a non-zero u32, got {self.session}")
        self._rtt = deque(maxlen=self.config.rtt_window)

    # -- States coming up -----------------------------------------------------------------
    def receive(self, data: bytes, source: Address, now_ns: int) -> Reason | None:
        """Check one datagram; None if it is the new newest State, else the drop reason."""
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
        if not isinstance(source, tuple) or source != tuple(self.config.lower):
            raise DatagramError(Reason.SOURCE, f"{source} is not the lower {self.config.lower}")
        state = decode_state(data)
        if state.session in self._retired:
            raise DatagramError(Reason.SESSION, f"lower session {state.session} was retired")
        newest = self._newest
        if state.session != self._lower_session:
            if self._lower_session:
                self._counts["lower_restarts"] += 1
                self._retired.add(self._lower_session)
                self._trip("lower_restart")
            self._lower_session = state.session
            newest = None
            self._answered = 0
        elif newest is not None and state.sequence <= newest.sequence:
            reason = Reason.DUPLICATE if state.sequence == newest.sequence else Reason.REORDERED
            raise DatagramError(reason, f"State {state.sequence}, newest {newest.sequence}")
        if newest is not None:
            self._counts["lost"] += state.sequence - newest.sequence - 1
            if state.applied_echo > newest.applied_echo:
                self._rtt.append(state.rtt_us)
        if self._rx_ns is not None:
            if now_ns - self._rx_ns > (1.0 + self.config.late_slack) * self.config.period * 1e9:
                self._counts["late"] += 1
        self._newest = state
        self._rx_ns = now_ns
        self._counts["accepted"] += 1
        self._follow_lower(state)

    def _follow_lower(self, state: State) -> None:
        if self._arming and state.drive_state is DriveState.RUN:
            if state.applied_echo >= self._arm_echo > 0:
                self._arming = False
        elif (
            self.armed
            and not self._arming
            and state.drive_state in (DriveState.HOLD, DriveState.INIT, DriveState.ESTOP)
        ):
            self._counts["lower_holds"] += 1
            self._trip(f"lower_{state.drive_state.name.lower()}")

    def _trip(self, fault: str) -> None:
        if self.fault is None:
            self.fault = fault
        self.armed = False
        self._arming = False

    # -- the watchdog -------------------------------------------------------------------------
    def poll(self, now_ns: int) -> str | None:
        """Fault the link if no State arrived for ``timeout_periods``; the latched fault."""
        if self._rx_ns is not None and self.fault is None:
            silent = now_ns - self._rx_ns
            if silent >= self.config.timeout_periods * self.config.period * 1e9:
                self._counts["timeouts"] += 1
                self._trip("link_timeout")
        return self.fault

    # -- operator actions ---------------------------------------------------------------------
    def arm(self, now_ns: int) -> None:
        """Clear the latched fault and arm: the next command is RUN + ARM. Refused (LinkError)
        while States are not arriving or the lower computer is in E-stop."""
        if self._rx_ns is None or now_ns - self._rx_ns > self.config.period * 1e9 * (
            1.0 + self.config.late_slack
        ):
            raise LinkError("cannot arm: no State from the lower computer in the last period")
        if self._newest.drive_state is DriveState.ESTOP:
            raise LinkError("cannot arm: the lower computer is in E-stop; clear it first")
        self.fault = None
        self.armed = True
        self._arming = self._newest.drive_state is not DriveState.RUN
        self._arm_echo = 0

    def disarm(self) -> None:
        """Hold (the operator's pause): every command is HOLD until :meth:`arm`."""
        self.armed = False
        self._arming = False

    def clear_estop(self) -> None:
        """The next HOLD command carries CLEAR_ESTOP (the lower computer then holds)."""
        self._clear_estop = True

    # -- the Command going down ---------------------------------------------------------------
    def command(
        self, now_ns: int, length_ref, rate_ref, accel_ref, estop: bool = False
    ) -> bytes | None:
        """The Command answering the newest State, or None if it was answered already (or no
        State came yet). Not armed or faulted: HOLD at the measured pose, whatever is asked.
        ``estop``: an ESTOP command, always, at once: before any State, and again for a State
        already answered (the lower computer honours an E-stop whatever it echoes)."""
        state = self._newest
        if estop:
            return self._estop_command(now_ns, length_ref)
        if state is None or self._answered == state.sequence:
            return None
        flags = NO_FLAGS
        if self.armed and self.fault is None:
            mode = Mode.RUN
            if self._arming:
                flags = Flag.ARM
                if self._arm_echo == 0:
                    self._arm_echo = state.sequence
        else:
            mode = Mode.HOLD
            length_ref, rate_ref, accel_ref = state.leg_length, ZERO6, ZERO6
            if self._clear_estop and state.drive_state is DriveState.ESTOP:
                flags = Flag.CLEAR_ESTOP
            elif state.drive_state is not DriveState.ESTOP:
                self._clear_estop = False
        data = self._encode(
            now_ns, state.sequence, state.session, mode, flags, length_ref, rate_ref, accel_ref
        )
        self._answered = state.sequence
        return data

    def _estop_command(self, now_ns: int, length_ref) -> bytes:
        state = self._newest
        if state is not None:
            echo, lower_session, length_ref = state.sequence, state.session, state.leg_length
            self._answered = state.sequence
        else:  # nothing to echo yet: the lower computer honours it all the same
            echo, lower_session = 0, self._lower_session or 1
        self._counts["estops"] += 1
        return self._encode(
            now_ns, echo, lower_session, Mode.ESTOP, NO_FLAGS, length_ref, ZERO6, ZERO6
        )

    def _encode(self, now_ns, echo, lower_session, mode, flags, length_ref, rate_ref, accel_ref):
        period_ns = self.config.period * 1e9
        cmd = Command(
            session=self.session,
            sequence=self._sequence + 1,
            echo=echo,
            lower_session=lower_session,
            timestamp_ns=now_ns,
            length_ref=length_ref,
            rate_ref=rate_ref,
            accel_ref=accel_ref,
            mode=mode,
            flags=flags,
            heartbeat=int(max(0, now_ns - self.start_ns) // period_ns) & 0xFFFFFFFF,
        )
        data = encode_command(cmd)
        self._sequence = cmd.sequence
        self._counts["commands"] += 1
        return data

    # -- reading ------------------------------------------------------------------------------
    @property
    def newest(self) -> State | None:
        """The newest State accepted (the measured legs and wrench the upper computer uses)."""
        return self._newest

    @property
    def answered(self) -> int:
        """The sequence of the newest State a Command answered (0: none yet)."""
        return self._answered

    @property
    def last_state_ns(self) -> int | None:
        """When the newest State was received [ns, the caller's clock]."""
        return self._rx_ns

    def counts(self) -> UpperCounts:
        c = self._counts
        return UpperCounts(
            received=c["received"],
            accepted=c["accepted"],
            dropped=tuple(sorted(self._dropped.items())),
            lost=c["lost"],
            late=c["late"],
            timeouts=c["timeouts"],
            lower_restarts=c["lower_restarts"],
            lower_holds=c["lower_holds"],
            commands=c["commands"],
            estops=c["estops"],
            rtt_us=tuple(self._rtt),
        )
