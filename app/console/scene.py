"""The console's 3D scene: robot, segments, wrench arrows, end-face paths, drag handle.

Meshes are sent to the browser once (``scene.add_mesh_simple``); each frame only moves a
handful of frames (``.position`` / ``.wxyz``) inside ``server.atomic()``:

- ``/robot/platform``: the platform pose from the snapshot; the plate, sensor, cradle and the
  movable segment hang under it at the fixed offsets read from assets/stewart.urdf.
- ``/robot/leg{i}_cylinder`` at base joint i and ``/robot/leg{i}_rod`` at platform joint i,
  both with local +z along the leg (base -> platform joint), computed directly from the base
  points, the platform pose and the IK leg vectors (no URDF forward kinematics per frame).
- ``/fixed``: the fixed segment's mating face at ``runtime.fixed_face_pose()``, with
  fixed_segment.stl and support.stl when present, else a plain tube drawn from the geometry.
- Arrows for the end-face wrench (tail at the anchor) and the injected wrench (head at it),
  anchored just above the end face (at its centre they would hide between the segments),
  the planned and the actual end-face path (bounded ring buffers), and a transform-controls
  handle on the movable segment's end face for the hand-drag spring.

Quaternions: Pinocchio and scipy use (x, y, z, w), viser uses (w, x, y, z); the only
conversion is :func:`app.upper.quaternions.quat_xyzw_to_wxyz`.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from app.upper.quaternions import quat_xyzw_to_wxyz, rotation_wxyz, wxyz_to_matrix
from robot.geometry import StewartGeometry
from robot.kinematics import leg_vectors, pose_to_matrix
from robot.urdf import ASSETS_DIR, URDF_NAME

_LEG_LINK = re.compile(r"^leg(\d+)_(cross|cylinder|rod)$")
FORCE_SCALE = 0.01  # arrow length per newton [m/N]
TORQUE_SCALE = 0.02  # arrow length per newton-metre [m/(N*m)]
MIN_ARROW = 0.01  # arrows shorter than this are hidden [m]
ARROW_LIFT = 0.08  # wrench arrows start this far above the segment's top at the face [m]
PATH_STEP = 1e-4  # a path point is appended once the face moved this far [m]


def z_to_direction_wxyz(directions) -> np.ndarray:
    """Quaternions (n, 4) (w, x, y, z) of the smallest rotations taking +z to each unit row.

    For unit d, q = (1 + d_z, -d_y, d_x, 0) / norm in (w, x, y, z); built here in scipy order
    (x, y, z, w) and converted with :func:`quat_xyzw_to_wxyz`. Undefined at d = -z (a leg
    pointing straight down), which the platform cannot reach.
    """
    d = np.asarray(directions, dtype=float)
    xyzw = np.stack([-d[:, 1], d[:, 0], np.zeros(len(d)), 1.0 + d[:, 2]], axis=1)
    xyzw /= np.linalg.norm(xyzw, axis=1, keepdims=True)
    return quat_xyzw_to_wxyz(xyzw)


def leg_frames(geometry: StewartGeometry, p, wxyz) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leg frames for the platform pose (p [m], wxyz): (base joints (6, 3), platform joints
    (6, 3) [m], quaternions (6, 4) wxyz turning +z onto each leg, base -> platform joint)."""
    legs = leg_vectors(geometry, p, wxyz_to_matrix(wxyz))
    directions = legs / np.linalg.norm(legs, axis=1, keepdims=True)
    return geometry.base_points, geometry.base_points + legs, z_to_direction_wxyz(directions)


