"""Compiled (numba) closed-chain step of :class:`robot.plant.StewartPlant`: what
``pin.constraintDynamics`` + ``advance_velocity`` + ``pin.integrate`` do, for this one tree.

Pinocchio still computes the joint-space mass matrix M (``pin.crba``; only its upper triangle is
read, which is all Pinocchio's C++ crba guarantees) and
the bias forces nle = C(q, v) v - g(q) (``pin.nonLinearEffects``); :func:`closed_chain_step`
does the rest in one call, from the analytic kinematics of the tree:

- joints 1..18: six legs, each RX (parent: the world) -> RY -> PZ, leg i on v (= q) indices
  3i..3i+2; joint 19: the free-flyer ``platform_joint`` (parent: the world), q[18:25] =
  [x, y, z, qx, qy, qz, qw] relative to its placement (R0, p0), v[18:24] = [v_b, w_b] in
  platform axes. M is block diagonal: six 3x3 leg blocks and the 6x6 platform block.
- loop i: a ``CONTACT_3D`` constraint, ``LOCAL`` frame, between the leg-i tip frame c1 (placed
  on the prismatic joint) and the platform point c2 (r_i in platform axes), Baumgarte gains
  (Kp [1/s^2], Kd [1/s]); no desired acceleration, no compliance, mu = 0.

Conventions, ported from Pinocchio 4.1 (src/algorithm/constrained-dynamics.hxx,
src/constraints/contact-info.hxx). R1 is the world rotation of c1, p1/p2 the world points of
c1/c2, v1/v2 their velocities and b1/b2 their classical accelerations at ddq = 0 (the drift:
``oMc1.actInv(oa) + w x v`` and ``R1^T (oa + oa_w x p2 + w x (v + w x p2))`` in the header)::

    J_i v = R1^T (v1 - v2)                          (leg columns +, platform columns -)
    e_i = -c1Mc2.translation = R1^T (p1 - p2),  de_i = R1^T (v1 - v2)
    rhs_i = R1^T (b2 - b1) - Kp e_i - Kd de_i       (so that R1^T (a1 - a2) = -Kp e - Kd de)

and the exact KKT system, solved once (ProximalSettings(1e-12, 0, 1): mu = 0)::

    J ddq = rhs,   M ddq = tau - nle + J^T lambda,

``lambda`` (18,) [N] being Pinocchio's ``data.lambda_c`` (minus the dual part of the KKT
solution): three rows per loop, c1 (leg tip) axes, the force the loop exerts on the leg tip;
the platform point receives its opposite.

Solve: each leg's 3x3 block L_i of J (its own joints' columns) is square and, away from a
leg's own singularity, invertible, so the Schur complement is taken onto the platform rather
than onto lambda (6x6 instead of 18x18, the same exact solution)::

    a_i = b_i - S_i a_p,     b_i = L_i^-1 rhs_i,  S_i = L_i^-1 Jp_i  (Jp_i: platform columns)
    (M_p + sum S_i^T M_i S_i) a_p = f_p + sum S_i^T (M_i b_i - f_i),   f = tau - nle
    lambda_i = L_i^-T (M_i a_i - f_i)

(M_i, M_p: the diagonal blocks of M; the 6x6 matrix is Cholesky-factored). Then semi-implicit
Euler: ``v_new = v + ddq dt``, ``q_new = integrate(q, v_new dt)``: the legs add, the free-flyer
follows Pinocchio's SE(3) integrate (src/multibody/liegroup/special-euclidean.hxx):
``exp6`` of the increment as [translation, quaternion] (src/spatial/explog-quaternion.hxx, with
its Taylor branches below eps^(1/4)), position ``quat * t + p``, quaternion ``quat * e``,
negated if its dot product with ``quat`` is negative, then ``firstOrderNormalize``
(coefficients times (3 - |q|^2) / 2, src/math/quaternion.hxx).

:func:`leg_space_terms` (the nominal model's, robot/nominal.py) reuses the loop Jacobians at
v = 0 for the leg-space terms at a closed configuration: with J v = 0, each leg's joint rates
are v_i = -L_i^-1 Jp_i v_p, the leg rates ldot = A v_p (A's rows the PZ rows of -L_i^-1 Jp_i),
so the velocity basis S (v = S ldot) has platform rows A^-1 and leg rows -L_i^-1 Jp_i A^-1,
and S^T M S, S^T g follow by M's diagonal blocks.

Units: m, rad, s, kg, N. tests/robot/test_closed_chain_kernel.py checks the kernels against
Pinocchio (lambda to ~1e-14 relative; ddq to ~1e-12 m/s^2 absolute, one rounding of the loops'
position error times Kp, ~1e-14 of the unconstrained acceleration; S, S^T M S, S^T g to
~1e-15);
benchmarks/closed_chain_step.py and benchmarks/nominal_terms.py time both paths.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numba import njit

from robot.plant_kernel import quaternion_matrix

N_LEGS = 6
NQ, NV, NC = 25, 24, 18  # configuration, velocity and constraint sizes
FF = 18  # first q and v index of the free-flyer
_EPS = float(np.finfo(float).eps)
_TS_PREC = _EPS**0.25  # TaylorSeriesExpansion<double>::precision<3>()
COND_MAX = 1e12  # largest Frobenius condition number of a leg block L_i (and of A)

# layout of the constants array (7, LEG_WIDTH): rows 0..5 legs, row 6 the platform
LEG_RX_R, LEG_RX_P = 0, 9  # RX joint placement: rotation (row major), translation [m]
LEG_RY_R, LEG_RY_P = 12, 21  # RY joint placement in the RX frame
LEG_AXIS = 24  # PZ axis in the RY frame (R_pz e_z)
LEG_TIP = 27  # tip origin at zero stroke in the RY frame: t_pz + R_pz t_tip [m]
LEG_TIP_R = 30  # tip rotation in the RY frame: R_pz R_tip
LEG_POINT = 39  # platform point r_i, platform axes [m]
LEG_WIDTH = 42
PLAT_R, PLAT_P, PLAT_KP, PLAT_KD = 0, 9, 12, 13  # platform placement, Kp [1/s^2], Kd [1/s]


@njit(cache=True, nogil=True)
def _cholesky6(A: np.ndarray) -> bool:
    """In place: A (6, 6), lower triangle read, -> its lower Cholesky factor (the strict upper
    triangle is left as is); False unless positive definite (NaN included)."""
    for j in range(6):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, 6):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / d
    return True


@njit(cache=True, nogil=True)
def _leg_loop(
    q: np.ndarray,
    v: np.ndarray,
    c: np.ndarray,
    R: np.ndarray,
    pP: np.ndarray,
    vb: np.ndarray,
    wb: np.ndarray,
    kp: float,
    kd: float,
    o: int,
    T: np.ndarray,
    L: np.ndarray,
    Jp: np.ndarray,
    rhs: np.ndarray,
) -> None:
    """Loop ``o // 3`` (constants ``c``: its row of the constants array). Fills its rows o..o+2
    of L (leg columns of J: (18, 3), columns the leg's three v), Jp (platform columns of J:
    (18, 6)) and ``rhs`` (18,) = R1^T (b2 - b1) - Kp e - Kd de (module docstring).

    ``R``, ``pP``: platform rotation and origin (world); ``vb``, ``wb``: its body twist
    (platform axes); ``T`` (12, 3) scratch."""
    a1, a2, s = q[o], q[o + 1], q[o + 2]
    qd1, qd2, sd = v[o], v[o + 1], v[o + 2]
    s1, c1 = math.sin(a1), math.cos(a1)
    s2, c2 = math.sin(a2), math.cos(a2)
    # RX: Ra1 = Ra0 Rx(a1) (rows 0-2 of T), axis u1 = Ra0 e_x (fixed in the world)
    for k in range(3):
        y, z = c[3 * k + 1], c[3 * k + 2]
        T[k, 0] = c[3 * k]
        T[k, 1] = c1 * y + s1 * z
        T[k, 2] = c1 * z - s1 * y
    u1x, u1y, u1z = c[0], c[3], c[6]
    # RY frame: Rb0 = Ra1 R_ry (rows 3-5), origin pb = pa + Ra1 t_ry, axis u2 = Rb0 e_y
    for k in range(3):
        for m in range(3):
            T[3 + k, m] = (
                T[k, 0] * c[LEG_RY_R + m]
                + T[k, 1] * c[LEG_RY_R + 3 + m]
                + T[k, 2] * c[LEG_RY_R + 6 + m]
            )
    t0, t1, t2 = c[LEG_RY_P], c[LEG_RY_P + 1], c[LEG_RY_P + 2]
    dbx = T[0, 0] * t0 + T[0, 1] * t1 + T[0, 2] * t2  # pb - pa
    dby = T[1, 0] * t0 + T[1, 1] * t1 + T[1, 2] * t2
    dbz = T[2, 0] * t0 + T[2, 1] * t1 + T[2, 2] * t2
    u2x, u2y, u2z = T[3, 1], T[4, 1], T[5, 1]
    # Rb1 = Rb0 Ry(a2) (rows 6-8)
    for k in range(3):
        x, z = T[3 + k, 0], T[3 + k, 2]
        T[6 + k, 0] = c2 * x - s2 * z
        T[6 + k, 1] = T[3 + k, 1]
        T[6 + k, 2] = s2 * x + c2 * z
    # tip c1: p1 = pb + Rb1 (tip + s axis), R1 = Rb1 R_tip (rows 9-11), u3 = Rb1 axis
    ex, ey, ez = c[LEG_AXIS], c[LEG_AXIS + 1], c[LEG_AXIS + 2]
    lx, ly, lz = c[LEG_TIP] + s * ex, c[LEG_TIP + 1] + s * ey, c[LEG_TIP + 2] + s * ez
    u3x = T[6, 0] * ex + T[6, 1] * ey + T[6, 2] * ez
    u3y = T[7, 0] * ex + T[7, 1] * ey + T[7, 2] * ez
    u3z = T[8, 0] * ex + T[8, 1] * ey + T[8, 2] * ez
    hx = T[6, 0] * lx + T[6, 1] * ly + T[6, 2] * lz  # p1 - pb
    hy = T[7, 0] * lx + T[7, 1] * ly + T[7, 2] * lz
    hz = T[8, 0] * lx + T[8, 1] * ly + T[8, 2] * lz
    for k in range(3):
        for m in range(3):
            T[9 + k, m] = (
                T[6 + k, 0] * c[LEG_TIP_R + m]
                + T[6 + k, 1] * c[LEG_TIP_R + 3 + m]
                + T[6 + k, 2] * c[LEG_TIP_R + 6 + m]
            )
    gx, gy, gz = hx + dbx, hy + dby, hz + dbz  # p1 - pa
    # world Jacobian columns of the tip point: u1 x (p1 - pa), u2 x (p1 - pb), u3
    j1x, j1y, j1z = u1y * gz - u1z * gy, u1z * gx - u1x * gz, u1x * gy - u1y * gx
    j2x, j2y, j2z = u2y * hz - u2z * hy, u2z * hx - u2x * hz, u2x * hy - u2y * hx
    vx = j1x * qd1 + j2x * qd2 + u3x * sd  # v_p1
    vy = j1y * qd1 + j2y * qd2 + u3y * sd
    vz = j1z * qd1 + j2z * qd2 + u3z * sd
    # drift (ddq = 0): a_p1 = d/dt(columns) v = w1 x v_p1
    #   + qd2 [(w1 x u2) x (p1 - pb) + u2 x (v_p1 - w1 x (pb - pa))] + sd w2 x u3,
    # w1 = qd1 u1, w2 = w1 + qd2 u2 (u2 turns with w1, u3 with w2)
    w1x, w1y, w1z = qd1 * u1x, qd1 * u1y, qd1 * u1z
    nx, ny, nz = w1y * u2z - w1z * u2y, w1z * u2x - w1x * u2z, w1x * u2y - w1y * u2x
    bx = vx - (w1y * dbz - w1z * dby)
    by = vy - (w1z * dbx - w1x * dbz)
    bz = vz - (w1x * dby - w1y * dbx)
    w2x, w2y, w2z = w1x + qd2 * u2x, w1y + qd2 * u2y, w1z + qd2 * u2z
    a1x = (
        (w1y * vz - w1z * vy)
        + qd2 * ((ny * hz - nz * hy) + (u2y * bz - u2z * by))
        + sd * (w2y * u3z - w2z * u3y)
    )
    a1y = (
        (w1z * vx - w1x * vz)
        + qd2 * ((nz * hx - nx * hz) + (u2z * bx - u2x * bz))
        + sd * (w2z * u3x - w2x * u3z)
    )
    a1z = (
        (w1x * vy - w1y * vx)
        + qd2 * ((nx * hy - ny * hx) + (u2x * by - u2y * bx))
        + sd * (w2x * u3y - w2y * u3x)
    )
    # platform point c2: p2 = pP + R r, v_p2 = R (vb + wb x r), drift a_p2 = R (wb x (...))
    rx, ry, rz = c[LEG_POINT], c[LEG_POINT + 1], c[LEG_POINT + 2]
    px = vb[0] + (wb[1] * rz - wb[2] * ry)
    py = vb[1] + (wb[2] * rx - wb[0] * rz)
    pz = vb[2] + (wb[0] * ry - wb[1] * rx)
    cx, cy, cz = wb[1] * pz - wb[2] * py, wb[2] * px - wb[0] * pz, wb[0] * py - wb[1] * px
    ddx = c[LEG_RX_P] + gx - (pP[0] + (R[0, 0] * rx + R[0, 1] * ry + R[0, 2] * rz))  # p1 - p2
    ddy = c[LEG_RX_P + 1] + gy - (pP[1] + (R[1, 0] * rx + R[1, 1] * ry + R[1, 2] * rz))
    ddz = c[LEG_RX_P + 2] + gz - (pP[2] + (R[2, 0] * rx + R[2, 1] * ry + R[2, 2] * rz))
    dvx = vx - (R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz)  # v_p1 - v_p2
    dvy = vy - (R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz)
    dvz = vz - (R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz)
    dax = (R[0, 0] * cx + R[0, 1] * cy + R[0, 2] * cz) - a1x  # a_p2 - a_p1
    day = (R[1, 0] * cx + R[1, 1] * cy + R[1, 2] * cz) - a1y
    daz = (R[2, 0] * cx + R[2, 1] * cy + R[2, 2] * cz) - a1z
    for k in range(3):
        r0, r1, r2 = T[9, k], T[10, k], T[11, k]  # row k of R1^T
        row = o + k
        L[row, 0] = r0 * j1x + r1 * j1y + r2 * j1z
        L[row, 1] = r0 * j2x + r1 * j2y + r2 * j2z
        L[row, 2] = r0 * u3x + r1 * u3y + r2 * u3z
        # platform columns -R1^T R [I, -[r]x]: Q = R1^T R, then [-Q, Q [r]x]
        Qx = r0 * R[0, 0] + r1 * R[1, 0] + r2 * R[2, 0]
        Qy = r0 * R[0, 1] + r1 * R[1, 1] + r2 * R[2, 1]
        Qz = r0 * R[0, 2] + r1 * R[1, 2] + r2 * R[2, 2]
        Jp[row, 0], Jp[row, 1], Jp[row, 2] = -Qx, -Qy, -Qz
        Jp[row, 3] = Qy * rz - Qz * ry
        Jp[row, 4] = Qz * rx - Qx * rz
        Jp[row, 5] = Qx * ry - Qy * rx
        e = r0 * ddx + r1 * ddy + r2 * ddz
        de = r0 * dvx + r1 * dvy + r2 * dvz
        rhs[row] = (r0 * dax + r1 * day + r2 * daz) - kp * e - kd * de


@njit(cache=True, nogil=True)
def integrate_free_flyer(q: np.ndarray, dq: np.ndarray, o: int, out: np.ndarray) -> None:
    """out[o:o+7] = q[o:o+7] (+) dq[o:o+6] on SE(3), Pinocchio's free-flyer ``integrate``:
    ``exp6`` of the twist increment (linear, angular; body axes) as (t, quaternion e),
    position ``quat * t + p``, quaternion ``quat * e`` (Eigen's SSE product ordering), negated
    when its dot product with ``quat`` is negative, then ``firstOrderNormalize``."""
    vx, vy, vz = dq[o], dq[o + 1], dq[o + 2]
    wx, wy, wz = dq[o + 3], dq[o + 4], dq[o + 5]
    # exp6: translation
    n2 = wx * wx + wy * wy + wz * wz
    t2 = n2 + _EPS * _EPS
    t = math.sqrt(t2)
    inv_t2 = 1.0 / t2
    if t < _TS_PREC:
        alpha_wxv = 0.5 - t2 / 24.0
        alpha_w2 = 1.0 / 6.0 - t2 / 120.0
    else:
        alpha_wxv = (1.0 - math.cos(t)) * inv_t2
        alpha_w2 = (t - math.sin(t)) * inv_t2 / t
    cx, cy, cz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx  # w x v
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx  # w x (w x v)
    tx = vx + alpha_wxv * cx + alpha_w2 * dx
    ty = vy + alpha_wxv * cy + alpha_w2 * dy
    tz = vz + alpha_wxv * cz + alpha_w2 * dz
    # exp3: quaternion (bx, by, bz, bw)
    t = math.sqrt(n2 + _EPS * _EPS)
    if n2 > _TS_PREC:
        ha = 0.5 * t
        sh = math.sin(ha)
        bx, by, bz, bw = sh * (wx / t), sh * (wy / t), sh * (wz / t), math.cos(ha)
    else:
        h = n2 / 4.0
        k = 0.5 * (1.0 - h / 6.0 + h * h / 120.0)
        bx, by, bz, bw = k * wx, k * wy, k * wz, 1.0 - h / 2.0 + h * h / 24.0
    ax, ay, az, aw = q[o + 3], q[o + 4], q[o + 5], q[o + 6]
    # position: quat * t + p (Eigen's _transformVector)
    ux, uy, uz = ay * tz - az * ty, az * tx - ax * tz, ax * ty - ay * tx
    ux, uy, uz = ux + ux, uy + uy, uz + uz
    out[o] = (tx + aw * ux + (ay * uz - az * uy)) + q[o]
    out[o + 1] = (ty + aw * uy + (az * ux - ax * uz)) + q[o + 1]
    out[o + 2] = (tz + aw * uz + (ax * uy - ay * ux)) + q[o + 2]
    # rotation: quat * e
    x = (aw * bx + ay * bz) - (az * by - ax * bw)
    y = (aw * by + ay * bw) + (az * bx - ax * bz)
    z = (aw * bz - ay * bx) + (az * bw + ax * by)
    w = (aw * bw - ay * by) - (az * bz + ax * bx)
    if (x * ax + z * az) + (y * ay + w * aw) < 0.0:
        x, y, z, w = -x, -y, -z, -w
    alpha = (3.0 - ((x * x + z * z) + (y * y + w * w))) / 2.0
    out[o + 3] = x * alpha
    out[o + 4] = y * alpha
    out[o + 5] = z * alpha
    out[o + 6] = w * alpha


@njit(cache=True, nogil=True)
def _inverse3(A: np.ndarray, o: int, out: np.ndarray) -> bool:
    """out[o:o+3] = A[o:o+3, :3]^-1 (adjugate / determinant); False if the determinant is not
    a finite number above 1e-12 of the product of A's column norms (a singular leg)."""
    a00, a01, a02 = A[o, 0], A[o, 1], A[o, 2]
    a10, a11, a12 = A[o + 1, 0], A[o + 1, 1], A[o + 1, 2]
    a20, a21, a22 = A[o + 2, 0], A[o + 2, 1], A[o + 2, 2]
    c00, c01, c02 = a11 * a22 - a12 * a21, a12 * a20 - a10 * a22, a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    scale = math.sqrt(
        (a00 * a00 + a10 * a10 + a20 * a20)
        * (a01 * a01 + a11 * a11 + a21 * a21)
        * (a02 * a02 + a12 * a12 + a22 * a22)
    )
    if not abs(det) > 1e-12 * scale:
        return False
    inv = 1.0 / det
    out[o, 0], out[o + 1, 0], out[o + 2, 0] = c00 * inv, c01 * inv, c02 * inv
    out[o, 1] = (a02 * a21 - a01 * a22) * inv
    out[o + 1, 1] = (a00 * a22 - a02 * a20) * inv
    out[o + 2, 1] = (a01 * a20 - a00 * a21) * inv
    out[o, 2] = (a01 * a12 - a02 * a11) * inv
    out[o + 1, 2] = (a02 * a10 - a00 * a12) * inv
    out[o + 2, 2] = (a00 * a11 - a01 * a10) * inv
    return True


@njit(cache=True, nogil=True)
def _leg_inverse(L: np.ndarray, o: int, Li: np.ndarray) -> bool:
    """Li[o:o+3] = the inverse of the leg block L[o:o+3]; False if it is singular or its
    Frobenius condition number |L| |L^-1| exceeds COND_MAX (also NaN): a leg at its universal
    joint's gimbal lock passes the determinant test but not this one."""
    if not _inverse3(L, o, Li):
        return False
    nl = ni = 0.0
    for r in range(o, o + 3):
        for k in range(3):
            nl += L[r, k] * L[r, k]
            ni += Li[r, k] * Li[r, k]
    return nl * ni <= COND_MAX * COND_MAX


@njit(cache=True, nogil=True)
def _platform_pose(q: np.ndarray, P: np.ndarray, R: np.ndarray, pP: np.ndarray) -> None:
    """Fill the platform's world rotation R = R0 R(quat) (Eigen's formula, as the free-flyer)
    and origin pP = p0 + R0 xyz from q's free-flyer; ``P``: the platform row of the constants."""
    Q = quaternion_matrix(q[FF + 3], q[FF + 4], q[FF + 5], q[FF + 6])
    for k in range(3):
        a, b, c = P[PLAT_R + 3 * k], P[PLAT_R + 3 * k + 1], P[PLAT_R + 3 * k + 2]
        R[k, 0] = a * Q[0, 0] + b * Q[1, 0] + c * Q[2, 0]
        R[k, 1] = a * Q[0, 1] + b * Q[1, 1] + c * Q[2, 1]
        R[k, 2] = a * Q[0, 2] + b * Q[1, 2] + c * Q[2, 2]
        pP[k] = P[PLAT_P + k] + (a * q[FF] + b * q[FF + 1] + c * q[FF + 2])


@njit(cache=True, nogil=True)
def closed_chain_step(
    q: np.ndarray,
    v: np.ndarray,
    tau: np.ndarray,
    M: np.ndarray,
    nle: np.ndarray,
    consts: np.ndarray,
    dt: float,
    q_new: np.ndarray,
    v_new: np.ndarray,
    ddq: np.ndarray,
    lam: np.ndarray,
) -> bool:
    """One closed-chain step: fill ``ddq`` (24,) [m/s^2, rad/s^2] and ``lam`` (18,) [N]
    (``pin.constraintDynamics``'s result and ``data.lambda_c``), ``v_new = v + ddq dt`` (24,)
    and ``q_new = integrate(q, v_new dt)`` (25,).

    Args:
        q, v, tau: configuration (25,), velocity (24,), generalized forces (24,).
        M: ``pin.crba``'s mass matrix (24, 24); only its diagonal blocks' upper triangles are
            read (all that Pinocchio's C++ crba fills; the Python binding's copy is symmetric).
        nle: ``pin.nonLinearEffects`` (24,).
        consts: (7, LEG_WIDTH), from :func:`closed_chain_constants`.
        dt: step [s].

    Returns False (the outputs then meaningless) if a leg Jacobian is singular or conditioned
    beyond COND_MAX (a universal joint at gimbal lock), the platform's
    Schur complement is not positive definite, or anything computed is not finite.
    """
    buf = np.empty(NC * 6 + 2 * NC * 3 + 36 + 36 + NC + 6 + 9 + 3 + NV)
    n = 0
    S = buf[n : n + NC * 6].reshape((NC, 6))  # platform columns Jp of J, then L^-1 Jp
    n += NC * 6
    L = buf[n : n + NC * 3].reshape((NC, 3))  # leg columns of J (3x3 per loop)
    n += NC * 3
    Li = buf[n : n + NC * 3].reshape((NC, 3))  # their inverses
    n += NC * 3
    A = buf[n : n + 36].reshape((6, 6))  # the platform's Schur complement, then its factor
    n += 36
    T = buf[n : n + 36].reshape((12, 3))  # scratch rotations of a leg
    n += 36
    rhs = buf[n : n + NC]  # J ddq = rhs, then b = L^-1 rhs per loop
    n += NC
    g = buf[n : n + 6]  # right side of the platform's reduced equation
    n += 6
    R = buf[n : n + 9].reshape((3, 3))
    n += 9
    pP = buf[n : n + 3]
    n += 3
    dq = buf[n : n + NV]
    # platform pose: R = R0 R(quat), pP = p0 + R0 xyz
    P = consts[N_LEGS]
    _platform_pose(q, P, R, pP)
    kp, kd = P[PLAT_KP], P[PLAT_KD]
    vb, wb = v[FF : FF + 3], v[FF + 3 : FF + 6]
    for i in range(N_LEGS):
        _leg_loop(q, v, consts[i], R, pP, vb, wb, kp, kd, 3 * i, T, L, S, rhs)
    # Eliminate each leg (L_i square): a_i = b_i - S_i a_p with b_i = L_i^-1 rhs_i and
    # S_i = L_i^-1 Jp_i; lambda_i = L_i^-T (M_i a_i - f_i). The platform then solves
    # (M_p + sum S_i^T M_i S_i) a_p = f_p + sum S_i^T (M_i b_i - f_i), f = tau - nle.
    for a in range(6):
        g[a] = tau[FF + a] - nle[FF + a]
        for c in range(a, 6):
            A[c, a] = M[FF + a, FF + c]  # lower triangle from crba's upper one
    for i in range(N_LEGS):
        o = 3 * i
        if not _leg_inverse(L, o, Li):
            return False
        r0, r1, r2 = rhs[o], rhs[o + 1], rhs[o + 2]
        for k in range(3):
            rhs[o + k] = Li[o + k, 0] * r0 + Li[o + k, 1] * r1 + Li[o + k, 2] * r2
        for a in range(6):
            j0, j1, j2 = S[o, a], S[o + 1, a], S[o + 2, a]
            for k in range(3):
                S[o + k, a] = Li[o + k, 0] * j0 + Li[o + k, 1] * j1 + Li[o + k, 2] * j2
        m00, m01, m02 = M[o, o], M[o, o + 1], M[o, o + 2]
        m11, m12, m22 = M[o + 1, o + 1], M[o + 1, o + 2], M[o + 2, o + 2]
        b0, b1, b2 = rhs[o], rhs[o + 1], rhs[o + 2]
        h0 = m00 * b0 + m01 * b1 + m02 * b2 - (tau[o] - nle[o])
        h1 = m01 * b0 + m11 * b1 + m12 * b2 - (tau[o + 1] - nle[o + 1])
        h2 = m02 * b0 + m12 * b1 + m22 * b2 - (tau[o + 2] - nle[o + 2])
        for a in range(6):
            s0, s1, s2 = S[o, a], S[o + 1, a], S[o + 2, a]
            g[a] += s0 * h0 + s1 * h1 + s2 * h2
            n0 = m00 * s0 + m01 * s1 + m02 * s2  # (M_i S_i)[:, a]
            n1 = m01 * s0 + m11 * s1 + m12 * s2
            n2 = m02 * s0 + m12 * s1 + m22 * s2
            for c in range(a, 6):
                A[c, a] += S[o, c] * n0 + S[o + 1, c] * n1 + S[o + 2, c] * n2
    if not _cholesky6(A):
        return False
    pa = ddq[FF : FF + 6]
    for a in range(6):
        s = g[a]
        for c in range(a):
            s -= A[a, c] * pa[c]
        pa[a] = s / A[a, a]
    for a in range(5, -1, -1):
        s = pa[a]
        for c in range(a + 1, 6):
            s -= A[c, a] * pa[c]
        pa[a] = s / A[a, a]
    for i in range(N_LEGS):
        o = 3 * i
        for k in range(3):
            s = rhs[o + k]
            for a in range(6):
                s -= S[o + k, a] * pa[a]
            ddq[o + k] = s
        d0, d1, d2 = ddq[o], ddq[o + 1], ddq[o + 2]
        h0 = M[o, o] * d0 + M[o, o + 1] * d1 + M[o, o + 2] * d2 - (tau[o] - nle[o])
        h1 = M[o, o + 1] * d0 + M[o + 1, o + 1] * d1 + M[o + 1, o + 2] * d2
        h1 -= tau[o + 1] - nle[o + 1]
        h2 = M[o, o + 2] * d0 + M[o + 1, o + 2] * d1 + M[o + 2, o + 2] * d2
        h2 -= tau[o + 2] - nle[o + 2]
        for k in range(3):
            lam[o + k] = Li[o, k] * h0 + Li[o + 1, k] * h1 + Li[o + 2, k] * h2
    # semi-implicit Euler (advance_velocity's operations), then integrate
    finite = True
    for k in range(NV):
        vk = v[k] + ddq[k] * dt
        v_new[k] = vk
        dq[k] = vk * dt
        if not (math.isfinite(vk) and math.isfinite(ddq[k])):
            finite = False
    for k in range(FF):
        q_new[k] = q[k] + dq[k]
    integrate_free_flyer(q, dq, FF, q_new)
    for k in range(NQ):
        if not math.isfinite(q_new[k]):
            finite = False
    for k in range(NC):
        if not math.isfinite(lam[k]):
            finite = False
    return finite


@njit(cache=True, nogil=True)
def _invert6(A: np.ndarray, out: np.ndarray) -> bool:
    """out (6, 6) = A^-1 by Gauss-Jordan elimination with partial pivoting (A overwritten);
    False if a pivot is zero or NaN (conditioning is the caller's test)."""
    for r in range(6):
        for c in range(6):
            out[r, c] = 1.0 if r == c else 0.0
    for c in range(6):
        piv, big = c, abs(A[c, c])
        for r in range(c + 1, 6):
            if abs(A[r, c]) > big:
                piv, big = r, abs(A[r, c])
        if not big > 0.0:  # also NaN
            return False
        if piv != c:
            for k in range(6):
                A[c, k], A[piv, k] = A[piv, k], A[c, k]
                out[c, k], out[piv, k] = out[piv, k], out[c, k]
        inv = 1.0 / A[c, c]
        for k in range(6):
            A[c, k] *= inv
            out[c, k] *= inv
        for r in range(6):
            if r != c:
                f = A[r, c]
                if f != 0.0:
                    for k in range(6):
                        A[r, k] -= f * A[c, k]
                        out[r, k] -= f * out[c, k]
    return True


@njit(cache=True, nogil=True)
def leg_space_terms(
    q: np.ndarray,
    M: np.ndarray,
    g: np.ndarray,
    consts: np.ndarray,
    S: np.ndarray,
    inertia: np.ndarray,
    gravity: np.ndarray,
) -> bool:
    """The closed chain's leg-space terms at a closed configuration ``q`` (25,), from the
    analytic loop Jacobians of :func:`closed_chain_step` (no Pinocchio Jacobian): the velocity
    basis ``S`` (24, 6) (v = S ldot, ldot the six prismatic rates; J S = 0, the prismatic rows
    the identity), ``inertia`` = S^T M S (6, 6) and ``gravity`` = S^T g (6,).

    With the loops closed, J v = 0 gives each leg's joint rates v_i = -X_i v_p, X_i =
    L_i^-1 Jp_i; its prismatic rate is the PZ row, so ldot = A v_p with A's row i
    -X_i[2, :], and::

        S = [leg i rows: -X_i A^-1 (row 2: e_i exactly); platform rows: A^-1]

    in Pinocchio's v order (leg i on rows 3i..3i+2, the free-flyer on 18..23; column i: leg
    i). Products by blocks: inertia = sum_i S_i^T M_i S_i + S_p^T M_p S_p (M's diagonal
    blocks, upper triangles only: what ``pin.crba`` fills; exactly symmetric), gravity
    = S^T g (``g``: ``pin.computeGeneralizedGravity``).

    Args:
        q: configuration (25,) (its loops closed: S is the null space at q's Jacobian).
        M: ``pin.crba``'s mass matrix (24, 24).
        g: generalized gravity (24,).
        consts: (7, LEG_WIDTH), from :func:`closed_chain_constants` (the gains unused).
        S, inertia, gravity: outputs (24, 6), (6, 6), (6,).

    Returns False (the outputs then meaningless) at a singular configuration: a leg's L_i or
    A singular to working precision (:func:`_inverse3`'s test, and a Frobenius condition number
    |B| |B^-1| above ``COND_MAX`` for B = L_i and A: a leg at its universal joint's gimbal
    lock has a vanishing column that the column-scaled determinant test alone accepts), or
    anything computed not finite.
    """
    buf = np.zeros(NC * 6 + 2 * NC * 3 + 36 + 36 + NC + 9 + 3 + NV)
    n = 0
    X = buf[n : n + NC * 6].reshape((NC, 6))  # platform columns Jp of J, then L^-1 Jp
    n += NC * 6
    L = buf[n : n + NC * 3].reshape((NC, 3))  # leg columns of J (3x3 per loop)
    n += NC * 3
    Li = buf[n : n + NC * 3].reshape((NC, 3))  # their inverses
    n += NC * 3
    A = buf[n : n + 36].reshape((6, 6))  # ldot = A v_p
    n += 36
    T = buf[n : n + 36].reshape((12, 3))  # scratch rotations of a leg
    n += 36
    rhs = buf[n : n + NC]  # the loops' right sides (unused here)
    n += NC
    R = buf[n : n + 9].reshape((3, 3))
    n += 9
    pP = buf[n : n + 3]
    n += 3
    zero = buf[n : n + NV]  # v = 0: the Jacobian blocks do not depend on it
    _platform_pose(q, consts[N_LEGS], R, pP)
    for i in range(N_LEGS):
        o = 3 * i
        _leg_loop(q, zero, consts[i], R, pP, zero[:3], zero[3:6], 0.0, 0.0, o, T, L, X, rhs)
        if not _leg_inverse(L, o, Li):
            return False
        for a in range(6):
            j0, j1, j2 = X[o, a], X[o + 1, a], X[o + 2, a]
            for k in range(3):
                X[o + k, a] = Li[o + k, 0] * j0 + Li[o + k, 1] * j1 + Li[o + k, 2] * j2
            A[i, a] = -X[o + 2, a]
    na = 0.0
    for r in range(6):
        for k in range(6):
            na += A[r, k] * A[r, k]
    P = S[FF : FF + 6]  # the platform rows: A^-1
    if not _invert6(A, P):
        return False
    ni = 0.0
    for r in range(6):
        for k in range(6):
            ni += P[r, k] * P[r, k]
    if not na * ni <= COND_MAX * COND_MAX:
        return False
    for i in range(N_LEGS):
        o = 3 * i
        for c in range(6):
            for k in range(2):
                s = 0.0
                for a in range(6):
                    s -= X[o + k, a] * P[a, c]
                S[o + k, c] = s
            S[o + 2, c] = 1.0 if c == i else 0.0
    # inertia (lower triangle, then mirrored) and gravity, block by block
    for a in range(6):
        s = 0.0
        for k in range(NV):
            s += S[k, a] * g[k]
        gravity[a] = s
        for c in range(a + 1):
            inertia[a, c] = 0.0
    for i in range(N_LEGS):
        o = 3 * i
        m00, m01, m02 = M[o, o], M[o, o + 1], M[o, o + 2]
        m11, m12, m22 = M[o + 1, o + 1], M[o + 1, o + 2], M[o + 2, o + 2]
        for c in range(6):
            s0, s1, s2 = S[o, c], S[o + 1, c], S[o + 2, c]
            n0 = m00 * s0 + m01 * s1 + m02 * s2  # (M_i S_i)[:, c]
            n1 = m01 * s0 + m11 * s1 + m12 * s2
            n2 = m02 * s0 + m12 * s1 + m22 * s2
            for a in range(c, 6):
                inertia[a, c] += S[o, a] * n0 + S[o + 1, a] * n1 + S[o + 2, a] * n2
    N = A  # scratch now: M_p A^-1, M_p from its upper triangle
    for r in range(6):
        for c in range(6):
            s = 0.0
            for k in range(6):
                m = M[FF + r, FF + k] if r <= k else M[FF + k, FF + r]
                s += m * P[k, c]
            N[r, c] = s
    finite = True
    for c in range(6):
        for a in range(c, 6):
            s = inertia[a, c]
            for k in range(6):
                s += P[k, a] * N[k, c]
            inertia[a, c] = s
            inertia[c, a] = s
            if not math.isfinite(s):
                finite = False
        if not math.isfinite(gravity[c]):
            finite = False
    for k in range(NV):
        for c in range(6):
            if not math.isfinite(S[k, c]):
                finite = False
    return finite


def closed_chain_constants(chain) -> tuple[np.ndarray]:
    """(consts,): the model constants of :func:`closed_chain_step` for ``chain`` (a
    :class:`robot.pin_model.ChainModel`), read from its Pinocchio model and constraints: a
    (7, LEG_WIDTH) float array, rows 0..5 the legs (joint placements of RX, RY, PZ, the tip
    placement, the platform point), row 6 the platform joint placement and the Baumgarte gains.

    Raises ValueError if the tree or the constraints are not the layout the kernel assumes.
    """
    model = chain.model
    if (model.nq, model.nv, model.njoints) != (NQ, NV, 20):
        raise ValueError("not the Stewart tree: expected nq=25, nv=24, 20 joints")
    kinds = ("JointModelRX", "JointModelRY", "JointModelPZ")
    for i in range(N_LEGS):
        for k, kind in enumerate(kinds):
            j = 3 * i + k + 1
            parent = 0 if k == 0 else j - 1
            ok = (
                model.joints[j].shortname() == kind
                and model.parents[j] == parent
                and model.idx_qs[j] == model.idx_vs[j] == j - 1
            )
            if not ok:
                raise ValueError(f"joint {j} is not leg {i}'s {kind} at index {j - 1}")
    jp = N_LEGS * 3 + 1
    ok = (
        model.joints[jp].shortname() == "JointModelFreeFlyer"
        and model.parents[jp] == 0
        and model.idx_qs[jp] == model.idx_vs[jp] == FF
    )
    if not ok:
        raise ValueError("joint 19 is not the free-flyer at q/v index 18")
    consts = np.zeros((N_LEGS + 1, LEG_WIDTH))
    gains = set()
    for i, cm in enumerate(chain.cms):
        if not (
            cm.type == pin.ContactType.CONTACT_3D
            and cm.reference_frame == pin.ReferenceFrame.LOCAL
            and cm.joint1_id == 3 * i + 3
            and cm.joint2_id == jp
        ):
            raise ValueError(f"constraint {i}: expected CONTACT_3D, LOCAL, leg tip - platform")
        if np.any(cm.desired_contact_acceleration.vector != 0.0):
            raise ValueError(f"constraint {i}: non-zero desired acceleration")
        baumgarte = cm.m_baumgarte_parameters
        gains.add((float(baumgarte.Kp), float(baumgarte.Kd)))
        rx, ry, pz = (model.jointPlacements[3 * i + k] for k in (1, 2, 3))
        tip = cm.joint1_placement
        row = consts[i]
        row[LEG_RX_R : LEG_RX_R + 9] = rx.rotation.ravel()
        row[LEG_RX_P : LEG_RX_P + 3] = rx.translation
        row[LEG_RY_R : LEG_RY_R + 9] = ry.rotation.ravel()
        row[LEG_RY_P : LEG_RY_P + 3] = ry.translation
        row[LEG_AXIS : LEG_AXIS + 3] = pz.rotation[:, 2]
        row[LEG_TIP : LEG_TIP + 3] = pz.translation + pz.rotation @ tip.translation
        row[LEG_TIP_R : LEG_TIP_R + 9] = (pz.rotation @ tip.rotation).ravel()
        row[LEG_POINT : LEG_POINT + 3] = cm.joint2_placement.translation
    if len(chain.cms) != N_LEGS or len(gains) != 1:
        raise ValueError("expected six constraints sharing one set of Baumgarte gains")
    (kp, kd), placement = gains.pop(), model.jointPlacements[jp]
    consts[N_LEGS, PLAT_R : PLAT_R + 9] = placement.rotation.ravel()
    consts[N_LEGS, PLAT_P : PLAT_P + 3] = placement.translation
    consts[N_LEGS, PLAT_KP] = kp
    consts[N_LEGS, PLAT_KD] = kd
    return (consts,)


__all__ = [
    "closed_chain_constants",
    "closed_chain_step",
    "integrate_free_flyer",
    "leg_space_terms",
]
