"""Streaming six-axis sensing pipeline: tare -> gravity compensation -> low-pass -> end face.

One sample per control tick (5 ms). Stages (paper Eqs. 1-7 and "Experimental settings"):

1. Zero-drift removal: ``tared = wrench_in_sensor - bias``. The bias is constant in sensor
   axes; it is measured on command from ``tare_samples`` samples taken at rest without
   contact, in any orientation: ``bias = mean_k(reading_k - gravity_wrench(R_k))``.
2. Gravity compensation of the nominal load beyond the sensor (mass ``m``, centre of mass
   ``c`` in sensor axes): ``compensated = tared - (m g_s, c x m g_s)``, ``g_s = R^T g_world``.
   What remains is the wrench the environment exerts on the segment, reduced at the sensor
   origin (statics of the load: sensor reading = gravity wrench + contact wrench).
3. Butterworth low-pass (:mod:`control.butterworth`), state initialised from the first
   sample (no start-up transient). Retuning the filter re-initialises it at rest at the last
   filtered output (bumpless).
4. Transfer to the end face and to world axes: ``F_face = F``,
   ``T_face = T + (p_sensor - p_face) x F = T - r x F`` with ``r = r_sensor_to_face``. The
   paper's Eqs. 5-7 put + on every term, which does not hold statics (see the tests). Then
   ``Q_i = (R F_face, R T_face)``: the wrench the environment exerts on the movable segment,
   at the end-face centre, in WORLD axes.

Bad samples are never read as zero force: :func:`sensing_step` raises
:class:`~control.errors.SensorDataError` with ``.reason`` in ``{'non_finite', 'stale',
'frozen', 'saturated'}`` and the state is left unchanged (the caller keeps the old state).

Completing a tare changes the bias by ``delta``; the filter state is shifted by
``-zi_unit * delta`` so the filter behaves as if the new bias had always been in place
(linear filter with unit DC gain): the filtered output carries no decaying remnant of the
old offset. The tick that completes the tare reports with the new bias, all its outputs.

Limitations: statics only (the load's inertial wrench under acceleration is not removed);
``R_world_sensor`` must be a rotation matrix (finite is checked, orthonormality is not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from control import butterworth
from control.errors import ControlError, ParameterError, SensorDataError
from control.rotations import skew


def _vector(name: str, value, size: int, *, allow_inf: bool = False) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise ParameterError(f"{name} must have shape ({size},), got {arr.shape}")
    ok = ~np.isnan(arr) if allow_inf else np.isfinite(arr)
    if not ok.all():
        raise ParameterError(f"{name} must be {'not NaN' if allow_inf else 'finite'}: {value!r}")
    return tuple(float(v) for v in arr)


def _bad_sample(reason: str, message: str) -> SensorDataError:
    return SensorDataError(f"{message} [{reason}]", reason=reason)


def _is_int(value) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


@dataclass(frozen=True)
class SensingParams:
    """Parameters of the sensing pipeline (SI units).

    Attributes:
        load_mass: Nominal mass of the load beyond the sensor [kg] (tool + sensor top +
            movable segment), >= 0.
        load_com: Its centre of mass in sensor axes, from the sensor origin [m].
        r_sensor_to_face: Position of the end-face centre in sensor axes, from the sensor
            origin [m].
        gravity_world: Gravity acceleration in world axes [m/s^2].
        gravity_compensation: Subtract the nominal load's gravity wrench (switch off to see
            the tared raw reading downstream).
        filter_order: Butterworth order (1..8).
        cutoff_hz: Butterworth -3.01 dB frequency [Hz].
        fs_hz: Sample rate [Hz] (one sample per control tick).
        tare_samples: Number of samples averaged by a tare (>= 1).
        frozen_ticks: A sample that is the K-th bit-identical one in a row is rejected as
            'frozen' (K >= 2; 0 disables the check, e.g. for a noise-free simulated sensor).
        max_age_s: A sample older than this relative to ``now`` is 'stale' [s] (only checked
            when ``now`` is passed to the step; inf disables).
        saturation: Per-channel limits [N, N, N, N*m, N*m, N*m]; ``|reading| >= limit`` is
            'saturated' (inf disables a channel).
    """

    load_mass: float = 0.0
    load_com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    r_sensor_to_face: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity_world: tuple[float, float, float] = (0.0, 0.0, -9.81)
    gravity_compensation: bool = True
    filter_order: int = 2
    cutoff_hz: float = 10.0
    fs_hz: float = 200.0
    tare_samples: int = 40
    frozen_ticks: int = 5
    max_age_s: float = math.inf
    saturation: tuple[float, ...] = (math.inf,) * 6

    def __post_init__(self) -> None:
        if not isinstance(self.load_mass, int | float | np.number) or not np.isfinite(
            self.load_mass
        ):
            raise ParameterError(f"load_mass must be a finite number, got {self.load_mass!r}")
        if self.load_mass < 0.0:
            raise ParameterError(f"load_mass must be >= 0 [kg], got {self.load_mass}")
        for name in ("load_com", "r_sensor_to_face", "gravity_world"):
            object.__setattr__(self, name, _vector(name, getattr(self, name), 3))
        sat = _vector("saturation", self.saturation, 6, allow_inf=True)
        if min(sat) <= 0.0:
            raise ParameterError(f"saturation limits must be > 0, got {sat}")
        object.__setattr__(self, "saturation", sat)
        if not isinstance(self.gravity_compensation, bool | np.bool_):
            raise ParameterError("gravity_compensation must be a bool")
        if not _is_int(self.tare_samples) or self.tare_samples < 1:
            raise ParameterError(f"tare_samples must be an integer >= 1, got {self.tare_samples!r}")
        if not _is_int(self.frozen_ticks) or self.frozen_ticks < 0 or self.frozen_ticks == 1:
            raise ParameterError(f"frozen_ticks must be 0 (off) or >= 2, got {self.frozen_ticks!r}")
        if not isinstance(self.max_age_s, int | float | np.number) or not self.max_age_s > 0.0:
            raise ParameterError(f"max_age_s must be > 0 [s] (inf allowed), got {self.max_age_s!r}")
        _ = self.butterworth  # validates order, cutoff and rate

    @property
    def butterworth(self) -> butterworth.ButterworthParams:
        return butterworth.ButterworthParams(self.filter_order, self.cutoff_hz, self.fs_hz)

    def gravity_wrench(self, r_world_sensor: np.ndarray) -> np.ndarray:
        """Expected reading (6,) of the nominal load at rest in orientation ``R_world_sensor``."""
        g_s = np.asarray(r_world_sensor, dtype=float).T @ np.asarray(self.gravity_world)
        f = self.load_mass * g_s
        return np.concatenate([f, np.cross(self.load_com, f)])


class SensingModel(NamedTuple):
    """Constants precomputed from :class:`SensingParams` for the per-tick path."""

    params: SensingParams
    ss: butterworth.SosStateSpace
    gravity_map: np.ndarray  # (6, 3): gravity wrench = gravity_map @ g_s
    g_world: np.ndarray  # (3,)
    face_map: np.ndarray  # (6, 6): wrench at face = face_map @ wrench at sensor origin
    saturation: np.ndarray | None  # (6,) or None when all limits are inf
    saturation_limits: np.ndarray  # (6,) the limits, inf where none (for the kernel)


def sensing_model(params: SensingParams) -> SensingModel:
    """Design the filter and fold the rigid-body maps once."""
    m = params.load_mass
    gravity_map = np.vstack([m * np.eye(3), m * skew(params.load_com)])
    face_map = np.eye(6)
    face_map[3:, :3] = -skew(params.r_sensor_to_face)  # T_face = T - r x F
    sat = np.array(params.saturation)
    return SensingModel(
        params=params,
        ss=butterworth.state_space(butterworth.design_sos(params.butterworth)),
        gravity_map=gravity_map,
        g_world=np.array(params.gravity_world),
        face_map=face_map,
        saturation=None if np.isinf(sat).all() else sat,
        saturation_limits=sat,
    )


class SensingState(NamedTuple):
    """Explicit pipeline state (never mutated; each step returns a new one)."""

    bias: np.ndarray  # (6,) zero drift in sensor axes [N, N*m]
    z: np.ndarray | None  # (2 n_sections, 6) filter state, sosfilt zi layout; None before 1st
    y: np.ndarray | None  # (6,) last filtered output (for bumpless retune)
    last_stamp: float  # stamp of the last accepted sample
    last_bytes: bytes  # raw bytes of the last accepted sample (frozen check)
    repeats: int  # bit-identical accepted samples in a row, ending with the last one
    tare_left: int  # samples still to collect; 0 = not taring
    tare_n: int  # samples the running tare averages
    tare_sum: np.ndarray  # (6,) sum of (reading - gravity wrench) so far


class SensingOutput(NamedTuple):
    """One tick's wrenches [N, N*m]."""

    tared: np.ndarray  # reading minus bias, sensor origin, sensor axes
    compensated: np.ndarray  # tared minus nominal load gravity (if enabled)
    filtered: np.ndarray  # low-passed compensated, sensor origin, sensor axes
    q_i: np.ndarray  # environment on segment at the end-face centre, WORLD axes


