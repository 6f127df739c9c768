"""Stewart platform geometry: one frozen, validated dataclass and the points it implies.

Layout (world frame: Z up, origin at the centre of the base joint circle, docking axis +Y):

- Six base joints (universal) on a circle of radius ``base_radius`` [m] in the plane z = 0, in
  three pairs at ``120 k +- base_pair_half_angle`` [deg].
- Six platform joints (spherical) on a circle of radius ``platform_radius`` [m] in the platform
  plane, in three pairs at ``60 + 120 k +- platform_pair_half_angle`` [deg], so each leg runs to
  the neighbouring pair (the classic 6-UPS layout with alternating leg inclination).
- Home pose: platform frame at (0, 0, ``nominal_height``), axes parallel to the world's.
- Leg length l [m] is the distance between the base and platform joint centres; the actuator
  allows ``l0 - stroke/2 <= l <= l0 + stroke/2`` with l0 the home length.

Frames fixed to the platform (offsets in the platform frame):

- ``sensor``: the six-axis sensor flange, ``sensor_height`` above the platform frame.
- The load beyond the flange (load-bearing tool, sensor top, movable segment) is the paper's
  equivalent mass block, m_B = 52.68 kg. Table 1 of the paper (its size and inertia) is
  missing: we take the bounding cuboid of the movable segment, lx x ly x lz =
  0.36 x 0.60 x 0.36 m (a 0.18 m radius, 0.60 m long segment lying along Y), centred
  ``payload_com_in_sensor`` above the flange, which gives
  Ixx = Izz = m (0.60^2 + 0.36^2) / 12 = 2.149 kg*m^2, Iyy = m (0.36^2 + 0.36^2) / 12 =
  1.138 kg*m^2.
- ``end_face``: the centre of the movable segment's end face, at the +Y end of the segment.

Defaults are sized for a platform rated for 100 kg: 15 kg top plate + 52.68 kg load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.checks import require_number
from robot.errors import GeometryError

PAPER_LOAD_MASS_KG = 52.68


def _vec3(value) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,):
        raise GeometryError(f"expected a 3-vector, got shape {arr.shape}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def cuboid_inertia(mass: float, size: tuple[float, float, float]) -> tuple[float, float, float]:
    """Principal inertia [kg*m^2] of a uniform cuboid of ``mass`` [kg] and edge lengths [m]."""
    lx, ly, lz = size
    return (
        mass * (ly**2 + lz**2) / 12.0,
        mass * (lx**2 + lz**2) / 12.0,
        mass * (lx**2 + ly**2) / 12.0,
    )


def cylinder_inertia(mass: float, radius: float, length: float) -> tuple[float, float, float]:
    """Principal inertia [kg*m^2] of a solid cylinder along its local z axis."""
    transverse = mass * (3.0 * radius**2 + length**2) / 12.0
    return (transverse, transverse, 0.5 * mass * radius**2)


@dataclass(frozen=True)
class StewartGeometry:
    """Dimensions, limits and masses of the Stewart platform and its load. SI units.

    Attributes:
        base_radius: radius of the base joint circle [m].
        platform_radius: radius of the platform joint circle [m].
        base_pair_half_angle_deg: half the angular spacing of a base joint pair [deg].
        platform_pair_half_angle_deg: half the angular spacing of a platform joint pair [deg].
        nominal_height: platform frame height above the base plane at home [m].
        stroke: total actuator stroke, centred on the home leg length [m].
        universal_limit_deg: max angle between a leg and the base normal (+Z) [deg].
        spherical_limit_deg: max angle between a leg and the platform normal [deg].
        cylinder_mass, cylinder_length, cylinder_radius: lower leg body on the universal
            joint [kg], [m], [m]; its centre of mass is ``cylinder_com`` [m] from the base joint.
        rod_mass, rod_length, rod_radius: piston rod [kg], [m], [m]; its centre of mass is
            ``rod_com`` [m] below the platform joint, along the leg.
        cross_mass: mass of each universal-joint cross [kg].
        plate_mass, plate_radius, plate_thickness: platform top plate [kg], [m], [m].
        sensor_height: sensor flange above the platform frame [m].
        payload_mass: equivalent load beyond the sensor flange [kg] (paper: 52.68 kg).
        payload_size: its cuboid edges (lx, ly, lz) [m].
        payload_com_in_sensor: its centre of mass in the sensor frame [m].
        segment_radius, segment_length: the movable segment, a cylinder along Y [m].
        face_in_sensor: end-face centre in the sensor frame [m].
        max_leg_force: actuator force limit [N].
        max_leg_speed: actuator speed limit [m/s].
        min_inverse_condition: smallest acceptable 1/cond(J) before a pose counts as
            near-singular [-].
    """

    base_radius: float = 0.50
    platform_radius: float = 0.30
    base_pair_half_angle_deg: float = 15.0
    platform_pair_half_angle_deg: float = 15.0
    nominal_height: float = 0.65
    stroke: float = 0.20
    universal_limit_deg: float = 40.0
    spherical_limit_deg: float = 40.0
    cylinder_mass: float = 3.0
    cylinder_length: float = 0.45
    cylinder_radius: float = 0.040
    cylinder_com: float = 0.20
    rod_mass: float = 1.5
    rod_length: float = 0.45
    rod_radius: float = 0.022
    rod_com: float = 0.20
    cross_mass: float = 0.10
    plate_mass: float = 15.0
    plate_radius: float = 0.36
    plate_thickness: float = 0.04
    sensor_height: float = 0.06
    payload_mass: float = PAPER_LOAD_MASS_KG
    payload_size: tuple[float, float, float] = (0.36, 0.60, 0.36)
    payload_com_in_sensor: tuple[float, float, float] = (0.0, 0.0, 0.25)
    segment_radius: float = 0.18
    segment_length: float = 0.60
    face_in_sensor: tuple[float, float, float] = (0.0, 0.30, 0.25)
    max_leg_force: float = 3000.0
    max_leg_speed: float = 0.15
    min_inverse_condition: float = 0.02

    def __post_init__(self) -> None:
        for name in (
            "payload_size",
            "payload_com_in_sensor",
            "face_in_sensor",
        ):
            object.__setattr__(self, name, _vec3(getattr(self, name)))
        scalars = {
            k: getattr(self, k)
            for k in self.__dataclass_fields__
            if k not in ("payload_size", "payload_com_in_sensor", "face_in_sensor")
        }
        for name, value in scalars.items():
            require_number(name, value, positive=True)
        vectors = self.payload_size + self.payload_com_in_sensor + self.face_in_sensor
        if not all(math.isfinite(v) for v in vectors):
            raise GeometryError("payload_size, payload_com_in_sensor, face_in_sensor: not finite")
        if min(self.payload_size) <= 0.0:
            raise GeometryError(f"payload_size must be positive, got {self.payload_size}")
        if self.base_pair_half_angle_deg >= 60.0 or self.platform_pair_half_angle_deg >= 60.0:
            raise GeometryError("pair half angles must be below 60 deg")
        if self.universal_limit_deg >= 90.0 or self.spherical_limit_deg >= 90.0:
            raise GeometryError("joint angle limits must be below 90 deg")
        if self.min_inverse_condition >= 1.0:
            raise GeometryError("min_inverse_condition must be below 1")
        lengths = np.linalg.norm(self.platform_points_home - self.base_points, axis=1)
        if self.stroke >= 2.0 * float(lengths.min()):
            raise GeometryError("stroke must be shorter than twice the home leg length")
        if self.cylinder_com >= self.cylinder_length or self.rod_com >= self.rod_length:
            raise GeometryError("leg centres of mass must lie within their bodies")
        if self.sensor_height <= self.plate_thickness:
            raise GeometryError("sensor_height must exceed plate_thickness (sensor on the plate)")

    # -- joint positions -------------------------------------------------------------------
    @property
    def base_angles_rad(self) -> np.ndarray:
        """Angular positions of the six base joints [rad], legs 0..5."""
        h = math.radians(self.base_pair_half_angle_deg)
        return np.array([2.0 * math.pi * k / 3.0 + s * h for k in range(3) for s in (-1, 1)])

    @property
    def platform_angles_rad(self) -> np.ndarray:
        """Angular positions of the six platform joints [rad], matched to the legs."""
        h = math.radians(self.platform_pair_half_angle_deg)
        third = 2.0 * math.pi / 3.0
        # leg 2k-1/2k run to the pair centred at 60 + 120 (k-1) deg; see the module docstring
        angles = []
        for k in range(3):
            angles.append(third * k - math.pi / 3.0 + h)  # pair centred at -60 + 120 k
            angles.append(third * k + math.pi / 3.0 - h)  # pair centred at +60 + 120 k
        return np.array(angles)

    @property
    def base_points(self) -> np.ndarray:
        """Base joint centres in the world frame, shape (6, 3) [m]."""
        a = self.base_angles_rad
        r = self.base_radius
        return np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(6)])

    @property
    def platform_points(self) -> np.ndarray:
        """Platform joint centres in the platform frame, shape (6, 3) [m]."""
        a = self.platform_angles_rad
        r = self.platform_radius
        return np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(6)])

    @property
    def home_position(self) -> np.ndarray:
        """Platform frame origin at home, world frame [m]."""
        return np.array([0.0, 0.0, self.nominal_height])

    @property
    def platform_points_home(self) -> np.ndarray:
        """Platform joint centres at home, world frame, shape (6, 3) [m]."""
        return self.platform_points + self.home_position

    @property
    def home_leg_lengths(self) -> np.ndarray:
        """Leg lengths at home [m], shape (6,)."""
        return np.linalg.norm(self.platform_points_home - self.base_points, axis=1)

    @property
    def home_leg_directions(self) -> np.ndarray:
        """Unit leg vectors (base -> platform joint) at home, shape (6, 3)."""
        d = self.platform_points_home - self.base_points
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    @property
    def leg_length_min(self) -> np.ndarray:
        """Shortest allowed leg length per leg [m]."""
        return self.home_leg_lengths - 0.5 * self.stroke

    @property
    def leg_length_max(self) -> np.ndarray:
        """Longest allowed leg length per leg [m]."""
        return self.home_leg_lengths + 0.5 * self.stroke

    # -- frames fixed to the platform ------------------------------------------------------
    @property
    def sensor_in_platform(self) -> np.ndarray:
        """Sensor flange origin in the platform frame [m] (axes parallel to the platform's)."""
        return np.array([0.0, 0.0, self.sensor_height])

    @property
    def face_in_platform(self) -> np.ndarray:
        """End-face centre in the platform frame [m]."""
        return self.sensor_in_platform + np.asarray(self.face_in_sensor)

    @property
    def payload_com_in_platform(self) -> np.ndarray:
        """Load centre of mass in the platform frame [m]."""
        return self.sensor_in_platform + np.asarray(self.payload_com_in_sensor)

    @property
    def payload_inertia(self) -> tuple[float, float, float]:
        """Principal inertia of the load about its centre of mass [kg*m^2]."""
        return cuboid_inertia(self.payload_mass, self.payload_size)
