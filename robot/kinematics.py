"""Kinematics of the Stewart platform: closed-form IK, Jacobian and its rate, Newton FK.

A pose is the platform frame in the world: position ``p`` [m] (3,) and rotation ``R`` (3, 3).
The Cartesian 6-vector form is [x, y, z, rx, ry, rz] with R = Rz(rz) Ry(ry) Rx(rx)
(extrinsic X-Y-Z, the URDF "rpy" convention, scipy ``"xyz"``) [m, rad].

A twist is [v; w]: ``v`` [m/s] the velocity of the platform frame ORIGIN and ``w`` [rad/s] the
angular velocity, both in world axes; its rate is [a; w_dot] with ``a`` [m/s^2] the origin's
acceleration. With ``n_i`` the unit leg vectors (base -> platform joint) and ``r_i = R b_i`` the
platform joint points relative to the platform origin (world axes), the leg rates are

    l_dot = J [v; w],   row i of J = [n_i^T, (r_i x n_i)^T],
    l_ddot = J [a; w_dot] + J_dot [v; w].

Everything here is vectorised numpy sized for the 5 ms control loop (1-15 us per call here,
see benchmarks/kinematics.py). The leg vectors of the last pose asked for are kept (keyed by the
bytes of p and R), so the IK, Jacobian, its rate and the reachability check of one reference
pose share them; results handed out are the caller's own arrays. Inputs are checked for shape
only: non-finite poses give non-finite results, so gate commanded poses with
:func:`robot.reachability.check_pose`. 3-vector cross products: :func:`cross3` (np.cross costs
~15 us per call here).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dgesvd as _dgesvd

from robot import kinematics_kernel as kk
from robot.errors import RobotError, UnreachablePoseError
from robot.geometry import StewartGeometry

# Levi-Civita symbol as a (9, 3) matrix: (a x b)_k = sum_ij eps_ijk a_i b_j. Row-wise cross
# products of (6, 3) arrays through one outer product and one matmul are ~6x faster than
# np.cross on this machine.
_EPS = np.zeros((3, 3, 3))
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0
_EPS9 = _EPS.reshape(9, 3)
_ONES3 = np.ones(3)


class _Constants(NamedTuple):
    base: np.ndarray  # (6, 3) base joint centres, world [m]
    platform_t: np.ndarray  # (3, 6) platform joint centres, platform frame, transposed [m]
    home_lengths: np.ndarray  # (6,) [m]
    half_stroke: float  # [m]
    char_length: float  # platform radius, the Jacobian's rotational scale [m]
    home_position: np.ndarray  # (3,) [m]


_CACHE: dict[int, tuple[StewartGeometry, _Constants]] = {}


def _constants(geometry: StewartGeometry) -> _Constants:
    """Geometry-derived arrays, computed once per geometry object (its properties recompute).

    Keyed by identity (a dict look-up is 10x cheaper than hashing the dataclass); the entry
    keeps the geometry alive so its id cannot be reused while cached.
    """
    entry = _CACHE.get(id(geometry))
    if entry is not None and entry[0] is geometry:
        return entry[1]
    if not isinstance(geometry, StewartGeometry):
        raise RobotError(f"expected a StewartGeometry, got {type(geometry).__name__}")
    arrays = (geometry.base_points, geometry.platform_points.T.copy(), geometry.home_leg_lengths)
    home = geometry.home_position
    for a in (*arrays, home):
        a.setflags(write=False)
    consts = _Constants(
        arrays[0], arrays[1], arrays[2], 0.5 * geometry.stroke, geometry.platform_radius, home
    )
    if len(_CACHE) >= 64:
        _CACHE.clear()
    _CACHE[id(geometry)] = (geometry, consts)
    return consts


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (6, 3) (or a broadcast (1, 3)) arrays, shape (6, 3)."""
    return (a[:, :, None] * b[:, None, :]).reshape(-1, 9) @ _EPS9


