"""Inverse-dynamics (computed-torque) baseline of paper Eq. 25, in leg space.

    u = M_nom (x_d'' + K_Dt e' + K_Pt e) + n_nom,     e = x_d - x

``M_nom`` (n, n) is the leg-space inertia and ``n_nom`` (n,) the leg-space bias force
(gravity, Coriolis/centripetal) of the nominal model, both passed per tick by the app; the
ARSMC gets the same nominal model through its ``u_ff`` (fair comparison). With a plant
``M l'' + n = u`` and an exact model, the error obeys ``e'' + K_Dt e' + K_Pt e = 0``;
defaults K_Pt = c^2, K_Dt = 2 c put a critically damped double pole at -c, the ARSMC's
sliding-surface pole (c = 20 1/s). ``M_nom`` may also be given as (n,), the per-leg scalar
(diagonal) form. Eq. 25's ``-J' l'`` term belongs to the Cartesian form and vanishes here:
the reference is already in leg space.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from control.errors import ControlError, ParameterError


@dataclass(frozen=True)
class InverseDynamicsParams:
    """Gains (scalar, shared by all legs).

    Attributes:
        kp: Position gain K_Pt [1/s^2].
        kd: Velocity gain K_Dt [1/s].
    """

    kp: float = 400.0
    kd: float = 40.0

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ParameterError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(value) or value <= 0.0:
                raise ParameterError(f"{name} must be finite and > 0, got {value}")
            object.__setattr__(self, name, float(value))

    @classmethod
    def critically_damped(cls, c: float) -> InverseDynamicsParams:
        """K_Pt = c^2, K_Dt = 2 c: double error pole at -c [1/s]."""
        if isinstance(c, bool) or not isinstance(c, int | float | np.number):
            raise ParameterError(f"c must be a number, got {c!r}")
        if not math.isfinite(c) or c <= 0.0:
            raise ParameterError(f"c must be finite and > 0 [1/s], got {c}")
        return cls(kp=c * c, kd=2.0 * c)

    @classmethod
    def paper_defaults(cls) -> InverseDynamicsParams:
        """Same error pole as the paper's ARSMC, c = 20 1/s (the paper gives no K_Pt, K_Dt)."""
        return cls.critically_damped(20.0)


def inverse_dynamics_step(
    params: InverseDynamicsParams,
    x: np.ndarray,
    x_dot: np.ndarray,
    x_d: np.ndarray,
    x_d_dot: np.ndarray,
    x_d_ddot: np.ndarray,
    m_nom: np.ndarray,
    n_nom: np.ndarray,
) -> np.ndarray:
    """Leg forces [N] (positive extends) for leg lengths [m], rates [m/s], accelerations [m/s^2].

    ``m_nom`` [kg] is (n, n) or (n,) (diagonal form); ``n_nom`` [N] is (n,).

    Raises:
        ControlError: shape mismatch or non-finite result.
    """
    m = np.asarray(m_nom, dtype=float)
    try:
        a = (
            np.asarray(x_d_ddot, dtype=float)
            + params.kd * np.subtract(x_d_dot, x_dot)
            + params.kp * np.subtract(x_d, x)
        )
        if m.ndim == 2 and m.shape != (a.shape[0], a.shape[0]):
            raise ValueError(f"m_nom {m.shape} does not match the legs {a.shape}")
        u = (m @ a if m.ndim == 2 else m * a) + n_nom
    except ValueError as exc:  # broadcasting or shape mismatch
        raise ControlError(f"inverse-dynamics inputs do not share one (n,) shape: {exc}") from None
    if u.shape != a.shape or a.ndim != 1:
        raise ControlError(f"inputs must share one (n,) shape, got {a.shape} and {u.shape}")
    if not math.isfinite(u @ u):
        raise ControlError("non-finite inverse-dynamics input")
    return u
