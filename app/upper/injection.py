"""Test wrenches injected at the end face: profiles, release ramps and the hand-drag spring.

The injected wrench acts on the plant like a hand on the movable segment (world axes, reduced
at the end-face centre [N, N*m]); the sensor feels it and the admittance law answers it.
All timing is in sim time, so a console run and a headless run agree tick for tick.

Profiles (operator vocabulary of a test bench):
- ``step``: jump to the wrench and stay until released.
- ``pulse``: jump to the wrench for ``duration`` [s], then back to zero.
- ``ramp``: go linearly to the wrench over ``duration`` [s], then stay until released.
- ``hold``: freeze whatever is applied now and keep it until released.
``release`` ramps the applied wrench to zero over ``release_time`` [s] (never a jump).
A drag (virtual spring from a dragged handle) adds on top and ramps out when the drag ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

PROFILES = ("hold", "step", "pulse", "ramp")


class InjectionError(ValueError):
    """A wrench injection request is invalid (profile, non-finite value, bad duration)."""


@dataclass(frozen=True)
class InjectionLimits:
    """Largest injectable wrench per component [N, N*m] and the release ramp [s]."""

    max_force: float = 200.0
    max_torque: float = 20.0
    release_time: float = 0.2


def _validate_wrench(wrench, limits: InjectionLimits) -> np.ndarray:
    try:
        w = np.array(wrench, dtype=float).reshape(-1)  # a copy: the caller keeps theirs
    except (TypeError, ValueError) as exc:
        raise InjectionError(f"wrench must be 6 numbers: {exc}") from None
    if w.shape != (6,):
        raise InjectionError(f"wrench must have 6 components, got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise InjectionError("wrench must be finite")
    if np.any(np.abs(w[:3]) > limits.max_force) or np.any(np.abs(w[3:]) > limits.max_torque):
        raise InjectionError(
            f"wrench beyond +-{limits.max_force} N / +-{limits.max_torque} N*m per component"
        )
    return w


def _read_only(a: np.ndarray) -> np.ndarray:
    """``a`` itself if already read-only, else a read-only copy."""
    if not a.flags.writeable:
        return a
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


class _Ramp:
    """Linear segment from ``start`` to ``end`` over [t0, t0 + duration]."""

    def __init__(self, start: np.ndarray, end: np.ndarray, t0: float, duration: float):
        self.start, self.end = _read_only(start), _read_only(end)  # handed out, never changed
        self.t0, self.duration = t0, duration

    def value(self, t: float) -> np.ndarray:
        if self.duration <= 0.0 or t >= self.t0 + self.duration:
            return self.end
        s = max(0.0, (t - self.t0) / self.duration)
        return self.start + s * (self.end - self.start)


def _same_key(a: tuple, b: tuple) -> bool:
    """The ramps by identity (they are replaced, never changed), the rest by value."""
    return a[0] is b[0] and a[1] is b[1] and a[2:] == b[2:]


class _Steady(NamedTuple):
    """The injected wrench while nothing ramps, keyed by the profiles it was made from."""

    key: tuple  # (test ramp, drag ramp, pulse end, past the pulse)
    wrench: np.ndarray  # (6,), read-only
    rows: dict[int, np.ndarray]  # n -> (n, 6) read-only rows, made on first use


class WrenchInjector:
    """Sum of the operator's test wrench and the hand-drag spring, as a function of sim time."""

    def __init__(self, limits: InjectionLimits | None = None):
        self.limits = limits or InjectionLimits()
        self.reset()

    def reset(self) -> None:
        zero = np.zeros(6)
        self._test = _Ramp(zero, zero, 0.0, 0.0)
        self._pulse_end: float | None = None
        self._drag = _Ramp(zero, zero, 0.0, 0.0)
        self.drag_owner: str | None = None
        self._steady: _Steady | None = None

    def apply(self, profile: str, wrench, t: float, duration: float = 0.0) -> None:
        """Start ``profile`` at sim time ``t`` [s]; raises InjectionError, changing nothing."""
        if profile not in PROFILES:
            raise InjectionError(f"profile must be one of {PROFILES}, got {profile!r}")
        if profile == "hold":
            now = self.test_wrench(t)
            self._test, self._pulse_end = _Ramp(now, now, t, 0.0), None
            return
        w = _validate_wrench(wrench, self.limits)
        if profile in ("pulse", "ramp") and not (
            isinstance(duration, int | float) and math.isfinite(duration) and duration > 0.0
        ):
            raise InjectionError(f"{profile} needs a positive duration [s], got {duration!r}")
        now = self.test_wrench(t)
        if profile == "ramp":
            self._test, self._pulse_end = _Ramp(now, w, t, float(duration)), None
        else:
            self._test = _Ramp(w, w, t, 0.0)
            self._pulse_end = t + float(duration) if profile == "pulse" else None

    def release(self, t: float) -> None:
        """Ramp the test wrench to zero from its present value."""
        now = self.test_wrench(t)
        self._test = _Ramp(now, np.zeros(6), t, self.limits.release_time)
        self._pulse_end = None

    def drag(self, wrench, t: float, owner: str | None = None) -> None:
        """Set the hand-drag spring pull (follows the handle; no ramp while dragging)."""
        w = _validate_wrench(wrench, self.limits)
        self._drag = _Ramp(w, w, t, 0.0)
        self.drag_owner = owner

    def end_drag(self, t: float, owner: str | None = None) -> None:
        """Release the drag pull with a ramp (drag ended, or its client disconnected)."""
        if owner is not None and self.drag_owner not in (None, owner):
            return
        now = self._drag.value(t)
        self._drag = _Ramp(now, np.zeros(6), t, self.limits.release_time)
        self.drag_owner = None

    def test_wrench(self, t: float) -> np.ndarray:
        if self._pulse_end is not None and t >= self._pulse_end:
            return np.zeros(6)
        return self._test.value(t)

    def wrench(self, t: float) -> np.ndarray:
        """Total injected wrench at sim time ``t`` [N, N*m] (6,), read-only (one array, reused
        while nothing ramps; always read-only, so the compiled steps see one array kind)."""
        steady = self._steady_over(t, t)
        if steady is not None:
            return steady.wrench
        w = self.test_wrench(t) + self._drag.value(t)
        w.setflags(write=False)
        return w

    def wrenches(self, times: list[float]) -> np.ndarray:
        """:meth:`wrench` at each of the increasing ``times`` [s], rows (n, 6); when nothing
        ramps or ends among them (the common case) one row repeated, the same numbers
        (read-only; reused while nothing changes)."""
        steady = self._steady_over(times[0], times[-1])
        if steady is None:
            rows = np.array([self.wrench(t) for t in times])
            rows.setflags(write=False)
            return rows
        rows = steady.rows.get(len(times))
        if rows is None:
            rows = np.empty((len(times), 6))
            rows[:] = steady.wrench
            rows.setflags(write=False)
            steady.rows[len(times)] = rows
        return rows

    def _steady_over(self, first: float, last: float) -> _Steady | None:
        """The cached steady state if the wrench is constant over [first, last] [s] (no ramp
        running, no pulse ending inside), else None. The profiles are replaced, never
        changed in place, so their identity keys the cache."""
        test, drag, pulse_end = self._test, self._drag, self._pulse_end
        if not (
            (test.duration <= 0.0 or first >= test.t0 + test.duration)
            and (drag.duration <= 0.0 or first >= drag.t0 + drag.duration)
            and (pulse_end is None or last < pulse_end or first >= pulse_end)
        ):
            return None
        past_pulse = pulse_end is not None and first >= pulse_end
        key, steady = (test, drag, pulse_end, past_pulse), self._steady
        if steady is None or not _same_key(steady.key, key):
            value = (np.zeros(6) if past_pulse else test.end) + drag.end
            value.setflags(write=False)
            steady = self._steady = _Steady(key, value, {})
        return steady
