"""The link pacer's statistics: lateness is the time from a State's kernel arrival stamp to the
tick that answers it, and its percentiles follow the window like the runtime pacer's."""

import types

import numpy as np
import pytest

from app.link.link_pacer import LinkPacer


class Arrivals:
    """A lower computer whose every wait yields a fresh State stamped ``late`` before now."""

    def __init__(self, clock):
        self.periods, self.clock, self.late_ns = 0, clock, 0
        self.link = types.SimpleNamespace(transport=types.SimpleNamespace(arrival_ns=None))

    def idle(self):
        pass

    def wait_unanswered(self, timeout):
        self.periods += 1  # the tick after this wait runs a period
        self.link.transport.arrival_ns = self.clock.now_ns - self.late_ns
        return True


class Clock:
    now_ns = 10**18

    def __call__(self):
        return self.now_ns


def test_lateness_is_arrival_to_tick_and_its_percentiles_refresh():
    clock = Clock()
    lower = Arrivals(clock)
    pacer = LinkPacer(lower, 0.005, clock_ns=clock)
    lates = []
    for k in range(120):
        lower.late_ns = (k % 10) * 100_000  # 0 .. 0.9 ms after the State arrived
        pacer.wait()
        lates.append(lower.late_ns * 1e-6)
        clock.now_ns += 5_000_000
        stats = pacer.stats()
    assert pacer.last_lateness_ms == pytest.approx(lates[-1])
    taken = 120 - pacer._since_percentiles
    window = np.array(lates[:taken])
    assert stats.lateness_p99_ms == pytest.approx(np.percentile(window, 99))
    assert stats.lateness_p50_ms == pytest.approx(np.percentile(window, 50))
    assert stats.overruns == 0
