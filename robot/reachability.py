"""Reachability of a platform pose: stroke, joint angles and conditioning, like a hexapod
controller's pose query. Cheap enough to gate every commanded pose of the 5 ms tick.

A pose is reachable when, for every leg i (numbered 0..5 as in the URDF):

- its length stays within the stroke, ``l0 - stroke/2 <= l_i <= l0 + stroke/2``;
- its universal joint angle (between the leg and the base normal +Z) is at most
  ``universal_limit_deg``;
- its spherical joint angle (between the leg and the platform normal R e_z) is at most
  ``spherical_limit_deg``;

and the Jacobian's dimensionless inverse condition number (:func:`singularity_measure`) is at
least ``min_inverse_condition``. ``margin`` (in [0, 1)) tightens every limit by the factor
(1 - margin): stroke usage within +-(1 - margin), joint angles within (1 - margin) * limit,
1/cond at least ``min_inverse_condition / (1 - margin)``. Limits are compared with 1 nm / 1 nrad
of slack so a pose computed to round-off exactly at a limit counts as reachable.

:func:`check_pose` computes the margin-independent numbers of a pose in one compiled kernel
(:func:`robot.kinematics_kernel.pose_measures`, most of it the 6 x 6 SVD of the conditioning)
and keeps those of the last pose, so checking the same pose again (e.g. with another margin)
skips the kernel. :func:`check_pose_numpy` is the same check through :mod:`robot.kinematics`
in numpy, kept as its tested reference. The result's arrays are read-only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot import kinematics_kernel as kk
from robot.errors import RobotError, UnreachablePoseError
from robot.geometry import StewartGeometry
from robot.kinematics import (
    _constants,
    _moment_arms,
    _pose_legs,
    _scaled_inverse_condition,
    pose_to_matrix,
)

AXES = ("X", "Y", "Z", "RX", "RY", "RZ")
_SLACK = 1e-9  # [m] on lengths, [rad] on angles
_ORTHO_TOL = 1e-6
_NAN6 = np.full(6, np.nan)
_NAN6.setflags(write=False)
_I3 = np.eye(3)
_I3.setflags(write=False)
# views into the packed measures of robot.kinematics_kernel.pose_measures
_LENGTHS = slice(kk.MEAS_LENGTHS, kk.MEAS_LENGTHS + 6)
_USAGE = slice(kk.MEAS_USAGE, kk.MEAS_USAGE + 6)
_ANGLES = slice(kk.MEAS_ANGLES, kk.MEAS_ANGLES + 12)
_UNIVERSAL = slice(kk.MEAS_ANGLES, kk.MEAS_ANGLES + 6)
_SPHERICAL = slice(kk.MEAS_ANGLES + 6, kk.MEAS_ANGLES + 12)
_SCALARS = slice(kk.MEAS_WORST_USAGE, kk.MEAS_SIZE)  # usage, ortho, 1/cond, finite, maxima
_LIMITS: dict = {}  # (id(geometry), margin) -> (geometry, limits); see robot.kinematics._CACHE


@dataclass(frozen=True, eq=False)
class Reachability:
    """Result of :func:`check_pose` (its arrays are read-only).

    Attributes:
        reachable: True when no limit is violated.
        reasons: one human-readable line per violated limit (empty when reachable).
        lengths: leg lengths [m], (6,).
        stroke_usage: (l - l0) / (stroke / 2) [-], (6,): 0 at home length, +-1 at the ends.
        universal_angles: angle between each leg and the base normal +Z [rad], (6,).
        spherical_angles: angle between each leg and the platform normal R e_z [rad], (6,).
        inverse_condition: the singularity measure 1/cond(J_s) [-] (0 when non-finite).
    """

    reachable: bool
    reasons: tuple[str, ...]
    lengths: np.ndarray
    stroke_usage: np.ndarray
    universal_angles: np.ndarray
    spherical_angles: np.ndarray
    inverse_condition: float


def _limits(geometry: StewartGeometry, margin: float):
    """(keep, stroke-usage bound, angle bounds (12,) [rad], 1/cond bound, universal and
    spherical angle bounds [rad]) for ``margin``."""
    if not (isinstance(margin, int | float) and 0.0 <= margin < 1.0):
        raise RobotError(f"margin must be in [0, 1), got {margin!r}")
    entry = _LIMITS.get((id(geometry), margin))
    if entry is not None and entry[0] is geometry:
        return entry[1]
    if len(_LIMITS) >= 64:
        _LIMITS.clear()
    limits = _compute_limits(geometry, float(margin))
    _LIMITS[(id(geometry), margin)] = (geometry, limits)
    return limits


def _compute_limits(geometry: StewartGeometry, margin: float):
    keep = 1.0 - margin
    universal = keep * math.radians(geometry.universal_limit_deg) + _SLACK
    spherical = keep * math.radians(geometry.spherical_limit_deg) + _SLACK
    angle_limits = np.repeat([universal, spherical], 6)
    angle_limits.setflags(write=False)
    usage_limit = keep + _SLACK / (0.5 * geometry.stroke)
    min_ic = geometry.min_inverse_condition / keep
    return keep, usage_limit, angle_limits, min_ic, universal, spherical


def check_pose(geometry: StewartGeometry, p, R, margin: float = 0.0) -> Reachability:
    """Whether the platform pose (p [m], R) is reachable; see the module docstring.

    A non-finite pose is refused ("non-finite pose") with NaN per-leg numbers. RobotError for
    p not (3,), R not (3, 3) or a margin outside [0, 1). Compiled: ~9 us for a new pose here
    (~5 us the kernel, mostly the SVD), ~3 us for the last pose again, against ~35 us for
    :func:`check_pose_numpy`, which it equals to round-off (benchmarks/reference.py).
    """
    keep, usage_limit, angle_limits, min_ic, universal, spherical = _limits(geometry, margin)
    p = np.asarray(p, dtype=float)
    R = np.asarray(R, dtype=float)
    if p.shape != (3,) or R.shape != (3, 3):
        raise RobotError(f"need p (3,) and R (3, 3), got {p.shape} and {R.shape}")
    m = _kernel_measures(kk.geometry_vector(geometry), p, R)
    if m[kk.MEAS_FINITE] == 0.0:
        return Reachability(False, ("non-finite pose",), _NAN6, _NAN6, _NAN6, _NAN6, 0.0)
    ok = _within(m, usage_limit, min_ic, universal, spherical)
    _, ortho, ic = m[_SCALARS][:3].tolist()
    lengths, usage = m[_LENGTHS], m[_USAGE]
    reasons: tuple[str, ...] = ()
    if not ok:
        c = _constants(geometry)
        args = (m[_ANGLES], ic, ortho, keep, usage_limit, angle_limits, min_ic)
        reasons = _reasons(c, lengths, usage, *args)
    return Reachability(ok, reasons, lengths, usage, m[_UNIVERSAL], m[_SPHERICAL], ic)


def within_limits(geometry: StewartGeometry, measures: np.ndarray, margin: float = 0.0) -> bool:
    """Whether packed measures (:func:`robot.kinematics_kernel.pose_measures`, (30,)) are
    within every limit at ``margin``: the decision of :func:`check_pose`, for a caller that
    has the measures already (False for a non-finite pose)."""
    _, usage_limit, _, min_ic, universal, spherical = _limits(geometry, margin)
    return _within(measures, usage_limit, min_ic, universal, spherical)


def _within(measures, usage_limit, min_ic, universal, spherical) -> bool:
    """The decision on packed measures with the limits of :func:`_limits`."""
    worst_usage, ortho, ic, finite, max_universal, max_spherical = measures[_SCALARS].tolist()
    return (
        finite != 0.0
        and worst_usage <= usage_limit
        and max_universal <= universal
        and max_spherical <= spherical
        and ic >= min_ic
        and ortho <= _ORTHO_TOL
    )


# the packed measures (read-only) of the last pose checked, keyed by geometry vector, p, R
_LAST_KERNEL: tuple = (None, b"", b"", None)


def _kernel_measures(geo: np.ndarray, p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """:func:`robot.kinematics_kernel.pose_measures` of float arrays p (3,), R (3, 3), cached
    for the last pose (replaced whole: thread-safe under the GIL)."""
    global _LAST_KERNEL
    key_p, key_R = p.tobytes(), R.tobytes()
    last_geo, last_p, last_R, last_m = _LAST_KERNEL
    if last_geo is geo and last_p == key_p and last_R == key_R:
        return last_m
    if not p.flags.carray:
        p = np.array(p, order="C")
    if not R.flags.carray:
        R = np.array(R, order="C")
    m = kk.pose_measures(geo, p, R)
    m.flags.writeable = False
    _LAST_KERNEL = (geo, key_p, key_R, m)
    return m


def check_pose_numpy(geometry: StewartGeometry, p, R, margin: float = 0.0) -> Reachability:
    """:func:`check_pose` in numpy through :mod:`robot.kinematics`: the reference the compiled
    path is tested and benchmarked against."""
    keep, usage_limit, angle_limits, min_ic, _, _ = _limits(geometry, margin)
    p = np.asarray(p, dtype=float)
    R = np.asarray(R, dtype=float)
    if p.shape != (3,) or R.shape != (3, 3):
        raise RobotError(f"need p (3,) and R (3, 3), got {p.shape} and {R.shape}")
    if not math.isfinite(float(p.sum() + R.sum())):  # NaN or +-inf anywhere (one reduction)
        return Reachability(False, ("non-finite pose",), _NAN6, _NAN6, _NAN6, _NAN6, 0.0)
    lengths, usage, worst_usage, ortho, angles, ic, c = _pose_measures(geometry, p, R)
    ok = (
        worst_usage <= usage_limit
        and (angles - angle_limits).max() <= 0.0
        and ic >= min_ic
        and ortho <= _ORTHO_TOL
    )
    reasons: tuple[str, ...] = ()
    if not ok:
        reasons = _reasons(
            c, lengths, usage, angles, ic, ortho, keep, usage_limit, angle_limits, min_ic
        )
    return Reachability(ok, reasons, lengths, usage, angles[:6], angles[6:], ic)


def _pose_measures(geometry: StewartGeometry, p: np.ndarray, R: np.ndarray):
    """(lengths, stroke usage, worst |usage|, orthonormality error, joint angles (12,),
    1/cond, geometry constants) of a finite pose, in numpy (the reference's own)."""
    c = _constants(geometry)
    entry = _pose_legs(c, p, R)
    _, _, lengths, n = entry.legs
    usage = (lengths - c.home_lengths) / c.half_stroke
    worst_usage = np.abs(usage).max()
    ortho = np.abs(R.T @ R - _I3).max()
    cosines = np.concatenate((n[:, 2], n @ R[:, 2]))
    angles = np.arccos(np.minimum(np.maximum(cosines, -1.0), 1.0))
    ic = _scaled_inverse_condition(n, _moment_arms(entry), c.char_length)
    usage.flags.writeable = angles.flags.writeable = False
    return lengths, usage, worst_usage, ortho, angles, ic, c


def _reasons(c, lengths, usage, angles, ic, ortho, keep, usage_limit, angle_limits, min_ic):
    out = []
    if ortho > _ORTHO_TOL:
        out.append(f"rotation matrix not orthonormal: max |R^T R - I| = {ortho:.2g}")
    for i in range(6):
        if usage[i] > usage_limit:
            hi = c.home_lengths[i] + keep * c.half_stroke
            out.append(f"leg {i} length {lengths[i]:.4f} m above max {hi:.4f} m")
        elif usage[i] < -usage_limit:
            lo = c.home_lengths[i] - keep * c.half_stroke
            out.append(f"leg {i} length {lengths[i]:.4f} m below min {lo:.4f} m")
    for j in range(12):
        if angles[j] > angle_limits[j]:
            kind = "universal" if j < 6 else "spherical"
            out.append(
                f"leg {j % 6} {kind} joint angle {math.degrees(angles[j]):.1f} deg"
                f" above limit {math.degrees(angle_limits[j] - _SLACK):.1f} deg"
            )
    if ic < min_ic:
        out.append(f"near-singular: 1/cond {ic:.3g} below {min_ic:.3g}")
    return tuple(out)


def require_reachable(geometry: StewartGeometry, p, R, margin: float = 0.0) -> Reachability:
    """:func:`check_pose`, raising UnreachablePoseError listing every reason when unreachable."""
    result = check_pose(geometry, p, R, margin)
    if not result.reachable:
        raise UnreachablePoseError("pose unreachable: " + "; ".join(result.reasons), result.reasons)
    return result


def check_pose6(geometry: StewartGeometry, pose6, margin: float = 0.0) -> Reachability:
    """:func:`check_pose` of the 6-vector [x, y, z, rx, ry, rz] [m, rad] (R = Rz Ry Rx)."""
    return check_pose(geometry, *pose_to_matrix(pose6), margin)


def require_reachable6(geometry: StewartGeometry, pose6, margin: float = 0.0) -> Reachability:
    """:func:`require_reachable` of the 6-vector [x, y, z, rx, ry, rz] [m, rad]."""
    return require_reachable(geometry, *pose_to_matrix(pose6), margin)


# -- workspace along single axes ---------------------------------------------------------------
@dataclass(frozen=True)
class AxisRange:
    """Travel along one pose coordinate from a start pose, the others held.

    Attributes:
        axis: "X", "Y", "Z" (travel [m]) or "RX", "RY", "RZ" (travel [rad]).
        lower, upper: the reachable interval of the offset (lower <= 0 <= upper), to ``tol``.
        lower_reasons, upper_reasons: what stops the travel just past each end (empty if the
            search span was reached first).
    """

    axis: str
    lower: float
    upper: float
    lower_reasons: tuple[str, ...]
    upper_reasons: tuple[str, ...]


def axis_ranges(
    geometry: StewartGeometry,
    pose6=None,
    margin: float = 0.0,
    tol: float = 1e-7,
    span: tuple[float, float] = (0.5, 1.5),
) -> tuple[AxisRange, ...]:
    """Max +- travel of each coordinate of [x, y, z, rx, ry, rz] alone from ``pose6``.

    Starts at ``pose6`` (default: home) and bisects :func:`check_pose6` along each coordinate
    and sign up to ``span`` = (translation [m], rotation [rad]), to ``tol`` [m or rad].
    Assumes the reachable set along each line is an interval (true for this workspace).
    Rotations change one rpy angle, i.e. turn about the platform frame origin.
    """
    home = np.concatenate((geometry.home_position, np.zeros(3)))
    start = home if pose6 is None else np.asarray(pose6, dtype=float)
    if start.shape != (6,) or not np.all(np.isfinite(start)):
        raise RobotError("pose6 must be a finite (6,) vector")
    if not (tol > 0.0 and min(span) > 0.0):
        raise RobotError("tol and span must be positive")
    require_reachable6(geometry, start, margin)
    out = []
    for k, axis in enumerate(AXES):
        ends = []
        for sign in (-1.0, 1.0):
            direction = np.zeros(6)
            direction[k] = sign
            ends.append(_bisect(geometry, start, direction, span[k >= 3], margin, tol))
        (lo, lo_reasons), (hi, hi_reasons) = ends
        out.append(AxisRange(axis, -lo, hi, lo_reasons, hi_reasons))
    return tuple(out)


def _bisect(geometry, start, direction, span, margin, tol):
    far = check_pose6(geometry, start + span * direction, margin)
    if far.reachable:
        return span, ()
    good, bad, reasons = 0.0, span, far.reasons
    while bad - good > tol:
        mid = 0.5 * (good + bad)
        result = check_pose6(geometry, start + mid * direction, margin)
        if result.reachable:
            good = mid
        else:
            bad, reasons = mid, result.reasons
    return good, reasons


def sample_reachable(
    geometry: StewartGeometry,
    rng: np.random.Generator,
    count: int,
    margin: float = 0.0,
    max_tries: int = 1_000_000,
) -> np.ndarray:
    """``count`` poses [x, y, z, rx, ry, rz] drawn uniformly from the reachable workspace.

    Rejection sampling from the box spanned by :func:`axis_ranges` around home (the workspace
    is smaller than that box: about 3 % of draws are kept). Returns shape (count, 6).
    """
    if not isinstance(rng, np.random.Generator):
        raise RobotError("rng must be a numpy Generator (seeded by the caller)")
    ranges = axis_ranges(geometry, margin=margin, tol=1e-4)
    home = np.concatenate((geometry.home_position, np.zeros(3)))
    lo = home + np.array([a.lower for a in ranges])
    hi = home + np.array([a.upper for a in ranges])
    out: list[np.ndarray] = []
    tries = 0
    while len(out) < count and tries < max_tries:
        tries += 1
        pose6 = rng.uniform(lo, hi)
        if check_pose6(geometry, pose6, margin).reachable:
            out.append(pose6)
    if len(out) < count:
        raise RobotError(f"found only {len(out)} of {count} reachable poses in {tries} draws")
    return np.array(out).reshape(count, 6)
