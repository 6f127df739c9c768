"""Planned assembly trajectory: minimum-jerk (quintic) segments through way poses.

Between way poses p_i and p_{i+1} (Cartesian 6-vectors [X, Y, Z, RX, RY, RZ], [m] and [rad])
over duration T_i, with tau = (t - t_i) / T_i::

    x(t) = p_i + (p_{i+1} - p_i) (10 tau^3 - 15 tau^4 + 6 tau^5)

so velocity and acceleration are zero at every way pose (the robot stops there) and the
trajectory is C2 across joins. Before t = 0 the first pose is held, after the end the last.
Rotation components are interpolated independently, like translations: adequate for the
small attitude corrections of docking, not a geodesic on SO(3) for large rotations.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from numba import njit

from control.errors import ControlError, ParameterError


@njit(cache=True, nogil=True)
def _segment_rows(waypoints, deltas, i, h, h1, h2, out):
    """out (3, 6) = waypoints[i] + h deltas[i], h1 deltas[i], h2 deltas[i]: numpy's
    elementwise operations on segment i (the same numbers)."""
    for j in range(waypoints.shape[1]):
        dp = deltas[i, j]
        out[0, j] = waypoints[i, j] + h * dp
        out[1, j] = h1 * dp
        out[2, j] = h2 * dp


class QuinticTrajectory:
    """Way poses ``(K + 1, 6)`` and segment durations ``(K,)`` [s], K >= 1."""

    def __init__(self, waypoints: np.ndarray, durations: np.ndarray) -> None:
        p = np.array(waypoints, dtype=float)
        d = np.array(durations, dtype=float).reshape(-1)
        if p.ndim != 2 or p.shape[1] != 6 or p.shape[0] < 2:
            raise ParameterError(f"waypoints must be (K + 1, 6) with K >= 1, got {p.shape}")
        if d.shape != (p.shape[0] - 1,):
            raise ParameterError(f"need {p.shape[0] - 1} durations, got {d.shape[0]}")
        if not np.isfinite(p).all():
            raise ParameterError("waypoints must be finite")
        if not np.isfinite(d).all() or (d <= 0.0).any():
            raise ParameterError(f"durations must be finite and > 0 [s], got {d}")
        p.setflags(write=False)
        d.setflags(write=False)
        self.waypoints = p
        self.durations = d
        self._starts = [0.0, *np.cumsum(d)[:-1].tolist()]
        self._deltas = np.diff(p, axis=0)
        self.duration = float(d.sum())
        self._zero = np.zeros(6)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_d, x_d_dot, x_d_ddot)`` (6,) each at time ``t`` [s]."""
        t = float(t)
        if not math.isfinite(t):
            raise ControlError(f"t must be finite, got {t}")
        if t <= 0.0:
            return self.waypoints[0].copy(), self._zero.copy(), self._zero.copy()
        if t >= self.duration:
            return self.waypoints[-1].copy(), self._zero.copy(), self._zero.copy()
        i = bisect.bisect_right(self._starts, t) - 1
        big_t = float(self.durations[i])
        tau = (t - self._starts[i]) / big_t
        t2 = tau * tau
        t3 = t2 * tau
        h = t3 * (10.0 - 15.0 * tau + 6.0 * t2)
        h1 = 30.0 * t2 * (1.0 - 2.0 * tau + t2) / big_t
        h2 = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2) / (big_t * big_t)
        out = np.empty((3, 6))  # rows: p_i + h dp, h' dp, h'' dp (one compiled call)
        _segment_rows(self.waypoints, self._deltas, i, h, h1, h2, out)
        return out[0], out[1], out[2]
