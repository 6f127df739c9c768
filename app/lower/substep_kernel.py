"""The docking loop's 1 ms substep in its common case, as one compiled call.

Per substep the loop checks the measured legs and the leg reference, runs the motion
controller (ARSMC or the position servo: ``motion``), checks its forces (app/lower/safety.py's
gate), evaluates the pin/hole/face contact at the state the step starts from, adds the
injected wrench, turns it all into the plant's generalized forces and advances the docking
phase. :func:`substep_forces` runs the compiled functions that do each of these, in that order
(:func:`app.lower.gated_arsmc.gated_arsmc` or :func:`app.lower.gated_position.gated_position`,
:func:`robot.contact_step.contact_step_forces`, :func:`robot.docking_state.next_phase_code`)
for :meth:`robot.plant.StewartPlant.run_steps`, which then integrates the step. The loop
uses it with ARSMC or the position servo, no latched fault and no motion blend; the first
substep it refuses (any gate check not passed, a non-finite force) is left untaken, and the
loop's general path takes it from the untouched state and names the fault. Same arithmetic as
the general path, so the same states to the bit (tests/app/test_gated_arsmc.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from app.lower.gated_arsmc import OK, gated_arsmc
from app.lower.gated_position import gated_position
from robot.contact_kernel import N_FIXED_OUT
from robot.contact_step import contact_step_forces
from robot.docking_state import next_phase_code

REFUSED_FORCES = 4  # the gate passed but the plant would refuse the forces (non-finite)
MOTION_ARSMC, MOTION_POSITION = 0, 1  # the motion controller a batch runs (``motion``)


@njit(cache=True, nogil=True)
def substep_forces(
    legs_at: np.ndarray,
    l0: np.ndarray,
    bounds: np.ndarray,
    lengths: np.ndarray,
    rates: np.ndarray,
    accelerations: np.ndarray,
    u_ff: np.ndarray,
    motion: int,
    gains: np.ndarray,
    injected: np.ndarray,
    layout: np.ndarray,
    limits: np.ndarray,
    R0: np.ndarray,
    p0: np.ndarray,
    face: np.ndarray,
    consts: np.ndarray,
    p_fixed: np.ndarray,
    R_fixed: np.ndarray,
    thresholds: np.ndarray,
    seat_tolerance: float,
    motion_state: np.ndarray,
    commanded: np.ndarray,
    phase: np.ndarray,
    out: np.ndarray,
    engaged: np.ndarray,
    scalars: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    k: int,
    tau: np.ndarray,
    legs: np.ndarray,
    stops: np.ndarray,
    wrench: np.ndarray,
) -> bool:
    """The forces of substep ``k`` from the plant state (q, v); True to take the step.

    The constants come first and the per-step arguments (q ... wrench) last, so that
    ``functools.partial(substep_forces, legs_at, ..., scalars)`` is the ``forces`` callback of
    :meth:`robot.plant.StewartPlant.run_steps` with no Python frame in between.

    Inputs: ``legs_at`` int64 [first leg q index, first leg v index, stride] and ``l0`` (6,)
    the leg lengths at zero stroke [m] (leg length = l0 + prismatic q); the gate's
    ``bounds``; the substep references ``lengths``, ``rates`` (n, 6) [m, m/s] and the tick's
    ``accelerations`` (6,) [m/s^2]; the feed-forward ``u_ff`` (6,) [N]; the ``motion``
    controller (MOTION_ARSMC or MOTION_POSITION) and its ``gains``: ARSMC's (8,)
    (:func:`control.arsmc.kernel_gains`) or the position servo's (5,)
    (:func:`control.position_servo.kernel_gains`); ``injected`` (n, 6) [N, N*m]; the plant's
    force constants (layout ... face); the contact's (consts, p_fixed, R_fixed); the phase
    ``thresholds`` (:func:`robot.docking_state.phase_thresholds`) and the seat tolerance [m].

    State, advanced only when taken: ``motion_state`` (6,), ARSMC's estimate Mhat [kg] or the
    position servo's error integral [m*s]; ``phase`` int64 (3,)
    [docking phase code, the code before the last substep taken, substeps taken (k + 1 of
    the last one)]. Outputs when taken: ``commanded`` (2, 6) the leg forces [N] and ARSMC's
    s [m/s] or the servo's position error [m]; ``out``, ``engaged`` (robot.contact_kernel's)
    and ``scalars`` (5,) [status, gap, max force, energy, OK] of the contact at this state;
    tau, legs, stops, wrench as ``robot.plant.StewartPlant.run_steps`` wants. Refused
    (False): ``scalars[4]`` is the first gate check not passed (app.lower.gated_arsmc's codes) or
    REFUSED_FORCES, and nothing else but the scratch of tau ... wrench is written.
    """
    iq, iv, stride = legs_at[0], legs_at[1], legs_at[2]
    x = l0 + q[iq : iq + 6 * stride : stride]  # as StewartPlant.leg_lengths
    x_dot = v[iv : iv + 6 * stride : stride].copy()
    u, s, m_new = np.empty(6), np.empty(6), np.empty(6)
    if motion == MOTION_POSITION:
        status = gated_position(
            bounds, x, x_dot, lengths[k], rates[k], u_ff, motion_state, np.zeros(6), gains,
            u, s, m_new,
        )  # fmt: skip
    else:
        status = gated_arsmc(
            bounds, x, x_dot, lengths[k], rates[k], accelerations, u_ff, motion_state,
            np.zeros(6), gains[0], gains[1], gains[2], gains[3], gains[4], gains[5], gains[6],
            gains[7], u, s, m_new,
        )  # fmt: skip
    if status != OK:
        scalars[4] = status
        return False
    frames, out_k, engaged_k = np.empty((9, 3)), np.empty(out.shape[0]), np.empty_like(engaged)
    finite, cstatus, gap, f_max, energy = contact_step_forces(
        u, injected[k], q, v, layout, limits, R0, p0, face, consts, p_fixed, R_fixed, frames,
        out_k, engaged_k, wrench, tau, legs, stops,
    )  # fmt: skip
    if not finite:
        scalars[4] = REFUSED_FORCES
        return False
    n = engaged.shape[0]
    depth = out_k[N_FIXED_OUT : N_FIXED_OUT + n]  # force, torque, face force, depths, ...
    seated = gap <= seat_tolerance
    phase[1] = phase[0]
    phase[0] = next_phase_code(phase[0], f_max, depth, engaged_k, seated, thresholds)
    phase[2] = k + 1
    motion_state[:] = m_new
    commanded[0] = u
    commanded[1] = s
    out[:] = out_k
    engaged[:] = engaged_k
    scalars[0], scalars[1], scalars[2], scalars[3], scalars[4] = cstatus, gap, f_max, energy, OK
    return True


@njit(cache=True, nogil=True)
def substep_references(
    lengths: np.ndarray,
    rates: np.ndarray,
    accelerations: np.ndarray,
    taus: np.ndarray,
    half_squares: np.ndarray,
    out: np.ndarray,
) -> None:
    """The tick's leg reference (l, l', l'' (6,) each [m, m/s, m/s^2]) extrapolated to each
    substep at ``taus`` (n,) [s] into ``out`` (2, n, 6): rows l + l' tau + l'' tau^2 / 2 and
    l' + l'' tau, with ``half_squares`` = tau^2 / 2 [s^2]; the numpy expressions' operations
    in their order (the same numbers)."""
    for k in range(taus.shape[0]):
        tau, half = taus[k], half_squares[k]
        for j in range(6):
            out[0, k, j] = lengths[j] + tau * rates[j] + half * accelerations[j]
            out[1, k, j] = rates[j] + tau * accelerations[j]


__all__ = [
    "MOTION_ARSMC",
    "MOTION_POSITION",
    "REFUSED_FORCES",
    "substep_forces",
    "substep_references",
]
