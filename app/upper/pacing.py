"""Pacing a fixed-step loop against the wall clock, and measuring how late it runs.

Sim time is exact and independent of the wall clock: each tick advances the same dt. The pacer
only decides *when* a tick may start. When a tick starts so late that one or more whole periods
were missed, those periods are skipped and counted as overruns: the loop never bursts to catch
up (DESIGN.md section 3), so the real-time factor drops instead of the loop jolting.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PacingStats:
    """Lateness of tick starts [ms] (p50, p99), skipped periods, real-time factor [-]."""

    lateness_p50_ms: float
    lateness_p99_ms: float
    overruns: int
    real_time_factor: float


class Pacer:
    """Release ticks of ``period`` [s] at wall-clock deadlines; ``speed`` > 1 runs faster.

    ``speed = 0`` means "as fast as possible" (no sleeping, lateness not measured).
    :meth:`stats` takes the lateness percentiles over the last ``window`` ticks, recomputed
    once every ``refresh`` ticks (0.1 s at 5 ms): two percentiles over 2000 samples cost
    ~0.14 ms, a sixth of a tick's own work, and every tick's snapshot asks for them.
    """

    def __init__(
        self,
        period: float,
        speed: float = 1.0,
        window: int = 2000,
        refresh: int = 20,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ):
        if not period > 0.0:
            raise ValueError(f"period must be positive, got {period}")
        if not speed >= 0.0:
            raise ValueError(f"speed must be >= 0, got {speed}")
        self.period = period
        self.speed = speed
        self._clock = clock
        self._sleep = sleep
        self._lateness = deque(maxlen=window)
        self._rtf_window = deque(maxlen=200)
        if not (isinstance(refresh, int) and refresh >= 1):
            raise ValueError(f"refresh must be an integer >= 1, got {refresh!r}")
        self._refresh = refresh
        self._since_percentiles = refresh  # ticks since the percentiles were taken
        self._percentiles = (0.0, 0.0)  # lateness p50, p99 [ms]
        self.overruns = 0
        self.restart()

    def restart(self) -> None:
        """Forget the schedule (after a pause): the next tick is due now."""
        self._next = self._clock()
        self._rtf_window.clear()

    def wait(self, count: bool = True) -> None:
        """Block until the next tick is due; skip periods already missed, and count them as
        overruns when ``count`` (the loop's owner counts only while the loop runs: a paused
        loop loses no sim time, so a late idle period is no overrun)."""
        now = self._clock()
        if self.speed == 0.0:
            self._rtf_window.append(now)
            self._next = now
            return
        step = self.period / self.speed
        if now < self._next:
            self._sleep(self._next - now)
            now = self._clock()
        self._rtf_window.append(now)
        late = now - self._next
        self.note_lateness(late)
        if late >= step:
            missed = int(late // step)
            if count:
                self.overruns += missed
            self._next += missed * step
        self._next += step

    def note_lateness(self, late: float) -> None:
        """Count one tick's lateness [s] into the window the percentiles are taken over."""
        self._lateness.append(late)
        self._since_percentiles += 1

    @property
    def last_lateness_ms(self) -> float:
        """How late the last tick started [ms] (0 when free-running)."""
        return self._lateness[-1] * 1e3 if self._lateness and self.speed else 0.0

    def stats(self) -> PacingStats:
        """Lateness percentiles as of at most ``refresh`` ticks ago; overruns and the
        real-time factor as of now."""
        if self._since_percentiles >= self._refresh:
            lat = np.asarray(self._lateness) * 1e3 if self._lateness else np.zeros(1)
            p50, p99 = np.percentile(lat, (50, 99))
            self._percentiles = (float(p50), float(p99))
            self._since_percentiles = 0
        rtf = 0.0
        if len(self._rtf_window) >= 2:
            span = self._rtf_window[-1] - self._rtf_window[0]
            if span > 0.0:
                rtf = (len(self._rtf_window) - 1) * self.period / span
        return PacingStats(
            lateness_p50_ms=self._percentiles[0],
            lateness_p99_ms=self._percentiles[1],
            overruns=self.overruns,
            real_time_factor=rtf,
        )