def initial_state(bias: np.ndarray | None = None) -> SensingState:
    """Fresh state: given bias (default zero), filter uninitialised, no tare running."""
    b = np.zeros(6) if bias is None else np.array(bias, dtype=float)
    if b.shape != (6,) or not np.isfinite(b).all():
        raise ParameterError(f"bias must be a finite (6,) vector, got {bias!r}")
    return SensingState(b, None, None, -math.inf, b"", 0, 0, 0, np.zeros(6))


def start_tare(model: SensingModel, state: SensingState) -> SensingState:
    """Begin collecting ``tare_samples`` samples (at rest, no contact); restarts a running tare."""
    n = model.params.tare_samples
    return state._replace(tare_left=n, tare_n=n, tare_sum=np.zeros(6))


def retune(model: SensingModel, state: SensingState, params: SensingParams):
    """New parameters at a tick boundary -> ``(model, state)``.

    A changed filter design restarts the filter at rest at the last filtered output, so the
    next output is ``y_last + D (x - y_last)``: no step. Bias and tare progress are kept.
    """
    new = sensing_model(params)
    if params.butterworth != model.params.butterworth and state.y is not None:
        state = state._replace(z=butterworth.steady_state(new.ss, state.y))
    return new, state


def checked_sample(
    model: SensingModel,
    state: SensingState,
    wrench_in_sensor,
    stamp,
    r_world_sensor,
    now: float | None = None,
) -> tuple[np.ndarray, np.ndarray, float, bytes, int]:
    """The checks :func:`sensing_step` makes on a sample before its stages: (x (6,), R (3, 3)
    float arrays, stamp [s], the sample's bytes, bit-identical samples in a row), or
    SensorDataError (non-finite, stale, frozen) / ControlError (shapes)."""
    x = np.asarray(wrench_in_sensor, dtype=float)
    r = np.asarray(r_world_sensor, dtype=float)
    if x.shape != (6,) or r.shape != (3, 3):
        raise ControlError(f"expected wrench (6,) and R (3, 3), got {x.shape} and {r.shape}")
    # x . x is non-finite iff some entry is (or |x| > 1e154, far beyond any saturation).
    if not math.isfinite(x.dot(x)):
        raise _bad_sample("non_finite", "non-finite sensor sample")
    stamp = float(stamp)
    if not math.isfinite(stamp):
        raise _bad_sample("non_finite", "non-finite sample stamp")
    if stamp <= state.last_stamp:
        raise _bad_sample("stale", f"stamp {stamp} does not advance on {state.last_stamp}")
    p = model.params
    if now is not None and now - stamp > p.max_age_s:
        raise _bad_sample("stale", f"sample is {now - stamp} s old (> {p.max_age_s} s)")
    raw_bytes = x.tobytes()
    repeats = state.repeats + 1 if raw_bytes == state.last_bytes else 1
    if p.frozen_ticks and repeats >= p.frozen_ticks:
        raise _bad_sample("frozen", f"{repeats} bit-identical samples in a row")
    return x, r, stamp, raw_bytes, repeats


