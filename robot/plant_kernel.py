"""Compiled (numba) arithmetic of one :class:`robot.plant.StewartPlant` step.

Kernels on plain float arrays beside the closed-chain step (robot/closed_chain_kernel.py):

- :func:`generalized_forces`: the joint-space force vector tau (nv,) of a step: actuator
  forces saturated at the force limit, smooth leg friction ``-c v - F_c tanh(v / v_eps)``
  (robot/plant_params.py :class:`FrictionParams`), unilateral end-stop spring-dampers outside
  the stroke (:class:`EndStopParams`), and the external wrench at the end face (world axes)
  reduced to the platform joint: ``F_p = R^T F``, ``T_p = R^T T + r x F_p`` with ``r`` the face
  centre in platform axes.
- :func:`state_frames`: the world-axes pose and twist of the platform and of the end face for a
  configuration/velocity pair. The free-flyer holds ``[x, y, z, qx, qy, qz, qw]`` of the
  platform relative to its joint placement (R0, p0), and a body twist ``[v; w]`` in platform
  axes; the rotation uses Eigen's quaternion-to-matrix formula (what Pinocchio evaluates), so
  the result equals ``placement * XYZQUATToSE3(q)`` to round-off.

The formulas are the plant's own; tests/robot/test_plant_kernel.py compares both kernels with
the NumPy/Pinocchio expressions they replace. One call costs ~1.5 us (most of it numba's
argument dispatch), against ~12 us for the same arithmetic as NumPy calls on (6,) arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation (3, 3) of the quaternion (x, y, z, w), Eigen's formula (exact for unit)."""
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - (tyy + tzz)
    R[0, 1] = txy - twz
    R[0, 2] = txz + twy
    R[1, 0] = txy + twz
    R[1, 1] = 1.0 - (txx + tzz)
    R[1, 2] = tyz - twx
    R[2, 0] = txz - twy
    R[2, 1] = tyz + twx
    R[2, 2] = 1.0 - (txx + tyy)
    return R


@njit(cache=True, nogil=True)
def platform_rotation(q: np.ndarray, ff_q: int, R0: np.ndarray) -> np.ndarray:
    """World rotation of the platform, ``R0 @ R(quaternion of q)`` (3, 3)."""
    Rq = quaternion_matrix(q[ff_q + 3], q[ff_q + 4], q[ff_q + 5], q[ff_q + 6])
    return R0 @ Rq