def _vec(x, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape != (3,):
        raise RobotError(f"{name} must have shape (3,), got {x.shape}")
    return x


def _rot(R) -> np.ndarray:
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise RobotError(f"R must have shape (3, 3), got {R.shape}")
    return R


def _legs(geometry: StewartGeometry, p, R):
    """(r, s, l, n): platform joints rel. origin, leg vectors, lengths, unit vectors."""
    return _legs_checked(_constants(geometry), _vec(p, "p"), _rot(R))


class _PoseLegs:
    """The leg arrays of one pose (read-only), and their moment arms r x n once needed."""

    __slots__ = ("consts", "key_R", "key_p", "legs", "rxn")

    def __init__(self, consts, key_p, key_R, legs):
        self.consts, self.key_p, self.key_R, self.legs = consts, key_p, key_R, legs
        self.rxn = None


# The last pose evaluated: one control tick asks for the same reference pose several times (IK
# and Jacobian, its rate, two reachability checks). Keyed by the bytes of p and R; replaced
# whole (thread-safe under the GIL), its arrays are read-only.
_LAST = _PoseLegs(None, b"", b"", None)


def _pose_legs(c: _Constants, p: np.ndarray, R: np.ndarray) -> _PoseLegs:
    """The (cached) :class:`_PoseLegs` of float arrays p (3,), R (3, 3)."""
    global _LAST
    key_p, key_R = p.tobytes(), R.tobytes()
    entry = _LAST
    if entry.consts is c and entry.key_p == key_p and entry.key_R == key_R:
        return entry
    r = (R @ c.platform_t).T
    s = r + (p - c.base)
    lengths = np.sqrt((s * s) @ _ONES3)
    n = s / lengths[:, None]
    for a in (r, s, lengths, n):
        a.flags.writeable = False
    entry = _LAST = _PoseLegs(c, key_p, key_R, (r, s, lengths, n))
    return entry


def _legs_checked(c: _Constants, p: np.ndarray, R: np.ndarray):
    """:func:`_legs` for float arrays of checked shape (read-only arrays, cached per pose)."""
    return _pose_legs(c, p, R).legs


def _moment_arms(entry: _PoseLegs) -> np.ndarray:
    """r_i x n_i, (6, 3) (read-only), of a cached pose."""
    rxn = entry.rxn
    if rxn is None:
        r, _, _, n = entry.legs
        rxn = entry.rxn = _cross_rows(r, n)
        rxn.flags.writeable = False
    return rxn


def _cross_matrix(w) -> np.ndarray:
    """W (3, 3) with r @ W = w x r for row vectors r (``w`` a float 3-vector)."""
    x, y, z = w.tolist()
    return np.array([[0.0, z, -y], [-z, 0.0, x], [y, -x, 0.0]])


def cross3(a, b) -> np.ndarray:
    """a x b of two 3-vectors, shape (3,) (np.cross costs ~15 us per call here, this ~1 us)."""
    a0, a1, a2 = _vec(a, "a").tolist()
    b0, b1, b2 = _vec(b, "b").tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


# -- rotations ---------------------------------------------------------------------------------
def skew(w) -> np.ndarray:
    """The matrix [w]x with [w]x u = w x u, shape (3, 3)."""
    x, y, z = _vec(w, "w").tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def so3_exp(w) -> np.ndarray:
    """Rotation matrix expm([w]x) of the rotation vector ``w`` [rad] (Rodrigues; the compiled
    formula of robot/kinematics_kernel.py, shared with the leg-reference kernel)."""
    return np.array(kk.so3_exp9(*_vec(w, "w").tolist())).reshape(3, 3)


def pose_to_matrix(pose6) -> tuple[np.ndarray, np.ndarray]:
    """[x, y, z, rx, ry, rz] [m, rad] -> (p (3,), R (3, 3)) with R = Rz Ry Rx."""
    pose6 = np.asarray(pose6, dtype=float)
    if pose6.shape != (6,):
        raise RobotError(f"pose6 must have shape (6,), got {pose6.shape}")
    R = np.array(kk.rpy_matrix9(*pose6[3:].tolist())).reshape(3, 3)
    return pose6[:3].copy(), R


def matrix_to_pose(p, R) -> np.ndarray:
    """(p, R) -> [x, y, z, rx, ry, rz] [m, rad], with ry in [-pi/2, pi/2]."""
    x, y, z = _vec(p, "p").tolist()
    (r00, _, _), (r10, _, _), (r20, r21, r22) = _rot(R).tolist()
    rx = math.atan2(r21, r22)
    ry = math.atan2(-r20, math.hypot(r21, r22))
    rz = math.atan2(r10, r00)
    return np.array([x, y, z, rx, ry, rz])


def rpy_rate_matrix(rpy) -> np.ndarray:
    """E(rpy), shape (3, 3): world angular velocity w = E d/dt[rx, ry, rz] for R = Rz Ry Rx."""
    _, b, c = _vec(rpy, "rpy").tolist()
    cb, sb, cc, sc = math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    return np.array([[cb * cc, -sc, 0.0], [cb * sc, cc, 0.0], [-sb, 0.0, 1.0]])


def rpy_rate_matrix_dot(rpy, rpy_dot) -> np.ndarray:
    """dE/dt (3, 3) of :func:`rpy_rate_matrix` along rpy' = ``rpy_dot``: the world angular
    acceleration is w' = E rpy'' + E' rpy'."""
    _, b, c = _vec(rpy, "rpy").tolist()
    _, bd, cd = _vec(rpy_dot, "rpy_dot").tolist()
    cb, sb, cc, sc = math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    return np.array(
        [
            [-sb * cc * bd - cb * sc * cd, -cc * cd, 0.0],
            [-sb * sc * bd + cb * cc * cd, -sc * cd, 0.0],
            [-cb * bd, 0.0, 0.0],
        ]
    )


# -- inverse kinematics and its derivatives ----------------------------------------------------
def leg_vectors(geometry: StewartGeometry, p, R) -> np.ndarray:
    """Vectors from each base joint to its platform joint, world frame, shape (6, 3) [m]."""
    return _legs(geometry, p, R)[1].copy()


def inverse_kinematics(geometry: StewartGeometry, p, R) -> np.ndarray:
    """Leg lengths [m], shape (6,), for the platform pose (p, R). Closed form, no limits."""
    return _legs(geometry, p, R)[2].copy()


def _jacobian(r: np.ndarray, n: np.ndarray) -> np.ndarray:
    return np.concatenate((n, _cross_rows(r, n)), axis=1)


def jacobian(geometry: StewartGeometry, p, R) -> np.ndarray:
    """J, shape (6, 6): leg rates [m/s] = J @ [v; w] (origin velocity, angular velocity, world).

    Row i is [n_i^T, ((R b_i) x n_i)^T]; columns 3..5 carry metres (leg m/s per rad/s).
    """
    entry = _pose_legs(_constants(geometry), _vec(p, "p"), _rot(R))
    return np.concatenate((entry.legs[3], _moment_arms(entry)), axis=1)


def inverse_kinematics_with_jacobian(geometry: StewartGeometry, p, R):
    """(leg lengths [m] (6,), J (6, 6)) in one pass; see :func:`jacobian`."""
    entry = _pose_legs(_constants(geometry), _vec(p, "p"), _rot(R))
    _, _, lengths, n = entry.legs
    return lengths.copy(), np.concatenate((n, _moment_arms(entry)), axis=1)


def jacobian_dot(geometry: StewartGeometry, p, R, v, w) -> np.ndarray:
    """dJ/dt, shape (6, 6), along the motion with origin velocity ``v`` [m/s], rate ``w`` [rad/s].

    With r_i' = w x r_i, s_i' = v + w x r_i and n_i' = (I - n_i n_i^T) s_i' / l_i, row i is
    [n_i'^T, (r_i' x n_i + r_i x n_i')^T]; so l_ddot = J [a; w_dot] + J_dot [v; w].
    """
    r, _, lengths, n = _legs(geometry, p, R)
    v, w = _vec(v, "v"), _vec(w, "w")
    r_dot = r @ _cross_matrix(w)  # w x r_i
    s_dot = r_dot + v
    n_dot = (s_dot - n * np.vecdot(n, s_dot)[:, None]) / lengths[:, None]
    # r' x n + r x n' through one sum of outer products (see _cross_rows)
    outer = r_dot[:, :, None] * n[:, None, :] + r[:, :, None] * n_dot[:, None, :]
    return np.concatenate((n_dot, outer.reshape(-1, 9) @ _EPS9), axis=1)


def leg_rates(geometry: StewartGeometry, p, R, v, w) -> np.ndarray:
    """Leg rates l_dot [m/s], shape (6,), for origin velocity ``v`` [m/s] and ``w`` [rad/s]."""
    r, _, _, n = _legs(geometry, p, R)
    s_dot = _cross_rows(_vec(w, "w")[None, :], r) + _vec(v, "v")
    return (n * s_dot).sum(axis=1)


def leg_accelerations(geometry: StewartGeometry, p, R, v, w, a, w_dot) -> np.ndarray:
    """Leg accelerations l_ddot [m/s^2], shape (6,).

    ``v`` [m/s], ``a`` [m/s^2]: origin velocity and acceleration; ``w`` [rad/s],
    ``w_dot`` [rad/s^2]: angular velocity and acceleration; all in world axes. Closed form
    l_ddot = n . s'' + (|s'|^2 - l_dot^2) / l with s' = v + w x r, s'' = a + w' x r + w x (w x r);
    equal to J [a; w_dot] + J_dot [v; w].
    """
    r, _, lengths, n = _legs(geometry, p, R)
    w = _vec(w, "w")[None, :]
    w_dot = _vec(w_dot, "w_dot")[None, :]
    wxr = _cross_rows(w, r)
    s_dot = wxr + _vec(v, "v")
    s_ddot = _cross_rows(w_dot, r) + _cross_rows(w, wxr) + _vec(a, "a")
    l_dot = (n * s_dot).sum(axis=1)
    return (n * s_ddot).sum(axis=1) + ((s_dot * s_dot).sum(axis=1) - l_dot**2) / lengths


def cartesian_jacobian_rpy(geometry: StewartGeometry, pose6) -> np.ndarray:
    """J_rpy, shape (6, 6): leg rates [m/s] = J_rpy @ d/dt [x, y, z, rx, ry, rz].

    J_rpy = J @ blockdiag(I, E(rpy)) with E from :func:`rpy_rate_matrix`.
    """
    p, R = pose_to_matrix(pose6)
    J = jacobian(geometry, p, R)
    J[:, 3:] = J[:, 3:] @ rpy_rate_matrix(np.asarray(pose6, dtype=float)[3:])
    return J


def _scaled_inverse_condition(n: np.ndarray, rxn: np.ndarray, char_length: float) -> float:
    """sigma_min / sigma_max of [n, rxn / L] (scaling the n block by L instead: same ratio)."""
    sv, info = _dgesvd(np.concatenate((n * char_length, rxn), axis=1), compute_uv=0)[1::2]
    if info != 0:  # LAPACK did not converge: fall back to numpy's SVD
        sv = np.linalg.svd(np.concatenate((n * char_length, rxn), axis=1), compute_uv=False)
    return float(sv[-1] / sv[0]) if sv[0] > 0.0 else 0.0


def singularity_measure(geometry: StewartGeometry, p, R) -> float:
    """1/cond(J_s) in [0, 1] [-]: 0 at a singularity, larger is better conditioned.

    J_s = J @ blockdiag(I, I / L) with L = ``platform_radius`` [m]: the rotational columns of J
    (metres) are divided by L, i.e. angular rates are counted as the speed [m/s] they give a
    point at the platform rim, so the measure is dimensionless and independent of the unit of
    length. It is sigma_min / sigma_max of J_s; compare with ``min_inverse_condition``.
    NaN for a non-finite pose.
    """
    c = _constants(geometry)
    entry = _pose_legs(c, _vec(p, "p"), _rot(R))
    rxn = _moment_arms(entry)
    if not math.isfinite(float(rxn.sum())):
        return math.nan
    return _scaled_inverse_condition(entry.legs[3], rxn, c.char_length)


# -- forward kinematics ------------------------------------------------------------------------
def forward_kinematics(
    geometry: StewartGeometry,
    lengths,
    p0=None,
    R0=None,
    tol: float = 1e-12,
    max_iter: int = 50,
    *,
    check_workspace: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Platform pose (p [m], R) with leg lengths ``lengths`` [m] (6,), by damped Newton.

    Starts from home, or from (``p0``, ``R0``); each step solves J [dp; dw] = lengths - l and
    updates p <- p + dp, R <- expm([dw]x) R, halving the step while the residual norm grows.
    Stops when max |l - lengths| <= ``tol`` [m]. Raises UnreachablePoseError if it does not
    converge in ``max_iter`` steps, meets a singular J, or (``check_workspace``) the solution
    violates :func:`robot.reachability.check_pose` (stroke, joint angles, conditioning), which
    also rejects the other assembly modes of the closed chain.
    """
    target = np.asarray(lengths, dtype=float)
    if target.shape != (6,):
        raise RobotError(f"lengths must have shape (6,), got {target.shape}")
    if not np.all(np.isfinite(target)) or np.any(target <= 0.0):
        raise UnreachablePoseError(
            f"leg lengths must be finite and positive, got {target}", ("non-finite lengths",)
        )
    if not (math.isfinite(tol) and tol > 0.0) or int(max_iter) < 1:
        raise RobotError(f"need tol > 0 and max_iter >= 1, got {tol}, {max_iter}")
    c = _constants(geometry)
    p = c.home_position.copy() if p0 is None else _vec(p0, "p0").copy()
    R = np.eye(3) if R0 is None else _rot(R0).copy()
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R))):
        raise RobotError("initial guess must be finite")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-9:
        raise RobotError("R0 must be a rotation matrix")
    r, _, lengths, n = _legs(geometry, p, R)
    f = lengths - target
    for _ in range(int(max_iter)):
        if np.abs(f).max() <= tol:
            break
        try:
            delta = np.linalg.solve(_jacobian(r, n), -f)
        except np.linalg.LinAlgError as exc:
            raise UnreachablePoseError(
                "forward kinematics met a singular Jacobian", ("singular Jacobian",)
            ) from exc
        norm = float(f @ f)
        step = 1.0
        for _ in range(30):
            p_new, R_new = p + step * delta[:3], so3_exp(step * delta[3:]) @ R
            r_new, _, l_new, n_new = _legs(geometry, p_new, R_new)
            f_new = l_new - target
            if float(f_new @ f_new) < norm:
                break
            step *= 0.5
        else:
            raise UnreachablePoseError(
                "forward kinematics stalled (no descent)", ("forward kinematics stalled",)
            )
        p, R, r, n, f = p_new, R_new, r_new, n_new, f_new
    residual = float(np.abs(f).max())
    if not residual <= tol:
        raise UnreachablePoseError(
            f"forward kinematics did not converge in {max_iter} steps (residual {residual:.3g} m)",
            ("forward kinematics did not converge",),
        )
    if check_workspace:
        from robot.reachability import check_pose  # reachability imports this module

        result = check_pose(geometry, p, R)
        if not result.reachable:
            raise UnreachablePoseError(
                "forward kinematics landed outside the workspace: " + "; ".join(result.reasons),
                result.reasons,
            )
    return p, R
