"""The safety layer of the loop: the output gate, the servo hold, the back-off, the watchdogs.

- :func:`gate_violation` checks every leg-force command before ``plant.step`` (or, later,
  hardware): all numbers finite; the commanded leg lengths inside the stroke with a margin; the
  commanded leg rates inside ``max_leg_speed``; the forces inside ``max_leg_force``. A
  violation is a named fault; the loop then holds. :func:`state_violation` does the same for
  the measured leg lengths and rates (a leg driven to its end-stop within the force limit).
- :func:`hold_forces` is the last-resort servo hold in leg space: gravity feed-forward plus a
  critically damped PD toward leg lengths clipped into the stroke, saturated at the force limit.
  It is finite whenever the measured state is, so a hold never commands zero force (the
  platform would fall) and never passes a bad number on.
- :func:`backoff_offset` is the smooth (quintic, rest-to-rest) retreat along the docking axis
  after a rigid collision.
- :class:`OverrunWatchdog` counts control ticks that started a whole period late (the pacer
  skipped periods); ``limit`` of them in a row trip it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.geometry import StewartGeometry


class SafetyError(ValueError):
    """A safety parameter is invalid."""


def _positive(name: str, value) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not (ok and value > 0.0):
        raise SafetyError(f"{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class SafetyParams:
    """Limits and responses of the safety layer.

    Attributes:
        stroke_margin: fraction of the half stroke kept free at each end for commanded leg
            lengths [-] (the reference pose gate of app/loop.py uses a wider one, so this gate
            is the last line, not the first).
        overrun_limit: control ticks in a row that start a whole period late before the loop
            holds [-].
        backoff_distance: retreat along -Y after a rigid collision [m].
        backoff_time: duration of that retreat (rest to rest) [s].
        hold_bandwidth: natural frequency of the last-resort leg servo hold [rad/s]
            (critically damped; above the 9 1/s open-loop growth rate, DESIGN.md section 6).
    """

    stroke_margin: float = 0.01
    overrun_limit: int = 10
    backoff_distance: float = 0.005
    backoff_time: float = 0.5
    hold_bandwidth: float = 30.0

    def __post_init__(self) -> None:
        m = self.stroke_margin
        if not (isinstance(m, int | float) and not isinstance(m, bool) and 0.0 <= m < 0.5):
            raise SafetyError(f"stroke_margin must be in [0, 0.5), got {m!r}")
        n = self.overrun_limit
        if not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
            raise SafetyError(f"overrun_limit must be an integer >= 1, got {n!r}")
        for name in ("backoff_distance", "backoff_time", "hold_bandwidth"):
            _positive(name, getattr(self, name))


@dataclass(frozen=True, eq=False)
class GateLimits:
    """The numbers the output gate compares against, for one geometry (SI)."""

    length_min: np.ndarray  # (6,) [m]
    length_max: np.ndarray  # (6,) [m]
    max_force: float  # [N]
    max_speed: float  # [m/s]

    @classmethod
    def for_geometry(cls, geometry: StewartGeometry, params: SafetyParams) -> GateLimits:
        slack = params.stroke_margin * 0.5 * geometry.stroke
        lo = np.asarray(geometry.leg_length_min, dtype=float) + slack
        hi = np.asarray(geometry.leg_length_max, dtype=float) - slack
        lo.setflags(write=False)
        hi.setflags(write=False)
        return cls(lo, hi, float(geometry.max_leg_force), float(geometry.max_leg_speed))


def _vec6(a) -> np.ndarray | None:
    if type(a) is not np.ndarray or a.dtype != np.float64:
        a = np.asarray(a, dtype=float)
    return a if a.shape == (6,) else None


def gate_violation(limits: GateLimits, u, l_d, ld_dot) -> str | None:
    """The fault name for the leg command (forces ``u`` [N], lengths ``l_d`` [m], rates
    ``ld_dot`` [m/s], each (6,)), or None when it may reach the plant.

    Runs twice per 1 ms substep: ndarray methods, no numpy dispatch wrappers."""
    u, l_d, ld_dot = _vec6(u), _vec6(l_d), _vec6(ld_dot)
    if u is None or l_d is None or ld_dot is None:
        return "gate_non_finite"
    if not math.isfinite(u.sum() + l_d.sum() + ld_dot.sum()):
        return "gate_non_finite"
    if (l_d < limits.length_min).any() or (l_d > limits.length_max).any():
        return "gate_stroke"
    if abs(ld_dot).max() > limits.max_speed:
        return "gate_speed"
    if abs(u).max() > limits.max_force:
        return "gate_force"
    return None


def state_violation(limits: GateLimits, x, x_dot) -> str | None:
    """The fault name for measured leg lengths ``x`` [m] and rates ``x_dot`` [m/s] (6,) past
    the gated stroke or the speed limit (a leg driven to its end-stop), or None."""
    x, x_dot = _vec6(x), _vec6(x_dot)
    if x is None or x_dot is None or not math.isfinite(x.sum() + x_dot.sum()):
        return "state_non_finite"
    if (x < limits.length_min).any() or (x > limits.length_max).any():
        return "leg_end_stop"
    if abs(x_dot).max() > limits.max_speed:
        return "leg_overspeed"
    return None


def hold_lengths(limits: GateLimits, lengths) -> np.ndarray:
    """Leg lengths to hold [m]: the measured ones clipped into the gated stroke."""
    return np.clip(np.asarray(lengths, dtype=float), limits.length_min, limits.length_max)


def hold_forces(
    limits: GateLimits,
    params: SafetyParams,
    x,
    x_dot,
    l_hold,
    inertia,
    gravity,
) -> np.ndarray:
    """Leg forces [N] of the last-resort servo hold: ``G + M (wn^2 (l_hold - x) - 2 wn x')``,
    saturated at the force limit. ``inertia`` (6, 6) [kg] and ``gravity`` (6,) [N] are the
    nominal leg-space model; a non-finite model falls back to the PD alone."""
    x, x_dot = np.asarray(x, dtype=float), np.asarray(x_dot, dtype=float)
    wn = params.hold_bandwidth
    acc = wn * wn * (np.asarray(l_hold, dtype=float) - x) - 2.0 * wn * x_dot
    M = np.asarray(inertia, dtype=float)
    G = np.asarray(gravity, dtype=float)
    if M.shape == (6, 6) and G.shape == (6,) and math.isfinite(float(M.sum() + G.sum())):
        u = G + M @ acc
    else:
        u = 60.0 * acc  # ~ the moving mass per leg [kg]
    u = np.nan_to_num(u, nan=0.0, posinf=limits.max_force, neginf=-limits.max_force)
    return np.clip(u, -limits.max_force, limits.max_force)


def backoff_offset(t: float, distance: float, duration: float) -> tuple[float, float, float]:
    """Retreat (d [m], d' [m/s], d'' [m/s^2]) at ``t`` [s] after its start: the quintic
    rest-to-rest profile d = D (10 s^3 - 15 s^4 + 6 s^5), s = t / T, peak speed 1.875 D / T."""
    s = min(max(t / duration, 0.0), 1.0)
    d = distance * s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    v = distance / duration * 30.0 * s * s * (1.0 - s) ** 2
    a = distance / duration**2 * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
    return d, v, a


class OverrunWatchdog:
    """Trips after ``limit`` control ticks in a row that started a whole period late."""

    def __init__(self, limit: int) -> None:
        if not (isinstance(limit, int) and not isinstance(limit, bool) and limit >= 1):
            raise SafetyError(f"limit must be an integer >= 1, got {limit!r}")
        self.limit = limit
        self.in_a_row = 0
        self.total = 0

    def observe(self, missed_periods: int) -> bool:
        """Record one tick that skipped ``missed_periods`` (>= 0); True when tripped."""
        if missed_periods > 0:
            self.in_a_row += 1
            self.total += missed_periods
        else:
            self.in_a_row = 0
        return self.in_a_row >= self.limit

    def reset(self) -> None:
        self.in_a_row = 0
