"""Pacing a loop by its lower computer's States, for a runtime driving a robot over the link.

A runtime's own :class:`~app.upper.pacing.Pacer` releases ticks at deadlines of its own clock. Over
the link the lower computer owns the clock (docs/protocol.md 1): a tick released at an
arbitrary phase of the lower computer's period answers a State up to a period old, and its
Command then reaches the lower computer after the next State went out (dropped as stale).
:class:`LinkPacer` releases each tick when a State no Command has answered yet is the
newest, at once after it arrived; a tick that ran no period (the loop paused) makes the link
hold at once (RemoteLower.idle: HOLD answers, re-armed by the next RUN period), and a paused
loop cycles once a period. Its statistics are a free-running pacer's (no deadlines: no
lateness, no overruns; the link's own counts say how late the States were).
"""

from __future__ import annotations

from app.upper.pacing import Pacer


class LinkPacer(Pacer):
    """A :class:`Pacer` whose ``wait`` waits for ``lower``'s next unanswered State
    (``lower``: an app.link.remote_lower.RemoteLower), at most ``period`` [s]."""

    def __init__(self, lower, period: float):
        super().__init__(period, speed=0.0)
        self.lower = lower
        self._periods = lower.periods

    def wait(self, count: bool = True) -> None:
        if self.lower.periods == self._periods:  # the last tick ran no period: paused
            self.lower.idle()  # hold at once (the lower computer must not time out)
        self._periods = self.lower.periods
        self.lower.wait_unanswered(self.period)
        super().wait(count)
