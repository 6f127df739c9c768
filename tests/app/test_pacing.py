"""The pacer against a simulated clock: deadlines, skipped periods, real-time factor."""

import itertools

import pytest

from app.upper.pacing import Pacer


class FakeClock:
    """A wall clock that only moves when the loop works or sleeps."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now

    def sleep(self, dt):
        self.now += dt


def test_on_time_loop_is_paced_at_the_period():
    clock = FakeClock()
    pacer = Pacer(0.005, clock=clock, sleep=clock.sleep)
    starts = []
    for _ in range(100):
        pacer.wait()
        starts.append(clock.now)
        clock.now += 0.001  # 1 ms of work per 5 ms tick
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert gaps == pytest.approx([0.005] * 99)
    stats = pacer.stats()
    assert stats.overruns == 0
    assert stats.lateness_p99_ms == pytest.approx(0.0, abs=1e-9)
    assert stats.real_time_factor == pytest.approx(1.0, rel=1e-9)


def test_overrun_skips_missed_periods_and_never_bursts():
    clock = FakeClock()
    pacer = Pacer(0.005, clock=clock, sleep=clock.sleep)
    pacer.wait()
    clock.now += 0.0125  # one tick takes 12.5 ms: deadlines at 5 and 10 ms are missed
    pacer.wait()
    assert pacer.overruns == 1  # 12.5 ms late by 7.5 ms against the 5 ms deadline: one skip
    t_second = clock.now
    pacer.wait()
    # next deadline is 15 ms: the loop sleeps, it does not run back-to-back to catch up
    assert clock.now == pytest.approx(0.015)
    assert clock.now > t_second


def test_speed_zero_runs_free_and_rejects_bad_arguments():
    clock = FakeClock()
    pacer = Pacer(0.005, speed=0.0, clock=clock, sleep=clock.sleep)
    for _ in range(10):
        pacer.wait()
        clock.now += 0.0001
    assert clock.now == pytest.approx(0.001)
    assert pacer.stats().real_time_factor == pytest.approx(50.0, rel=1e-6)
    with pytest.raises(ValueError):
        Pacer(0.0)
    with pytest.raises(ValueError):
        Pacer(0.005, speed=-1.0)


def test_periods_skipped_while_not_counting_are_skipped_but_not_overruns():
    """The loop's owner counts overruns only while the loop runs (a paused loop loses no
    sim time): the schedule still skips the missed periods, the counter stays."""
    clock = FakeClock()
    pacer = Pacer(0.005, clock=clock, sleep=clock.sleep)
    pacer.wait(count=False)
    clock.now += 0.0125
    pacer.wait(count=False)
    assert pacer.overruns == 0
    pacer.wait(count=True)
    assert clock.now == pytest.approx(0.015)  # the same schedule as when counting
    clock.now += 0.0125
    pacer.wait(count=True)
    assert pacer.overruns == 1


def test_lateness_percentiles_are_the_windows_and_at_most_refresh_ticks_old():
    """p50/p99 equal numpy's over the last ``window`` latenesses when taken, and a change in
    lateness shows within ``refresh`` ticks (they are recomputed once every ``refresh``)."""
    import numpy as np

    clock = FakeClock()
    pacer = Pacer(0.005, window=50, refresh=10, clock=clock, sleep=clock.sleep)
    late = []
    for k in range(200):
        pacer.wait()
        start = clock.now
        extra = 0.005 if k >= 100 and k % 7 == 0 else 0.0  # 6 ms: the next starts 1 ms late
        clock.now += 0.001 + extra
        late.append(start)
        stats = pacer.stats()
        if k == 99:
            assert stats.lateness_p99_ms == pytest.approx(0.0, abs=1e-9)
    # the deadlines are every 5 ms from t=0; each start's lateness is start - deadline
    deadlines = np.arange(200) * 0.005
    lateness_ms = (np.array(late) - deadlines) * 1e3
    assert pacer._since_percentiles < 10
    taken = 200 - pacer._since_percentiles  # the percentiles are those of ticks [taken-50, taken)
    window = lateness_ms[taken - 50 : taken]
    assert stats.lateness_p50_ms == pytest.approx(np.percentile(window, 50), abs=1e-9)
    assert stats.lateness_p99_ms == pytest.approx(np.percentile(window, 99), abs=1e-9)
    assert stats.lateness_p99_ms > 0.5
    with pytest.raises(ValueError):
        Pacer(0.005, refresh=0)
