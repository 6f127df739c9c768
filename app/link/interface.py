"""What the upper computer sees of its lower computer, whichever it is.

The split of the loop plugs in here: the upper computer's tick calls
``lower.exchange(LegCommand(...))`` once per period and gets back the newest measured
:class:`~app.link.protocol.State` (legs, raw wrench, drive state, faults). Two
implementations are meant to satisfy :class:`LowerComputer`: the embedded one (the plant and
the leg servo in process, stepped by ``exchange``; to be built on top of
:class:`~app.link.lower_rules.LowerRules`) and :class:`~app.link.udp_lower.UdpLowerComputer`
(the same rules' other end across UDP). The upper computer never knows which it has.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from app.link.errors import DatagramError, LinkConfigError
from app.link.protocol import State, Vec6, as_vec6


@dataclass(frozen=True)
class LegCommand:
    """The upper computer's references for one period: ``length_ref`` [m], ``rate_ref`` [m/s],
    ``accel_ref`` [m/s^2] per leg; ``estop`` asks for an E-stop instead."""

    length_ref: Vec6
    rate_ref: Vec6
    accel_ref: Vec6
    estop: bool = False

    def __post_init__(self):
        for name in ("length_ref", "rate_ref", "accel_ref"):
            try:
                object.__setattr__(self, name, as_vec6(name, getattr(self, name)))
            except DatagramError as exc:
                raise LinkConfigError(str(exc)) from exc
        if not isinstance(self.estop, bool):
            raise LinkConfigError(f"estop must be a bool, got {self.estop!r}")


class LowerComputer(Protocol):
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
