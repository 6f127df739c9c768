"""Step-response metrics of a sampled signal: rise time, overshoot, settling time.

All functions take samples y(t) of a response to a step whose final value `final` is known
(e.g. Q / K_P for the admittance law) and work for either sign of `final`. Crossing times are
interpolated linearly between samples (error O(dt^2) for a smooth response).

- rise time: from the first crossing of `low * final` to the first crossing of
  `high * final` (10-90 % by default) [s]; None if the record never reaches `high * final`.
- overshoot: 100 * max(0, max(y / final) - 1) [%].
- time to peak: the time of the largest y / final, refined by the parabola through the
  largest sample and its two neighbours [s]; for a response without overshoot, the time it
  first comes closest to (or crosses) the final value from below is its largest sample.
- settling time: the time after which y stays within `band * |final|` of `final` for the
  rest of the record (2 % by default) [s]; None if the last sample is outside the band.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from control.errors import ParameterError

__all__ = [
    "StepMetrics",
    "overshoot_pct",
    "peak_time",
    "rise_time",
    "settling_time",
    "step_metrics",
]


class StepMetrics(NamedTuple):
    rise_time_s: float | None
    overshoot_pct: float
    settling_time_s: float | None


def _normalised(t, y, final) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or t.shape != y.shape or t.size < 2:
        raise ParameterError(
            f"t and y must be 1-D of the same length >= 2, got {t.shape}, {y.shape}"
        )
    if not (np.isfinite(t).all() and np.isfinite(y).all()):
        raise ParameterError("t and y must be finite")
    if not np.all(np.diff(t) > 0):
        raise ParameterError("t must be strictly increasing")
    final = float(final)
    if not math.isfinite(final) or final == 0.0:
        raise ParameterError(f"final value must be finite and non-zero, got {final}")
    return t, y / final


def _first_crossing(t: np.ndarray, r: np.ndarray, level: float) -> float | None:
    above = np.flatnonzero(r >= level)
    if above.size == 0:
        return None
    k = int(above[0])
    if k == 0:
        return float(t[0])
    r0, r1 = r[k - 1], r[k]
    return float(t[k - 1] + (level - r0) / (r1 - r0) * (t[k] - t[k - 1]))


def rise_time(t, y, final, low: float = 0.1, high: float = 0.9) -> float | None:
    """Time from the first crossing of low*final to the first of high*final [s], or None."""
    if not 0.0 <= low < high <= 1.0:
        raise ParameterError(f"need 0 <= low < high <= 1, got {low}, {high}")
    t, r = _normalised(t, y, final)
    t_low, t_high = _first_crossing(t, r, low), _first_crossing(t, r, high)
    return None if t_low is None or t_high is None else t_high - t_low


def overshoot_pct(y, final) -> float:
    """Peak overshoot beyond the final value, in % of |final| (0 if never beyond)."""
    y = np.asarray(y, dtype=float)
    _, r = _normalised(np.arange(y.size, dtype=float), y, final)
    return float(max(0.0, r.max() - 1.0) * 100.0)


def peak_time(t, y, final) -> float:
    """Time of the largest y / final [s] (the first one if several samples tie), refined by
    the parabola through it and its neighbours (error O(dt^2) near a smooth peak, against
    dt / 2 for the sample alone); at either end of the record, the sample's own time."""
    t, r = _normalised(t, y, final)
    k = int(np.argmax(r))
    if k == 0 or k == t.size - 1:
        return float(t[k])
    h0, h2 = t[k - 1] - t[k], t[k + 1] - t[k]  # the parabola r[k] + b x + a x^2, x = t - t[k]
    d0, d2 = (r[k - 1] - r[k]) / h0, (r[k + 1] - r[k]) / h2
    a = (d2 - d0) / (h2 - h0)
    if not a < 0.0:
        return float(t[k])
    x = -(d0 - a * h0) / (2.0 * a)
    return float(t[k] + min(max(x, h0), h2))


def settling_time(t, y, final, band: float = 0.02) -> float | None:
    """Entry time into the +-band*|final| tube for good [s]; None if it ends outside."""
    if not 0.0 < band < 1.0:
        raise ParameterError(f"band must lie in (0, 1), got {band}")
    t, r = _normalised(t, y, final)
    err = np.abs(r - 1.0)
    outside = np.flatnonzero(err > band)
    if outside.size == 0:
        return float(t[0])
    k = int(outside[-1])
    if k == t.size - 1:
        return None
    e0, e1 = err[k], err[k + 1]
    return float(t[k] + (e0 - band) / (e0 - e1) * (t[k + 1] - t[k]))


def step_metrics(t, y, final, band: float = 0.02) -> StepMetrics:
    """10-90 % rise time, overshoot and `band` settling time of y(t) towards `final`."""
    return StepMetrics(
        rise_time(t, y, final), overshoot_pct(y, final), settling_time(t, y, final, band)
    )