@njit(cache=True, nogil=True)
def generalized_forces(
    f_cmd: np.ndarray,
    wrench: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    layout: np.ndarray,
    limits: np.ndarray,
    R0: np.ndarray,
    face: np.ndarray,
    tau: np.ndarray,
    legs: np.ndarray,
    contact: np.ndarray,
) -> bool:
    """Fill tau (nv,) (zeros on entry), the leg forces (3, 6) [N] and the end-stop contact
    flags (6,) bool (False on entry); rows of the leg forces: actuator (saturated), friction,
    end-stop, positive extends. (Outputs are passed in: an array a kernel returns costs
    ~0.5 us of boxing.) Returns False, the outputs then meaningless, when ``f_cmd`` or
    ``wrench`` holds a NaN or an infinity.

    Args:
        f_cmd: commanded leg forces (6,) [N], positive extends.
        wrench: external wrench ON the movable segment at the face centre, world (6,) [N, N*m].
        q, v: configuration (nq,) and velocity (nv,) of the tree.
        layout: int64 [first prismatic q, first prismatic v, prismatic stride, ff_q, ff_v].
        limits: [force limit N, viscous N*s/m, Coulomb N, v_eps m/s, half stroke m,
            end-stop stiffness N/m, end-stop damping N*s/m].
        R0: rotation of the platform joint placement (3, 3).
        face: end-face centre in platform axes (3,) [m].
    """
    iq, iv, step, ff_q, ff_v = layout[0], layout[1], layout[2], layout[3], layout[4]
    f_lim, visc, coul, v_eps, h, k_stop, c_stop = (
        limits[0],
        limits[1],
        limits[2],
        limits[3],
        limits[4],
        limits[5],
        limits[6],
    )
    for i in range(6):
        if not (math.isfinite(f_cmd[i]) and math.isfinite(wrench[i])):
            return False
    f_act, f_fric, f_stop = legs[0], legs[1], legs[2]
    for i in range(6):
        rate = v[iv + i * step]
        stroke = q[iq + i * step]
        f_act[i] = min(max(f_cmd[i], -f_lim), f_lim)
        f_fric[i] = -visc * rate - coul * math.tanh(rate / v_eps)
        f_stop[i] = 0.0
        if stroke < -h:  # below the lower stop: push out, never pull in
            f_stop[i] = max(-k_stop * (stroke + h) - c_stop * rate, 0.0)
            contact[i] = True
        elif stroke > h:
            f_stop[i] = min(-k_stop * (stroke - h) - c_stop * rate, 0.0)
            contact[i] = True
        tau[iv + i * step] = f_act[i] + f_fric[i] + f_stop[i]
    if wrench[0] != 0.0 or wrench[1] != 0.0 or wrench[2] != 0.0:
        nonzero = True
    else:
        nonzero = wrench[3] != 0.0 or wrench[4] != 0.0 or wrench[5] != 0.0
    if nonzero:
        R = platform_rotation(q, ff_q, R0)
        # F and T in platform axes (R^T x), then T_o = T_face + r x F
        f0 = R[0, 0] * wrench[0] + R[1, 0] * wrench[1] + R[2, 0] * wrench[2]
        f1 = R[0, 1] * wrench[0] + R[1, 1] * wrench[1] + R[2, 1] * wrench[2]
        f2 = R[0, 2] * wrench[0] + R[1, 2] * wrench[1] + R[2, 2] * wrench[2]
        t0 = R[0, 0] * wrench[3] + R[1, 0] * wrench[4] + R[2, 0] * wrench[5]
        t1 = R[0, 1] * wrench[3] + R[1, 1] * wrench[4] + R[2, 1] * wrench[5]
        t2 = R[0, 2] * wrench[3] + R[1, 2] * wrench[4] + R[2, 2] * wrench[5]
        r0, r1, r2 = face[0], face[1], face[2]
        tau[ff_v + 0] = f0
        tau[ff_v + 1] = f1
        tau[ff_v + 2] = f2
        tau[ff_v + 3] = t0 + (r1 * f2 - r2 * f1)
        tau[ff_v + 4] = t1 + (r2 * f0 - r0 * f2)
        tau[ff_v + 5] = t2 + (r0 * f1 - r1 * f0)
    return True


@njit(cache=True, nogil=True)
def state_frames(
    q: np.ndarray,
    v: np.ndarray,
    ff_q: int,
    ff_v: int,
    R0: np.ndarray,
    p0: np.ndarray,
    face: np.ndarray,
    out: np.ndarray,
) -> None:
    """Fill ``out`` (9, 3), world axes, rows: p, R (3 rows), v_origin, w, p_face, face offset
    R r, v_face of the platform and its end face (one array: the caller takes views).

    ``p0``, ``R0``: the platform joint placement; ``face``: the face centre in platform axes.
    ``v_face = v_origin + w x (R r)``.
    """
    R = platform_rotation(q, ff_q, R0)
    out[1:4] = R
    out[0] = p0 + R0 @ q[ff_q : ff_q + 3]
    v_lin = R @ v[ff_v : ff_v + 3]
    w = R @ v[ff_v + 3 : ff_v + 6]
    offset = R @ face
    out[4] = v_lin
    out[5] = w
    out[6] = out[0] + offset
    out[7] = offset
    out[8, 0] = v_lin[0] + (w[1] * offset[2] - w[2] * offset[1])
    out[8, 1] = v_lin[1] + (w[2] * offset[0] - w[0] * offset[2])
    out[8, 2] = v_lin[2] + (w[0] * offset[1] - w[1] * offset[0])


