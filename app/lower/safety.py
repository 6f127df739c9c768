"""The safety layer of the loop: the output gate, the servo hold, the back-off, the watchdogs.

- :func:`gate_violation` checks every leg-force command before ``plant.step`` (or, later,
  hardware): all numbers finite; the commanded leg lengths inside the stroke with a margin; the
  commanded leg rates inside ``max_leg_speed``; the forces inside ``max_leg_force``. A
  violation is a named fault; the loop then holds. :func:`state_violation` does the same for
  the measured leg lengths and rates (a leg driven to its end-stop within the force limit);
  :func:`substep_violation` does both (state, reference, optionally forces) in one call. All
  three first try a compiled (numba) all-inside test that can only answer "no fault"; anything
  else goes to the plain numpy definitions, which name the fault.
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
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit, types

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
            lengths [-] (the reference pose gate of app/upper/loop.py uses a wider one, so this gate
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
    """The numbers the output gate compares against, for one geometry (SI).

    ``length_min`` / ``length_max`` are stored as read-only float copies (when they convert),
    so the fast-path bounds derived from them once here can never go stale.
    """

    length_min: np.ndarray  # (6,) [m]
    length_max: np.ndarray  # (6,) [m]
    max_force: float  # [N]
    max_speed: float  # [m/s]

    def __post_init__(self) -> None:
        bounds = None
        try:
            lo = np.array(self.length_min, dtype=float)
            hi = np.array(self.length_max, dtype=float)
        except (TypeError, ValueError, OverflowError):
            pass  # left as given: the general checks handle (or reject) them on every call
        else:
            lo.setflags(write=False)
            hi.setflags(write=False)
            object.__setattr__(self, "length_min", lo)
            object.__setattr__(self, "length_max", hi)
            bounds = _fast_bounds(lo, hi, self.max_speed, self.max_force)
        object.__setattr__(self, "_bounds", bounds)

    @property
    def kernel_bounds(self) -> np.ndarray | None:
        """The limits packed for :func:`all_inside_kernel` ([lo (6), hi (6), v, f],
        read-only), or None when they are not plain numbers (the general checks decide)."""
        return self._bounds

    @classmethod
    def for_geometry(cls, geometry: StewartGeometry, params: SafetyParams) -> GateLimits:
        slack = params.stroke_margin * 0.5 * geometry.stroke
        lo = np.asarray(geometry.leg_length_min, dtype=float) + slack
        hi = np.asarray(geometry.leg_length_max, dtype=float) - slack
        return cls(lo, hi, float(geometry.max_leg_force), float(geometry.max_leg_speed))


# -- fast path ------------------------------------------------------------------------------
# The checks below run three times per 1 ms substep. Each first asks a compiled kernel whether
# every value is provably inside its limit; only when it is not (a fault, or an input that is
# not a 1-D float64 array) does the general numpy definition run and name the fault. The fast
# path therefore can only ever answer None, and only where the general definition does too.

_BIG = 1e300  # fast bounds are clipped into [-_BIG, _BIG]: a value inside is finite, and no
# sum of up to 30 such values overflows (the general checks test finiteness on sums)
_ARRAY = types.Array(types.float64, 1, "A", readonly=True)  # also takes writable / C arrays


def _fast_bounds(lo, hi, max_speed, max_force) -> np.ndarray | None:
    """[lo (6), hi (6), v, f] for :func:`all_inside_kernel`, or None when the limits are not plain
    numbers with v, f >= 0 (then the general checks decide every call)."""
    try:
        v, f = float(max_speed), float(max_force)
        lo6, hi6 = np.broadcast_to(lo, (6,)), np.broadcast_to(hi, (6,))
    except (TypeError, ValueError, OverflowError):
        return None
    if not (v >= 0.0 and f >= 0.0):
        return None
    b = np.empty(14)
    b[:6] = np.maximum(lo6, -_BIG)  # NaN stays NaN: no value is then inside
    b[6:12] = np.minimum(hi6, _BIG)
    b[12], b[13] = min(v, _BIG), min(f, _BIG)
    b.setflags(write=False)
    return b


def _jit(signature):
    """numba njit (eager, one signature) with an on-disk cache, or without one if need be."""

    def wrap(fn):
        try:
            return njit(signature, cache=True, nogil=True)(fn)
        except RuntimeError as exc:  # "cannot cache function ...: no locator available"
            warnings.warn(f"safety kernel not cached ({exc})", stacklevel=2)
            return njit(signature, cache=False, nogil=True)(fn)

    return wrap


@_jit(types.boolean(_ARRAY, _ARRAY, _ARRAY, _ARRAY, _ARRAY, _ARRAY))
def all_inside_kernel(bounds, x, x_dot, l_d, ld_dot, u):
    """True when all five are (6,) and x, l_d in [lo, hi], |x_dot|, |ld_dot| <= v, |u| <= f
    (``bounds`` from :func:`_fast_bounds`); NaN fails every comparison. Inputs that are not
    1-D float64 arrays raise TypeError (no other signature is compiled)."""
    n = 6
    if x.shape[0] != n or x_dot.shape[0] != n or l_d.shape[0] != n:
        return False
    if ld_dot.shape[0] != n or u.shape[0] != n:
        return False
    v, f = bounds[12], bounds[13]
    for i in range(n):
        lo, hi = bounds[i], bounds[n + i]
        if not (lo <= x[i] <= hi and lo <= l_d[i] <= hi):
            return False
        if not (-v <= x_dot[i] <= v and -v <= ld_dot[i] <= v and -f <= u[i] <= f):
            return False
    return True


def _all_inside(limits, x, x_dot, l_d, ld_dot, u) -> bool:
    bounds = getattr(limits, "_bounds", None)
    if bounds is None:
        return False
    try:
        return all_inside_kernel(bounds, x, x_dot, l_d, ld_dot, u)
    except TypeError:  # not 1-D float64 arrays: the general definition decides
        return False


_ZERO6 = np.zeros(6)
_ZERO6.setflags(write=False)


# -- the checks -----------------------------------------------------------------------------
def _vec6(a) -> np.ndarray | None:
    if type(a) is not np.ndarray or a.dtype != np.float64:
        try:
            a = np.asarray(a, dtype=float)
        except (TypeError, ValueError, OverflowError):  # e.g. a string, None, a ragged list
            return None
    return a if a.shape == (6,) else None


def _gate_violation(limits: GateLimits, u, l_d, ld_dot) -> str | None:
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


def _state_violation(limits: GateLimits, x, x_dot) -> str | None:
    x, x_dot = _vec6(x), _vec6(x_dot)
    if x is None or x_dot is None or not math.isfinite(x.sum() + x_dot.sum()):
        return "state_non_finite"
    if (x < limits.length_min).any() or (x > limits.length_max).any():
        return "leg_end_stop"
    if abs(x_dot).max() > limits.max_speed:
        return "leg_overspeed"
    return None


def gate_violation(limits: GateLimits, u, l_d, ld_dot) -> str | None:
    """The fault name for the leg command (forces ``u`` [N], lengths ``l_d`` [m], rates
    ``ld_dot`` [m/s], each (6,)), or None when it may reach the plant.

    First of: "gate_non_finite" (not six numbers each, or a sum of them not finite),
    "gate_stroke" (a length outside [length_min, length_max]), "gate_speed" (a rate above
    max_speed), "gate_force" (a force above max_force)."""
    if _all_inside(limits, l_d, ld_dot, l_d, ld_dot, u):
        return None
    return _gate_violation(limits, u, l_d, ld_dot)


def state_violation(limits: GateLimits, x, x_dot) -> str | None:
    """The fault name for measured leg lengths ``x`` [m] and rates ``x_dot`` [m/s] (6,) past
    the gated stroke or the speed limit (a leg driven to its end-stop), or None.

    First of: "state_non_finite", "leg_end_stop", "leg_overspeed"."""
    if _all_inside(limits, x, x_dot, x, x_dot, _ZERO6):
        return None
    return _state_violation(limits, x, x_dot)


def substep_violation(limits: GateLimits, x, x_dot, u, l_d, ld_dot) -> str | None:
    """Both checks of a substep in one call: the measured legs (``x`` [m], ``x_dot`` [m/s]),
    the leg reference (``l_d`` [m], ``ld_dot`` [m/s]) and, unless ``u`` is None, the leg
    forces ``u`` [N]. Exactly::

        state_violation(limits, x, x_dot)
        or gate_violation(limits, zeros(6), l_d, ld_dot)
        or (None if u is None else gate_violation(limits, u, l_d, ld_dot))
    """
    if _all_inside(limits, x, x_dot, l_d, ld_dot, _ZERO6 if u is None else u):
        return None
    bad = _state_violation(limits, x, x_dot) or _gate_violation(limits, _ZERO6, l_d, ld_dot)
    if bad is None and u is not None:
        bad = _gate_violation(limits, u, l_d, ld_dot)
    return bad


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
