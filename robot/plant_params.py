"""Parameters of the simulated ("true") Stewart plant: what the controllers do not know.

The controllers get :class:`robot.nominal.NominalModel` (nominal payload, no friction). The plant
differs from it by the payload's mass, centre of mass and inertia, leg friction, and has
stroke end-stops. The paper says only that the Coriolis and friction terms are unknown to the
controller; the defaults below are our choice:

- payload mass +4 % (54.79 kg instead of 52.68 kg), inertia scaled with it, centre of mass
  offset by (+3, -4, +5) mm in the sensor frame;
- leg friction: viscous 60 N*s/m, Coulomb 15 N regularised as ``F_c tanh(v / v_eps)`` with
  ``v_eps`` = 2 mm/s (a typical ball-screw actuator of this size);
- end-stops: 1e6 N/m with 8e3 N*s/m damping: damping ratio 0.65-1.1 for the 14-39 kg a leg
  sees against its stop (the leg-space inertia's smallest eigenvalue, ~14 kg, to
  1 / (Lambda^-1)_ii, 26-39 kg); omega dt = 0.27 at 1 ms steps, well inside the stability limit.

:meth:`TruePlantParams.ideal` gives a plant equal to the nominal model (no friction, exact
payload), used by the statics tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from robot.checks import require_number
from robot.errors import GeometryError
from robot.geometry import StewartGeometry, cuboid_inertia


def _finite_vec(name: str, value, n: int) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise GeometryError(f"{name} must be {n} finite numbers, got {value!r}")
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class FrictionParams:
    """Leg friction, per prismatic actuator.

    Attributes:
        viscous: viscous coefficient [N*s/m].
        coulomb: Coulomb level [N].
        velocity_scale: regularisation speed ``v_eps`` of ``tanh(v / v_eps)`` [m/s].
    """

    viscous: float = 60.0
    coulomb: float = 15.0
    velocity_scale: float = 2e-3

    def __post_init__(self) -> None:
        require_number("viscous", self.viscous, nonnegative=True)
        require_number("coulomb", self.coulomb, nonnegative=True)
        require_number("velocity_scale", self.velocity_scale, positive=True)

    def forces(self, leg_velocities: np.ndarray) -> np.ndarray:
        """Friction force on each leg [N] (opposes the leg rate ``leg_velocities`` [m/s])."""
        v = np.asarray(leg_velocities, dtype=float)
        return -self.viscous * v - self.coulomb * np.tanh(v / self.velocity_scale)


@dataclass(frozen=True)
class EndStopParams:
    """Stroke end-stops: unilateral spring-damper outside [l_min, l_max] on each leg.

    The force acts only while the leg is past a limit, pushes it back in, and never pulls
    (a damping term that would pull the leg into the stop is clipped to zero).

    Attributes:
        stiffness: [N/m].
        damping: [N*s/m].
    """

    stiffness: float = 1e6
    damping: float = 8e3

    def __post_init__(self) -> None:
        require_number("stiffness", self.stiffness, positive=True)
        require_number("damping", self.damping, nonnegative=True)

    def forces(
        self, stroke: np.ndarray, rate: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(force on each leg [N], contact flags (6,) bool) for prismatic values ``stroke`` [m]."""
        below = np.minimum(stroke - lower, 0.0)  # <= 0
        above = np.maximum(stroke - upper, 0.0)  # >= 0
        f_low = np.maximum(-self.stiffness * below - self.damping * rate, 0.0)
        f_high = np.minimum(-self.stiffness * above - self.damping * rate, 0.0)
        contact_low, contact_high = below < 0.0, above > 0.0
        force = np.where(contact_low, f_low, 0.0) + np.where(contact_high, f_high, 0.0)
        return force, contact_low | contact_high


@dataclass(frozen=True)
class PayloadSpec:
    """The load beyond the sensor flange: a rigid body with principal axes along the sensor's.

    Attributes:
        mass: [kg].
        com_in_sensor: centre of mass in the sensor frame [m].
        inertia: principal moments about the centre of mass, sensor axes [kg*m^2].
    """

    mass: float
    com_in_sensor: tuple[float, float, float]
    inertia: tuple[float, float, float]

    def __post_init__(self) -> None:
        require_number("payload mass", self.mass, positive=True)
        object.__setattr__(
            self, "com_in_sensor", _finite_vec("com_in_sensor", self.com_in_sensor, 3)
        )
        object.__setattr__(self, "inertia", _finite_vec("inertia", self.inertia, 3))
        a, b, c = self.inertia
        if min(self.inertia) <= 0.0 or a + b < c or b + c < a or a + c < b:
            raise GeometryError(f"payload inertia violates the triangle inequality: {self.inertia}")

    @classmethod
    def nominal(cls, geometry: StewartGeometry) -> PayloadSpec:
        """The payload the URDF and the nominal model use."""
        return cls(geometry.payload_mass, geometry.payload_com_in_sensor, geometry.payload_inertia)

    @property
    def inertia_matrix(self) -> np.ndarray:
        """Inertia about the centre of mass, sensor axes, (3, 3) [kg*m^2]."""
        return np.diag(self.inertia)


