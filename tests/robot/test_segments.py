"""Segment / pin / hole geometry, capture range, and the segment meshes."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import trimesh

from robot.errors import GeometryError
from robot.meshes import stl_bytes
from robot.segment_meshes import (
    MESH_FILES,
    fixed_segment_mesh,
    movable_segment_mesh,
    segment_meshes,
    support_mesh,
)
from robot.segments import (
    SegmentGeometry,
    hole_axis,
    hole_centres,
    pin_axis,
    pin_base_centres,
    pin_tip_centres,
    pin_tip_lateral_errors,
    rotation_zyx,
)

G = SegmentGeometry()
DEG = math.radians(1.0)


def test_default_derived_dimensions():
    assert G.n_pins == 6
    np.testing.assert_allclose(G.hole_radius - G.pin_radius, 0.5 * G.clearance)
    np.testing.assert_allclose(G.pin_tip_radius, 0.006 - 0.0075 * math.tan(math.radians(30.0)))
    np.testing.assert_allclose(G.hole_chamfer_depth, G.hole_chamfer_width)  # 45 deg
    np.testing.assert_allclose(G.catch_radius, G.hole_mouth_radius - G.pin_tip_radius)
    assert G.hole_depth >= G.pin_protrusion


@pytest.mark.parametrize(
    "bad",
    [
        {"outer_radius": -0.18},
        {"pin_diameter": math.nan},
        {"clearance": 0.0},  # interference is rejected: docking needs a sliding fit
        {"clearance": -1e-5},
        {"clearance": 0.002},
        {"inner_radius": 0.2},
        {"hole_depth": 0.02},  # shallower than the pin protrusion
        {"pin_chamfer_length": 0.012},  # consumes the whole pin radius at 30 deg
        {"pin_chamfer_angle_deg": 80.0},
        {"pin_circle_radius": 0.175},  # hole mouths off the face annulus
        {"pin_angles_deg": (0.0, 3.0)},  # overlapping holes
        {"pin_angles_deg": ()},
        {"support_axis_height": 0.2},
        {"movable_length": "0.6"},
    ],
)
def test_invalid_geometry_raises(bad):
    with pytest.raises(GeometryError):
        SegmentGeometry(**bad)


def test_pins_and_holes_coincide_when_mated():
    holes, bases, tips = hole_centres(G), pin_base_centres(G), pin_tip_centres(G)
    np.testing.assert_allclose(bases, holes)
    np.testing.assert_allclose(tips - bases, np.tile(pin_axis() * G.pin_protrusion, (6, 1)))
    np.testing.assert_allclose(hole_axis(), pin_axis())  # both point into the movable holes
    np.testing.assert_allclose(np.linalg.norm(holes[:, [0, 2]], axis=1), G.pin_circle_radius)
    assert np.all(holes[:, 1] == 0.0)
    angles = np.degrees(np.arctan2(holes[:, 2], holes[:, 0])) % 360.0
    np.testing.assert_allclose(np.diff(angles), 60.0)
    assert pin_tip_lateral_errors(G, 0, 0, 0, 0, 0).max() < 1e-15


def _lateral_errors_by_intersection(x, z, rx, ry, rz):
    """Independent route: slide the movable face plane along fixed Y until it meets each tip,
    then measure the tip's in-plane distance from the hole centre (fixed-frame coordinates)."""
    R = rotation_zyx(rx, ry, rz)
    n = R @ np.array([0.0, 1.0, 0.0])  # movable face normal
    out = []
    for tip, hole in zip(pin_tip_centres(G), hole_centres(G), strict=True):
        t0 = np.array([x, 0.0, z])
        y = float((tip - t0) @ n) / n[1]  # face plane through t0 + y e_y contains the tip
        hole_f = t0 + np.array([0.0, y, 0.0]) + R @ hole
        d = tip - hole_f
        out.append(np.linalg.norm(d - (d @ n) * n))
    return np.array(out)


def test_worst_case_capture_range_stays_inside_the_catch_radius():
    """+-3 mm in X and Z and +-0.5 deg about X, Y, Z, all at their limits at once."""
    worst = 0.0
    for sx, sz, a, b, c in itertools.product((-1.0, 1.0), repeat=5):
        args = (3e-3 * sx, 3e-3 * sz, 0.5 * DEG * a, 0.5 * DEG * b, 0.5 * DEG * c)
        errs = pin_tip_lateral_errors(G, *args)
        np.testing.assert_allclose(errs, _lateral_errors_by_intersection(*args), atol=1e-12)
        worst = max(worst, errs.max())
    # translation alone: 3 sqrt(2) mm; RY adds up to 0.14 m * 0.5 deg = 1.22 mm tangentially;
    # RX, RZ tilt the face and move the crossing point by only ~r * angle^2
    assert 3e-3 * math.sqrt(2.0) < worst < 3e-3 * math.sqrt(2.0) + 0.14 * 0.5 * DEG + 1e-5
    assert worst < G.catch_radius - 1.5e-3  # >= 1.5 mm of margin
    rng = np.random.default_rng(1)
    for _ in range(200):  # interior of the box never exceeds its corners here
        x, z = rng.uniform(-3e-3, 3e-3, 2)
        rx, ry, rz = rng.uniform(-0.5, 0.5, 3) * DEG
        assert pin_tip_lateral_errors(G, x, z, rx, ry, rz).max() <= worst + 1e-12
    sharp = SegmentGeometry(pin_chamfer_length=1e-3, hole_chamfer_width=0.5e-3)
    assert sharp.catch_radius < worst  # without real lead-ins the same range is not caught