def stroke_colors(usage, levels: int = 20) -> np.ndarray:
    """RGB uint8 (n, 3) of legs by stroke usage in [-1, 1]: green at 0, yellow, red at +-1.

    ``|usage|`` is clipped to [0, 1] and quantised to ``levels`` steps so a leg's colour
    message is only sent when it visibly changes. Non-finite usage shows grey.
    """
    u = np.asarray(usage, dtype=float).reshape(-1)
    finite = np.isfinite(u)
    a = np.round(np.clip(np.abs(np.where(finite, u, 0.0)), 0.0, 1.0) * levels) / levels
    green, yellow, red = np.array([40, 170, 70]), np.array([230, 200, 40]), np.array([215, 40, 35])
    lo = green + (yellow - green) * np.clip(2.0 * a, 0.0, 1.0)[:, None]
    rgb = np.where((a <= 0.5)[:, None], lo, yellow + (red - yellow) * (2.0 * a - 1.0)[:, None])
    rgb[~finite] = (128, 128, 128)
    return np.round(rgb).astype(np.uint8)


@dataclass(frozen=True)
class VisualPart:
    """One URDF visual: its mesh file, colour and pose in its group frame."""

    group: str  # "world", "platform", "cylinder" or "rod"
    leg: int  # leg index for "cylinder" / "rod", else -1
    mesh_file: Path
    rgb: tuple[int, int, int]
    position: tuple[float, float, float]
    wxyz: tuple[float, float, float, float]


def _origin(elem) -> np.ndarray:
    """4x4 transform of a URDF <origin> child of ``elem`` (identity if absent)."""
    T = np.eye(4)
    o = elem.find("origin") if elem is not None else None
    if o is not None:
        T[:3, 3] = [float(v) for v in o.get("xyz", "0 0 0").split()]
        rpy = [float(v) for v in o.get("rpy", "0 0 0").split()]
        T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    return T


def robot_visuals(urdf_path: Path) -> list[VisualPart]:
    """The visuals of assets/stewart.urdf, each placed in the frame that moves it.

    Links fixed (through fixed joints) to ``platform`` go in the platform group; ``leg{i}_cylinder``
    and ``leg{i}_rod`` in their leg groups; ``base_link`` and the joint crosses (balls at the base
    joints) stay in the world.
    """
    root = ET.parse(urdf_path).getroot()
    joint_of_child = {j.find("child").get("link"): j for j in root.findall("joint")}

    def anchored(link: str) -> tuple[str, np.ndarray]:
        """(anchor link, T_anchor_link) walking up fixed joints."""
        T = np.eye(4)
        while link in joint_of_child and joint_of_child[link].get("type") == "fixed":
            joint = joint_of_child[link]
            T = _origin(joint) @ T
            link = joint.find("parent").get("link")
        return link, T

    parts = []
    for link in root.findall("link"):
        anchor, T_anchor = anchored(link.get("name"))
        m = _LEG_LINK.match(anchor)
        if anchor == "platform":
            group, leg = "platform", -1
        elif m and m.group(2) in ("cylinder", "rod"):
            group, leg = m.group(2), int(m.group(1))
        elif m:  # joint cross: a ball at the base joint, drawn static at the joint origin
            group, leg, T_anchor = "world", -1, _origin(joint_of_child[anchor]) @ T_anchor
        elif anchor in joint_of_child:
            raise ValueError(f"unexpected movable link {anchor!r} in {urdf_path}")
        else:
            group, leg = "world", -1
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is None:
                continue
            color = visual.find("material/color")
            rgba = [
                float(v)
                for v in (color.get("rgba") if color is not None else "0.7 0.7 0.7 1").split()
            ]
            T = T_anchor @ _origin(visual)
            parts.append(
                VisualPart(
                    group=group,
                    leg=leg,
                    mesh_file=urdf_path.parent / mesh.get("filename"),
                    rgb=tuple(round(255 * c) for c in rgba[:3]),
                    position=tuple(T[:3, 3]),
                    wxyz=tuple(rotation_wxyz(T[:3, :3])),
                )
            )
    return parts