@njit(cache=True, nogil=True)
def leg_joints(
    p: np.ndarray,
    R: np.ndarray,
    platform_points: np.ndarray,
    base_points: np.ndarray,
    leg_rotations: np.ndarray,
    l0: np.ndarray,
    u1_q: np.ndarray,
    u2_q: np.ndarray,
    prismatic_q: np.ndarray,
    out: np.ndarray,
) -> None:
    """Write into ``out`` (nq,) each leg's universal angles and prismatic joint for the
    platform pose (p [m], R): the leg vector d = R r + (p - b) in the leg's base frame (the
    leg points along ``R_leg Rx(a1) Ry(a2) e_z``), a1 = atan2(-d_y, d_z),
    a2 = atan2(d_x, hypot(d_y, d_z)), prismatic = |d| - l0. ``platform_points`` (6, 3) in
    platform axes, ``base_points`` (6, 3) and ``leg_rotations`` (6, 3, 3) in the world, the
    joints' q indices (6,) each (:meth:`robot.pin_model.ChainModel.configuration_numpy`)."""
    for i in range(6):
        r = platform_points[i]
        L = leg_rotations[i]
        b = base_points[i]
        d0 = (R[0, 0] * r[0] + R[0, 1] * r[1] + R[0, 2] * r[2]) + (p[0] - b[0])
        d1 = (R[1, 0] * r[0] + R[1, 1] * r[1] + R[1, 2] * r[2]) + (p[1] - b[1])
        d2 = (R[2, 0] * r[0] + R[2, 1] * r[1] + R[2, 2] * r[2]) + (p[2] - b[2])
        x = L[0, 0] * d0 + L[1, 0] * d1 + L[2, 0] * d2  # R_leg^T d
        y = L[0, 1] * d0 + L[1, 1] * d1 + L[2, 1] * d2
        z = L[0, 2] * d0 + L[1, 2] * d1 + L[2, 2] * d2
        h = math.hypot(y, z)
        out[u1_q[i]] = math.atan2(-y, z)
        out[u2_q[i]] = math.atan2(x, h)
        out[prismatic_q[i]] = math.hypot(x, h) - l0[i]


@njit(cache=True, nogil=True)
def close_loops(
    q: np.ndarray,
    ff_q: int,
    R0: np.ndarray,
    p0: np.ndarray,
    platform_points: np.ndarray,
    base_points: np.ndarray,
    leg_rotations: np.ndarray,
    l0: np.ndarray,
    u1_q: np.ndarray,
    u2_q: np.ndarray,
    prismatic_q: np.ndarray,
    out: np.ndarray,
) -> float:
    """Fill ``out`` (nq,) with ``q`` whose legs' joints are re-solved (:func:`leg_joints`) from
    the platform pose so every loop closes; return the residual of ``q`` before that [m]
    (largest distance between a leg tip, where q's own joints put it, and its platform joint
    point). The free-flyer is copied bit for bit; R0, p0 its joint placement."""
    R = platform_rotation(q, ff_q, R0)
    p = p0 + R0 @ q[ff_q : ff_q + 3]
    worst = 0.0
    for i in range(6):
        r = platform_points[i]
        L = leg_rotations[i]
        b = base_points[i]
        P0 = p[0] + (R[0, 0] * r[0] + R[0, 1] * r[1] + R[0, 2] * r[2])
        P1 = p[1] + (R[1, 0] * r[0] + R[1, 1] * r[1] + R[1, 2] * r[2])
        P2 = p[2] + (R[2, 0] * r[0] + R[2, 1] * r[1] + R[2, 2] * r[2])
        # the tip where q's own joints put it: base + length R_leg Rx(a1) Ry(a2) e_z
        a1, a2 = q[u1_q[i]], q[u2_q[i]]
        c2 = math.cos(a2)
        e0, e1, e2 = math.sin(a2), -math.sin(a1) * c2, math.cos(a1) * c2
        length = l0[i] + q[prismatic_q[i]]
        t0 = b[0] + length * (L[0, 0] * e0 + L[0, 1] * e1 + L[0, 2] * e2) - P0
        t1 = b[1] + length * (L[1, 0] * e0 + L[1, 1] * e1 + L[1, 2] * e2) - P1
        t2 = b[2] + length * (L[2, 0] * e0 + L[2, 1] * e1 + L[2, 2] * e2) - P2
        worst = max(worst, t0 * t0 + t1 * t1 + t2 * t2)
    out[:] = q
    leg_joints(p, R, platform_points, base_points, leg_rotations, l0, u1_q, u2_q, prismatic_q, out)
    return math.sqrt(worst)


