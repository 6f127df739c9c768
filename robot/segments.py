"""Segment, locating-pin and pin-hole geometry of the docking scene. SI units.

Scene (world: Z up, docking axis +Y). The movable segment rides on the Stewart platform with
its axis along Y; its end face (an annulus) looks toward +Y. The fixed segment waits on its
support, its mating end face looking toward -Y. Each end face carries six axial locating holes
on a circle (H1-H6 on the movable segment, G1-G6 on the fixed one, 60 deg apart, paper Fig. 2).

Locating pins (our choice, the paper does not say): six pins are pressed into G1-G6 of the fixed
segment (interference fit, so they are part of the fixed body) and protrude ``pin_protrusion``
toward -Y. Their tips carry a conical lead-in chamfer; the mouths of H1-H6 carry a 45 deg
chamfer. Pins slide into H1-H6 with a small diametral *clearance* (not interference): a sliding
fit lets the compliant controller finish the insertion with tens of newtons, whereas an
interference fit needs a press force of kN and would make every docking a "rigid collision".
0.06 mm diametral (about 12 H7/f7) still locates the segments to +-0.03 mm radially.

Face frames (one convention for both segments). Origin at the face centre, +Y along the docking
axis pointing from the movable segment toward the fixed one, X and Z in the face plane. So the
movable face frame's +Y points OUT of the movable face (the movable body occupies y < 0), and
the fixed face frame's +Y points INTO the fixed body (it occupies y > 0; the pins occupy
-pin_protrusion <= y <= 0). Mated with zero misalignment the two face frames coincide, every pin
axis coincides with its hole axis and the pins reach ``pin_protrusion`` deep into the holes.
Pin / hole k sits at angle theta_k in the face plane, at
(pin_circle_radius cos theta_k, 0, pin_circle_radius sin theta_k): theta from +X toward +Z.

Defaults: outer radius 0.18 m and length 0.60 m (as the plant's payload cuboid), inner radius
0.11 m, pin circle 0.14 m, pin diameter 12 mm, protrusion 30 mm, tip chamfer 7.5 mm long at 30
deg to the axis (tip flat of radius 1.67 mm), hole chamfer 3 mm wide at 45 deg, hole depth 35 mm.
The lead-ins catch a pin whose tip lands within ``catch_radius`` = 7.36 mm of its hole axis. The
worst case of the capture range (+-3 mm in X and Z, +-0.5 deg about X, Y and Z, all at their
limits at once) puts a tip 5.5 mm off its hole axis (see ``pin_tip_lateral_errors``), a margin
of 1.9 mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.checks import require_number
from robot.errors import GeometryError

DEFAULT_PIN_ANGLES_DEG = (0.0, 60.0, 120.0, 180.0, 240.0, 300.0)


@dataclass(frozen=True)
class SegmentGeometry:
    """Dimensions of both segments, the locating pins and holes. SI units.

    Attributes:
        outer_radius: outer radius of both segments and of their end-face annulus [m].
        inner_radius: bore radius of both (hollow) segments [m].
        movable_length: length of the movable segment along Y [m].
        fixed_length: length of the fixed segment along Y [m].
        pin_circle_radius: radius of the pin / hole circle [m].
        pin_diameter: locating pin diameter [m].
        clearance: diametral clearance of pin in hole, hole diameter - pin diameter [m] (> 0).
        pin_protrusion: pin length standing out of the fixed face [m].
        pin_chamfer_length: axial length of the conical lead-in at the pin tip [m].
        pin_chamfer_angle_deg: angle of that cone to the pin axis [deg].
        hole_chamfer_width: radial width of the 45-deg-type chamfer at the hole mouth [m].
        hole_chamfer_angle_deg: angle of the hole chamfer cone to the hole axis [deg].
        hole_depth: depth of the movable segment's holes below its face [m] (>= protrusion).
        pin_angles_deg: angular positions theta_k of pins / holes, from +X toward +Z [deg].
        support_axis_height: height of the fixed segment's axis above the floor its support
            stands on [m] (only the support mesh uses it).
    """

    outer_radius: float = 0.18
    inner_radius: float = 0.11
    movable_length: float = 0.60
    fixed_length: float = 0.60
    pin_circle_radius: float = 0.14
    pin_diameter: float = 0.012
    clearance: float = 6.0e-5
    pin_protrusion: float = 0.030
    pin_chamfer_length: float = 0.0075
    pin_chamfer_angle_deg: float = 30.0
    hole_chamfer_width: float = 0.003
    hole_chamfer_angle_deg: float = 45.0
    hole_depth: float = 0.035
    pin_angles_deg: tuple[float, ...] = DEFAULT_PIN_ANGLES_DEG
    support_axis_height: float = 0.96  # the movable face height at the robot home pose

    def __post_init__(self) -> None:
        angles = tuple(float(a) for a in np.asarray(self.pin_angles_deg, dtype=float).ravel())
        object.__setattr__(self, "pin_angles_deg", angles)
        scalars = {
            name: getattr(self, name)
            for name in (
                "outer_radius",
                "inner_radius",
                "movable_length",
                "fixed_length",
                "pin_circle_radius",
                "pin_diameter",
                "clearance",
                "pin_protrusion",
                "pin_chamfer_length",
                "pin_chamfer_angle_deg",
                "hole_chamfer_width",
                "hole_chamfer_angle_deg",
                "hole_depth",
                "support_axis_height",
            )
        }
        for name, value in scalars.items():
            require_number(name, value, positive=True)
        if not all(math.isfinite(a) for a in angles) or len(angles) < 1:
            raise GeometryError(f"pin_angles_deg must be finite and non-empty, got {angles!r}")
        if self.support_axis_height < self.outer_radius + 0.1:
            raise GeometryError("support_axis_height must exceed outer_radius + 0.1 m")
        if self.inner_radius >= self.outer_radius:
            raise GeometryError("inner_radius must be smaller than outer_radius")
        if self.clearance >= 0.1 * self.pin_diameter:
            raise GeometryError("clearance must be a small fraction (< 10 %) of the pin diameter")
        for name in ("pin_chamfer_angle_deg", "hole_chamfer_angle_deg"):
            if not 5.0 <= getattr(self, name) <= 75.0:
                raise GeometryError(f"{name} must lie in [5, 75] deg")
        if self.pin_tip_radius <= 0.0:
            raise GeometryError("pin chamfer too long/steep: it consumes the whole pin radius")
        if self.pin_chamfer_length >= self.pin_protrusion:
            raise GeometryError("pin_chamfer_length must be shorter than pin_protrusion")
        if self.hole_depth < self.pin_protrusion:
            raise GeometryError("hole_depth must be >= pin_protrusion (pins must seat fully)")
        if self.hole_chamfer_depth >= self.hole_depth:
            raise GeometryError("hole chamfer deeper than the hole")
        r_m = self.hole_mouth_radius
        if not (
            self.inner_radius < self.pin_circle_radius - r_m
            and self.pin_circle_radius + r_m < self.outer_radius
        ):
            raise GeometryError("hole mouths must lie inside the face annulus")
        t = np.radians(np.asarray(angles))
        pts = self.pin_circle_radius * np.stack([np.cos(t), np.sin(t)], axis=1)
        if len(angles) > 1:
            dist = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
            dist[np.diag_indices(len(angles))] = np.inf
            if dist.min() <= 2.0 * r_m:
                raise GeometryError("hole mouths overlap: pins too close together")

    # --- derived dimensions -------------------------------------------------------------------
    @property
    def n_pins(self) -> int:
        return len(self.pin_angles_deg)

    @property
    def pin_radius(self) -> float:
        """Pin radius r_p [m]."""
        return 0.5 * self.pin_diameter

    @property
    def hole_radius(self) -> float:
        """Hole radius r_h = r_p + clearance / 2 [m]."""
        return 0.5 * (self.pin_diameter + self.clearance)

    @property
    def pin_tip_radius(self) -> float:
        """Radius of the flat at the pin tip, r_p - chamfer_length tan(angle) [m]."""
        return self.pin_radius - self.pin_chamfer_length * math.tan(
            math.radians(self.pin_chamfer_angle_deg)
        )

    @property
    def hole_mouth_radius(self) -> float:
        """Radius of the hole chamfer where it meets the face, r_h + chamfer width [m]."""
        return self.hole_radius + self.hole_chamfer_width

    @property
    def hole_chamfer_depth(self) -> float:
        """Axial depth of the hole chamfer [m]."""
        return self.hole_chamfer_width / math.tan(math.radians(self.hole_chamfer_angle_deg))

    @property
    def catch_radius(self) -> float:
        """Largest tip-to-hole-axis offset the lead-ins still catch: mouth - tip radius [m]."""
        return self.hole_mouth_radius - self.pin_tip_radius

    @property
    def pin_angles_rad(self) -> np.ndarray:
        return np.radians(np.asarray(self.pin_angles_deg))


# --- pin and hole frames, each in its own face frame ------------------------------------------
def _circle_points(geometry: SegmentGeometry) -> np.ndarray:
    t = geometry.pin_angles_rad
    r = geometry.pin_circle_radius
    return np.stack([r * np.cos(t), np.zeros_like(t), r * np.sin(t)], axis=1)


def hole_centres(geometry: SegmentGeometry) -> np.ndarray:
    """Centres of H1..Hn where their axes pierce the movable face (movable face frame), (n, 3)."""
    return _circle_points(geometry)


def hole_axis() -> np.ndarray:
    """Unit axis of every hole, from its mouth toward its bottom (movable face frame): -Y."""
    return np.array([0.0, -1.0, 0.0])


def pin_base_centres(geometry: SegmentGeometry) -> np.ndarray:
    """Centres of the pins where they leave the fixed face (G1..Gn), fixed face frame, (n, 3)."""
    return _circle_points(geometry)


def pin_tip_centres(geometry: SegmentGeometry) -> np.ndarray:
    """Centres of the pin tip flats, fixed face frame, (n, 3) [m] (y = -pin_protrusion)."""
    return _circle_points(geometry) + pin_axis() * geometry.pin_protrusion


def pin_axis() -> np.ndarray:
    """Unit axis of every pin, from its base toward its tip (fixed face frame): -Y."""
    return np.array([0.0, -1.0, 0.0])


# --- capture range ------------------------------------------------------------------------------
def rotation_zyx(rx: float, ry: float, rz: float) -> np.ndarray:
    """R = Rz(rz) Ry(ry) Rx(rx) [rad], the project's [RX, RY, RZ] convention."""
    ca, cb, cc = math.cos(rx), math.cos(ry), math.cos(rz)
    sa, sb, sc = math.sin(rx), math.sin(ry), math.sin(rz)
    return np.array(
        [
            [cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
            [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
            [-sb, cb * sa, cb * ca],
        ]
    )


def pin_tip_lateral_errors(
    geometry: SegmentGeometry, x: float, z: float, rx: float, ry: float, rz: float
) -> np.ndarray:
    """Distance of each pin tip centre from its hole axis when the tip crosses the movable face.

    The movable face frame is offset from the fixed face frame by translation (x, y, z) [m] and
    rotation R = Rz(rz) Ry(ry) Rx(rx) [rad], y being the approach coordinate; for each pin y is
    chosen so that its tip centre lies in the movable face plane, and the returned value [m] is
    the in-plane distance from the tip centre to the hole axis there. The pin is caught by the
    lead-ins if this is below ``geometry.catch_radius``. Shape (n,).
    """
    R = rotation_zyx(rx, ry, rz)
    tips = pin_tip_centres(geometry)
    a = R[:, 1]  # movable +Y in fixed coordinates
    # tip in movable coords: R^T (tip - t); its y: a . (tip - (x, y, z)) = 0 -> solve for y
    y = (tips @ a - a[0] * x - a[2] * z) / a[1]
    t = np.stack([np.full_like(y, x), y, np.full_like(y, z)], axis=1)
    tips_m = (tips - t) @ R  # row-wise R^T (tip - t)
    d = tips_m - hole_centres(geometry)
    return np.hypot(d[:, 0], d[:, 2])
