"""From the planned face trajectory and the admittance offset to leg references.

The compliant reference of the end face is the planned face pose (+) the admittance offset
x_e: positions add, and the rotational offset is applied about the face centre in world axes,
R_c = exp([x_e_rot]x) R_d. Its rates use the small-offset approximation
w_c = w_d + d/dt x_e_rot, which is exact when the offset is not rotating about a moving axis;
the offsets of a docking run stay below a few degrees.

The platform reference follows from the fixed face offset r on the platform:
p = p_face - R r, v = v_face - w x (R r), a = a_face - w_dot x (R r) - w x (w x (R r)). Legs:
l = IK(p, R), l' = J [v; w], l'' = J [a; w_dot] + J' [v; w].

The loop passes x_e'' = 0: the offset's acceleration is not fed forward. A Caputo law of inertia
order beta in (1, 2) answers a force step with x_e ~ t^beta, so x_e'' ~ t^(beta - 2) is singular
at the onset of every change of force; sampled at 5 ms it is a train of spikes of size
~ h^(beta - 2). Fed forward through the motion controller's inertia term (Mhat x_d'' or
M_nom x_d'') these spikes shake the platform, the sensor feels the shaking as inertial force,
and the admittance loop goes unstable (measured: with x_e'' fed forward, a hold with only RX
compliant reaches 660 N of sensed force within 2 s; without it, 0.7 N). Position and rate of
the offset are smooth and carry the compliant motion; the planned trajectory's acceleration is
still fed forward.

:func:`leg_reference` runs all of this in one compiled kernel
(:func:`robot.kinematics_kernel.face_reference`); :func:`leg_reference_numpy` is the same
computation in numpy through :mod:`robot.kinematics`, kept as its tested reference.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from robot import kinematics_kernel as kk
from robot.geometry import StewartGeometry
from robot.kinematics import (
    cross3,
    inverse_kinematics_with_jacobian,
    jacobian_dot,
    pose_to_matrix,
    rpy_rate_matrix,
    rpy_rate_matrix_dot,
    so3_exp,
)
from robot.reachability import within_limits

_SHAPE6 = (6,)


class LegReference(NamedTuple):
    """Platform reference pose (p [m], R) and leg references l, l', l'' (6,) [m, m/s, m/s^2]."""

    p: np.ndarray
    R: np.ndarray
    face: np.ndarray
    lengths: np.ndarray
    rates: np.ndarray
    accelerations: np.ndarray


def compliant_face(face_d, x_e) -> tuple[np.ndarray, np.ndarray]:
    """Compliant face pose (p_face, R) from the planned 6-vector and the offset x_e (6,)."""
    p_d, R_d = pose_to_matrix(face_d)
    return p_d + x_e[:3], so3_exp(x_e[3:]) @ R_d


def leg_reference(
    geometry: StewartGeometry,
    face_d,
    face_d_dot,
    face_d_ddot,
    x_e,
    x_e_dot,
    x_e_ddot,
) -> LegReference:
    """Leg references for the planned face motion (6-vectors) plus the admittance offset.

    ``face_d`` [m, rad] with its rates ``face_d_dot``, ``face_d_ddot`` (rpy rates), the offset
    ``x_e`` [m, rad] and its rates, each (6,); RobotError on another shape. Non-finite inputs
    give non-finite references (gate them with :func:`robot.reachability.check_pose`).
    Compiled (:func:`robot.kinematics_kernel.face_reference`; ~4 us a call here against ~50 us
    for :func:`leg_reference_numpy`, which it equals to round-off, see benchmarks/reference.py).
    The six arrays are views of one fresh buffer.
    """
    out = kk.face_reference(
        *_kernel_args(geometry, face_d, face_d_dot, face_d_ddot, x_e, x_e_dot, x_e_ddot)
    )
    return LegReference(*kk.unpack_reference(out))


def _kernel_args(geometry, face_d, face_d_dot, face_d_ddot, x_e, x_e_dot, x_e_ddot) -> tuple:
    """The reference kernels' arguments: the geometry vector and the six 6-vectors as
    kernel arrays (RobotError on another shape)."""
    return (
        kk.geometry_vector(geometry),
        kk.as_kernel_array(face_d, _SHAPE6, "face_d"),
        kk.as_kernel_array(face_d_dot, _SHAPE6, "face_d_dot"),
        kk.as_kernel_array(face_d_ddot, _SHAPE6, "face_d_ddot"),
        kk.as_kernel_array(x_e, _SHAPE6, "x_e"),
        kk.as_kernel_array(x_e_dot, _SHAPE6, "x_e_dot"),
        kk.as_kernel_array(x_e_ddot, _SHAPE6, "x_e_ddot"),
    )


def checked_leg_reference(
    geometry: StewartGeometry,
    face_d,
    face_d_dot,
    face_d_ddot,
    x_e,
    x_e_dot,
    x_e_ddot,
    margin: float = 0.0,
) -> tuple[LegReference, bool]:
    """(:func:`leg_reference`, whether its platform pose passes
    :func:`robot.reachability.check_pose` at ``margin``), both from one compiled call
    (:func:`robot.kinematics_kernel.face_reference_measures`); the same numbers as the two
    calls (tests/app/test_reference.py). Ask ``check_pose`` for the reasons of a refusal."""
    out = kk.face_reference_measures(
        *_kernel_args(geometry, face_d, face_d_dot, face_d_ddot, x_e, x_e_dot, x_e_ddot)
    )
    ref = LegReference(*kk.unpack_reference(out))
    return ref, within_limits(geometry, out[kk.REF_SIZE :], margin)


def leg_reference_numpy(
    geometry: StewartGeometry,
    face_d,
    face_d_dot,
    face_d_ddot,
    x_e,
    x_e_dot,
    x_e_ddot,
) -> LegReference:
    """:func:`leg_reference` in plain numpy: the reference the compiled path is tested and
    benchmarked against (~50 us). Math domain errors (ValueError) for infinite angles."""
    p_face, R = compliant_face(face_d, x_e)
    E = rpy_rate_matrix(face_d[3:])
    v_face = face_d_dot[:3] + x_e_dot[:3]
    w = E @ face_d_dot[3:] + x_e_dot[3:]
    a_face = face_d_ddot[:3] + x_e_ddot[:3]
    w_dot = E @ face_d_ddot[3:] + rpy_rate_matrix_dot(face_d[3:], face_d_dot[3:]) @ face_d_dot[3:]
    w_dot = w_dot + x_e_ddot[3:]
    r = R @ geometry.face_in_platform
    p = p_face - r
    w_x_r = cross3(w, r)
    v = v_face - w_x_r
    a = a_face - cross3(w_dot, r) - cross3(w, w_x_r)
    lengths, J = inverse_kinematics_with_jacobian(geometry, p, R)
    twist = np.concatenate([v, w])
    rates = J @ twist
    accelerations = J @ np.concatenate([a, w_dot]) + jacobian_dot(geometry, p, R, v, w) @ twist
    face = np.concatenate([p_face, face_d[3:] + x_e[3:]])
    return LegReference(p, R, face, lengths, rates, accelerations)
