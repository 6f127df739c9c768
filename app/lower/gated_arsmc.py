"""The substep's common case, ARSMC between the two gate checks, in one compiled call.

Every 1 ms substep the loop checks the measured legs and the leg reference (app/lower/safety.py),
runs the motion controller and checks its forces before they reach the plant. With ARSMC, no
fault latched, no motion blend, that is three compiled functions: app.lower.safety's all-inside
test, :func:`control.arsmc.arsmc_legs`, the all-inside test again. :func:`gated_arsmc` calls
the same three in one (~2 us against ~8 us for three calls and the Python between them). It answers
only "all inside, here are the forces" (0); anything else (a value outside a limit, a
non-finite input) sends the loop to its general path, which recomputes the step from the
untouched controller state and names the fault, so the fast path changes no outcome.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from app.lower.safety import all_inside_kernel
from control.arsmc import arsmc_legs

OK, STATE_OR_REFERENCE, NON_FINITE, COMMAND = 0, 1, 2, 3


@njit(cache=True, nogil=True)
def gated_arsmc(
    bounds: np.ndarray,
    x: np.ndarray,
    x_dot: np.ndarray,
    l_d: np.ndarray,
    ld_dot: np.ndarray,
    l_dd: np.ndarray,
    u_ff: np.ndarray,
    m_hat: np.ndarray,
    zero: np.ndarray,
    c: float,
    k: float,
    eta: float,
    half_a: float,
    gain: float,
    m_min: float,
    m_max: float,
    dead_zone: float,
    u: np.ndarray,
    s: np.ndarray,
    m_new: np.ndarray,
) -> int:
    """ARSMC leg forces ``u`` (and ``s``, ``m_new``) for the measured legs (x [m], x_dot
    [m/s]) and the reference (l_d [m], ld_dot [m/s], l_dd [m/s^2]) with the feed-forward
    ``u_ff`` [N], between the gate's checks (``bounds`` of app.lower.safety.GateLimits, ``zero`` a
    (6,) zero array); the gains as :func:`control.arsmc.kernel_gains`.

    Returns OK (0) when the legs, the reference and the forces are all inside the gate;
    otherwise STATE_OR_REFERENCE, NON_FINITE or COMMAND, the outputs then meaningless.
    """
    if not all_inside_kernel(bounds, x, x_dot, l_d, ld_dot, zero):
        return STATE_OR_REFERENCE
    args = (c, k, eta, half_a, gain, m_min, m_max, dead_zone)
    if not arsmc_legs(x, x_dot, l_d, ld_dot, l_dd, u_ff, m_hat, *args, u, s, m_new):
        return NON_FINITE
    if not all_inside_kernel(bounds, l_d, ld_dot, l_d, ld_dot, u):
        return COMMAND
    return OK


__all__ = ["COMMAND", "NON_FINITE", "OK", "STATE_OR_REFERENCE", "gated_arsmc"]
