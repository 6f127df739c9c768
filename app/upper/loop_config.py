"""What decides a run of the loop (:class:`LoopConfig`) and what one tick did
(:class:`TickRecord`). World axes, SI units."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np

from app.lower.safety import SafetyParams
from app.upper.world import Misalignment

MOTION_CONTROLLERS = ("arsmc", "inverse-dynamics", "position")


class LoopError(ValueError):
    """A loop configuration is invalid."""


@dataclass(frozen=True)
class LoopConfig:
    """Everything that decides a run. Times [s]; ``seed`` drives all randomness."""

    scenario: str = "hold"
    scenario_args: tuple[tuple[str, object], ...] = ()
    order: str = "fractional"
    damping: str = "variable"
    motion: str = "arsmc"
    compliance: bool = True
    misalignment: Misalignment = field(default_factory=Misalignment)
    seed: int = 0
    sensor_noise: bool = True
    control_dt: float = 0.005
    plant_dt: float = 0.001
    reference_margin: float = 0.02
    collision_limit: float = 200.0
    safety: SafetyParams = field(default_factory=SafetyParams)

    def __post_init__(self) -> None:
        if self.motion not in MOTION_CONTROLLERS:
            raise LoopError(f"motion must be one of {MOTION_CONTROLLERS}, got {self.motion!r}")
        for name in ("control_dt", "plant_dt"):
            value = getattr(self, name)
            if not (isinstance(value, float | int) and math.isfinite(value) and value > 0):
                raise LoopError(f"{name} must be a positive number, got {value!r}")
        n = round(self.control_dt / self.plant_dt)
        if n < 1 or abs(n * self.plant_dt - self.control_dt) > 1e-12:
            raise LoopError(
                f"plant_dt {self.plant_dt} must divide control_dt {self.control_dt} exactly"
            )

    @cached_property
    def n_sub(self) -> int:
        """Plant substeps per control tick."""
        return round(self.control_dt / self.plant_dt)


class TickRecord(NamedTuple):
    """What one tick did (world axes, SI), for experiments and the console."""

    t: float
    face_planned: np.ndarray
    face_reference: np.ndarray
    face_actual: np.ndarray
    wrench_raw: np.ndarray
    wrench_filtered: np.ndarray
    wrench_face: np.ndarray
    wrench_contact: np.ndarray
    wrench_injected: np.ndarray
    x_e: np.ndarray
    alpha: np.ndarray
    damping: np.ndarray
    leg_lengths: np.ndarray
    leg_reference: np.ndarray
    leg_forces: np.ndarray
    stroke_usage: np.ndarray
    sliding: np.ndarray
    inertia_estimate: np.ndarray
    contact_force_max: float
    pin_lateral_max: float
    pin_depths: np.ndarray
    phase: str
    inertia_true: np.ndarray | None = None  # (6,) the plant's own leg-space inertia diagonal [kg]
