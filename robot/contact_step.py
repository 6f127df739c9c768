"""One plant step against the fixed segment, its forces in one compiled call.

The docking loop's 1 ms substep evaluates the pin/hole/face contact at the end-face pose and
twist of the state the step starts from, adds the operator's injected wrench and steps the
plant with the sum (:meth:`robot.plant.StewartPlant.step_in_contact`). As three calls (the
plant's frames, the contact kernel, the plant's force kernel) with the Python between them
that costs ~11 us per substep; :func:`contact_step_forces` runs the same three compiled
functions in one call (~4 us), so the result is the same to the bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from robot.contact_kernel import contact_kernel
from robot.plant_kernel import generalized_forces, state_frames


@njit(cache=True, nogil=True)
def contact_step_forces(
    f_cmd: np.ndarray,
    injected: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    layout: np.ndarray,
    limits: np.ndarray,
    R0: np.ndarray,
    p0: np.ndarray,
    face: np.ndarray,
    consts: np.ndarray,
    p_fixed: np.ndarray,
    R_fixed: np.ndarray,
    frames: np.ndarray,
    out: np.ndarray,
    engaged: np.ndarray,
    wrench: np.ndarray,
    tau: np.ndarray,
    legs: np.ndarray,
    stops: np.ndarray,
):
    """The forces of one step in contact, into caller-owned buffers.

    1. ``frames`` (9, 3): :func:`robot.plant_kernel.state_frames` of (q, v) (layout[3:5] are
       the free-flyer's q and v indices; R0, p0 its joint placement; ``face`` the face centre
       in platform axes).
    2. ``out``, ``engaged``: :func:`robot.contact_kernel.contact_kernel` of that end-face pose
       and twist against the fixed face (p_fixed, R_fixed), ``consts`` the contact model's.
    3. ``wrench`` (6,) = contact force and torque + ``injected`` (world, at the face centre).
    4. ``tau`` (zeros on entry), ``legs`` (3, 6), ``stops`` (False on entry):
       :func:`robot.plant_kernel.generalized_forces` of ``f_cmd`` and ``wrench``.

    Returns (finite, contact status, face gap [m], max contact force [N], elastic energy [J]);
    ``finite`` is False when ``f_cmd`` or the wrench holds a NaN or an infinity.
    """
    state_frames(q, v, layout[3], layout[4], R0, p0, face, frames)
    status, gap, f_max, energy = contact_kernel(
        consts, frames[6], frames[1:4], frames[8], frames[5], p_fixed, R_fixed, out, engaged
    )
    for i in range(6):
        wrench[i] = out[i] + injected[i]
    finite = generalized_forces(f_cmd, wrench, q, v, layout, limits, R0, face, tau, legs, stops)
    return finite, status, gap, f_max, energy


__all__ = ["contact_step_forces"]