def sensing_step(
    model: SensingModel,
    state: SensingState,
    wrench_in_sensor: np.ndarray,
    stamp: float,
    r_world_sensor: np.ndarray,
    now: float | None = None,
) -> tuple[SensingOutput, SensingState]:
    """Process one sample.

    Args:
        model: From :func:`sensing_model`.
        state: Current state.
        wrench_in_sensor: Raw reading (6,) [N, N*m]: the wrench the load exerts on the
            sensor, at the sensor origin, in sensor axes.
        stamp: Acquisition time [s] or sequence number; must strictly increase.
        r_world_sensor: Orientation (3, 3) of the sensor frame in world at acquisition.
        now: Current time [s]; if given, ``now - stamp > max_age_s`` is stale.

    Returns:
        ``(output, new_state)``.

    Raises:
        SensorDataError: non-finite, stale, frozen or saturated sample (state unchanged).
        ControlError: wrong shapes.
    """
    x, r, stamp, raw_bytes, repeats = checked_sample(
        model, state, wrench_in_sensor, stamp, r_world_sensor, now
    )
    p = model.params
    ss = model.ss
    tared, gravity, comp, y, q_i = np.empty((5, 6))  # views of one buffer
    z = np.empty((ss.a.shape[0], 6))  # the filter state after this sample
    status = _pipeline(
        x, state.bias, model.saturation_limits, model.gravity_map, model.g_world, r,
        bool(p.gravity_compensation), ss.zi_unit if state.z is None else state.z,
        state.z is None, ss.c, ss.d, ss.a, ss.b, model.face_map, tared, gravity, comp, y, z,
        q_i,
    )  # fmt: skip
    if status == _SATURATED:
        raise _bad_sample("saturated", "sensor channel at its saturation limit")
    if status == _NON_FINITE:
        raise _bad_sample("non_finite", "non-finite orientation")
    if not p.gravity_compensation:
        comp = tared

    bias, y_kept, tare_left, tare_sum = state.bias, y, state.tare_left, state.tare_sum
    if tare_left:
        tare_sum = tare_sum + (x - gravity)
        tare_left -= 1
        if not tare_left:
            bias = tare_sum / state.tare_n
            delta = bias - state.bias
            z = z - ss.zi_unit * delta
            # this sample is reported with the new bias too: a caller that starts its
            # admittance on the tick the tare completes must not see the old offset (the
            # payload error, 130 N at -25 %) as a force step
            y_kept = y = y - delta
            tared, comp = tared - delta, comp - delta
            face = model.face_map @ y
            q_i = np.concatenate((r @ face[:3], r @ face[3:]))
    new_state = SensingState(
        bias, z, y_kept, stamp, raw_bytes, repeats, tare_left, state.tare_n, tare_sum
    )
    return SensingOutput(tared, comp, y, q_i), new_state


