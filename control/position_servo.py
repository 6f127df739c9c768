"""A stiff per-leg position servo: PID with integral action, as an industrial hexapod's drive.

A robot without admittance control follows its planned trajectory under the drives' own
position loops. This is that baseline (``--controller position``), for the compliance-off
docking run: per leg, on the leg length x [m] against the reference l_d [m], l_d' [m/s]::

    e = l_d - x,   e' = l_d' - x'
    v = u_ff + kp e + kd e' + ki I              (I = the integral of e [m*s])
    u = clip(v, -F, F)                          (the drive's force limit F [N])
    I <- I + e dt    unless v is beyond +-F and e pushes it further out (clamping anti-windup)

``u_ff`` is the gravity load per leg from the nominal model (the feed-forward every controller
here gets; a drive's gravity compensation): the integral only has to take up what the model
misses (payload error, friction), so it winds up neither at start nor in free motion. A blocked
leg, on the other hand, sees its integral grow until the force limit: that is what makes a
position servo stiff against a jam, and what the paper's ARSMC (no integral term) is not.

Gains from a drive's position bandwidth
---------------------------------------
Per leg the plant is the leg's effective inertia m [kg] (the diagonal of the leg-space mass
matrix S^T M S at home with the nominal payload: ~72-74 kg here), m x'' = u - load. With the
PID the error obeys ``m s^3 + kd s^2 + kp s + ki = 0``. Placing the roots at
``(s + w)(s^2 + 2 zeta w s + w^2)`` (a real pole at the bandwidth w, a pair of damping zeta)::

    kd = (2 zeta + 1) m w,   kp = (2 zeta + 1) m w^2,   ki = m w^3

We assume what an electromechanical (ball-screw) industrial hexapod in the 50-100 kg payload
class is tuned to: a closed-loop position bandwidth of f = 10 Hz (w = 2 pi f = 62.8 rad/s) with
zeta = 0.7. For m = 73 kg that gives kp ~ 6.9e5 N/m (0.69 N per um, about 17 times the ARSMC's
k c = 40 N/mm), kd ~ 1.1e4 N*s/m and ki ~ 1.8e7 N/(m*s). At the 1 ms servo tick the
explicit velocity loop needs kd dt / m < 2: here 0.15. The bandwidth and damping are
parameters (:class:`PositionServoParams`); none is fitted to a result.

It is the baseline *without* compliance. Under FVDAC (compliance on) a 10 Hz inner loop is
too fast for the outer one: the sensor at the flange reads the segment's inertial reaction
through the 10 Hz Butterworth, and the loop oscillates (measured in the hold scenario: the
sensor saturates after 0.7 s at 10 and 20 Hz; at 2 and 5 Hz it holds). The loop then latches
``sensor_saturated`` and holds, as for any fault; it does not crash.

Implementation: written once leg by leg on floats (:func:`position_legs_py`, the readable
reference) and compiled by numba (:data:`position_legs`), the form the loop's compiled substep
(app/lower/substep_kernel.py) and its general path both call, like control/arsmc.py's law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from control.errors import ControlError, ParameterError


@dataclass(frozen=True)
class PositionServoParams:
    """A per-leg PID position servo, from its bandwidth and the leg's effective inertia (SI).

    Attributes:
        bandwidth_hz: Closed-loop position bandwidth f [Hz]; w = 2 pi f.
        zeta: Damping ratio of the complex pole pair [1].
        inertia: The leg's effective inertia m [kg] the gains are designed for.
        force_limit: The drive's force limit F [N] (output saturation, anti-windup).
    """

    bandwidth_hz: float = 10.0
    zeta: float = 0.7
    inertia: float = 73.0
    force_limit: float = 3000.0

    def __post_init__(self) -> None:
        for name in ("bandwidth_hz", "zeta", "inertia", "force_limit"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ParameterError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(value) or value <= 0.0:
                raise ParameterError(f"{name} must be finite and > 0, got {value}")
            object.__setattr__(self, name, float(value))

    @property
    def omega(self) -> float:
        """w = 2 pi f [rad/s]."""
        return 2.0 * math.pi * self.bandwidth_hz

    @property
    def kp(self) -> float:
        """(2 zeta + 1) m w^2 [N/m]."""
        return (2.0 * self.zeta + 1.0) * self.inertia * self.omega**2

    @property
    def kd(self) -> float:
        """(2 zeta + 1) m w [N*s/m]."""
        return (2.0 * self.zeta + 1.0) * self.inertia * self.omega

    @property
    def ki(self) -> float:
        """m w^3 [N/(m*s)]."""
        return self.inertia * self.omega**3

    def stable_at(self, dt: float) -> bool:
        """Whether the explicit velocity loop is stable at tick ``dt`` [s]: kd dt / m < 2."""
        return self.kd * dt / self.inertia < 2.0


class PositionServoState(NamedTuple):
    """The integral of the position error per leg [m*s], shape (n_legs,)."""

    integral: np.ndarray


def position_legs_py(x, x_dot, x_d, x_d_dot, u_ff, integral, kp, kd, ki, force_limit, dt, u,
                     e_out, integral_new):  # fmt: skip
    """The law, leg by leg, into ``u`` [N], ``e_out`` [m] and ``integral_new`` [m*s]; False if
    ``u`` is not finite (then the outputs are meaningless).

    Plain Python on 1-D arrays; :data:`position_legs` is this function compiled by numba.
    """
    finite = True
    for i in range(integral.shape[0]):
        e = x_d[i] - x[i]
        v = u_ff[i] + kp * e + kd * (x_d_dot[i] - x_dot[i]) + ki * integral[i]
        if not math.isfinite(v):
            finite = False
        # clamping anti-windup: no integration while saturated in the direction e pushes
        winding = (v > force_limit and e > 0.0) or (v < -force_limit and e < 0.0)
        u[i] = min(max(v, -force_limit), force_limit)
        e_out[i] = e
        integral_new[i] = integral[i] if winding else integral[i] + e * dt
    return finite


position_legs = njit(cache=True, nogil=True)(position_legs_py)


def kernel_gains(params: PositionServoParams, dt: float) -> tuple[float, ...]:
    """(kp, kd, ki, F, dt): the gain arguments of :func:`position_legs` for a tick ``dt``."""
    return params.kp, params.kd, params.ki, params.force_limit, dt


def _legs(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ControlError(f"position servo input {name} is not numeric: {exc}") from None
    if arr.shape != shape:
        raise ControlError(f"position servo input {name} must have shape {shape}, got {arr.shape}")
    return arr


def position_step(
    params: PositionServoParams,
    state: PositionServoState,
    x: np.ndarray,
    x_dot: np.ndarray,
    x_d: np.ndarray,
    x_d_dot: np.ndarray,
    u_ff: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, PositionServoState, np.ndarray]:
    """One servo tick for all legs: ``(u [N], new state, e [m])``.

    Args:
        x, x_dot: Measured leg lengths [m] and rates [m/s].
        x_d, x_d_dot: Reference leg lengths [m] and rates [m/s].
        u_ff: Gravity feed-forward per leg [N].
        dt: Tick [s] over which the error is integrated.

    Raises:
        ControlError: non-positive dt, wrong shapes or non-finite inputs (state unchanged).
    """
    if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0.0):
        raise ControlError(f"dt must be finite and > 0 [s], got {dt!r}")
    shape = state.integral.shape
    u, e, integral = np.empty(shape), np.empty(shape), np.empty(shape)
    args = [_legs(v, shape, n) for v, n in ((x, "x"), (x_dot, "x_dot"), (x_d, "x_d"),
                                            (x_d_dot, "x_d_dot"), (u_ff, "u_ff"))]  # fmt: skip
    if not position_legs(*args, state.integral, *kernel_gains(params, dt), u, e, integral):
        raise ControlError("non-finite position servo input")
    return u, PositionServoState(integral), e


class PositionServo:
    """Thin stateful wrapper around :func:`position_step`."""

    def __init__(self, params: PositionServoParams, n_legs: int = 6) -> None:
        if isinstance(n_legs, bool) or not isinstance(n_legs, int) or n_legs < 1:
            raise ParameterError(f"n_legs must be a positive integer, got {n_legs!r}")
        self.params = params
        self.state = PositionServoState(np.zeros(n_legs))
        self.error = np.zeros(n_legs)

    def step(self, x, x_dot, x_d, x_d_dot, u_ff, dt: float) -> np.ndarray:
        u, self.state, self.error = position_step(
            self.params, self.state, x, x_dot, x_d, x_d_dot, u_ff, dt
        )
        return u

    def commit(self, integral: np.ndarray, error: np.ndarray) -> None:
        """Adopt a step computed elsewhere by :func:`position_legs` with this servo's state
        and :func:`kernel_gains` (the loop's compiled substep)."""
        shape = self.state.integral.shape
        integral, error = np.array(integral, dtype=float), np.array(error, dtype=float)
        if integral.shape != shape or error.shape != shape:
            raise ControlError(f"commit needs the integral and error of shape {shape}")
        self.state = PositionServoState(integral)
        self.error = error

    def reset(self) -> None:
        """The integral back to zero."""
        self.state = PositionServoState(np.zeros_like(self.state.integral))
        self.error = np.zeros_like(self.error)


__all__ = [
    "PositionServo",
    "PositionServoParams",
    "PositionServoState",
    "kernel_gains",
    "position_legs",
    "position_legs_py",
    "position_step",
]
