"""The six-axis force/torque sensor at the tool flange (the ``sensor`` frame).

The sensor measures the wrench transmitted through the flange. Newton-Euler on the load beyond
it (true payload: mass m, centre of mass c, inertia I about c; sensor origin o; contact wrench
(F_c, T_c) that the environment exerts on the segment at the end-face centre f, world axes):

    F = m g + F_c - m a_c
    T = (c - o) x (m g - m a_c) + T_c + (f - o) x F_c - (I w' + w x I w)

is the wrench the load exerts ON the sensor, reduced at o; ``wrench_in_sensor`` is it in sensor
axes (docs: notes/conventions.md). At rest without contact it reads (m g_s, r_c x m g_s).

The reading adds a constant zero drift (bias), seeded white noise, then saturates per channel.
Defaults are typical of a 6-axis F/T sensor of this class (e.g. a 1500 N / 150 N*m strain-gauge
sensor): noise 0.3 N and 0.02 N*m (1 sigma), bias (2, -1.5, 3) N and (0.1, -0.08, 0.05) N*m.
A new sample is taken only when :meth:`SixAxisSensor.read` is called at a multiple of the
sample period (5 ms) of the plant's time; between boundaries the last sample is returned again
(same sequence number). The plant's accelerations are those of its last 1 ms step, so a sample
at time t describes the load at t - 1 ms (pose, rates, accelerations and contact wrench of the
same instant; see :class:`robot.plant.LoadMotion`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from robot.errors import GeometryError, RobotError

_TIME_TOL = 1e-9  # [s]


def _vec6(name: str, value, *, positive: bool = False, nonneg: bool = False) -> tuple:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (6,) or not np.all(np.isfinite(arr)):
        raise GeometryError(f"{name} must be 6 finite numbers, got {value!r}")
    if positive and np.any(arr <= 0.0):
        raise GeometryError(f"{name} must be positive, got {value!r}")
    if nonneg and np.any(arr < 0.0):
        raise GeometryError(f"{name} must be >= 0, got {value!r}")
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class SensorParams:
    """Six-axis sensor model, channels [FX, FY, FZ, TX, TY, TZ] in sensor axes.

    Attributes:
        bias: constant zero drift added to every reading [N, N*m].
        noise_std: white-noise standard deviation per channel [N, N*m].
        measuring_range: symmetric saturation per channel [N, N*m].
        period: sample period [s].
    """

    bias: tuple = (2.0, -1.5, 3.0, 0.10, -0.08, 0.05)
    noise_std: tuple = (0.3, 0.3, 0.3, 0.02, 0.02, 0.02)
    measuring_range: tuple = (1500.0, 1500.0, 1500.0, 150.0, 150.0, 150.0)
    period: float = 5e-3

    def __post_init__(self) -> None:
        object.__setattr__(self, "bias", _vec6("bias", self.bias))
        object.__setattr__(self, "noise_std", _vec6("noise_std", self.noise_std, nonneg=True))
        object.__setattr__(
            self, "measuring_range", _vec6("measuring_range", self.measuring_range, positive=True)
        )
        if not (isinstance(self.period, int | float) and math.isfinite(self.period)):
            raise GeometryError(f"period must be a finite number, got {self.period!r}")
        if self.period <= 0.0:
            raise GeometryError(f"period must be positive, got {self.period}")

    @classmethod
    def ideal(cls, period: float = 5e-3) -> SensorParams:
        """No bias, no noise (saturation kept)."""
        return cls(bias=(0.0,) * 6, noise_std=(0.0,) * 6, period=period)


@dataclass(frozen=True)
class SensorSample:
    """One sensor reading.

    Attributes:
        seq: sample number, +1 per new sample (0 for the first).
        time: plant time of the sample [s].
        wrench_in_sensor: the reading (6,) [N, N*m] (bias, noise, saturation included).
        saturated: channels at their range limit (6,) bool.
    """

    seq: int
    time: float
    wrench_in_sensor: np.ndarray
    saturated: np.ndarray


def load_wrench_in_sensor(motion) -> np.ndarray:
    """The true wrench (6,) [N, N*m] the load exerts on the sensor, at its origin, sensor axes.

    ``motion`` is a :class:`robot.plant.LoadMotion` (world-axes pose, accelerations, contact
    wrench and the true payload).
    """
    pay = motion.payload
    m = pay.mass
    ix, iy, iz = pay.inertia  # principal moments about the centre of mass, sensor axes
    o = motion.sensor_position
    # everything in sensor axes: rows @ R = R^T row
    (
        (gx, gy, gz),
        (cx, cy, cz),
        (fx, fy, fz),
        (Fx, Fy, Fz),
        (Tx, Ty, Tz),
        (wx, wy, wz),
        (dx, dy, dz),
    ) = (
        np.concatenate(
            (
                motion.gravity - motion.com_acceleration,
                motion.com_position - o,
                motion.face_position - o,
                motion.face_wrench_world,
                motion.angular_velocity,
                motion.angular_acceleration,
            )
        ).reshape(7, 3)
        @ motion.R_world_sensor
    ).tolist()
    gx, gy, gz = m * gx, m * gy, m * gz  # weight minus inertial force m (g - a_c)
    hx, hy, hz = ix * wx, iy * wy, iz * wz  # angular momentum I w about the centre of mass
    return np.array(
        [
            gx + Fx,
            gy + Fy,
            gz + Fz,
            (cy * gz - cz * gy) + Tx + (fy * Fz - fz * Fy) - (ix * dx + (wy * hz - wz * hy)),
            (cz * gx - cx * gz) + Ty + (fz * Fx - fx * Fz) - (iy * dy + (wz * hx - wx * hz)),
            (cx * gy - cy * gx) + Tz + (fx * Fy - fy * Fx) - (iz * dz + (wx * hy - wy * hx)),
        ]
    )


@njit(cache=True, nogil=True)
def _reading(wrench, bias, std, noise, limit, reading, saturated) -> None:
    """raw = wrench + bias + std noise per channel; ``saturated`` where |raw| >= limit, the
    reading clipped into [-limit, limit] (the NumPy expressions, channel by channel)."""
    for i in range(6):
        raw = wrench[i] + bias[i] + std[i] * noise[i]
        saturated[i] = abs(raw) >= limit[i]
        reading[i] = min(max(raw, -limit[i]), limit[i])


class SixAxisSensor:
    """Sampled six-axis sensor on a plant.

    Args:
        rng: seeded generator for the noise.
        params: sensor model (default :class:`SensorParams`).
    """

    def __init__(self, rng: np.random.Generator, params: SensorParams | None = None):
        if not isinstance(rng, np.random.Generator):
            raise RobotError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        self.params = params or SensorParams()
        self._rng = rng
        self._bias = np.asarray(self.params.bias)
        self._std = np.asarray(self.params.noise_std)
        self._range = np.asarray(self.params.measuring_range)
        # compile (or load) the reading kernel now, not in the first paced tick
        _reading(np.zeros(6), self._bias, self._std, np.zeros(6), self._range, np.empty(6),
                 np.empty(6, dtype=bool))  # fmt: skip
        self._last_index: int | None = None
        self._last: SensorSample | None = None
        self._seq = 0

    @property
    def last_sample(self) -> SensorSample | None:
        """The latest sample (None before the first)."""
        return self._last

    def read(self, plant) -> SensorSample | None:
        """The sample for the plant's current time: a new one when ``plant.time`` is on a
        sample boundary not sampled yet, else the previous one (None before the first).

        The true wrench is the plant's compiled :meth:`robot.plant.StewartPlant.
        load_wrench_in_sensor`, equal to :func:`load_wrench_in_sensor` of its
        ``load_motion()`` to round-off (tests/robot/test_sensor.py)."""
        t = float(plant.time)
        k = round(t / self.params.period)
        if abs(t - k * self.params.period) <= _TIME_TOL and k != self._last_index:
            self._last = self._sample(plant.load_wrench_in_sensor(), t)
            self._last_index = k
        return self._last

    def _sample(self, true_wrench_in_sensor, time: float) -> SensorSample:
        """Turn a true wrench (6,) into a new sample at ``time`` [s] (bias, noise, saturation)."""
        wrench = np.asarray(true_wrench_in_sensor, dtype=float)
        # NaN/inf: the sum is non-finite (in Python floats: a numpy reduction costs ~0.7 us)
        if wrench.shape != (6,) or not math.isfinite(sum(wrench.tolist())):
            raise RobotError(f"true wrench must be 6 finite numbers, got {wrench}")
        reading, saturated = np.empty(6), np.empty(6, dtype=bool)
        _reading(wrench, self._bias, self._std, self._rng.standard_normal(6), self._range,
                 reading, saturated)  # fmt: skip
        reading.flags.writeable = False
        saturated.flags.writeable = False
        sample = SensorSample(self._seq, float(time), reading, saturated)
        self._seq += 1
        return sample