@dataclass(frozen=True)
class TruePlantParams:
    """What the simulated plant is, as opposed to what the controller knows.

    Attributes:
        payload_mass_factor: true payload mass / nominal [-].
        payload_com_offset: true minus nominal payload centre of mass, sensor frame [m].
        gravity: gravity vector, world frame [m/s^2].
        friction: leg friction.
        end_stop: stroke end-stops.
        leg_force_limit: actuator saturation [N]; None uses ``geometry.max_leg_force``.
    """

    payload_mass_factor: float = 1.04
    payload_com_offset: tuple[float, float, float] = (0.003, -0.004, 0.005)
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    friction: FrictionParams = field(default_factory=FrictionParams)
    end_stop: EndStopParams = field(default_factory=EndStopParams)
    leg_force_limit: float | None = None

    def __post_init__(self) -> None:
        require_number("payload_mass_factor", self.payload_mass_factor, positive=True)
        for name, n in (("payload_com_offset", 3), ("gravity", 3)):
            object.__setattr__(self, name, _finite_vec(name, getattr(self, name), n))
        if not isinstance(self.friction, FrictionParams):
            raise GeometryError("friction must be a FrictionParams")
        if not isinstance(self.end_stop, EndStopParams):
            raise GeometryError("end_stop must be an EndStopParams")
        if self.leg_force_limit is not None:
            require_number("leg_force_limit", self.leg_force_limit, positive=True)

    @classmethod
    def ideal(cls, gravity=(0.0, 0.0, -9.81)) -> TruePlantParams:
        """A plant equal to the nominal model: exact payload, no friction (end-stops kept)."""
        return cls(
            payload_mass_factor=1.0,
            payload_com_offset=(0.0, 0.0, 0.0),
            gravity=gravity,
            friction=FrictionParams(0.0, 0.0),
        )

    def payload(self, geometry: StewartGeometry) -> PayloadSpec:
        """The true payload (same cuboid shape, mass scaled, centre of mass offset)."""
        mass = geometry.payload_mass * self.payload_mass_factor
        com = np.asarray(geometry.payload_com_in_sensor) + np.asarray(self.payload_com_offset)
        return PayloadSpec(mass, tuple(com), cuboid_inertia(mass, geometry.payload_size))

    def force_limit(self, geometry: StewartGeometry) -> float:
        """Actuator saturation [N]."""
        return geometry.max_leg_force if self.leg_force_limit is None else self.leg_force_limit


@dataclass(frozen=True)
class SimulationParams:
    """Numerics of the closed-chain integrator.

    Attributes:
        dt: fixed step [s] (semi-implicit Euler).
        baumgarte_kp: loop-closure position gain [1/s^2].
        baumgarte_kd: loop-closure velocity gain [1/s].
        max_constraint_residual: residual above which the plant counts as diverged [m].
        check_every: steps between loop-closure checks [-].
        projection_tolerance: at a check, a residual above this is removed by projecting q
            back onto the loops (one Gauss-Newton step) [m].
    """

    dt: float = 1e-3
    baumgarte_kp: float = 1e4
    baumgarte_kd: float = 200.0
    max_constraint_residual: float = 1e-3
    check_every: int = 10
    projection_tolerance: float = 1e-7

    def __post_init__(self) -> None:
        require_number("dt", self.dt, positive=True)
        require_number("baumgarte_kp", self.baumgarte_kp, nonnegative=True)
        require_number("baumgarte_kd", self.baumgarte_kd, nonnegative=True)
        require_number("max_constraint_residual", self.max_constraint_residual, positive=True)
        require_number("projection_tolerance", self.projection_tolerance, positive=True)
        if not isinstance(self.check_every, int) or self.check_every < 1:
            raise GeometryError(f"check_every must be an int >= 1, got {self.check_every!r}")
        if self.dt > 0.01:
            raise GeometryError(f"dt must be at most 10 ms, got {self.dt}")
