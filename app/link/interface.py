"""The link's exchange with a lower computer across UDP, one period at a time.

The loop's own boundary is :class:`app.lower.interface.LowerComputer` (measure / period /
configure / reset / arm / clear / status), with the embedded implementation in
app/lower/embedded.py. :class:`LegCommand` is defined there (mode "run" / "hold" / "estop";
``estop`` a property) and re-exported here. :class:`LinkExchange` is the exchange-level
protocol the UDP implementation of that boundary is built on:
:class:`~app.link.udp_lower.UdpLowerComputer` calls ``exchange(LegCommand(...))`` once per
period and gets back the newest measured :class:`~app.link.protocol.State` (legs, raw
wrench, drive state, faults).
"""

from __future__ import annotations

from typing import Protocol

from app.link.protocol import State
from app.lower.interface import LegCommand  # the loop's command, defined at the boundary


class LinkExchange(Protocol):
    """One period's exchange with a lower computer, and the operator's link actions."""

    @property
    def fault(self) -> str | None:
        """The latched link fault (``link_timeout``, ``lower_restart``, ``lower_hold`` ...)."""

    def exchange(self, command: LegCommand) -> State | None:
        """Send ``command`` for the coming period; the newest State after it (None before the
        first). While not armed or faulted the lower computer is told to HOLD instead."""

    def arm(self) -> None:
        """Re-arm after a hold or fault (refused with LinkError while the link is down)."""

    def disarm(self) -> None:
        """Hold at the measured pose until :meth:`arm`."""

    def clear_estop(self) -> None:
        """Release a latched E-stop of the lower computer into HOLD."""


LowerComputer = LinkExchange  # the name this protocol had before app/lower/

__all__ = ["LegCommand", "LinkExchange", "LowerComputer"]
