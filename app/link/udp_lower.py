"""The upper computer's end of the UDP link: a :class:`~app.link.interface.LowerComputer`.

``exchange`` answers the newest State with the period's command and waits (at most
``(1 + late_slack)`` periods) for the next State, feeding every datagram that arrives to
:class:`~app.link.upper_rules.UpperRules` and polling its watchdog meanwhile. The lower
computer's clock paces the exchange, as KUKA RSI's does.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from app.link.errors import LinkConfigError
from app.link.interface import LegCommand
from app.link.protocol import State
from app.link.udp import UdpTransport
from app.link.upper_rules import UpperCounts, UpperRules


class UdpLowerComputer:
    """A lower computer across UDP; ``transport``'s peer must be the rules' lower address."""

    def __init__(
        self,
        transport: UdpTransport,
        rules: UpperRules,
        clock: Callable[[], int] = time.monotonic_ns,
    ):
        if transport.peer != rules.config.lower:
            raise LinkConfigError(
                f"transport peer {transport.peer} is not the rules' lower {rules.config.lower}"
            )
        self.transport = transport
        self.rules = rules
        self._clock = clock

    @property
    def fault(self) -> str | None:
        return self.rules.fault

    def poll(self) -> None:
        """Feed waiting datagrams to the rules and run the watchdog."""
        for data, source in self.transport.receive():
            self.rules.receive(data, source, self._clock())
        self.rules.poll(self._clock())

    def wait_state(self, timeout: float) -> State | None:
        """Wait up to ``timeout`` [s] for a State newer than the newest; the newest after it."""
        before = self.rules.newest
        deadline = self._clock() + int(timeout * 1e9)
        while True:
            self.poll()
            if self.rules.newest is not before:
                return self.rules.newest
            left = deadline - self._clock()
            if left <= 0:
                return self.rules.newest
            self.transport.wait(left * 1e-9)

    def exchange(self, command: LegCommand) -> State | None:
        self.poll()
        data = self.rules.command(
            self._clock(),
            command.length_ref,
            command.rate_ref,
            command.accel_ref,
            estop=command.estop,
        )
        if data is not None:
            self.transport.send(data)
        config = self.rules.config
        return self.wait_state(config.period * (1.0 + config.late_slack))

    def arm(self) -> None:
        self.poll()
        self.rules.arm(self._clock())

    def disarm(self) -> None:
        self.rules.disarm()

    def clear_estop(self) -> None:
        self.rules.clear_estop()

    def counts(self) -> UpperCounts:
        return self.rules.counts()
