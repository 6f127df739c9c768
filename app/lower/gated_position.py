"""The substep's common case with the position servo between the two gate checks, one call.

The same shape as app/lower/gated_arsmc.py: app.lower.safety's all-inside test of the measured
legs and the reference, :func:`control.position_servo.position_legs`, the all-inside test of its
forces. Only "all inside, here are the forces" (OK) is answered; anything else sends the loop
to its general path, which recomputes the step from the untouched servo state and names the
fault.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from app.lower.gated_arsmc import COMMAND, NON_FINITE, OK, STATE_OR_REFERENCE
from app.lower.safety import all_inside_kernel
from control.position_servo import position_legs


@njit(cache=True, nogil=True)
def gated_position(
    bounds: np.ndarray,
    x: np.ndarray,
    x_dot: np.ndarray,
    l_d: np.ndarray,
    ld_dot: np.ndarray,
    u_ff: np.ndarray,
    integral: np.ndarray,
    zero: np.ndarray,
    gains: np.ndarray,
    u: np.ndarray,
    e: np.ndarray,
    integral_new: np.ndarray,
) -> int:
    """Position-servo leg forces ``u`` (and the error ``e`` [m], ``integral_new`` [m*s]) for
    the measured legs and the reference, between the gate's checks; ``gains`` (5,) as
    :func:`control.position_servo.kernel_gains`. Returns OK or the first check not passed."""
    if not all_inside_kernel(bounds, x, x_dot, l_d, ld_dot, zero):
        return STATE_OR_REFERENCE
    kp, kd, ki, force_limit, dt = gains[0], gains[1], gains[2], gains[3], gains[4]
    args = (kp, kd, ki, force_limit, dt)
    if not position_legs(x, x_dot, l_d, ld_dot, u_ff, integral, *args, u, e, integral_new):
        return NON_FINITE
    if not all_inside_kernel(bounds, l_d, ld_dot, l_d, ld_dot, u):
        return COMMAND
    return OK


__all__ = ["gated_position"]
