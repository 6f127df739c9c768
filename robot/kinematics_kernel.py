"""Compiled (numba) kernels of the per-tick kinematics: the fast path of the 5 ms control tick.

The same maths as :mod:`robot.kinematics` (which stays the checked numpy reference), on plain
float arrays: numba cannot take the :class:`StewartGeometry` dataclass, so its numbers are
packed once per geometry into one read-only vector (:func:`geometry_vector`, layout below).

- :func:`face_reference` (used by :func:`app.upper.reference.leg_reference`): the compliant face
  pose (planned face 6-vector [x, y, z, rx, ry, rz], R_d = Rz Ry Rx, (+) the admittance offset,
  R = exp([x_e_rot]x) R_d), the platform pose behind it, the leg lengths, rates and
  accelerations, packed in one (36,) vector (see ``REF_*``).
- :func:`pose_measures` (used by :func:`robot.reachability.check_pose`): the margin-independent
  numbers of one platform pose (lengths, stroke usage, joint angles, orthonormality error,
  scaled inverse condition), packed in one (30,) vector (see ``MEAS_*``).
- :func:`ik_jacobian`, :func:`jacobian_dot`, :func:`leg_rates_accelerations`: the building
  blocks on their own, for tests against the numpy reference.

Kernels take the read-only geometry vector and C-contiguous writable float64 arrays of
checked shapes (the callers normalise their inputs with :func:`as_kernel_array`, so one compiled
specialisation serves every call) and do no validation: non-finite inputs give non-finite
results. The scaled inverse condition is sigma_min / sigma_max of [n L, r x n] from LAPACK's
values-only SVD (numba's ``np.linalg.cond(A, -2)``: dgesdd, bidiagonalisation + dqds, which
gave the same bits as scipy's dgesvd of the numpy path on the same matrices in our tests).
Compiled on first use (~2-5 s per kernel) and cached on disk (``cache=True``, in
``robot/__pycache__``; ~0.2 s to load).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from robot.errors import RobotError
from robot.geometry import StewartGeometry

# -- packed geometry vector ---------------------------------------------------------------------
GEO_BASE = 0  # (6, 3) base joint centres, world, row-major [m]
GEO_PLATFORM = 18  # (6, 3) platform joint centres, platform frame, row-major [m]
GEO_HOME = 36  # (6,) home leg lengths [m]
GEO_FACE = 42  # (3,) end-face centre in the platform frame [m]
GEO_HALF_STROKE = 45  # stroke / 2 [m]
GEO_CHAR_LENGTH = 46  # platform radius, the rotational scale of the Jacobian [m]
GEO_SIZE = 47

# -- packed outputs -----------------------------------------------------------------------------
REF_P, REF_R, REF_FACE = 0, 3, 12  # platform origin (3,) [m], R (9,) row-major, face 6-vector
REF_LENGTHS, REF_RATES, REF_ACCELERATIONS = 18, 24, 30  # (6,) each [m, m/s, m/s^2]
REF_SIZE = 36
MEAS_LENGTHS, MEAS_USAGE, MEAS_ANGLES = 0, 6, 12  # (6,), (6,), (12,): universal then spherical
MEAS_WORST_USAGE, MEAS_ORTHO, MEAS_IC = 24, 25, 26  # max |usage|, max |R^T R - I|, 1/cond
MEAS_FINITE = 27  # 1.0 when p and R are finite (else the other entries are NaN)
MEAS_MAX_UNIVERSAL, MEAS_MAX_SPHERICAL = 28, 29  # largest joint angle of each kind [rad]
MEAS_SIZE = 30

_F64 = np.dtype(np.float64)
_GEO_CACHE: dict[int, tuple[StewartGeometry, np.ndarray]] = {}


def geometry_vector(geometry: StewartGeometry) -> np.ndarray:
    """The packed, read-only (47,) vector of ``geometry`` (layout ``GEO_*``), cached.

    Keyed by identity like :func:`robot.kinematics._constants` (hashing the dataclass costs
    more than the kernels); the entry keeps the geometry alive so its id is not reused.
    """
    entry = _GEO_CACHE.get(id(geometry))
    if entry is not None and entry[0] is geometry:
        return entry[1]
    if not isinstance(geometry, StewartGeometry):
        raise RobotError(f"expected a StewartGeometry, got {type(geometry).__name__}")
    geo = np.concatenate(
        (
            geometry.base_points.reshape(-1),
            geometry.platform_points.reshape(-1),
            geometry.home_leg_lengths,
            geometry.face_in_platform,
            [0.5 * geometry.stroke, geometry.platform_radius],
        )
    ).astype(np.float64)
    geo.setflags(write=False)
    if len(_GEO_CACHE) >= 64:
        _GEO_CACHE.clear()
    _GEO_CACHE[id(geometry)] = (geometry, geo)
    return geo


# -- building blocks (compiled into the kernels that call them) ---------------------------------
@njit(cache=True)
def _legs(geo, p, R, r, lengths, n):
    """Fill r_i = R b_i, l_i = |s_i|, n_i = s_i / l_i with s_i = r_i + (p - a_i); (6, 3)/(6,)."""
    for i in range(6):
        bx = geo[GEO_PLATFORM + 3 * i]
        by = geo[GEO_PLATFORM + 3 * i + 1]
        bz = geo[GEO_PLATFORM + 3 * i + 2]
        for k in range(3):
            r[i, k] = R[k, 0] * bx + R[k, 1] * by + R[k, 2] * bz
        s0 = r[i, 0] + (p[0] - geo[GEO_BASE + 3 * i])
        s1 = r[i, 1] + (p[1] - geo[GEO_BASE + 3 * i + 1])
        s2 = r[i, 2] + (p[2] - geo[GEO_BASE + 3 * i + 2])
        length = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        lengths[i] = length
        n[i, 0] = s0 / length
        n[i, 1] = s1 / length
        n[i, 2] = s2 / length


@njit(cache=True)
def _moment_arms(r, n, rxn):
    """Fill rxn_i = r_i x n_i, (6, 3)."""
    for i in range(6):
        rxn[i, 0] = r[i, 1] * n[i, 2] - r[i, 2] * n[i, 1]
        rxn[i, 1] = r[i, 2] * n[i, 0] - r[i, 0] * n[i, 2]
        rxn[i, 2] = r[i, 0] * n[i, 1] - r[i, 1] * n[i, 0]


@njit(cache=True)
def _jacobian_dot_rows(r, lengths, n, v, w, jd):
    """Fill J_dot (6, 6): row i = [n_i', r_i' x n_i + r_i x n_i'] with r_i' = w x r_i,
    n_i' = (s_i' - n_i (n_i . s_i')) / l_i, s_i' = v + r_i'."""
    for i in range(6):
        r0, r1, r2 = r[i, 0], r[i, 1], r[i, 2]
        n0, n1, n2 = n[i, 0], n[i, 1], n[i, 2]
        rd0 = w[1] * r2 - w[2] * r1
        rd1 = w[2] * r0 - w[0] * r2
        rd2 = w[0] * r1 - w[1] * r0
        sd0, sd1, sd2 = rd0 + v[0], rd1 + v[1], rd2 + v[2]
        ns = n0 * sd0 + n1 * sd1 + n2 * sd2
        nd0 = (sd0 - n0 * ns) / lengths[i]
        nd1 = (sd1 - n1 * ns) / lengths[i]
        nd2 = (sd2 - n2 * ns) / lengths[i]
        jd[i, 0] = nd0
        jd[i, 1] = nd1
        jd[i, 2] = nd2
        # r' x n + r x n' as one antisymmetrised sum of outer products (the numpy path's order)
        jd[i, 3] = (rd1 * n2 + r1 * nd2) - (rd2 * n1 + r2 * nd1)
        jd[i, 4] = (rd2 * n0 + r2 * nd0) - (rd0 * n2 + r0 * nd2)
        jd[i, 5] = (rd0 * n1 + r0 * nd1) - (rd1 * n0 + r1 * nd0)


@njit(cache=True)
def _j_row(n, rxn, i, v, w):
    """Row i of J [v; w]: n_i . v + (r_i x n_i) . w."""
    return (
        n[i, 0] * v[0]
        + n[i, 1] * v[1]
        + n[i, 2] * v[2]
        + rxn[i, 0] * w[0]
        + rxn[i, 1] * w[1]
        + rxn[i, 2] * w[2]
    )


@njit(cache=True)
def _rates_accelerations(n, rxn, jd, v, w, a, w_dot, rates, acc):
    """Fill l' = J [v; w] and l'' = J [a; w_dot] + J_dot [v; w], (6,) each."""
    for i in range(6):
        rates[i] = _j_row(n, rxn, i, v, w)
        jdt = (
            jd[i, 0] * v[0]
            + jd[i, 1] * v[1]
            + jd[i, 2] * v[2]
            + jd[i, 3] * w[0]
            + jd[i, 4] * w[1]
            + jd[i, 5] * w[2]
        )
        acc[i] = _j_row(n, rxn, i, a, w_dot) + jdt


@njit(cache=True)
def rpy_matrix9(rx, ry, rz):
    """Rz(rz) Ry(ry) Rx(rx) as 9 numbers, row-major (the formula of
    robot.kinematics.pose_to_matrix, which calls this)."""
    ca, cb, cc = math.cos(rx), math.cos(ry), math.cos(rz)
    sa, sb, sc = math.sin(rx), math.sin(ry), math.sin(rz)
    return (
        cc * cb,
        cc * sb * sa - sc * ca,
        cc * sb * ca + sc * sa,
        sc * cb,
        sc * sb * sa + cc * ca,
        sc * sb * ca - cc * sa,
        -sb,
        cb * sa,
        cb * ca,
    )


@njit(cache=True)
def so3_exp9(x, y, z):
    """expm([w]x) of the rotation vector (x, y, z) [rad] as 9 numbers, row-major (Rodrigues;
    robot.kinematics.so3_exp calls this)."""
    xx, yy, zz = x * x, y * y, z * z
    theta2 = xx + yy + zz
    if theta2 < 1e-16:  # second-order series, exact to round-off for |w| < 1e-8
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        theta = math.sqrt(theta2)
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta2
    # I + a K + b K^2 with K = [w]x, K^2 = w w^T - |w|^2 I
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    ax, ay, az = a * x, a * y, a * z
    return (
        1.0 - b * (yy + zz),
        bxy - az,
        bxz + ay,
        bxy + az,
        1.0 - b * (xx + zz),
        byz - ax,
        bxz - ay,
        byz + ax,
        1.0 - b * (xx + yy),
    )


@njit(cache=True)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


# -- kernels ------------------------------------------------------------------------------------
@njit(cache=True)
def face_reference(geo, face_d, face_d_dot, face_d_ddot, x_e, x_e_dot, x_e_ddot):
    """Packed (36,) [p, R, face, l, l', l''] (layout ``REF_*``) of the compliant reference.

    p_face = p_d + x_e[:3], R = exp([x_e[3:]]x) Rz Ry Rx(face_d[3:]); w = E(rpy) rpy' +
    x_e'[3:], w_dot = E(rpy) rpy'' + E'(rpy, rpy') rpy' + x_e''[3:] (E and E' from
    :func:`robot.kinematics.rpy_rate_matrix` and ``rpy_rate_matrix_dot``);
    the platform origin p = p_face - R r_f with r_f the face offset, v = v_face - w x (R r_f),
    a = a_face - w_dot x (R r_f) - w x (w x (R r_f)); l = IK(p, R), l' = J [v; w],
    l'' = J [a; w_dot] + J_dot [v; w]. face = [p_face, face_d[3:] + x_e[3:]]. All 6-vectors
    [m, rad] and their rates; see :mod:`app.upper.reference`.
    """
    out = np.empty(REF_SIZE)
    work = np.empty(90)  # scratch: r, n, r x n (6, 3) and J_dot (6, 6)
    R = out[REF_R : REF_R + 9].reshape((3, 3))
    Rd = rpy_matrix9(face_d[3], face_d[4], face_d[5])
    Ex = so3_exp9(x_e[3], x_e[4], x_e[5])
    for i in range(3):
        for j in range(3):
            R[i, j] = Ex[3 * i] * Rd[j] + Ex[3 * i + 1] * Rd[3 + j] + Ex[3 * i + 2] * Rd[6 + j]
    # E(rpy) [rx, ry, rz]' with its zero entries kept (as the numpy path: 0 * inf is NaN)
    cb, sb = math.cos(face_d[4]), math.sin(face_d[4])
    cc, sc = math.cos(face_d[5]), math.sin(face_d[5])
    u0, u1, u2 = face_d_dot[3], face_d_dot[4], face_d_dot[5]
    w = (
        (cb * cc * u0 + -sc * u1 + 0.0 * u2) + x_e_dot[3],
        (cb * sc * u0 + cc * u1 + 0.0 * u2) + x_e_dot[4],
        (-sb * u0 + 0.0 * u1 + 1.0 * u2) + x_e_dot[5],
    )
    # E' rpy' (robot.kinematics.rpy_rate_matrix_dot), then E rpy'' + E' rpy'
    bd, cd = u1, u2
    e0 = (-sb * cc * bd - cb * sc * cd) * u0 + (-cc * cd) * u1 + 0.0 * u2
    e1 = (-sb * sc * bd + cb * cc * cd) * u0 + (-sc * cd) * u1 + 0.0 * u2
    e2 = (-cb * bd) * u0 + 0.0 * u1 + 0.0 * u2
    u0, u1, u2 = face_d_ddot[3], face_d_ddot[4], face_d_ddot[5]
    w_dot = (
        ((cb * cc * u0 + -sc * u1 + 0.0 * u2) + e0) + x_e_ddot[3],
        ((cb * sc * u0 + cc * u1 + 0.0 * u2) + e1) + x_e_ddot[4],
        ((-sb * u0 + 0.0 * u1 + 1.0 * u2) + e2) + x_e_ddot[5],
    )
    fx, fy, fz = geo[GEO_FACE], geo[GEO_FACE + 1], geo[GEO_FACE + 2]
    rf0 = R[0, 0] * fx + R[0, 1] * fy + R[0, 2] * fz
    rf1 = R[1, 0] * fx + R[1, 1] * fy + R[1, 2] * fz
    rf2 = R[2, 0] * fx + R[2, 1] * fy + R[2, 2] * fz
    wr = _cross(w[0], w[1], w[2], rf0, rf1, rf2)
    wdr = _cross(w_dot[0], w_dot[1], w_dot[2], rf0, rf1, rf2)
    wwr = _cross(w[0], w[1], w[2], wr[0], wr[1], wr[2])
    rf = (rf0, rf1, rf2)
    p = out[REF_P : REF_P + 3]
    for k in range(3):
        p_face = face_d[k] + x_e[k]
        out[REF_FACE + k] = p_face
        out[REF_FACE + 3 + k] = face_d[3 + k] + x_e[3 + k]
        p[k] = p_face - rf[k]
    v = (
        (face_d_dot[0] + x_e_dot[0]) - wr[0],
        (face_d_dot[1] + x_e_dot[1]) - wr[1],
        (face_d_dot[2] + x_e_dot[2]) - wr[2],
    )
    a = (
        (face_d_ddot[0] + x_e_ddot[0]) - wdr[0] - wwr[0],
        (face_d_ddot[1] + x_e_ddot[1]) - wdr[1] - wwr[1],
        (face_d_ddot[2] + x_e_ddot[2]) - wdr[2] - wwr[2],
    )
    r = work[0:18].reshape((6, 3))
    n = work[18:36].reshape((6, 3))
    rxn = work[36:54].reshape((6, 3))
    jd = work[54:90].reshape((6, 6))
    lengths = out[REF_LENGTHS : REF_LENGTHS + 6]
    _legs(geo, p, R, r, lengths, n)
    _moment_arms(r, n, rxn)
    _jacobian_dot_rows(r, lengths, n, v, w, jd)
    _rates_accelerations(
        n,
        rxn,
        jd,
        v,
        w,
        a,
        w_dot,
        out[REF_RATES : REF_RATES + 6],
        out[REF_ACCELERATIONS : REF_ACCELERATIONS + 6],
    )
    return out


@njit(cache=True)
def _scaled_inverse_condition(n, rxn, char_length, A):
    """sigma_min / sigma_max of [n L, r x n] (6, 6) (filled into A); 0 for a zero matrix,
    NaN if it is not finite (both from singular_value_ratio)."""
    for i in range(6):
        for k in range(3):
            A[i, k] = n[i, k] * char_length
            A[i, 3 + k] = rxn[i, k]
    return singular_value_ratio(A)


@njit(cache=True)
def singular_value_ratio(A):
    """sigma_min / sigma_max of A (m, n), m >= n, by one-sided Jacobi (Hestenes) rotations of
    its columns, in place (A is overwritten, first scaled by a power of two so that no sum of
    squares overflows or underflows): plane rotations make every pair of columns orthogonal
    to round-off, then the singular values are the column norms; 0 for a zero matrix, NaN
    for a non-finite one. Relative accuracy at least that of LAPACK's dgesdd (tested against
    ``np.linalg.svd``); ~2 us for 6 x 6 against ~4 us for numba's LAPACK call, which also
    allocates its workspace on every call."""
    m, n = A.shape
    biggest = 0.0
    for i in range(m):
        for j in range(n):
            x = abs(A[i, j])
            if not math.isfinite(x):
                return math.nan
            biggest = max(biggest, x)
    if biggest == 0.0:
        return 0.0
    scale = math.ldexp(1.0, -math.frexp(biggest)[1])  # a power of two: exact, entries <= 1
    for i in range(m):
        for j in range(n):
            A[i, j] *= scale
    for _ in range(60):  # a 6 x 6 converges in 5 to 9 sweeps
        rotated = False
        for i in range(n - 1):
            for j in range(i + 1, n):
                a, b, c = 0.0, 0.0, 0.0
                for k in range(m):
                    a += A[k, i] * A[k, i]
                    b += A[k, j] * A[k, j]
                    c += A[k, i] * A[k, j]
                if abs(c) <= 1e-15 * (math.sqrt(a) * math.sqrt(b)):  # orthogonal to round-off
                    continue
                rotated = True
                zeta = (b - a) / (2.0 * c)
                if abs(zeta) > 1e150:  # t ~ 1 / (2 zeta), zeta^2 would overflow
                    t = 0.5 / zeta
                else:
                    t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                cs = 1.0 / math.sqrt(1.0 + t * t)
                sn = cs * t
                for k in range(m):
                    x, y = A[k, i], A[k, j]
                    A[k, i] = cs * x - sn * y
                    A[k, j] = sn * x + cs * y
        if not rotated:
            break
    smax, smin = 0.0, math.inf
    for i in range(n):
        s = 0.0
        for k in range(m):
            s += A[k, i] * A[k, i]
        s = math.sqrt(s)
        smax = max(smax, s)
        smin = min(smin, s)
    return smin / smax  # smax > 0: the scaled A has an entry in [0.5, 1]


@njit(cache=True)
def _nan_max(x, value):
    """max(x, value) that keeps a NaN once met (as numpy's max)."""
    if value > x or value != value:
        return value
    return x


@njit(cache=True)
def pose_measures(geo, p, R):
    """Packed (30,) margin-independent measures of the pose (p (3,) [m], R (3, 3)); layout
    ``MEAS_*``. Not finite: MEAS_FINITE = 0 and NaN elsewhere."""
    out = np.empty(MEAS_SIZE)
    for k in range(3):
        finite = math.isfinite(p[k])
        for j in range(3):
            finite = finite and math.isfinite(R[k, j])
        if not finite:
            out[:] = np.nan
            out[MEAS_FINITE] = 0.0
            return out
    out[MEAS_FINITE] = 1.0
    work = np.empty(90)  # scratch: r, n, r x n (6, 3) and the scaled Jacobian (6, 6)
    r = work[0:18].reshape((6, 3))
    n = work[18:36].reshape((6, 3))
    rxn = work[36:54].reshape((6, 3))
    lengths = out[MEAS_LENGTHS : MEAS_LENGTHS + 6]
    _legs(geo, p, R, r, lengths, n)
    _moment_arms(r, n, rxn)
    half = geo[GEO_HALF_STROKE]
    worst = 0.0
    max_u = 0.0
    max_s = 0.0
    for i in range(6):
        u = (lengths[i] - geo[GEO_HOME + i]) / half
        out[MEAS_USAGE + i] = u
        worst = _nan_max(worst, abs(u))
        # cosines with the base normal +Z and the platform normal R e_z, clipped to [-1, 1]
        cu = min(max(n[i, 2], -1.0), 1.0) if n[i, 2] == n[i, 2] else n[i, 2]
        cs = n[i, 0] * R[0, 2] + n[i, 1] * R[1, 2] + n[i, 2] * R[2, 2]
        cs = min(max(cs, -1.0), 1.0) if cs == cs else cs
        out[MEAS_ANGLES + i] = math.acos(cu)
        out[MEAS_ANGLES + 6 + i] = math.acos(cs)
        max_u = _nan_max(max_u, out[MEAS_ANGLES + i])
        max_s = _nan_max(max_s, out[MEAS_ANGLES + 6 + i])
    ortho = 0.0
    for i in range(3):
        for j in range(3):
            g = R[0, i] * R[0, j] + R[1, i] * R[1, j] + R[2, i] * R[2, j]
            ortho = _nan_max(ortho, abs(g - (1.0 if i == j else 0.0)))
    out[MEAS_WORST_USAGE] = worst
    out[MEAS_ORTHO] = ortho
    A = work[54:90].reshape((6, 6))
    out[MEAS_IC] = _scaled_inverse_condition(n, rxn, geo[GEO_CHAR_LENGTH], A)
    out[MEAS_MAX_UNIVERSAL] = max_u
    out[MEAS_MAX_SPHERICAL] = max_s
    return out


@njit(cache=True)
def ik_jacobian(geo, p, R):
    """(leg lengths [m] (6,), J (6, 6)) of the pose, row i of J = [n_i, r_i x n_i]."""
    r = np.empty((6, 3))
    n = np.empty((6, 3))
    rxn = np.empty((6, 3))
    lengths = np.empty(6)
    _legs(geo, p, R, r, lengths, n)
    _moment_arms(r, n, rxn)
    J = np.empty((6, 6))
    J[:, :3] = n
    J[:, 3:] = rxn
    return lengths, J


@njit(cache=True)
def jacobian_dot(geo, p, R, v, w):
    """J_dot (6, 6) of the pose along the origin velocity v [m/s] and angular rate w [rad/s]."""
    r = np.empty((6, 3))
    n = np.empty((6, 3))
    lengths = np.empty(6)
    jd = np.empty((6, 6))
    _legs(geo, p, R, r, lengths, n)
    _jacobian_dot_rows(r, lengths, n, v, w, jd)
    return jd


@njit(cache=True)
def leg_rates_accelerations(geo, p, R, v, w, a, w_dot):
    """(l' [m/s], l'' [m/s^2]) (6,) each for the twist [v; w] and its rate [a; w_dot]."""
    r = np.empty((6, 3))
    n = np.empty((6, 3))
    rxn = np.empty((6, 3))
    lengths = np.empty(6)
    jd = np.empty((6, 6))
    rates = np.empty(6)
    acc = np.empty(6)
    _legs(geo, p, R, r, lengths, n)
    _moment_arms(r, n, rxn)
    _jacobian_dot_rows(r, lengths, n, v, w, jd)
    _rates_accelerations(n, rxn, jd, v, w, a, w_dot, rates, acc)
    return rates, acc


@njit(cache=True)
def face_reference_measures(geo, face_d, face_d_dot, face_d_ddot, x_e, x_e_dot, x_e_ddot):
    """(36 + 30,) :func:`face_reference`'s buffer followed by :func:`pose_measures` of its
    platform pose (p, R): the reference and its reachability measures in one call."""
    ref = face_reference(geo, face_d, face_d_dot, face_d_ddot, x_e, x_e_dot, x_e_ddot)
    out = np.empty(REF_SIZE + MEAS_SIZE)
    out[:REF_SIZE] = ref
    R = ref[REF_R : REF_R + 9].reshape((3, 3))
    out[REF_SIZE:] = pose_measures(geo, ref[REF_P : REF_P + 3], R)
    return out


def unpack_reference(out: np.ndarray) -> tuple[np.ndarray, ...]:
    """(p (3,), R (3, 3), face (6,), lengths, rates, accelerations (6,) each): views of a
    :func:`face_reference` buffer (layout ``REF_*``)."""
    return (
        out[REF_P : REF_P + 3],
        out[REF_R : REF_R + 9].reshape(3, 3),
        out[REF_FACE : REF_FACE + 6],
        out[REF_LENGTHS : REF_LENGTHS + 6],
        out[REF_RATES : REF_RATES + 6],
        out[REF_ACCELERATIONS : REF_ACCELERATIONS + 6],
    )


def as_kernel_array(x, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``x`` as a C-contiguous writable float64 array of ``shape`` (copied only if needed),
    so every call meets the same compiled specialisation; RobotError on another shape."""
    if type(x) is np.ndarray and x.dtype is _F64 and x.shape == shape and x.flags.carray:
        return x  # the common case, checked in ~0.15 us
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise RobotError(f"{name} must have shape {shape}, got {a.shape}")
    if not a.flags.carray:  # read-only, strided or misaligned: one copy
        a = np.array(a, dtype=np.float64, order="C")
    return a
