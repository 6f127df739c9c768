"""Where things stand in the docking cell: the fixed segment, the start and docked poses.

Face poses are 6-vectors [x, y, z, rx, ry, rz] of the movable end-face frame in the world
([m, rad], R = Rz Ry Rx), the robot's pose being implied by the fixed offset of the face on the
platform. The fixed segment waits so that the two faces coincide when the platform is
``dock_offset_y`` [m] ahead of its home pose along the docking axis +Y; its actual placement
differs from that nominal one by the operator's misalignment (X, Z, RX, RY, RZ), which the
planned assembly trajectory does not know about -- that is what compliance is for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from robot.geometry import StewartGeometry
from robot.segments import SegmentGeometry


class WorldError(ValueError):
    """A docking-cell setting is invalid (non-finite, outside the capture range...)."""


@dataclass(frozen=True)
class Misalignment:
    """Offset of the fixed segment from where the plan expects it, in its face frame.

    x_mm, z_mm [mm] lateral; rx_deg, ry_deg, rz_deg [deg] about the face centre.
    """

    x_mm: float = 2.0
    z_mm: float = -1.5
    rx_deg: float = 0.3
    ry_deg: float = -0.4
    rz_deg: float = 0.25

    def __post_init__(self) -> None:
        for name in ("x_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise WorldError(f"misalignment {name} must be finite, got {value!r}")
        if abs(self.x_mm) > 6.0 or abs(self.z_mm) > 6.0:
            raise WorldError("lateral misalignment beyond +-6 mm: the lead-ins cannot catch it")
        if max(abs(self.rx_deg), abs(self.ry_deg), abs(self.rz_deg)) > 1.5:
            raise WorldError("angular misalignment beyond +-1.5 deg: outside the capture range")

    @classmethod
    def parse(cls, text: str) -> Misalignment:
        """From "X,Z,RX,RY,RZ" in mm and degrees."""
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            raise WorldError(f"misalignment must be 5 numbers X,Z,RX,RY,RZ, got {text!r}") from None
        if len(values) != 5:
            raise WorldError(f"misalignment must be 5 numbers X,Z,RX,RY,RZ, got {text!r}")
        return cls(*values)

    def as_vector(self) -> np.ndarray:
        """[x, 0, z, rx, ry, rz] [m, rad]."""
        return np.array(
            [
                self.x_mm * 1e-3,
                0.0,
                self.z_mm * 1e-3,
                math.radians(self.rx_deg),
                math.radians(self.ry_deg),
                math.radians(self.rz_deg),
            ]
        )


@dataclass(frozen=True)
class DockingCell:
    """The layout of the cell. Distances [m]."""

    geometry: StewartGeometry = field(default_factory=StewartGeometry)
    segments: SegmentGeometry = field(default_factory=SegmentGeometry)
    misalignment: Misalignment = field(default_factory=Misalignment)
    dock_offset_y: float = 0.040
    start_gap: float = 0.050

    def __post_init__(self) -> None:
        if not self.start_gap > self.segments.pin_protrusion:
            raise WorldError("start_gap must exceed the pin protrusion (no contact at start)")
        if not self.dock_offset_y > self.segments.pin_protrusion:
            raise WorldError("at home the pins must be clear of the holes: raise dock_offset_y")

    @property
    def home_face_pose(self) -> np.ndarray:
        """Movable face pose with the platform at home."""
        return np.concatenate(
            [self.geometry.home_position + self.geometry.face_in_platform, [0, 0, 0]]
        )

    @property
    def docked_face_pose(self) -> np.ndarray:
        """Where the plan expects the faces to meet (nominal fixed face)."""
        return self.home_face_pose + np.array([0.0, self.dock_offset_y, 0.0, 0.0, 0.0, 0.0])

    @property
    def start_face_pose(self) -> np.ndarray:
        """Start of the docking run: ``start_gap`` short of the nominal fixed face."""
        return self.docked_face_pose - np.array([0.0, self.start_gap, 0.0, 0.0, 0.0, 0.0])

    def fixed_face(self) -> tuple[np.ndarray, np.ndarray]:
        """Actual (p, R) of the fixed segment's face frame in the world."""
        nominal = self.docked_face_pose
        m = self.misalignment.as_vector()
        return nominal[:3] + m[:3], Rotation.from_euler("xyz", m[3:]).as_matrix()


def face_to_platform(geometry: StewartGeometry, p_face, R) -> np.ndarray:
    """Platform origin [m] for the face centre ``p_face`` and orientation ``R``."""
    return np.asarray(p_face) - np.asarray(R) @ geometry.face_in_platform
