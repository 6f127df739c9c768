"""Compiled kinematics kernels against the numpy reference of robot.kinematics and
robot.reachability, and the leg rates they give against finite differences of the lengths.
(The whole compiled leg reference against app.upper.reference.leg_reference_numpy:
tests/app/test_reference.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot import kinematics as kin
from robot import kinematics_kernel as kk
from robot import reachability as rc
from robot.errors import RobotError
from robot.geometry import StewartGeometry

G = StewartGeometry()
GEO = kk.geometry_vector(G)
HOME6 = np.r_[G.home_position, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def poses() -> np.ndarray:
    """300 seeded platform poses [x, y, z, rx, ry, rz] drawn from the reachable workspace."""
    return rc.sample_reachable(G, np.random.default_rng(20250117), 300)


def _face6(pose6: np.ndarray) -> np.ndarray:
    """The end-face 6-vector of the platform pose (same rpy, face centre position)."""
    p, R = kin.pose_to_matrix(pose6)
    return np.r_[p + R @ G.face_in_platform, pose6[3:]]


def _motion(rng: np.random.Generator, offset: bool = True):
    """Planned face rates and accelerations, and an admittance offset with its rates (6,) each."""
    face_d_dot = np.r_[rng.normal(scale=0.05, size=3), rng.normal(scale=0.2, size=3)]
    face_d_ddot = np.r_[rng.normal(scale=0.5, size=3), rng.normal(scale=2.0, size=3)]
    scale = 1.0 if offset else 0.0
    x_e = scale * np.r_[rng.normal(scale=3e-3, size=3), rng.normal(scale=0.02, size=3)]
    x_e_dot = scale * rng.normal(scale=0.01, size=6)
    x_e_ddot = scale * rng.normal(scale=0.1, size=6)
    return face_d_dot, face_d_ddot, x_e, x_e_dot, x_e_ddot


def test_geometry_vector_packs_the_geometry_once():
    np.testing.assert_array_equal(GEO[kk.GEO_BASE : kk.GEO_BASE + 18], G.base_points.ravel())
    np.testing.assert_array_equal(
        GEO[kk.GEO_PLATFORM : kk.GEO_PLATFORM + 18], G.platform_points.ravel()
    )
    np.testing.assert_array_equal(GEO[kk.GEO_HOME : kk.GEO_HOME + 6], G.home_leg_lengths)
    np.testing.assert_array_equal(GEO[kk.GEO_FACE : kk.GEO_FACE + 3], G.face_in_platform)
    assert GEO[kk.GEO_HALF_STROKE] == 0.5 * G.stroke
    assert GEO[kk.GEO_CHAR_LENGTH] == G.platform_radius
    assert GEO.shape == (kk.GEO_SIZE,) and not GEO.flags.writeable
    assert kk.geometry_vector(G) is kk.geometry_vector(G)  # cached (the cache may have been
    # cleared since GEO was made: other tests build many geometries)
    other = StewartGeometry(stroke=0.3)  # equal-valued geometries are distinct objects
    assert kk.geometry_vector(other)[kk.GEO_HALF_STROKE] == 0.15
    with pytest.raises(RobotError):
        kk.geometry_vector("not a geometry")


def test_ik_jacobian_and_its_rate_match_numpy(poses):
    rng = np.random.default_rng(1)
    worst = dict.fromkeys(("lengths", "J", "J_dot", "rates", "accelerations"), 0.0)
    for pose6 in poses:
        p, R = kin.pose_to_matrix(pose6)
        v, w, a, w_dot = (rng.normal(scale=s, size=3) for s in (0.1, 0.3, 1.0, 3.0))
        lengths, J = kk.ik_jacobian(GEO, p, R)
        l_ref, J_ref = kin.inverse_kinematics_with_jacobian(G, p, R)
        jd = kk.jacobian_dot(GEO, p, R, v, w)
        rates, acc = kk.leg_rates_accelerations(GEO, p, R, v, w, a, w_dot)
        # rates and accelerations against the closed forms n . s' and
        # n . s'' + (|s'|^2 - l'^2) / l (independent of J_dot)
        for name, got, ref in (
            ("lengths", lengths, l_ref),
            ("J", J, J_ref),
            ("J_dot", jd, kin.jacobian_dot(G, p, R, v, w)),
            ("rates", rates, kin.leg_rates(G, p, R, v, w)),
            ("accelerations", acc, kin.leg_accelerations(G, p, R, v, w, a, w_dot)),
        ):
            worst[name] = max(worst[name], float(np.abs(got - ref).max()))
    assert worst["lengths"] <= 1e-15 and worst["J"] <= 1e-15 and worst["J_dot"] <= 1e-14
    assert worst["rates"] <= 1e-15 and worst["accelerations"] <= 1e-13


def test_face_reference_is_the_planned_pose_plus_the_offset():
    """Zero offset: the platform sits where the planned face asks (R = Rz Ry Rx); a pure
    rotational offset turns the platform about the face centre, which stays put."""
    face_d = _face6(HOME6 + np.array([0.02, -0.01, 0.03, 0.05, -0.04, 0.1]))
    zero = np.zeros(6)
    p, R, face, *_ = kk.unpack_reference(
        kk.face_reference(GEO, face_d, zero, zero, zero, zero, zero)
    )
    p_d, R_d = kin.pose_to_matrix(face_d)
    np.testing.assert_allclose(R, R_d, rtol=0, atol=1e-16)
    np.testing.assert_allclose(p + R @ G.face_in_platform, p_d, rtol=0, atol=1e-16)
    np.testing.assert_array_equal(face, face_d)
    x_e = np.r_[0.0, 0.0, 0.0, 0.01, -0.02, 0.03]
    p2, R2, *_ = kk.unpack_reference(kk.face_reference(GEO, face_d, zero, zero, x_e, zero, zero))
    np.testing.assert_allclose(R2, kin.so3_exp(x_e[3:]) @ R_d, rtol=0, atol=1e-16)
    np.testing.assert_allclose(p2 + R2 @ G.face_in_platform, p_d, rtol=0, atol=1e-15)


def test_face_reference_rates_are_derivatives_of_the_lengths():
    """Along face_d(t) = f0 + t f1 + t^2/2 f2 (rpy and their rates) with a translating offset,
    l' and l'' are the time derivatives of l(t) (central differences, h = 1e-4 s); with all
    three rpy angles turning, w_dot needs E' rpy' (it was once left out: 0.02 m/s^2 off)."""
    rng = np.random.default_rng(3)
    h = 1e-4
    for _ in range(20):
        f0 = _face6(HOME6 + np.r_[rng.normal(scale=0.02, size=3), rng.normal(scale=0.05, size=3)])
        f1, f2, e0, e1, e2 = _motion(rng)
        e0[3:], e1[3:], e2[3:] = 0.0, 0.0, 0.0  # w_c = w_d + x_e_rot' is exact only then
        assert np.abs(kin.rpy_rate_matrix_dot(f0[3:], f1[3:]) @ f1[3:]).max() > 1e-3

        def at(t, f0=f0, f1=f1, f2=f2, e0=e0, e1=e1, e2=e2):
            face = f0 + t * f1 + 0.5 * t * t * f2
            x_e = e0 + t * e1 + 0.5 * t * t * e2
            return kk.face_reference(GEO, face, f1 + t * f2, f2, x_e, e1 + t * e2, e2)

        l_m, l_0, l_p = (at(t)[kk.REF_LENGTHS : kk.REF_LENGTHS + 6] for t in (-h, 0.0, h))
        out = at(0.0)
        rates = out[kk.REF_RATES : kk.REF_RATES + 6]
        acc = out[kk.REF_ACCELERATIONS : kk.REF_ACCELERATIONS + 6]
        np.testing.assert_allclose((l_p - l_m) / (2 * h), rates, rtol=0, atol=1e-8)
        np.testing.assert_allclose((l_p - 2 * l_0 + l_m) / h**2, acc, rtol=0, atol=2e-6)


def test_rpy_rate_matrix_dot_is_the_derivative_of_e():
    rng = np.random.default_rng(8)
    h = 1e-6
    for _ in range(50):
        rpy, rate = rng.normal(scale=0.5, size=3), rng.normal(size=3)
        fd = (kin.rpy_rate_matrix(rpy + h * rate) - kin.rpy_rate_matrix(rpy - h * rate)) / (2 * h)
        np.testing.assert_allclose(kin.rpy_rate_matrix_dot(rpy, rate), fd, rtol=0, atol=1e-9)


def _assert_same_check(a: rc.Reachability, b: rc.Reachability, atol: float = 1e-13) -> float:
    """Equal results (same verdict and reasons, numbers to ``atol``); returns the max deviation."""
    assert a.reachable == b.reachable
    assert a.reasons == b.reasons
    worst = abs(a.inverse_condition - b.inverse_condition)
    for name in ("lengths", "stroke_usage", "universal_angles", "spherical_angles"):
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=name)
        if not np.all(np.isnan(x)):
            worst = max(worst, float(np.abs(x - y).max()))
        assert not x.flags.writeable
    assert worst <= atol
    return worst


def test_check_pose_matches_numpy_on_reachable_poses(poses):
    worst = 0.0
    for k, pose6 in enumerate(poses):
        p, R = kin.pose_to_matrix(pose6)
        margin = (0.0, 0.05, 0.2)[k % 3]
        fast = rc.check_pose(G, p, R, margin)
        assert type(fast.reachable) is bool and type(fast.inverse_condition) is float
        worst = max(worst, _assert_same_check(fast, rc.check_pose_numpy(G, p, R, margin)))
        if margin == 0.0:
            assert fast.reachable
            assert fast.inverse_condition == pytest.approx(
                kin.singularity_measure(G, p, R), rel=1e-14
            )
    assert worst <= 1e-14


def _kinds(reasons) -> set[str]:
    kinds = set()
    for r in reasons:
        for key, kind in (
            ("length", "stroke"),
            ("universal", "universal"),
            ("spherical", "spherical"),
            ("near-singular", "conditioning"),
            ("orthonormal", "orthonormality"),
            ("non-finite", "non-finite"),
        ):
            if key in r:
                kinds.add(kind)
    return kinds


WIDE = StewartGeometry(stroke=1.0, universal_limit_deg=89.0, spherical_limit_deg=89.0)
LONG = StewartGeometry(stroke=0.8)


def _offset(axis: str, value: float) -> np.ndarray:
    pose6 = HOME6.copy()
    pose6[rc.AXES.index(axis)] += value
    return pose6


@pytest.mark.parametrize(
    "geometry, pose6, R, kinds",
    [
        (G, _offset("Z", 0.2), None, {"stroke"}),
        (G, _offset("Z", -0.2), None, {"stroke"}),
        (LONG, _offset("X", 0.4), None, {"universal", "spherical"}),
        (G, _offset("RX", 0.35), None, {"spherical"}),
        (WIDE, _offset("RZ", math.radians(88.0)), None, {"conditioning"}),
        (G, _offset("RZ", 1.55), None, {"stroke", "universal", "spherical", "conditioning"}),
        (G, HOME6, 1.01 * np.eye(3), {"orthonormality"}),
        (G, HOME6, np.diag([1.0, 1.0, math.nan]), {"non-finite"}),
        (G, _offset("X", math.inf), None, {"non-finite"}),
    ],
)
def test_check_pose_matches_numpy_on_each_kind_of_refusal(geometry, pose6, R, kinds):
    p, R_pose = kin.pose_to_matrix(np.asarray(pose6, dtype=float))
    R = R_pose if R is None else R
    for margin in (0.0, 0.1):
        fast = rc.check_pose(geometry, p, R, margin)
        assert not fast.reachable
        assert kinds <= _kinds(fast.reasons)
        if margin == 0.0:
            assert _kinds(fast.reasons) == kinds
        _assert_same_check(fast, rc.check_pose_numpy(geometry, p, R, margin))


def test_check_pose_matches_numpy_across_a_wide_box():
    """Random poses well beyond the workspace: every mix of reasons, same as numpy."""
    rng = np.random.default_rng(5)
    seen: set[str] = set()
    for k in range(400):
        pose6 = HOME6 + rng.uniform(-1.0, 1.0, 6) * [0.3, 0.3, 0.25, 0.8, 0.8, 1.6]
        p, R = kin.pose_to_matrix(pose6)
        margin = (0.0, 0.3)[k % 2]
        fast = rc.check_pose(G, p, R, margin)
        _assert_same_check(fast, rc.check_pose_numpy(G, p, R, margin))
        seen |= _kinds(fast.reasons)
    assert seen == {"stroke", "universal", "spherical", "conditioning"}


def test_check_pose_normalises_its_inputs():
    """Lists, read-only, strided and Fortran-ordered arrays give the plain result; bad shapes
    and margins raise RobotError."""
    p, R = kin.pose_to_matrix(HOME6 + np.array([0.01, -0.02, 0.03, 0.05, 0.02, -0.1]))
    plain = rc.check_pose(G, p.copy(), R.copy())
    frozen_p, frozen_R = p.copy(), R.copy()
    frozen_p.flags.writeable = frozen_R.flags.writeable = False
    strided_p = np.repeat(p, 2)[::2]
    for args in (
        (p.tolist(), R.tolist()),
        (frozen_p, frozen_R),
        (strided_p, np.asfortranarray(R)),
    ):
        rc.check_pose(G, HOME6[:3], np.eye(3))  # a different pose in between: no cache hit
        _assert_same_check(rc.check_pose(G, *args), plain, atol=0.0)
    for bad_p, bad_R in ((np.zeros(2), R), (p, np.eye(4)), (p, R.ravel())):
        with pytest.raises(RobotError):
            rc.check_pose(G, bad_p, bad_R)
    with pytest.raises(RobotError):
        rc.check_pose(G, p, R, margin=1.0)


def test_kernel_arrays_are_normalised_once():
    x = np.linspace(0.0, 1.0, 6)
    assert kk.as_kernel_array(x, (6,), "x") is x  # already C-contiguous writable float64
    frozen = x.copy()
    frozen.flags.writeable = False
    for value in (frozen, x.tolist(), np.arange(6), np.repeat(x, 2)[::2]):
        got = kk.as_kernel_array(value, (6,), "x")
        assert got.dtype == np.float64 and got.flags.carray
        np.testing.assert_array_equal(got, np.asarray(value, dtype=float))
    for bad in (np.zeros(5), np.zeros((6, 1)), 1.0):
        with pytest.raises(RobotError, match="x must have shape"):
            kk.as_kernel_array(bad, (6,), "x")


def test_singular_value_ratio_matches_lapack():
    """The Jacobi ratio sigma_min / sigma_max against np.linalg.svd (LAPACK): seeded 6 x 6
    matrices with condition numbers from 1 to 1e8 (U diag(s) V^T), a rank-deficient one and
    tall ones; relative agreement to round-off amplified by the conditioning."""
    rng = np.random.default_rng(11)
    for k in range(400):
        m = 6 if k % 4 else 9
        U, _ = np.linalg.qr(rng.standard_normal((m, 6)))
        V, _ = np.linalg.qr(rng.standard_normal((6, 6)))
        cond = 10.0 ** rng.uniform(0.0, 8.0)
        s = np.sort(np.geomspace(1.0, 1.0 / cond, 6) * rng.uniform(0.5, 2.0, 6))[::-1]
        A = (U * s) @ V.T * 10.0 ** rng.uniform(-3, 3)
        ref = np.linalg.svd(A, compute_uv=False)
        got = kk.singular_value_ratio(A.copy())
        assert got == pytest.approx(ref[-1] / ref[0], rel=1e-15 * (ref[0] / ref[-1]) + 1e-14)
    singular = rng.standard_normal((6, 6))
    singular[:, 5] = singular[:, 0] - 2.0 * singular[:, 3]  # rank 5
    assert kk.singular_value_ratio(singular.copy()) < 1e-14


def test_singular_value_ratio_at_any_scale():
    """The ratio is scale-free: the same to round-off from 1e-170 to 1e300 times a matrix (no
    sum of squares overflows or underflows); 0 for a zero matrix, NaN for a non-finite one."""
    rng = np.random.default_rng(12)
    A = rng.standard_normal((6, 6))
    ref = np.linalg.svd(A, compute_uv=False)
    for scale in (1e-170, 1e-77, 1.0, 1e77, 1e150, 1e300):
        assert kk.singular_value_ratio(A * scale) == pytest.approx(ref[-1] / ref[0], rel=1e-13)
    assert kk.singular_value_ratio(np.zeros((6, 6))) == 0.0
    bad = A.copy()
    bad[2, 3] = np.nan
    assert math.isnan(kk.singular_value_ratio(bad))
    bad[2, 3] = np.inf
    assert math.isnan(kk.singular_value_ratio(bad))