@njit(cache=True, nogil=True)
def load_wrench(
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    ff_q: int,
    ff_v: int,
    R0: np.ndarray,
    points: np.ndarray,
    gravity: np.ndarray,
    face_wrench: np.ndarray,
    mass: float,
    inertia: np.ndarray,
    out: np.ndarray,
) -> None:
    """Fill ``out`` (6,) with the wrench [N, N*m] the load beyond the flange exerts ON the
    sensor, at its origin, sensor axes (parallel to the platform's), for the configuration
    ``q``, body velocity ``v`` and acceleration ``a`` of the platform free-flyer (indices
    ff_q, ff_v; R0 its joint placement's rotation).

    Newton-Euler of robot/sensor.py in platform axes: ``points`` (3, 3) rows sensor origin o,
    end-face centre f and load centre of mass c [m]; a_c = a + w' x c + w x (v + w x c) (the
    classical acceleration of c from the body twist and its rate); with G = m (R^T g - a_c)
    and the face wrench (F, T) rotated by R^T::

        F_s = G + F,  T_s = (c - o) x G + T + (f - o) x F - (I w' + w x I w)

    ``inertia`` (3,) the principal moments about c [kg*m^2] in sensor axes.
    """
    R = platform_rotation(q, ff_q, R0)
    vx, vy, vz = v[ff_v], v[ff_v + 1], v[ff_v + 2]
    wx, wy, wz = v[ff_v + 3], v[ff_v + 4], v[ff_v + 5]
    ax, ay, az = a[ff_v], a[ff_v + 1], a[ff_v + 2]
    dx, dy, dz = a[ff_v + 3], a[ff_v + 4], a[ff_v + 5]
    rx, ry, rz = points[2, 0], points[2, 1], points[2, 2]
    ux, uy, uz = vx + (wy * rz - wz * ry), vy + (wz * rx - wx * rz), vz + (wx * ry - wy * rx)
    acx = ax + (dy * rz - dz * ry) + (wy * uz - wz * uy)
    acy = ay + (dz * rx - dx * rz) + (wz * ux - wx * uz)
    acz = az + (dx * ry - dy * rx) + (wx * uy - wy * ux)
    g0, g1, g2 = gravity[0], gravity[1], gravity[2]
    F0, F1, F2 = face_wrench[0], face_wrench[1], face_wrench[2]
    T0, T1, T2 = face_wrench[3], face_wrench[4], face_wrench[5]
    gx = mass * ((R[0, 0] * g0 + R[1, 0] * g1 + R[2, 0] * g2) - acx)
    gy = mass * ((R[0, 1] * g0 + R[1, 1] * g1 + R[2, 1] * g2) - acy)
    gz = mass * ((R[0, 2] * g0 + R[1, 2] * g1 + R[2, 2] * g2) - acz)
    Fx = R[0, 0] * F0 + R[1, 0] * F1 + R[2, 0] * F2
    Fy = R[0, 1] * F0 + R[1, 1] * F1 + R[2, 1] * F2
    Fz = R[0, 2] * F0 + R[1, 2] * F1 + R[2, 2] * F2
    Tx = R[0, 0] * T0 + R[1, 0] * T1 + R[2, 0] * T2
    Ty = R[0, 1] * T0 + R[1, 1] * T1 + R[2, 1] * T2
    Tz = R[0, 2] * T0 + R[1, 2] * T1 + R[2, 2] * T2
    cx, cy, cz = rx - points[0, 0], ry - points[0, 1], rz - points[0, 2]
    fx, fy, fz = (
        points[1, 0] - points[0, 0],
        points[1, 1] - points[0, 1],
        points[1, 2] - points[0, 2],
    )
    ix, iy, iz = inertia[0], inertia[1], inertia[2]
    hx, hy, hz = ix * wx, iy * wy, iz * wz  # angular momentum I w about the centre of mass
    out[0] = gx + Fx
    out[1] = gy + Fy
    out[2] = gz + Fz
    out[3] = (cy * gz - cz * gy) + Tx + (fy * Fz - fz * Fy) - (ix * dx + (wy * hz - wz * hy))
    out[4] = (cz * gx - cx * gz) + Ty + (fz * Fx - fx * Fz) - (iy * dy + (wz * hx - wx * hz))
    out[5] = (cx * gy - cy * gx) + Tz + (fx * Fy - fy * Fx) - (iz * dz + (wx * hy - wy * hx))


