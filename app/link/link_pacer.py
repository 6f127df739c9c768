"""Pacing a loop by its lower computer's States, for a runtime driving a robot over the link.

A runtime's own :class:`~app.upper.pacing.Pacer` releases ticks at deadlines of its own clock. Over
the link the lower computer owns the clock (docs/protocol.md 1): a tick released at an
arbitrary phase of the lower computer's period answers a State up to a period old, and its
Command then reaches the lower computer after the next State went out (dropped as stale).
:class:`LinkPacer` releases each tick when a State no Command has answered yet is the
newest, at once after it arrived; a tick that ran no period (the loop paused) makes the link
hold at once (RemoteLower.idle: HOLD answers, re-armed by the next RUN period), and a paused
loop cycles once a period.

Its statistics, in the same fields as the runtime's own pacer (the status line's):

- lateness [ms]: how long after the State it answers arrived (the kernel's arrival stamp,
  app/link/udp.py) a tick started: the deadline is the State's arrival, not a clock of this
  side. It counts what the upper computer adds before it can answer (the rest of the previous
  tick after its exchange, the snapshot, a stall waiting for a core or the GIL), not the link's
  own transport time (the RTT says that);
- overruns: none are counted (no tick is skipped by this side: a State the loop answers too
  late is one the link's rules count ``late``, and the lower computer counts ``missed``);
- the real-time factor: ticks per wall second times the period, as free-running.
"""

from __future__ import annotations

import time

from app.upper.pacing import Pacer


class LinkPacer(Pacer):
    """A :class:`Pacer` whose ``wait`` waits for ``lower``'s next unanswered State
    (``lower``: an app.link.remote_lower.RemoteLower), at most ``period`` [s]."""

    def __init__(self, lower, period: float, clock_ns=time.time_ns):
        super().__init__(period, speed=0.0)
        self.lower = lower
        self._periods = lower.periods
        self._clock_ns = clock_ns  # CLOCK_REALTIME, the clock of the kernel's arrival stamps

    def wait(self, count: bool = True) -> None:
        if self.lower.periods == self._periods:  # the last tick ran no period: paused
            self.lower.idle()  # hold at once (the lower computer must not time out)
        self._periods = self.lower.periods
        fresh = self.lower.wait_unanswered(self.period)
        super().wait(count)
        arrival = self.lower.link.transport.arrival_ns
        if fresh and arrival is not None:
            self.note_lateness(max(0, self._clock_ns() - arrival) * 1e-9)

    @property
    def last_lateness_ms(self) -> float:
        """How late after its State's arrival the last tick started [ms] (0 before one)."""
        return self._lateness[-1] * 1e3 if self._lateness else 0.0
