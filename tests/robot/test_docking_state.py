"""Docking phase machine (robot.docking_state) driven by real contact diagnostics."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from robot.contact import ContactModel
from robot.docking_state import DockingMonitor, DockingParams, DockingPhase, next_phase
from robot.errors import RobotError
from robot.segments import SegmentGeometry

G = SegmentGeometry()
MODEL = ContactModel(G)
PARAMS = DockingParams.for_geometry(G)
I3, Z3 = np.eye(3), np.zeros(3)
P = DockingPhase


def contact(x=0.0, y=-0.05, z=0.0):
    return MODEL.evaluate(np.array([x, y, z]), I3, Z3, Z3, Z3, I3)


def run(states, monitor=None):
    monitor = DockingMonitor(PARAMS) if monitor is None else monitor
    return [monitor.step(contact(*s)) for s in states], monitor


def test_centred_insertion_goes_approach_inserting_docked():
    ys = np.linspace(-0.05, 0.0, 501) - 0.5e-4  # grid off the phase boundaries
    phases, _ = run([(0.0, y, 0.0) for y in ys])
    tip_depth = ys + G.pin_protrusion
    expected = [
        P.DOCKED if d >= G.pin_protrusion - 1e-4 else P.INSERTING if d > 0.0 else P.APPROACH
        for d in tip_depth
    ]  # docked once the faces are within the 0.1 mm seat tolerance
    assert phases == expected


def test_pin_on_face_beside_hole_is_contact_then_back_to_approach():
    phases, _ = run([(0.0, -0.05, 12e-3), (0.0, -G.pin_protrusion + 2e-4, 12e-3), (0.0, -0.05, 0)])
    assert phases == [P.APPROACH, P.CONTACT, P.APPROACH]


def test_chamfer_contact_counts_as_inserting():
    r = contact(x=3e-3, y=-G.pin_protrusion + 6e-3)
    assert r.max_contact_force > 1.0 and r.engaged.all()
    assert next_phase(P.APPROACH, r, PARAMS) is P.INSERTING


def test_rigid_collision_latches_until_reset():
    k = MODEL.params.face_stiffness
    crush = PARAMS.force_limit / k * 1.5  # seated and pressed to 1.5x the force limit
    phases, monitor = run([(0.0, -0.05, 0.0), (0.0, crush, 0.0), (0.0, 0.0, 0.0), (0.0, -0.05, 0)])
    assert phases == [P.APPROACH, P.RIGID_COLLISION, P.RIGID_COLLISION, P.RIGID_COLLISION]
    assert math.isclose(monitor.peak_force, 1.5 * PARAMS.force_limit, rel_tol=1e-9)
    monitor.reset()
    assert monitor.phase is P.APPROACH and monitor.peak_force == 0.0
    assert monitor.step(contact(y=0.0)) is P.DOCKED


def test_force_exactly_at_limit_is_not_a_collision():
    diag = SimpleNamespace(
        max_contact_force=200.0, insertion_depth=np.full(6, 0.03), engaged=np.ones(6, bool),
        faces_seated=True,
    )  # fmt: skip
    assert next_phase(P.INSERTING, diag, PARAMS) is P.DOCKED
    diag.max_contact_force = 200.0001
    assert next_phase(P.DOCKED, diag, PARAMS) is P.RIGID_COLLISION


def test_docked_needs_every_pin_at_full_depth_and_seated_faces():
    depth = np.full(6, 0.03)
    depth[4] = 0.03 - 1e-3  # one pin short by more than the tolerance
    diag = SimpleNamespace(
        max_contact_force=5.0, insertion_depth=depth, engaged=np.ones(6, bool), faces_seated=True
    )
    assert next_phase(P.INSERTING, diag, PARAMS) is P.INSERTING
    diag.insertion_depth = np.full(6, 0.03)
    diag.faces_seated = False
    assert next_phase(P.INSERTING, diag, PARAMS) is P.INSERTING
    diag.faces_seated = True
    assert next_phase(P.INSERTING, diag, PARAMS) is P.DOCKED


@pytest.mark.parametrize(
    "bad",
    [
        {"force_limit": 0.0},
        {"full_depth": -0.03},
        {"depth_tolerance": 0.05},
        {"contact_force_threshold": math.inf},
        {"contact_force_threshold": 300.0},
        {"force_limit": True},
    ],
)
def test_invalid_params_raise(bad):
    with pytest.raises(RobotError):
        DockingParams(**bad)


def test_bad_phase_or_nan_force_raises_and_leaves_monitor_unchanged():
    monitor = DockingMonitor(PARAMS)
    monitor.step(contact(y=-0.01))
    before = (monitor.phase, monitor.peak_force)
    bad = SimpleNamespace(
        max_contact_force=math.nan, insertion_depth=np.zeros(6), engaged=np.zeros(6, bool),
        faces_seated=False,
    )  # fmt: skip
    with pytest.raises(RobotError):
        monitor.step(bad)
    assert (monitor.phase, monitor.peak_force) == before
    with pytest.raises(RobotError):
        next_phase("approach", contact(), PARAMS)


def test_compiled_phase_law_equals_next_phase():
    """next_phase_code (the batched substep's) against next_phase on seeded diagnostics near
    every threshold, from every phase."""
    from robot.docking_state import PHASE_CODE, PHASES, next_phase_code, phase_thresholds

    params = DockingParams(force_limit=150.0)
    thresholds = phase_thresholds(params)
    rng = np.random.default_rng(4)
    seen = set()
    for _ in range(4000):
        n = int(rng.integers(1, 7))
        full = params.full_depth - params.depth_tolerance
        depth = full + rng.choice([-1e-3, -1e-9, 0.0, 1e-9, 2e-3], size=n)
        engaged = rng.random(n) < rng.choice([0.0, 0.5, 0.9, 1.0])
        force = float(rng.choice([0.0, 0.05, 0.1, 0.1000001, 40.0, 150.0, 150.0001, 300.0]))
        seated = bool(rng.random() < 0.5)
        phase = PHASES[int(rng.integers(5))]
        diag = SimpleNamespace(
            max_contact_force=force, insertion_depth=depth, engaged=engaged, faces_seated=seated
        )
        want = next_phase(phase, diag, params)
        got = next_phase_code(PHASE_CODE[phase], force, depth, engaged, seated, thresholds)
        assert PHASES[got] is want, (phase, diag)
        seen.add(want)
    assert seen == set(PHASES)
