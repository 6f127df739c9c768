"""StewartGeometry: validation, derived joint points and their symmetry, payload inertia."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import trimesh

from robot.errors import GeometryError
from robot.geometry import (
    PAPER_LOAD_MASS_KG,
    StewartGeometry,
    cuboid_inertia,
    cylinder_inertia,
)

G = StewartGeometry()
VECTOR_FIELDS = ("payload_size", "payload_com_in_sensor", "face_in_sensor")
SCALAR_FIELDS = tuple(
    f.name for f in dataclasses.fields(StewartGeometry) if f.name not in VECTOR_FIELDS
)


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# -- validation ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", SCALAR_FIELDS)
@pytest.mark.parametrize("bad", (math.nan, math.inf, -math.inf, 0.0, -1.0, "1.0", None))
def test_every_scalar_must_be_finite_and_positive(name, bad):
    with pytest.raises(GeometryError):
        StewartGeometry(**{name: bad})


@pytest.mark.parametrize("name", VECTOR_FIELDS)
@pytest.mark.parametrize(
    "bad", ((0.1, 0.2), (0.1, 0.2, 0.3, 0.4), (0.1, math.nan, 0.3), (math.inf, 0.2, 0.3))
)
def test_vectors_must_be_finite_3_vectors(name, bad):
    with pytest.raises(GeometryError):
        StewartGeometry(**{name: bad})


@pytest.mark.parametrize("bad", ((0.0, 0.6, 0.36), (0.36, -0.6, 0.36)))
def test_payload_size_must_be_positive(bad):
    with pytest.raises(GeometryError):
        StewartGeometry(payload_size=bad)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"base_pair_half_angle_deg": 60.0},  # pairs would overlap their neighbours
        {"platform_pair_half_angle_deg": 75.0},
        {"universal_limit_deg": 90.0},
        {"spherical_limit_deg": 120.0},
        {"min_inverse_condition": 1.0},  # 1/cond(J) <= 1 always
        {"stroke": 2.0 * G.home_leg_lengths[0]},  # legs would shrink to zero length
        {"cylinder_com": G.cylinder_length},
        {"rod_com": 0.5},
        {"sensor_height": G.plate_thickness},  # the flange would sit inside the plate
    ],
)
def test_inconsistent_values_are_refused(kwargs):
    with pytest.raises(GeometryError):
        StewartGeometry(**kwargs)


def test_geometry_is_frozen_and_vectors_are_normalised_to_tuples():
    with pytest.raises(dataclasses.FrozenInstanceError):
        G.stroke = 0.3  # type: ignore[misc]
    g = StewartGeometry(payload_size=np.array([0.36, 0.6, 0.36]))
    assert g.payload_size == (0.36, 0.6, 0.36) and isinstance(g.payload_size[0], float)
    assert hash(g) == hash(G) and g == G


# -- derived points ------------------------------------------------------------------------------
def test_six_legs_on_their_circles():
    assert G.base_points.shape == (6, 3) and G.platform_points.shape == (6, 3)
    np.testing.assert_allclose(
        np.linalg.norm(G.base_points[:, :2], axis=1), G.base_radius, atol=1e-15
    )
    np.testing.assert_allclose(
        np.linalg.norm(G.platform_points[:, :2], axis=1), G.platform_radius, atol=1e-15
    )
    np.testing.assert_array_equal(G.base_points[:, 2], 0.0)
    np.testing.assert_array_equal(G.platform_points[:, 2], 0.0)
    np.testing.assert_allclose(
        G.platform_points_home, G.platform_points + np.array([0, 0, G.nominal_height])
    )
    # pairs 2 * half angle apart, pair centres 120 deg apart
    base_deg = np.degrees(G.base_angles_rad)
    np.testing.assert_allclose(base_deg[1::2] - base_deg[::2], 2 * G.base_pair_half_angle_deg)
    np.testing.assert_allclose(0.5 * (base_deg[1::2] + base_deg[::2]), [0, 120, 240], atol=1e-12)
    plat_deg = np.degrees(G.platform_angles_rad)
    np.testing.assert_allclose(0.5 * (plat_deg[1:5:2] + plat_deg[2:6:2]), [60, 180], atol=1e-12)


def test_home_lengths_equal_and_in_closed_form():
    """|b - a|^2 = rb^2 + rp^2 - 2 rb rp cos(30 deg) for every leg (base pair at +-15 deg,
    platform joints at +-45 deg), so l0^2 = h^2 + that."""
    lengths = G.home_leg_lengths
    assert lengths.shape == (6,)
    np.testing.assert_allclose(lengths, lengths[0], atol=1e-15)
    gap = math.radians(60.0 - G.base_pair_half_angle_deg - G.platform_pair_half_angle_deg)
    rb, rp, h = G.base_radius, G.platform_radius, G.nominal_height
    assert lengths[0] == pytest.approx(
        math.sqrt(h**2 + rb**2 + rp**2 - 2 * rb * rp * math.cos(gap)), abs=1e-15
    )
    np.testing.assert_allclose(G.leg_length_max - G.leg_length_min, G.stroke, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(G.home_leg_directions, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(
        G.home_leg_directions * lengths[:, None], G.platform_points_home - G.base_points, atol=1e-15
    )


def test_layout_has_120_deg_symmetry_and_a_mirror_plane():
    """Rz(120 deg) maps leg i onto leg i + 2; the XZ mirror maps legs 0<->1, 2<->5, 3<->4."""
    rot = _rz(2 * math.pi / 3)
    shift = (np.arange(6) + 2) % 6
    for points in (G.base_points, G.platform_points, G.home_leg_directions):
        np.testing.assert_allclose(points @ rot.T, points[shift], atol=1e-15)
    mirror = np.diag([1.0, -1.0, 1.0])
    swap = [1, 0, 5, 4, 3, 2]
    for points in (G.base_points, G.platform_points, G.home_leg_directions):
        np.testing.assert_allclose(points @ mirror, points[swap], atol=1e-15)


def test_legs_alternate_their_inclination():
    """Each leg leans tangentially toward the neighbouring pair, alternating sign (6-UPS)."""
    d = G.home_leg_directions
    tangent = np.column_stack([-np.sin(G.base_angles_rad), np.cos(G.base_angles_rad), np.zeros(6)])
    lean = np.sum(d * tangent, axis=1)
    np.testing.assert_array_equal(np.sign(lean), [-1, 1, -1, 1, -1, 1])
    np.testing.assert_allclose(np.abs(lean), abs(lean[0]), atol=1e-15)


def test_frames_fixed_to_the_platform():
    np.testing.assert_array_equal(G.sensor_in_platform, [0, 0, G.sensor_height])
    np.testing.assert_allclose(G.face_in_platform, [0.0, 0.30, G.sensor_height + 0.25])
    np.testing.assert_allclose(G.payload_com_in_platform, [0.0, 0.0, G.sensor_height + 0.25])
    # the end face is the +Y end of the segment, half its length ahead of its centre of mass
    np.testing.assert_allclose(
        G.face_in_platform - G.payload_com_in_platform, [0, G.segment_length / 2, 0]
    )


# -- inertia -------------------------------------------------------------------------------------
def test_payload_inertia_matches_the_docstring():
    assert G.payload_mass == PAPER_LOAD_MASS_KG == 52.68
    ixx, iyy, izz = G.payload_inertia
    assert ixx == pytest.approx(2.149, abs=5e-4) and izz == pytest.approx(2.149, abs=5e-4)
    assert iyy == pytest.approx(1.138, abs=5e-4)
    assert ixx == pytest.approx(52.68 * (0.60**2 + 0.36**2) / 12, rel=1e-15)
    assert iyy == pytest.approx(52.68 * (0.36**2 + 0.36**2) / 12, rel=1e-15)


def test_inertia_formulas_against_trimesh_solids():
    """Independent reference: trimesh integrates the inertia of the closed mesh."""
    size, mass = (0.36, 0.60, 0.36), 52.68
    box = trimesh.creation.box(extents=size)
    np.testing.assert_allclose(
        np.diag(box.moment_inertia) * mass / box.volume, cuboid_inertia(mass, size), rtol=1e-12
    )
    cyl = trimesh.creation.cylinder(radius=0.04, height=0.45, sections=512)
    np.testing.assert_allclose(
        np.diag(cyl.moment_inertia) * 3.0 / cyl.volume, cylinder_inertia(3.0, 0.04, 0.45), rtol=1e-4
    )