class PathBuffer:
    """Bounded ring buffer of 3D points drawn as ``capacity - 1`` line segments.

    Unused segments repeat the newest point (zero length, invisible), so the array sent to
    the browser keeps one shape.
    """

    def __init__(self, capacity: int = 400, min_step: float = PATH_STEP) -> None:
        if capacity < 2:
            raise ValueError("a path needs room for at least 2 points")
        self.capacity, self.min_step = capacity, min_step
        self.clear()

    def clear(self) -> None:
        self._points = np.zeros((self.capacity, 3))
        self._count = 0
        self._head = 0  # index of the next write
        self.dirty = True

    def append(self, point) -> bool:
        """Add ``point`` [m] if it is finite and moved ``min_step`` from the newest; True if so."""
        p = np.asarray(point, dtype=float)
        if not np.all(np.isfinite(p)):
            return False
        if self._count and np.linalg.norm(p - self._points[self._head - 1]) < self.min_step:
            return False
        self._points[self._head] = p
        self._head = (self._head + 1) % self.capacity
        self._count = min(self._count + 1, self.capacity)
        self.dirty = True
        return True

    def ordered(self) -> np.ndarray:
        """The stored points, oldest first, shape (count, 3)."""
        if self._count < self.capacity:
            return self._points[: self._count].copy()
        return np.roll(self._points, -self._head, axis=0)

    def segments(self) -> np.ndarray:
        """Line segments (capacity - 1, 2, 3) through the stored points, oldest first."""
        pts = self.ordered()
        out = np.empty((self.capacity - 1, 2, 3))
        if len(pts) == 0:
            out[:] = 0.0
            return out
        full = np.concatenate([pts, np.repeat(pts[-1:], self.capacity - len(pts), axis=0)])
        out[:, 0], out[:, 1] = full[:-1], full[1:]
        return out


def _finite(*arrays) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in arrays)


