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
    """

    def __init__(
        self,
        period: float,
        speed: float = 1.0,
        window: int = 2000,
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
        self._lateness.append(late)
        if late >= step:
            missed = int(late // step)
            if count:
                self.overruns += missed
            self._next += missed * step
        self._next += step

    @property
    def last_lateness_ms(self) -> float:
        """How late the last tick started [ms] (0 when free-running)."""
        return self._lateness[-1] * 1e3 if self._lateness and self.speed else 0.0

    def stats(self) -> PacingStats:
        lat = np.asarray(self._lateness) * 1e3 if self._lateness else np.zeros(1)
        rtf = 0.0
        if len(self._rtf_window) >= 2:
            span = self._rtf_window[-1] - self._rtf_window[0]
            if span > 0.0:
                rtf = (len(self._rtf_window) - 1) * self.period / span
        return PacingStats(
            lateness_p50_ms=float(np.percentile(lat, 50)),
            lateness_p99_ms=float(np.percentile(lat, 99)),
            overruns=self.overruns,
            real_time_factor=rtf,
        )
