"""See the docking where it happens: camera presets and the docking read-out.

At the default camera the robot fills a fifth of the view and the pin/hole interface is a few
pixels. Three presets move the camera of the browser that asks (the camera is per browser in
viser, so one operator's close-up changes nobody else's view):

- ``overview``: the whole cell, as the console opens;
- ``interface``: a close-up of the docking interface, from the side and a little above, so
  the gap along the docking axis (world Y) and the lateral offset are both visible;
- ``follow``: the same close-up distance, looking at the moving end face, kept on it while
  the segment moves (until another preset is chosen).

The read-out compares the moving face with the fixed segment's mating face: insertion depth
(deepest pin), lateral misalignment (offset across the docking axis, in the fixed face's
frame), angular misalignment (angle of the relative rotation), the largest contact force
against the rigid-collision limit, and the phase.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from robot.kinematics import pose_to_matrix

CAMERA_PRESETS = ("overview", "interface", "follow")
PRESET_LABELS = ("Overview", "Docking interface", "Follow end face")
OVERVIEW = ((1.9, -1.5, 1.6), (0.0, 0.35, 0.75))  # (position, look_at) [m]
CLOSE_UP = np.array([0.45, -0.25, 0.2])  # camera offset from what it looks at [m]
FORCE_LIMIT_N = 200.0  # robot.docking_state.DockingParams.force_limit


def camera_preset(name: str, face_p, fixed_p) -> tuple[tuple, tuple]:
    """(position, look_at) [m] of preset ``name`` for the face and fixed-face positions."""
    if name == "overview":
        return OVERVIEW
    if name == "interface":
        target = 0.5 * (np.asarray(face_p, float) + np.asarray(fixed_p, float))
    elif name == "follow":
        target = np.asarray(face_p, float)
    else:
        raise ValueError(f"camera preset must be one of {', '.join(CAMERA_PRESETS)}: {name!r}")
    if not np.all(np.isfinite(target)):
        return OVERVIEW
    return tuple((target + CLOSE_UP).tolist()), tuple(target.tolist())


def misalignment(face_pose, fixed_p, fixed_R) -> tuple[float, float, float]:
    """(axial gap [m], lateral misalignment [m], angular misalignment [rad]) of the moving
    face against the fixed face; axes of the fixed face, docking along its y axis (the gap
    is positive while the faces are apart)."""
    p, R = pose_to_matrix(face_pose)
    R_fix = np.asarray(fixed_R, float)
    d = R_fix.T @ (p - np.asarray(fixed_p, float))
    angle = float(np.linalg.norm(Rotation.from_matrix(R_fix.T @ R).as_rotvec()))
    return float(-d[1]), float(math.hypot(d[0], d[2])), angle


def docking_markdown(snap, fixed_p, fixed_R, force_limit: float = FORCE_LIMIT_N) -> str:
    """The docking read-out of ``snap`` in mm, deg and N."""
    try:
        gap, lateral, angle = misalignment(snap.face_pose, fixed_p, fixed_R)
    except (ValueError, ArithmeticError):
        gap = lateral = angle = math.nan
    depth = max((float(d) for d in snap.pin_depths), default=0.0)
    force = float(snap.contact_force_max)
    share = 100.0 * force / force_limit
    over = " **OVER**" if force > force_limit else ""
    return (
        f"docking: phase **{snap.docking_phase}** | insertion depth {1e3 * depth:.1f} mm | "
        f"gap {1e3 * gap:.1f} mm  \n"
        f"misalignment: lateral {1e3 * lateral:.2f} mm, angular {math.degrees(angle):.2f} deg | "
        f"largest contact force {force:.1f} N of {force_limit:.0f} N ({share:.0f} %){over}"
    )


class DockingView:
    """The read-out and the camera preset buttons (build inside the Live panel's tab)."""

    def __init__(self, gui, fixed_face) -> None:
        self.fixed_p, self.fixed_R = (np.asarray(a, float) for a in fixed_face)
        self.buttons = gui.add_button_group("camera", PRESET_LABELS)
        self.text = gui.add_markdown("docking: -")
        self.following: set[int] = set()  # client ids whose camera follows the end face
        self._face_p = np.full(3, np.nan)
        self.buttons.on_click(self._on_click)

    def set_fixed_face(self, p, R) -> None:
        self.fixed_p, self.fixed_R = np.asarray(p, float), np.asarray(R, float)

    async def _on_click(self, event) -> None:  # the pressing browser's own camera
        client = event.client
        if client is None or event.target.value not in PRESET_LABELS:
            return
        name = CAMERA_PRESETS[PRESET_LABELS.index(event.target.value)]
        self.apply(client, name)

    def apply(self, client, name: str) -> None:
        """Move ``client``'s camera to preset ``name``."""
        if name == "follow":
            self.following.add(client.client_id)
        else:
            self.following.discard(client.client_id)
        position, look_at = camera_preset(name, self._face_p, self.fixed_p)
        with client.atomic():
            client.camera.look_at = look_at
            client.camera.position = position

    def forget(self, client_id: int) -> None:
        self.following.discard(client_id)

    def update(self, snap, clients) -> None:
        """New read-out text; the following cameras moved with the face."""
        self._face_p = np.asarray(snap.face_pose[:3], float)
        text = docking_markdown(snap, self.fixed_p, self.fixed_R)
        if self.text.content != text:
            self.text.content = text
        for cid in list(self.following):
            client = clients.get(cid)
            if client is None:
                self.following.discard(cid)
                continue
            position, look_at = camera_preset("follow", self._face_p, self.fixed_p)
            with client.atomic():
                client.camera.look_at = look_at
                client.camera.position = position
