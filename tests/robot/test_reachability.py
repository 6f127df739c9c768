"""Reachability: every axis refused beyond its limit for the right reason, margins, singularity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot import kinematics as kin
from robot import reachability as rc
from robot.errors import RobotError, UnreachablePoseError
from robot.geometry import StewartGeometry

G = StewartGeometry()
HOME6 = np.r_[G.home_position, 0.0, 0.0, 0.0]
# horizontal distance from each base joint to its platform joint at home [m] (all equal)
DH = math.sqrt(G.home_leg_lengths[0] ** 2 - G.nominal_height**2)


@pytest.fixture(scope="module")
def ranges() -> dict[str, rc.AxisRange]:
    return {a.axis: a for a in rc.axis_ranges(G, tol=1e-9)}


def _kinds(reasons) -> set[str]:
    kinds = set()
    for r in reasons:
        if "length" in r:
            kinds.add("stroke")
        elif "universal joint angle" in r:
            kinds.add("universal")
        elif "spherical joint angle" in r:
            kinds.add("spherical")
        elif r.startswith("near-singular"):
            kinds.add("conditioning")
        else:
            kinds.add(r)
    return kinds


def _offset(axis: str, value: float) -> np.ndarray:
    pose6 = HOME6.copy()
    pose6[rc.AXES.index(axis)] += value
    return pose6


def test_home_is_reachable_with_the_expected_numbers():
    result = rc.check_pose(G, G.home_position, np.eye(3))
    assert result.reachable and result.reasons == ()
    np.testing.assert_allclose(result.lengths, G.home_leg_lengths, atol=1e-15)
    np.testing.assert_allclose(result.stroke_usage, 0.0, atol=1e-14)
    home_angle = math.atan2(DH, G.nominal_height)  # every leg leans the same way by symmetry
    np.testing.assert_allclose(result.universal_angles, home_angle, atol=1e-12)
    np.testing.assert_allclose(result.spherical_angles, home_angle, atol=1e-12)
    assert result.inverse_condition == pytest.approx(
        kin.singularity_measure(G, G.home_position, np.eye(3)), rel=1e-14
    )
    assert result.inverse_condition > G.min_inverse_condition


def test_joint_angles_are_between_leg_and_base_or_platform_normal():
    p, R = kin.pose_to_matrix([0.03, -0.02, 0.68, 0.1, -0.15, 0.2])
    result = rc.check_pose(G, p, R)
    d = kin.leg_vectors(G, p, R)
    for normal, angles in (
        ([0, 0, 1], result.universal_angles),
        (R[:, 2], result.spherical_angles),
    ):
        expected = np.arctan2(np.linalg.norm(np.cross(d, normal), axis=1), d @ normal)
        np.testing.assert_allclose(angles, expected, atol=1e-12)
    # a pure translation keeps the platform normal vertical: both joints see the same angle
    translated = rc.check_pose(G, G.home_position + np.array([0.05, -0.04, 0.02]), np.eye(3))
    np.testing.assert_allclose(translated.universal_angles, translated.spherical_angles, atol=1e-14)


# expected first limit on each axis and sign, from the geometry: heave, sway and surge stretch
# or shorten legs along their own directions (stroke); twist about Z stretches every other leg
# (stroke, at 36.5 deg of lean, before the 40 deg joints); tilting turns the platform normal
# away from the legs on the rising side (spherical joints)
FIRST_LIMIT = {"X": "stroke", "Y": "stroke", "Z": "stroke", "RX": "spherical", "RY": "spherical"}
FIRST_LIMIT["RZ"] = "stroke"


@pytest.mark.parametrize("axis", rc.AXES)
@pytest.mark.parametrize("sign", (-1.0, 1.0))
def test_every_axis_is_refused_beyond_its_limit_for_the_right_reason(axis, sign, ranges):
    limit = ranges[axis].upper if sign > 0 else -ranges[axis].lower
    assert 0.05 < limit < 1.0  # finite travel both ways on every axis [m or rad]
    reasons = ranges[axis].upper_reasons if sign > 0 else ranges[axis].lower_reasons
    assert _kinds(reasons) == {FIRST_LIMIT[axis]}
    assert rc.check_pose6(G, _offset(axis, sign * (limit - 1e-6))).reachable
    for factor in (1.01, 1.5):  # just past the limit, and far past it
        result = rc.check_pose6(G, _offset(axis, sign * factor * limit))
        assert not result.reachable
        assert FIRST_LIMIT[axis] in _kinds(result.reasons)


def test_heave_and_twist_limits_match_closed_form(ranges):
    """Heave changes all legs alike: l^2 = DH^2 + z^2. Twist by t about Z gives
    l^2 = h^2 + rb^2 + rp^2 - 2 rb rp cos(t + phi_p - phi_b) for each leg."""
    h = G.nominal_height
    assert ranges["Z"].upper == pytest.approx(
        math.sqrt(G.leg_length_max[0] ** 2 - DH**2) - h, abs=1e-8
    )
    assert ranges["Z"].lower == pytest.approx(
        math.sqrt(G.leg_length_min[0] ** 2 - DH**2) - h, abs=1e-8
    )
    rb, rp = G.base_radius, G.platform_radius
    gap = G.platform_angles_rad[1] - G.base_angles_rad[1]  # leg 1 leads the twist
    t_max = math.acos((h**2 + rb**2 + rp**2 - G.leg_length_max[1] ** 2) / (2 * rb * rp)) - gap
    assert ranges["RZ"].upper == pytest.approx(t_max, abs=1e-8)
    assert ranges["RZ"].lower == pytest.approx(-t_max, abs=1e-8)  # mirror symmetry
    assert {r.split()[1] for r in ranges["RZ"].upper_reasons} == {"1", "3", "5"}
    assert {r.split()[1] for r in ranges["RZ"].lower_reasons} == {"0", "2", "4"}
    # heave reaches the stroke ends exactly: usage +-1
    top = rc.check_pose6(G, _offset("Z", ranges["Z"].upper))
    np.testing.assert_allclose(top.stroke_usage, 1.0, atol=1e-7)
    bottom = rc.check_pose6(G, _offset("Z", ranges["Z"].lower))
    np.testing.assert_allclose(bottom.stroke_usage, -1.0, atol=1e-7)


def test_mirror_symmetry_in_y(ranges):
    """The layout is symmetric about the XZ plane: Y, RX and RZ travel is symmetric."""
    for axis in ("Y", "RX", "RZ"):
        assert ranges[axis].lower == pytest.approx(-ranges[axis].upper, abs=1e-8)


def test_universal_joint_limit_binds_when_the_stroke_is_long():
    long_stroke = StewartGeometry(stroke=0.8)
    result = rc.check_pose6(long_stroke, _offset("X", 0.4))
    assert _kinds(result.reasons) == {"universal", "spherical"}  # parallel platform: equal
    assert any("universal joint angle" in r and "above limit 40.0 deg" in r for r in result.reasons)


def test_margin_tightens_every_limit(ranges):
    near = _offset("X", 0.9 * ranges["X"].upper)
    assert rc.check_pose6(G, near).reachable
    tight = rc.check_pose6(G, near, margin=0.2)
    assert not tight.reachable
    tight_max = G.home_leg_lengths[0] + 0.8 * 0.5 * G.stroke
    stroke_reasons = [r for r in tight.reasons if "length" in r]
    assert stroke_reasons and all(f"above max {tight_max:.4f} m" in r for r in stroke_reasons)
    tilt = _offset("RX", 0.9 * ranges["RX"].upper)
    assert rc.check_pose6(G, tilt).reachable
    assert "above limit 32.0 deg" in " ".join(rc.check_pose6(G, tilt, margin=0.2).reasons)
    narrowed = {a.axis: a for a in rc.axis_ranges(G, margin=0.2, tol=1e-9)}
    for axis in rc.AXES:
        assert (
            ranges[axis].lower
            < narrowed[axis].lower
            < 0.0
            < narrowed[axis].upper
            < ranges[axis].upper
        )
    h = G.nominal_height
    z_top = math.sqrt((G.home_leg_lengths[0] + 0.8 * 0.5 * G.stroke) ** 2 - DH**2) - h
    assert narrowed["Z"].upper == pytest.approx(z_top, abs=1e-8)
    for bad in (-0.1, 1.0, math.nan, "0.1"):
        with pytest.raises(RobotError):
            rc.check_pose(G, G.home_position, np.eye(3), margin=bad)


def test_near_singular_twist_is_flagged():
    """Turned ~90 deg about Z, the legs line up into the classic singularity."""
    result = rc.check_pose6(G, _offset("RZ", math.radians(89.0)))
    assert result.inverse_condition < G.min_inverse_condition
    assert "conditioning" in _kinds(result.reasons)
    assert any(r.startswith("near-singular: 1/cond 0.00") for r in result.reasons)
    # with stroke and joints wide open only the conditioning refuses it
    wide = StewartGeometry(stroke=1.0, universal_limit_deg=89.0, spherical_limit_deg=89.0)
    assert _kinds(rc.check_pose6(wide, _offset("RZ", math.radians(88.0))).reasons) == {
        "conditioning"
    }
    assert rc.check_pose6(wide, _offset("RZ", math.radians(80.0))).reachable
    # and the margin raises the conditioning threshold
    assert not rc.check_pose6(wide, _offset("RZ", math.radians(80.0)), margin=0.6).reachable


@pytest.mark.parametrize(
    "p, R",
    [
        ([math.nan, 0.0, 0.65], np.eye(3)),
        ([0.0, 0.0, math.inf], np.eye(3)),
        ([0.0, 0.0, 0.65], np.diag([1.0, 1.0, math.nan])),
        ([0.0, 0.0, 0.65], np.full((3, 3), -math.inf)),
    ],
)
def test_non_finite_pose_is_refused(p, R):
    result = rc.check_pose(G, p, R)
    assert not result.reachable and result.reasons == ("non-finite pose",)
    assert np.all(np.isnan(result.lengths))
    with pytest.raises(UnreachablePoseError) as info:
        rc.require_reachable(G, p, R)
    assert info.value.reasons == ("non-finite pose",)


def test_non_rotation_matrix_is_refused():
    result = rc.check_pose(G, G.home_position, 1.01 * np.eye(3))
    assert not result.reachable
    assert result.reasons[0].startswith("rotation matrix not orthonormal")
    with pytest.raises(RobotError):
        rc.check_pose(G, G.home_position, np.eye(2))


def test_require_reachable_lists_every_reason():
    pose6 = _offset("RY", 0.5)
    result = rc.check_pose6(G, pose6)
    assert len(result.reasons) > 2
    with pytest.raises(UnreachablePoseError) as info:
        rc.require_reachable6(G, pose6)
    assert info.value.reasons == result.reasons
    for reason in result.reasons:
        assert reason in str(info.value)
    ok = rc.require_reachable(G, G.home_position, np.eye(3))
    assert ok.reachable


def test_axis_ranges_around_a_working_pose_and_bad_starts():
    work = HOME6 + np.array([0.0, 0.05, 0.02, 0.0, 0.0, 0.0])
    for k, r in enumerate(rc.axis_ranges(G, work, tol=1e-6)):
        e = np.eye(6)[k]
        assert r.lower < 0.0 < r.upper
        assert rc.check_pose6(G, work + r.upper * e).reachable
        assert rc.check_pose6(G, work + r.lower * e).reachable
        assert not rc.check_pose6(G, work + (r.upper + 1e-5) * e).reachable
        assert not rc.check_pose6(G, work + (r.lower - 1e-5) * e).reachable
    with pytest.raises(UnreachablePoseError):
        rc.axis_ranges(G, _offset("Z", 0.5))
    with pytest.raises(RobotError):
        rc.axis_ranges(G, [0.0] * 5)


def test_sample_reachable_is_seeded_and_reachable():
    a = rc.sample_reachable(G, np.random.default_rng(5), 20)
    b = rc.sample_reachable(G, np.random.default_rng(5), 20)
    np.testing.assert_array_equal(a, b)
    assert all(rc.check_pose6(G, x).reachable for x in a)
    assert np.ptp(a, axis=0).min() > 0.02  # spread over every coordinate