_OK, _SATURATED, _NON_FINITE = 0, 1, 2  # what _pipeline returns


@njit(cache=True, nogil=True)
def _pipeline(x, bias, saturation, gravity_map, g_world, r, compensate, z_in, start, c, d, a, b,
              face_map, tared, gravity, comp, y, z_out, q_i):  # fmt: skip
    """Stages 1-4 of one sample, channel by channel, into tared ... q_i (6,) and the filter
    state z_out (2n, 6): tared = x - bias; gravity = gravity_map (R^T g_world); comp =
    tared - gravity (if ``compensate``); the filter from z_in (or, when ``start``, from the
    steady state of comp: z_in is then zi_unit (2n, 1)): y = c z + d comp, z' = a z + b comp;
    q_i = [R (face_map y)[:3], R (face_map y)[3:]]. Returns _SATURATED if some |x| reaches
    its ``saturation`` limit (inf: none), then the outputs are not written; _NON_FINITE if
    q_i is not finite; else _OK."""
    for j in range(6):
        if abs(x[j]) >= saturation[j]:
            return _SATURATED
    dim = a.shape[0]
    g0 = g_world[0] * r[0, 0] + g_world[1] * r[1, 0] + g_world[2] * r[2, 0]  # g_s = R^T g
    g1 = g_world[0] * r[0, 1] + g_world[1] * r[1, 1] + g_world[2] * r[2, 1]
    g2 = g_world[0] * r[0, 2] + g_world[1] * r[1, 2] + g_world[2] * r[2, 2]
    z = np.empty((dim, 6))
    for j in range(6):
        tared[j] = x[j] - bias[j]
        gravity[j] = gravity_map[j, 0] * g0 + gravity_map[j, 1] * g1 + gravity_map[j, 2] * g2
        comp[j] = tared[j] - gravity[j] if compensate else tared[j]
        for i in range(dim):
            z[i, j] = z_in[i, 0] * comp[j] if start else z_in[i, j]
    for j in range(6):
        acc = 0.0
        for i in range(dim):
            acc += c[i] * z[i, j]
        y[j] = acc + d * comp[j]
        for i in range(dim):
            acc = 0.0
            for m in range(dim):
                acc += a[i, m] * z[m, j]
            z_out[i, j] = acc + b[i, 0] * comp[j]
    face = np.empty(6)
    for j in range(6):
        acc = 0.0
        for m in range(6):
            acc += face_map[j, m] * y[m]
        face[j] = acc
    total = 0.0
    for half in range(2):
        o = 3 * half
        for i in range(3):
            value = r[i, 0] * face[o] + r[i, 1] * face[o + 1] + r[i, 2] * face[o + 2]
            q_i[o + i] = value
            total += value * value
    return _OK if math.isfinite(total) else _NON_FINITE


class SensingPipeline:
    """Thin stateful wrapper: ``step(...) -> SensingOutput``; commands apply between ticks."""

    def __init__(self, params: SensingParams, bias: np.ndarray | None = None) -> None:
        self.model = sensing_model(params)
        self.state = initial_state(bias)

    @property
    def params(self) -> SensingParams:
        return self.model.params

    @property
    def taring(self) -> bool:
        return self.state.tare_left > 0

    def step(self, wrench_in_sensor, stamp, r_world_sensor, now=None) -> SensingOutput:
        out, self.state = sensing_step(
            self.model, self.state, wrench_in_sensor, stamp, r_world_sensor, now
        )
        return out

    def tare(self) -> None:
        self.state = start_tare(self.model, self.state)

    def retune(self, params: SensingParams) -> None:
        self.model, self.state = retune(self.model, self.state, params)

    def reset(self, bias: np.ndarray | None = None) -> None:
        """Forget filter, stamps and tare; keep the current bias unless one is given."""
        self.state = initial_state(self.state.bias if bias is None else bias)
