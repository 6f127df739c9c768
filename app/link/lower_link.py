"""The lower computer's end of the UDP link: its rules behind a socket, paced by the caller.

Per period the lower computer (the plant-backed simulator, or a test's stand-in) calls
:meth:`LowerLink.period` with what it measured; then, substep by substep,
:meth:`LowerLink.listen_for_switch` until that substep starts, running it on the boundary's
set-point while nothing arrived, and the rest of the period on the command answering that
State (or an E-stop) once it has; then :meth:`LowerLink.listen_until` for the rest of the
period. So every command is checked (and its round trip timed) when it arrives and an E-stop
latches at once.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from app.link.errors import LinkConfigError
from app.link.lower_rules import LowerCounts, LowerRules, Setpoint, Switch
from app.link.protocol import DriveState
from app.link.udp import UdpTransport


class LowerLink:
    """``transport``'s peer must be the rules' configured peer (the only source accepted)."""

    def __init__(
        self,
        transport: UdpTransport,
        rules: LowerRules,
        clock: Callable[[], int] = time.monotonic_ns,
    ):
        if transport.peer != rules.config.peer:
            raise LinkConfigError(
                f"transport peer {transport.peer} is not the rules' peer {rules.config.peer}"
            )
        self.transport = transport
        self.rules = rules
        self._clock = clock

    def poll(self) -> DriveState:
        """Check every datagram waiting; the drive state after them (ESTOP takes effect here)."""
        for data, source in self.transport.receive():
            self.rules.receive(data, source, self._clock())
        return self.rules.drive_state

    def period(
        self, measured_length, measured_rate, wrench, wrench_sample: int = 0, periods: int = 1
    ) -> Setpoint:
        """The period boundary: decide on what arrived, send the new State, return the
        set-point to follow until the next boundary (``periods``: boundaries since the last
        call, see :meth:`LowerRules.period`)."""
        self.poll()
        setpoint = self.rules.period(measured_length, measured_rate, periods)
        state = self.rules.state(
            self._clock(), measured_length, measured_rate, wrench, wrench_sample
        )
        self.transport.send(state)
        return setpoint

    def listen_for_switch(self, deadline_ns: int) -> Switch | None:
        """Check datagrams as they arrive until one takes effect within this period
        (:meth:`LowerRules.switch`: the answering RUN command, or an E-stop) or the clock
        reaches ``deadline_ns`` [ns]; that switch, or None."""
        while True:
            self.poll()
            switch = self.rules.switch()
            if switch is not None:
                return switch
            left = deadline_ns - self._clock()
            if left <= 0:
                return None
            self.transport.wait(left * 1e-9)

    def listen_until(self, deadline_ns: int) -> DriveState:
        """Check datagrams as they arrive until the clock reaches ``deadline_ns`` [ns]."""
        while True:
            state = self.poll()
            left = deadline_ns - self._clock()
            if left <= 0:
                return state
            self.transport.wait(left * 1e-9)

    def counts(self) -> LowerCounts:
        return self.rules.counts()
