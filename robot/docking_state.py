"""Docking phase machine over the contact diagnostics (``robot.contact.ContactResult``).

Phases, checked in this order each substep:

1. RIGID_COLLISION: the largest contact resultant (any pin/hole pair or the face) exceeds
   ``force_limit`` [N]. Latches: once entered it stays until ``reset``.
2. DOCKED: every pin at full depth (insertion depth >= full_depth - depth_tolerance), every pin
   engaged in its hole, and the faces seated.
3. INSERTING: at least one pin tip engaged inside its hole (past the face plane, within the
   mouth), with or without force (a centred pin slides in the clearance force-free).
4. CONTACT: some contact force (> contact_force_threshold) but no pin inside a hole yet
   (e.g. a pin tip on the face beside its hole).
5. APPROACH: none of the above.

Except for the latch the phase is a function of the current diagnostics, so a pin pulled back
out of its hole goes back to CONTACT or APPROACH.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from robot.checks import require_number
from robot.errors import RobotError
from robot.segments import SegmentGeometry


class DockingPhase(enum.Enum):
    APPROACH = "approach"
    CONTACT = "contact"
    INSERTING = "inserting"
    DOCKED = "docked"
    RIGID_COLLISION = "rigid_collision"


@dataclass(frozen=True)
class DockingParams:
    """Thresholds of the phase machine. SI units.

    Attributes:
        full_depth: pin insertion depth of the mated pose, = pin_protrusion [m].
        depth_tolerance: how far short of full depth still counts as docked [m].
        force_limit: contact resultant above which the docking is a rigid collision [N]
            (200 N: twice the paper's largest compliant peak, 96.7 N in Fig. 12).
        contact_force_threshold: resultant above which a contact counts [N].
    """

    full_depth: float = 0.030
    depth_tolerance: float = 5.0e-4
    force_limit: float = 200.0
    contact_force_threshold: float = 0.1

    def __post_init__(self) -> None:
        for name in ("full_depth", "depth_tolerance", "force_limit", "contact_force_threshold"):
            require_number(name, getattr(self, name), nonnegative=True, error=RobotError)
        if self.full_depth <= 0.0 or self.force_limit <= 0.0:
            raise RobotError("full_depth and force_limit must be > 0")
        if self.depth_tolerance >= self.full_depth:
            raise RobotError("depth_tolerance must be smaller than full_depth")
        if self.contact_force_threshold >= self.force_limit:
            raise RobotError("contact_force_threshold must be below force_limit")

    @classmethod
    def for_geometry(cls, geometry: SegmentGeometry, **overrides) -> DockingParams:
        """Parameters whose full depth is the geometry's pin protrusion."""
        return cls(full_depth=geometry.pin_protrusion, **overrides)


def next_phase(phase: DockingPhase, diagnostics, params: DockingParams) -> DockingPhase:
    """Phase after one substep, from the previous phase and a ``ContactResult``.

    ``diagnostics`` needs: max_contact_force [N], insertion_depth (n,) [m], engaged (n,),
    faces_seated.
    """
    if not isinstance(phase, DockingPhase):
        raise RobotError(f"phase must be a DockingPhase, got {phase!r}")
    force = float(diagnostics.max_contact_force)
    if not math.isfinite(force):
        raise RobotError("max_contact_force must be finite")
    if phase is DockingPhase.RIGID_COLLISION or force > params.force_limit:
        return DockingPhase.RIGID_COLLISION
    engaged = np.asarray(diagnostics.engaged, dtype=bool).tolist()  # a few pins: Python bools
    if bool(diagnostics.faces_seated) and all(engaged):
        depth = np.asarray(diagnostics.insertion_depth, dtype=float)
        if bool((depth >= params.full_depth - params.depth_tolerance).all()):
            return DockingPhase.DOCKED
    if any(engaged):
        return DockingPhase.INSERTING
    if force > params.contact_force_threshold:
        return DockingPhase.CONTACT
    return DockingPhase.APPROACH


# the phases by code, for compiled callers (:func:`next_phase_code`)
PHASES = (
    DockingPhase.APPROACH,
    DockingPhase.CONTACT,
    DockingPhase.INSERTING,
    DockingPhase.DOCKED,
    DockingPhase.RIGID_COLLISION,
)
PHASE_CODE = {phase: code for code, phase in enumerate(PHASES)}


def phase_thresholds(params: DockingParams) -> np.ndarray:
    """[force_limit, contact_force_threshold, full_depth - depth_tolerance] for
    :func:`next_phase_code`."""
    full = params.full_depth - params.depth_tolerance
    return np.array([params.force_limit, params.contact_force_threshold, full])


@njit(cache=True, nogil=True)
def next_phase_code(code, max_force, depth, engaged, seated, thresholds) -> int:
    """:func:`next_phase` on codes (index into :data:`PHASES`), for a compiled substep:
    ``max_force`` [N], ``depth`` (n,) [m], ``engaged`` (n,) bool, ``seated`` bool of the
    contact, ``thresholds`` from :func:`phase_thresholds` (a finite force is the caller's
    to ensure)."""
    if code == 4 or max_force > thresholds[0]:
        return 4
    n = engaged.shape[0]
    any_engaged, all_engaged = False, True
    for i in range(n):
        if engaged[i]:
            any_engaged = True
        else:
            all_engaged = False
    if seated and all_engaged:
        full = True
        for i in range(n):
            if not depth[i] >= thresholds[2]:
                full = False
        if full:
            return 3
    if any_engaged:
        return 2
    if max_force > thresholds[1]:
        return 1
    return 0


@dataclass
class DockingMonitor:
    """Thin stateful wrapper: holds the phase and the peak force seen since ``reset``."""

    params: DockingParams = field(default_factory=DockingParams)
    phase: DockingPhase = DockingPhase.APPROACH
    peak_force: float = 0.0

    def step(self, diagnostics) -> DockingPhase:
        """Advance one substep; returns the new phase (unchanged state on bad input)."""
        phase = next_phase(self.phase, diagnostics, self.params)
        self.phase = phase
        self.peak_force = max(self.peak_force, float(diagnostics.max_contact_force))
        return phase

    def reset(self) -> None:
        self.phase = DockingPhase.APPROACH
        self.peak_force = 0.0