class ConsoleScene:
    """All 3D content of the console and its per-frame update from a Snapshot."""

    def __init__(
        self,
        server,
        geometry: StewartGeometry,
        fixed_face: tuple[np.ndarray, np.ndarray],
        *,
        assets_dir: Path = ASSETS_DIR,
        path_capacity: int = 400,
    ) -> None:
        self.server, self.geometry = server, geometry
        scene = server.scene
        scene.set_up_direction("+z")
        scene.add_grid("/floor", width=4.0, height=4.0, position=(0.0, 0.3, -0.041))
        self._meshes: dict[Path, trimesh.Trimesh] = {}
        scene.add_frame("/robot/base", show_axes=False)
        self.platform = scene.add_frame("/robot/platform", show_axes=False)
        parents = {"world": "/robot/base", "platform": "/robot/platform"}
        legs: dict[tuple, list[int]] = {}
        for k, part in enumerate(robot_visuals(Path(assets_dir) / URDF_NAME)):
            if part.group in ("cylinder", "rod"):  # one batched mesh per leg visual, 6 instances
                key = (part.group, part.mesh_file, part.rgb, part.position, part.wxyz)
                legs.setdefault(key, []).append(part.leg)
            else:
                self._add_mesh(f"{parents[part.group]}/visual{k}", part.mesh_file, part.rgb, part)
        self._leg_batches = []
        for k, ((group, path, rgb, pos, wxyz), idx) in enumerate(legs.items()):
            mesh = self._mesh(path)
            n = len(idx)
            handle = scene.add_batched_meshes_simple(
                f"/robot/legs/{group}{k}",
                mesh.vertices,
                mesh.faces,
                batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
                batched_positions=np.zeros((n, 3)),
                batched_colors=np.tile(rgb, (n, 1)),
                lod="off",
            )
            self._leg_batches.append(
                (group, np.asarray(idx), np.asarray(pos), wxyz_to_matrix(wxyz), handle)
            )
        self._leg_rgb = np.zeros((6, 3), dtype=np.uint8)
        self._fixed_assets = self._add_fixed_segment(Path(assets_dir) / "meshes")
        self.set_fixed_face(*fixed_face)
        arrow = {"shaft_radius": 0.006, "head_radius": 0.016, "head_length": 0.03}
        zero = np.zeros((1, 2, 3))
        self.arrows = {
            "face_force": scene.add_arrows("/wrench/face_force", zero, (240, 120, 20), **arrow),
            "face_torque": scene.add_arrows("/wrench/face_torque", zero, (240, 200, 40), **arrow),
            "injected_force": scene.add_arrows("/wrench/inj_force", zero, (190, 40, 200), **arrow),
            "injected_torque": scene.add_arrows("/wrench/inj_torque", zero, (90, 90, 230), **arrow),
        }
        for handle in self.arrows.values():
            handle.visible = False
        self.paths = {"planned": PathBuffer(path_capacity), "actual": PathBuffer(path_capacity)}
        seg = self.paths["planned"].segments()
        self.path_lines = {
            "planned": scene.add_line_segments(
                "/paths/planned", seg, (60, 120, 255), thickness=0.002
            ),
            "actual": scene.add_line_segments("/paths/actual", seg, (255, 60, 60), thickness=0.002),
        }
        self.drag_handle = scene.add_transform_controls(
            "/drag", scale=0.25, depth_test=False, opacity=0.85
        )
        self.dragging = False  # set by the panel while a client drags the handle
        self._last_tick = -1

    # -- construction helpers --------------------------------------------------------------
    def _mesh(self, path: Path) -> trimesh.Trimesh:
        if path not in self._meshes:
            self._meshes[path] = trimesh.load(path, force="mesh")
        return self._meshes[path]

    def _add_mesh(self, name: str, path: Path, rgb, pose: VisualPart | None = None):
        mesh = self._mesh(path)
        kwargs = {} if pose is None else {"position": pose.position, "wxyz": pose.wxyz}
        return self.server.scene.add_mesh_simple(
            name, mesh.vertices, mesh.faces, color=tuple(int(c) for c in rgb), **kwargs
        )

    def _add_fixed_segment(self, mesh_dir: Path) -> bool:
        """Fixed segment (and its support) in the fixed face frame; True if from assets."""
        scene = self.server.scene
        self.fixed = scene.add_frame("/fixed", show_axes=False)
        fixed_stl, support_stl = mesh_dir / "fixed_segment.stl", mesh_dir / "support.stl"
        if fixed_stl.exists():
            self._add_mesh("/fixed/segment", fixed_stl, (185, 160, 120))
            if support_stl.exists():
                self._add_mesh("/fixed/support", support_stl, (70, 75, 85))
            return True
        # Fallback: a tube of the movable segment's radius, body along +Y of the face frame,
        # with the six locating pins sticking out toward -Y (robot/segments.py layout).
        from robot.segments import SegmentGeometry, pin_base_centres

        seg = SegmentGeometry()
        g = self.geometry
        body = trimesh.creation.cylinder(
            radius=g.segment_radius, height=g.segment_length, sections=64
        )
        body.apply_transform(trimesh.transformations.rotation_matrix(-math.pi / 2, [1, 0, 0]))
        body.apply_translation([0.0, 0.5 * g.segment_length, 0.0])
        scene.add_mesh_simple("/fixed/segment", body.vertices, body.faces, color=(190, 150, 90))
        pin = trimesh.creation.cylinder(
            radius=seg.pin_radius, height=seg.pin_protrusion, sections=16
        )
        pin.apply_transform(trimesh.transformations.rotation_matrix(-math.pi / 2, [1, 0, 0]))
        pin.apply_translation([0.0, -0.5 * seg.pin_protrusion, 0.0])
        for k, c in enumerate(pin_base_centres(seg)):
            scene.add_mesh_simple(
                f"/fixed/pin{k}", pin.vertices, pin.faces, color=(200, 170, 60), position=tuple(c)
            )
        # the old solid movable_segment.stl has no holes: mark H1-H6 on its end face
        hole = trimesh.creation.cylinder(radius=seg.hole_mouth_radius, height=0.002, sections=16)
        hole.apply_transform(trimesh.transformations.rotation_matrix(-math.pi / 2, [1, 0, 0]))
        face = self.geometry.face_in_platform
        for k, c in enumerate(pin_base_centres(seg)):
            scene.add_mesh_simple(
                f"/robot/platform/hole{k}",
                hole.vertices,
                hole.faces,
                color=(25, 25, 30),
                position=tuple(face + c),
            )
        return False

    def set_fixed_face(self, p, R) -> None:
        """Place the fixed segment's mating face at (p [m], R) in the world."""
        if _finite(p, R):
            self.fixed.position = np.asarray(p, dtype=float)
            self.fixed.wxyz = rotation_wxyz(R)

    # -- per frame -------------------------------------------------------------------------
    def update(self, snap) -> None:
        """Move everything to the state of ``snap`` (a Snapshot). Call inside server.atomic()."""
        p = np.asarray(snap.platform_position, dtype=float)
        q = np.asarray(snap.platform_quat_wxyz, dtype=float)
        if snap.tick < self._last_tick:  # the runtime was reset: start the paths afresh
            for path in self.paths.values():
                path.clear()
        self._last_tick = snap.tick
        if _finite(p, q) and abs(np.linalg.norm(q) - 1.0) < 1e-3:
            self.platform.position = p
            self.platform.wxyz = q
            base, tips, quats = leg_frames(self.geometry, p, q)
            for group, idx, pos, R_vis, handle in self._leg_batches:
                origin, q_leg = (base[idx] if group == "cylinder" else tips[idx]), quats[idx]
                if np.any(pos) or np.any(R_vis != np.eye(3)):  # a visual offset in the link
                    R = np.array([wxyz_to_matrix(qi) for qi in q_leg])
                    origin, q_leg = origin + R @ pos, rotation_wxyz(R @ R_vis)
                handle.batched_positions = origin
                handle.batched_wxyzs = q_leg
        rgb = stroke_colors(snap.stroke_usage)
        if np.any(rgb != self._leg_rgb):
            for group, idx, _, _, handle in self._leg_batches:
                if group == "cylinder":
                    handle.batched_colors = rgb[idx]
            self._leg_rgb = rgb
        face = np.asarray(snap.face_pose, dtype=float)
        if _finite(face):
            p_face, R_face = pose_to_matrix(face)
            # drawn from just above the face: at its centre they hide between the segments
            anchor = p_face + R_face[:, 2] * (self.geometry.segment_radius + ARROW_LIFT)
            self._update_arrows(anchor, snap.wrench_face, snap.wrench_injected)
            self.paths["actual"].append(p_face)
            if not self.dragging:
                self.drag_handle.position = p_face
                self.drag_handle.wxyz = rotation_wxyz(R_face)
        planned = np.asarray(snap.planned_face_pose, dtype=float)
        if _finite(planned):
            self.paths["planned"].append(planned[:3])

    def flush_paths(self) -> None:
        """Send the path line segments if they changed (cheaper at a lower rate)."""
        for name, path in self.paths.items():
            if path.dirty:
                self.path_lines[name].points = path.segments()
                path.dirty = False

    def _update_arrows(self, p_face: np.ndarray, wrench_face, wrench_injected) -> None:
        w_face = np.asarray(wrench_face, dtype=float)
        w_inj = np.asarray(wrench_injected, dtype=float)
        vectors = {
            "face_force": (w_face[:3] * FORCE_SCALE, False),
            "face_torque": (w_face[3:] * TORQUE_SCALE, False),
            "injected_force": (w_inj[:3] * FORCE_SCALE, True),
            "injected_torque": (w_inj[3:] * TORQUE_SCALE, True),
        }
        for name, (v, ends_at_face) in vectors.items():
            handle = self.arrows[name]
            length = float(np.linalg.norm(v)) if _finite(v) else 0.0
            if length < MIN_ARROW:
                handle.visible = False
                continue
            tail, head = (p_face - v, p_face) if ends_at_face else (p_face, p_face + v)
            handle.points = np.stack([tail, head])[None]
            handle.visible = True
