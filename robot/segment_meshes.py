"""Visual meshes of the two segments and the fixed segment's support, as binary STL.

Built vertex by vertex from surfaces of revolution and fixed tessellations (no boolean
operations), so the bytes are deterministic and checked-in assets can be compared with a fresh
generation. Each mesh is expressed in its segment's face frame (see ``robot.segments``):

- ``movable_segment.stl``: hollow tube from y = -movable_length to 0, its end face at y = 0
  (normal +Y) pierced by the six holes H1-H6, each drawn as a real blind recess (45 deg chamfer,
  wall, bottom) so the holes show as dark wells under shading.
- ``fixed_segment.stl``: hollow tube from y = 0 to fixed_length, its end face at y = 0 (normal -Y)
  with the six pins (cylinder + conical tip + tip flat) standing out to y = -pin_protrusion.
- ``support.stl``: base plate, column and cradle under the fixed segment, down to the floor at
  z = -support_axis_height (fixed face frame).

Run ``python -m robot.segment_meshes ASSETS_DIR`` to (re)write the files.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from robot.segments import SegmentGeometry, hole_centres, pin_base_centres

TUBE_SECTIONS = 96
PIN_SECTIONS = 24
ARC_STEPS_PER_RAD = 96 / (2 * math.pi)  # face arcs: 96 steps per turn, as the tube
RADIAL_STEPS = 4
PIN_ANCHOR_DEPTH = 0.01  # pins drawn this far into the fixed segment (pressed-in part) [m]

MESH_FILES = ("movable_segment.stl", "fixed_segment.stl", "support.stl")


def _revolve(profile, angles, centre=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Surface of revolution about the axis parallel to Y through (x, z) = centre.

    ``profile`` rows are (radius, y); ``angles`` [rad] are the sample angles in the X-Z plane
    (from +X toward +Z), closed periodically. The outward normal is (d profile) x (d angle), so
    a profile running +Y at constant radius faces away from the axis. Radius-0 points collapse
    to one vertex (no degenerate triangles).
    """
    profile = np.asarray(profile, dtype=float)
    angles = np.asarray(angles, dtype=float)
    m = len(angles)
    c, s = np.cos(angles), np.sin(angles)
    verts, index = [], []
    for r, y in profile:
        start = sum(len(v) for v in verts)
        if r == 0.0:
            verts.append(np.array([[centre[0], y, centre[1]]]))
            index.append(np.full(m, start))
        else:
            ring = np.stack([centre[0] + r * c, np.full(m, y), centre[1] + r * s], axis=1)
            verts.append(ring)
            index.append(start + np.arange(m))
    faces = []
    nxt = np.roll(np.arange(m), -1)
    for i in range(len(profile) - 1):
        a, b = index[i], index[i + 1]
        if profile[i, 0] != 0.0:  # triangle (a_j, b_j, a_j+1)
            faces.append(np.stack([a, b, a[nxt]], axis=1))
        if profile[i + 1, 0] != 0.0:  # triangle (a_j+1, b_j, b_j+1)
            faces.append(np.stack([a[nxt], b, b[nxt]], axis=1))
    return np.concatenate(verts), np.concatenate(faces)


def _merge(parts) -> trimesh.Trimesh:
    verts, faces, offset = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    return trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)


def _arc_angles(lo: float, hi: float) -> np.ndarray:
    return np.linspace(lo, hi, max(2, round((hi - lo) * ARC_STEPS_PER_RAD)) + 1)


