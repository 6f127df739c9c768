"""The operator's scenarios: where the robot starts, the planned face trajectory, what is
compliant, and the wrenches a test injects, all in sim time.

- ``hold``: hold the home pose; the operator injects wrenches by hand.
- ``response`` (paper Fig. 8, Table 2): hold still, then a step wrench at the end face.
- ``tracking`` (paper Fig. 9, Table 3): no planned motion; +20 N along Z for 3 s, then -20 N
  for 3 s: all motion is made by the admittance law.
- ``docking`` (paper Figs. 10-12): Process 1 brings the movable segment along +Y to just short
  of contact; Process 2 inserts the pins slowly while the admittance law adjusts X, Z and the
  three rotations (Y, the docking axis, follows the plan: it is masked stiff).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.upper.world import DockingCell
from control.trajectory import QuinticTrajectory

SCENARIO_NAMES = ("hold", "response", "tracking", "docking")
ALL_COMPLIANT = (True,) * 6
DOCKING_MASK = (True, False, True, True, True, True)
NONE_COMPLIANT = (False,) * 6


class ScenarioError(ValueError):
    """Unknown scenario or invalid scenario setting."""


@dataclass(frozen=True)
class Injection:
    """A scheduled test wrench: at sim time ``t`` [s], ``profile`` with ``wrench`` (6,)."""

    t: float
    profile: str
    wrench: tuple[float, ...] = (0.0,) * 6
    duration: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """A scenario: start face pose (6,), planned face trajectory, compliance mask, injections.

    ``release_at`` [s] lists sim times at which the test wrench is released (ramped out).
    """

    name: str
    plan: QuinticTrajectory
    mask: tuple[bool, ...]
    injections: tuple[Injection, ...] = ()
    release_at: tuple[float, ...] = ()
    duration: float = float("inf")

    @property
    def start_face_pose(self) -> np.ndarray:
        return self.plan.waypoints[0].copy()


def _hold(pose: np.ndarray) -> QuinticTrajectory:
    return QuinticTrajectory(np.stack([pose, pose]), np.array([1.0]))


def hold(cell: DockingCell, pose: np.ndarray | None = None) -> Scenario:
    """Hold ``pose`` (default the home face pose) with every axis compliant."""
    pose = cell.home_face_pose if pose is None else np.asarray(pose, dtype=float)
    return Scenario("hold", _hold(pose), ALL_COMPLIANT)


def response(
    cell: DockingCell,
    axis: int = 2,
    value: float = 20.0,
    t_step: float = 0.5,
    duration: float = 5.0,
) -> Scenario:
    """Hold still, then step ``value`` [N or N*m] on ``axis`` (0..5) at ``t_step`` [s]."""
    if axis not in range(6):
        raise ScenarioError(f"axis must be 0..5, got {axis!r}")
    wrench = np.zeros(6)
    wrench[axis] = value
    return Scenario(
        "response",
        _hold(cell.home_face_pose),
        ALL_COMPLIANT,
        injections=(Injection(t_step, "step", tuple(wrench)),),
        duration=duration,
    )


def tracking(
    cell: DockingCell, force: float = 20.0, t_on: float = 1.0, dwell: float = 3.0, tail: float = 2.0
) -> Scenario:
    """+force along Z for ``dwell`` [s], then -force for ``dwell``, then release."""
    up = (0.0, 0.0, force, 0.0, 0.0, 0.0)
    down = (0.0, 0.0, -force, 0.0, 0.0, 0.0)
    return Scenario(
        "tracking",
        _hold(cell.home_face_pose),
        ALL_COMPLIANT,
        injections=(Injection(t_on, "step", up), Injection(t_on + dwell, "step", down)),
        release_at=(t_on + 2 * dwell,),
        duration=t_on + 2 * dwell + tail,
    )


def docking(
    cell: DockingCell,
    compliance: bool = True,
    wait: float = 1.0,
    approach_time: float = 3.0,
    insert_time: float = 15.0,
    approach_stop: float = 0.001,
    preload: float = 3.0e-3,
    tail: float = 4.0,
) -> Scenario:
    """Process 1 (approach without contact), then Process 2 (insertion) along +Y.

    The approach stops ``approach_stop`` [m] before the pin tips reach the movable face; the
    insertion ends ``preload`` [m] past the nominal seating, so the faces are pressed together:
    with the servo's soft axial stiffness that is a push of about 55 N, enough for the seating
    contact to overcome the rotational admittance springs (K_P = 8 N*m/deg) that pull the
    face back toward the planned (misaligned) attitude, up to the corners of the capture
    range (+-3 mm, +-0.5 deg). With 0.2 mm the faces stay 0.5 mm apart at the rim; with 2 mm,
    0.14 mm at the worst corner (seated means within 0.1 mm).
    """
    start = cell.start_face_pose
    contact_gap = cell.segments.pin_protrusion + approach_stop
    before_contact = cell.docked_face_pose - np.array([0, contact_gap, 0, 0, 0, 0])
    seated = cell.docked_face_pose + np.array([0, preload, 0, 0, 0, 0])
    plan = QuinticTrajectory(
        np.stack([start, start, before_contact, seated]),
        np.array([wait, approach_time, insert_time]),
    )
    return Scenario(
        "docking",
        plan,
        DOCKING_MASK if compliance else NONE_COMPLIANT,
        duration=wait + approach_time + insert_time + tail,
    )


def make(name: str, cell: DockingCell, **kwargs) -> Scenario:
    """Scenario ``name`` (one of SCENARIO_NAMES) for ``cell``."""
    builders = {"hold": hold, "response": response, "tracking": tracking, "docking": docking}
    if name not in builders:
        raise ScenarioError(f"scenario must be one of {SCENARIO_NAMES}, got {name!r}")
    return builders[name](cell, **kwargs)