@njit(cache=True, nogil=True)
def rotation_quaternion(R: np.ndarray, out: np.ndarray, o: int) -> None:
    """out[o:o+4] = (x, y, z, w) of the rotation matrix R, Eigen's algorithm (what
    ``pin.SE3ToXYZQUAT`` evaluates)."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0.0:
        t = math.sqrt(t + 1.0)
        out[o + 3] = 0.5 * t
        t = 0.5 / t
        out[o] = (R[2, 1] - R[1, 2]) * t
        out[o + 1] = (R[0, 2] - R[2, 0]) * t
        out[o + 2] = (R[1, 0] - R[0, 1]) * t
    else:
        i = 0
        if R[1, 1] > R[0, 0]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        j = (i + 1) % 3
        k = (j + 1) % 3
        t = math.sqrt(R[i, i] - R[j, j] - R[k, k] + 1.0)
        out[o + i] = 0.5 * t
        t = 0.5 / t
        out[o + 3] = (R[k, j] - R[j, k]) * t
        out[o + j] = (R[j, i] + R[i, j]) * t
        out[o + k] = (R[k, i] + R[i, k]) * t


@njit(cache=True, nogil=True)
def configuration(
    p: np.ndarray,
    R: np.ndarray,
    platform_points: np.ndarray,
    base_points: np.ndarray,
    leg_rotations: np.ndarray,
    l0: np.ndarray,
    u1_q: np.ndarray,
    u2_q: np.ndarray,
    prismatic_q: np.ndarray,
    ff_q: int,
    R0_inv: np.ndarray,
    p0_inv: np.ndarray,
    out: np.ndarray,
) -> None:
    """Fill ``out`` (nq,) with the tree configuration that closes every loop at the platform
    pose (p [m], R): :func:`leg_joints`, and the free-flyer
    ``[R0_inv p + p0_inv, quaternion(R0_inv R)]`` relative to the platform joint placement
    whose inverse is (R0_inv, p0_inv)."""
    leg_joints(p, R, platform_points, base_points, leg_rotations, l0, u1_q, u2_q, prismatic_q, out)
    Rf = np.empty((3, 3))
    for a in range(3):
        out[ff_q + a] = p0_inv[a] + (
            R0_inv[a, 0] * p[0] + R0_inv[a, 1] * p[1] + R0_inv[a, 2] * p[2]
        )
        for c in range(3):
            Rf[a, c] = R0_inv[a, 0] * R[0, c] + R0_inv[a, 1] * R[1, c] + R0_inv[a, 2] * R[2, c]
    rotation_quaternion(Rf, out, ff_q + 3)


__all__ = [
    "close_loops",
    "configuration",
    "generalized_forces",
    "leg_joints",
    "load_wrench",
    "platform_rotation",
    "quaternion_matrix",
    "rotation_quaternion",
    "state_frames",
]