def _sectors(g: SegmentGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hole centres sorted by angle and their sectors [lo, hi] [rad] (half-way to neighbours)."""
    theta = g.pin_angles_rad
    order = np.argsort(theta)
    ts = theta[order]
    gaps = np.diff(np.concatenate([ts, ts[:1] + 2.0 * math.pi]))
    hi = ts + 0.5 * gaps
    lo = np.roll(hi, 1)
    lo[0] -= 2.0 * math.pi
    return hole_centres(g)[order], lo, hi


def _sector_boundary(g: SegmentGeometry, lo: float, hi: float) -> np.ndarray:
    """Closed boundary (x, z) of the face annulus sector [lo, hi] [rad], counter-clockwise."""
    ro, ri = g.outer_radius, g.inner_radius
    outer = _arc_angles(lo, hi)
    inner = outer[::-1]
    radii = np.linspace(ro, ri, RADIAL_STEPS + 1)
    pts = [np.stack([ro * np.cos(outer), ro * np.sin(outer)], axis=1)[:-1]]
    pts.append(np.stack([radii * math.cos(hi), radii * math.sin(hi)], axis=1)[:-1])
    pts.append(np.stack([ri * np.cos(inner), ri * np.sin(inner)], axis=1)[:-1])
    pts.append(np.stack([radii[::-1] * math.cos(lo), radii[::-1] * math.sin(lo)], axis=1)[:-1])
    return np.concatenate(pts)


def _holed_face(g: SegmentGeometry) -> list[tuple[np.ndarray, np.ndarray]]:
    """Movable face (y = 0, normal +Y) with a hole mouth per pin, and the hole recesses.

    The annulus is cut into one sector per hole (boundaries half-way between neighbours). Each
    sector is star-shaped seen from its hole centre, so its boundary and the mouth circle,
    sampled at the same angles psi around the hole centre, bound a strip of quads.
    """
    centres, lo, hi = _sectors(g)
    depth, r_h, r_m = g.hole_depth, g.hole_radius, g.hole_mouth_radius
    parts = []
    for k in range(len(centres)):
        h = centres[k, [0, 2]]
        b = _sector_boundary(g, lo[k], hi[k])
        psi = np.unwrap(np.arctan2(b[:, 1] - h[1], b[:, 0] - h[0]))
        mouth = h + r_m * np.stack([np.cos(psi), np.sin(psi)], axis=1)
        n = len(b)
        xz = np.concatenate([b, mouth])
        verts = np.stack([xz[:, 0], np.zeros(2 * n), xz[:, 1]], axis=1)
        j = np.arange(n)
        jn = np.roll(j, -1)
        # b, m counter-clockwise in (x, z) => these windings give normal +Y
        faces = np.concatenate(
            [np.stack([j, n + j, jn], axis=1), np.stack([n + j, n + jn, jn], axis=1)]
        )
        parts.append((verts, faces))
        recess = [(r_m, 0.0), (r_h, -g.hole_chamfer_depth), (r_h, -depth), (0.0, -depth)]
        parts.append(_revolve(recess, psi, centre=h))
    return parts


def movable_segment_mesh(geometry: SegmentGeometry | None = None) -> trimesh.Trimesh:
    """Movable segment in its face frame: tube y in [-L, 0], holed end face at y = 0."""
    g = SegmentGeometry() if geometry is None else geometry
    ro, ri, length = g.outer_radius, g.inner_radius, g.movable_length
    _, lo, hi = _sectors(g)  # tube rings share the face arcs' vertices (watertight seam)
    angles = np.concatenate([_arc_angles(a, b)[:-1] for a, b in zip(lo, hi, strict=True)])
    tube = _revolve([(ri, 0.0), (ri, -length), (ro, -length), (ro, 0.0)], angles)
    return _merge([tube, *_holed_face(g)])


def fixed_segment_mesh(geometry: SegmentGeometry | None = None) -> trimesh.Trimesh:
    """Fixed segment in its face frame: tube y in [0, L], face at y = 0 with the six pins."""
    g = SegmentGeometry() if geometry is None else geometry
    ro, ri, length = g.outer_radius, g.inner_radius, g.fixed_length
    angles = np.linspace(0.0, 2.0 * math.pi, TUBE_SECTIONS, endpoint=False)
    parts = [_revolve([(ri, 0.0), (ro, 0.0), (ro, length), (ri, length), (ri, 0.0)], angles)]
    pin_angles = np.linspace(0.0, 2.0 * math.pi, PIN_SECTIONS, endpoint=False)
    p, rp, rt, lc = g.pin_protrusion, g.pin_radius, g.pin_tip_radius, g.pin_chamfer_length
    anchor = PIN_ANCHOR_DEPTH
    profile = [(0.0, -p), (rt, -p), (rp, -p + lc), (rp, anchor), (0.0, anchor)]
    for c in pin_base_centres(g):
        parts.append(_revolve(profile, pin_angles, centre=(c[0], c[2])))
    return _merge(parts)


def _box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    box = trimesh.creation.box(bounds=np.array([lo, hi], dtype=float))
    return np.asarray(box.vertices), np.asarray(box.faces)


def support_mesh(geometry: SegmentGeometry | None = None) -> trimesh.Trimesh:
    """Support under the fixed segment, fixed face frame: floor at z = -support_axis_height."""
    g = SegmentGeometry() if geometry is None else geometry
    floor, ro, length = -g.support_axis_height, g.outer_radius, g.fixed_length
    plate_top = floor + 0.03
    cradle_bottom = -ro - 0.05  # above plate_top: SegmentGeometry checks the height
    parts = [
        _box([-0.30, 0.05 * length, floor], [0.30, 0.95 * length, plate_top]),
        _box([-0.10, 0.20 * length, plate_top], [0.10, 0.80 * length, cradle_bottom]),
        _box([-0.85 * ro, 0.25 * length, cradle_bottom], [0.85 * ro, 0.75 * length, -0.6 * ro]),
    ]
    return _merge(parts)


def segment_meshes(geometry: SegmentGeometry | None = None) -> dict[str, trimesh.Trimesh]:
    """All segment-side meshes by file name."""
    g = SegmentGeometry() if geometry is None else geometry
    return {
        "movable_segment.stl": movable_segment_mesh(g),
        "fixed_segment.stl": fixed_segment_mesh(g),
        "support.stl": support_mesh(g),
    }