def test_meshes_are_deterministic_bytes(tmp_path):
    a = {name: stl_bytes(mesh) for name, mesh in segment_meshes().items()}
    b = {name: stl_bytes(mesh) for name, mesh in segment_meshes().items()}
    assert sorted(a) == sorted(MESH_FILES)
    for name in MESH_FILES:
        data = a[name]
        assert data == b[name]
        assert len(data) == 84 + 50 * len(segment_meshes()[name].faces)  # binary STL
        (tmp_path / name).write_bytes(data)
        loaded = trimesh.load(tmp_path / name, file_type="stl")
        assert len(loaded.faces) == len(segment_meshes()[name].faces)
    assert stl_bytes(movable_segment_mesh()) == a["movable_segment.stl"]


def _closed(mesh):
    mesh = mesh.copy()
    mesh.merge_vertices()
    assert mesh.is_watertight and mesh.is_winding_consistent
    return mesh


def test_mesh_volumes_match_the_geometry():
    n_tube = 96  # tube tessellation of the defaults
    ring = 0.5 * n_tube * math.sin(2 * math.pi / n_tube) * (G.outer_radius**2 - G.inner_radius**2)
    rh, rm, ch, depth = G.hole_radius, G.hole_mouth_radius, G.hole_chamfer_depth, G.hole_depth
    hole = math.pi * rh**2 * (depth - ch) + math.pi * ch / 3 * (rm**2 + rm * rh + rh**2)
    movable = _closed(movable_segment_mesh())
    removed = ring * G.movable_length - movable.volume
    np.testing.assert_allclose(removed, 6 * hole, rtol=0.02)  # polygonal holes
    rp, rt, lc = G.pin_radius, G.pin_tip_radius, G.pin_chamfer_length
    poly = 0.5 * 24 * math.sin(2 * math.pi / 24)
    anchor = 0.01  # pins are drawn 10 mm into the fixed segment
    pin = poly * (rp**2 * (G.pin_protrusion - lc + anchor) + lc / 3 * (rp**2 + rp * rt + rt**2))
    fixed = _closed(fixed_segment_mesh())
    np.testing.assert_allclose(fixed.volume, ring * G.fixed_length + 6 * pin, rtol=1e-9)
    assert _closed(support_mesh()).volume > 0.0


def test_mesh_placement_in_face_frames():
    mov, fix, sup = movable_segment_mesh(), fixed_segment_mesh(), support_mesh()
    np.testing.assert_allclose(mov.bounds, [[-0.18, -G.movable_length, -0.18], [0.18, 0.0, 0.18]])
    np.testing.assert_allclose(fix.bounds, [[-0.18, -G.pin_protrusion, -0.18], [0.18, 0.6, 0.18]])
    # the movable end face (y = 0) faces +Y, the fixed one -Y
    at_face = np.abs(mov.triangles_center[:, 1]) < 1e-12
    assert at_face.sum() > 100 and np.all(mov.face_normals[at_face, 1] > 0.999)
    ring = (np.abs(fix.triangles_center[:, 1]) < 1e-12) & (
        np.linalg.norm(fix.triangles_center[:, [0, 2]], axis=1) > G.inner_radius
    )
    assert np.all(fix.face_normals[ring, 1] < -0.999)
    # pin tip flats sit at the tip centres; hole bottoms below the hole centres
    tips = fix.vertices[np.abs(fix.vertices[:, 1] + G.pin_protrusion) < 1e-12]
    for c in pin_tip_centres(G):
        near = np.linalg.norm(tips - c, axis=1)
        assert near.min() < 1e-12 and np.isclose(np.sort(near)[1], G.pin_tip_radius)
    bottoms = mov.vertices[np.abs(mov.vertices[:, 1] + G.hole_depth) < 1e-12]
    for c in hole_centres(G):
        assert np.linalg.norm(bottoms - (c - [0, G.hole_depth, 0]), axis=1).min() < 1e-12
    np.testing.assert_allclose(sup.bounds[0, 2], -G.support_axis_height)
    assert sup.bounds[1, 2] < -G.outer_radius + 0.1 and sup.bounds[1, 1] < G.fixed_length
