"""Physics of the pin/hole/face penalty contact (robot.contact)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from robot.contact import ContactModel, ContactParams, evaluate_contact
from robot.errors import RobotError
from robot.segments import SegmentGeometry, rotation_zyx

G = SegmentGeometry()
FRICTIONLESS = ContactModel(G, ContactParams(friction=0.0))
DEFAULT = ContactModel()
I3 = np.eye(3)
Z3 = np.zeros(3)
DEG = math.radians(1.0)


def evaluate(model, x=0.0, y=-0.05, z=0.0, rx=0.0, ry=0.0, rz=0.0, v=Z3, w=Z3):
    """Movable face frame at (x, y, z), R = Rz Ry Rx, relative to a fixed face frame at the
    world origin (y < 0: the movable face is behind the fixed one)."""
    return model.evaluate(np.array([x, y, z]), rotation_zyx(rx, ry, rz), v, w, Z3, I3)


def y_for_tip_depth(depth):
    """Movable face y that puts the (untilted) pin tips ``depth`` below the movable face."""
    return depth - G.pin_protrusion


def so3_exp(w):
    theta = float(np.linalg.norm(w))
    if theta == 0.0:
        return I3.copy()
    k = np.asarray(w) / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return I3 + math.sin(theta) * K + (1.0 - math.cos(theta)) * (K @ K)


def test_far_apart_gives_exactly_zero():
    for rx, rz in itertools.product((-0.5 * DEG, 0.5 * DEG), repeat=2):
        r = evaluate(DEFAULT, x=3e-3, y=-0.05, z=-3e-3, rx=rx, rz=rz, v=np.array([0, 1.0, 0]))
        assert not r.in_contact
        assert np.all(r.force == 0.0) and np.all(r.torque == 0.0)
        assert r.max_contact_force == 0.0 and r.elastic_energy == 0.0
        assert np.all(r.insertion_depth == 0.0) and not r.engaged.any()


@pytest.mark.parametrize("depth", [1e-4, 2e-3, 8e-3, 15e-3, 29.5e-3])
def test_centred_pin_feels_no_force_at_any_depth(depth):
    radial_clearance = 0.5 * G.clearance
    for dx, dz in [(0.0, 0.0), (0.9 * radial_clearance, 0.0), (0.0, -0.9 * radial_clearance)]:
        r = evaluate(DEFAULT, x=dx, y=y_for_tip_depth(depth), z=dz)
        assert np.all(r.force == 0.0) and np.all(r.pin_lateral_force == 0.0)
        np.testing.assert_allclose(r.insertion_depth, depth, atol=1e-12)
        assert r.engaged.all() and not r.faces_seated


def _first_contact_depth_on_cone(rho):
    """Tip depth at which the hole's chamfer-bottom edge touches the pin cone (pin offset rho)."""
    q = G.hole_radius - rho  # edge distance from the pin axis
    s = (q - G.pin_tip_radius) / math.tan(math.radians(G.pin_chamfer_angle_deg))
    return G.hole_chamfer_depth + s


def _first_contact_depth_on_hole_chamfer(rho):
    """Tip depth at which the pin's tip edge touches the 45 deg hole chamfer."""
    return (G.hole_mouth_radius - (rho + G.pin_tip_radius)) * math.tan(
        math.radians(G.hole_chamfer_angle_deg)
    )


@pytest.mark.parametrize(
    ("offset", "first_depth", "lateral_over_axial"),
    [
        # hole edge on the 30 deg pin lead-in: normal at 30 deg to the radial direction
        (3e-3, _first_contact_depth_on_cone(3e-3), 1.0 / math.tan(math.radians(30.0))),
        # pin tip edge on the 45 deg hole chamfer
        (6e-3, _first_contact_depth_on_hole_chamfer(6e-3), 1.0),
    ],
)
def test_offset_pin_on_chamfer_is_pushed_toward_hole_axis(offset, first_depth, lateral_over_axial):
    direction = np.array([math.cos(0.7), 0.0, math.sin(0.7)])  # movable offset, any direction
    before = evaluate(
        FRICTIONLESS, *(offset * direction + [0, y_for_tip_depth(first_depth - 1e-5), 0])
    )
    assert not before.in_contact
    dx, _, dz = offset * direction
    r = evaluate(FRICTIONLESS, x=dx, y=y_for_tip_depth(first_depth + 1e-4), z=dz)
    assert r.in_contact
    pin_offset = -offset * direction  # each pin relative to its hole axis
    for f_movable in r.pin_forces:
        f_pin = -f_movable  # reaction on the (fixed) pin
        lateral = np.array([f_pin[0], 0.0, f_pin[2]])
        # toward the hole axis, exactly along -offset, and opposing insertion
        np.testing.assert_allclose(
            lateral / np.linalg.norm(lateral), -pin_offset / offset, atol=1e-9
        )
        assert f_movable[1] < 0.0
        np.testing.assert_allclose(
            np.linalg.norm(lateral) / -f_movable[1], lateral_over_axial, rtol=1e-9
        )
    np.testing.assert_allclose(r.pin_lateral_force, np.linalg.norm(r.pin_forces[:, [0, 2]], axis=1))


def test_pin_tip_outside_hole_gives_pure_axial_push():
    offset, pen = 12e-3, 2e-4  # tip flat entirely on the face (catch radius 7.36 mm)
    assert offset - G.pin_tip_radius > G.hole_mouth_radius
    r = evaluate(FRICTIONLESS, z=offset, y=y_for_tip_depth(pen))
    assert np.all(np.abs(r.pin_forces[:, [0, 2]]) < 1e-12)
    # the untilted tip flat rests on three points per pin (far, near, lowest = centre)
    np.testing.assert_allclose(r.pin_forces[:, 1], -3.0 * FRICTIONLESS.params.pin_stiffness * pen)
    assert not r.engaged.any()


def test_worst_case_misalignment_every_pin_first_touches_a_lead_in():
    """Capture range +-3 mm (X, Z) and +-0.5 deg (RX, RY, RZ) all at their limits: lowering the
    segment, each pin's first contact is a lead-in (lateral/axial ~ 1), never the flat face."""
    lim = 0.5 * DEG
    ys = np.arange(-0.033, -0.020, 2e-5)
    for sx, sz, a, b, c in itertools.product((-1, 1), repeat=5):
        R = rotation_zyx(a * lim, b * lim, c * lim)
        first = np.full(G.n_pins, np.nan)
        for y in ys:
            r = FRICTIONLESS.evaluate(np.array([3e-3 * sx, y, 3e-3 * sz]), R, Z3, Z3, Z3, I3)
            f = r.pin_forces
            new = np.isnan(first) & (np.abs(f[:, 1]) > 0.0)
            first[new] = np.hypot(f[new, 0], f[new, 2]) / -f[new, 1]
            if not np.isnan(first).any():
                break
        assert not np.isnan(first).any()
        assert first.min() > 0.9, (sx, sz, a, b, c, first)


def test_seating_brings_a_driven_body_to_rest_at_F_over_k():
    """1-DOF body of 50 kg pushed at 20 N into the seated faces, 1 ms semi-implicit Euler."""
    m, drive, dt = 50.0, 20.0, 1e-3
    k = DEFAULT.params.face_stiffness
    y, vy = -1e-3, 0.05  # 1 mm before seating, approaching at 50 mm/s
    energy = []
    for _ in range(3000):
        r = evaluate(DEFAULT, y=y, v=np.array([0.0, vy, 0.0]))
        vy += dt * (drive + r.force[1]) / m
        y += dt * vy
        energy.append(0.5 * m * vy**2 + r.elastic_energy - drive * y)
        assert np.all(r.pin_lateral_force == 0.0)
    np.testing.assert_allclose(y, drive / k, rtol=1e-3)  # penetration y = F / k
    assert abs(vy) < 1e-6
    assert r.faces_seated and r.face_gap < 0.0
    assert max(energy) <= energy[0] + 1e-3 * drive * 1e-3  # no energy gain beyond O(dt)


@pytest.mark.parametrize("axis", [0, 2])
@pytest.mark.parametrize("sign", [-1.0, 1.0])
def test_tilted_seated_face_gets_restoring_moment(axis, sign):
    tilt = sign * 0.05 * DEG
    angles = [tilt if axis == 0 else 0.0, 0.0, tilt if axis == 2 else 0.0]
    r = evaluate(FRICTIONLESS, y=1e-4, rx=angles[0], rz=angles[2])
    assert r.torque[axis] * tilt < 0.0
    assert abs(r.torque[2 - axis]) < 1e-9 * abs(r.torque[axis])
    assert r.force[1] < 0.0


@pytest.mark.parametrize("axis", [0, 2])
def test_tilted_pins_in_holes_give_restoring_moment(axis):
    """Faces 5 mm apart, pins 25 mm deep: a tilt presses each pin on two opposite wall points."""
    tilt = 0.2 * DEG
    r = evaluate(
        FRICTIONLESS, y=-5e-3, rx=tilt if axis == 0 else 0.0, rz=tilt if axis == 2 else 0.0
    )
    assert not r.faces_seated and r.pin_lateral_force.min() > 0.0
    assert r.torque[axis] * tilt < 0.0


def test_unilateral_no_pull_when_separating_fast():
    for vy in (-0.01, -0.1, -1.0, -10.0):
        r = evaluate(FRICTIONLESS, y=1e-4, v=np.array([0.0, vy, 0.0]))  # face seated 0.1 mm
        assert r.force[1] <= 0.0
    r = evaluate(FRICTIONLESS, y=1e-4, v=np.array([0.0, -1.0, 0.0]))
    assert np.all(r.force == 0.0)  # damping would exceed k pen: clamped, not pulling
    # lead-in contact (3 mm offset, 0.1 mm into the pin cones), segment pulled back fast
    y_lead = y_for_tip_depth(_first_contact_depth_on_cone(3e-3) + 1e-4)
    assert evaluate(FRICTIONLESS, x=3e-3, y=y_lead).max_contact_force > 1.0
    r = evaluate(FRICTIONLESS, x=3e-3, y=y_lead, v=np.array([0.0, -1.0, 0.0]))
    assert np.all(r.force == 0.0) and not np.any(r.pin_forces)
    # any velocity: every lead-in normal pushes the segment back (-Y), and fn >= 0
    rng = np.random.default_rng(0)
    for _ in range(100):
        r = evaluate(
            FRICTIONLESS, x=3e-3, y=y_lead, v=rng.normal(0, 0.1, 3), w=rng.normal(0, 0.5, 3)
        )
        assert np.all(r.pin_forces[:, 1] <= 0.0) and r.force[1] <= 0.0


def test_force_and_torque_are_minus_gradient_of_elastic_energy():
    """Static frictionless penalty forces derive from U = sum k pen^2 / 2 (finite differences,
    translations of the face origin and world-axis rotations about it)."""
    poses = [
        (4e-3, -0.028, -3e-3, 0.004, 0.004, 0.003),  # lead-ins, tilted
        (0.02e-3, -0.01, 0.01e-3, 0.003, 0.0, 0.002),  # pins on the hole walls
        (0.0, 1e-4, 0.0, 0.001, 0.0, 0.0005),  # faces seated, tilted
    ]
    h = 1e-8
    for pose in poses:
        p0, R0 = np.array(pose[:3]), rotation_zyx(*pose[3:])
        r = FRICTIONLESS.evaluate(p0, R0, Z3, Z3, Z3, I3)
        grad_p, grad_r = np.zeros(3), np.zeros(3)
        for i in range(3):
            d = np.zeros(3)
            d[i] = h

            def energy(p, R):
                return FRICTIONLESS.evaluate(p, R, Z3, Z3, Z3, I3).elastic_energy

            grad_p[i] = (energy(p0 + d, R0) - energy(p0 - d, R0)) / (2 * h)
            grad_r[i] = (energy(p0, so3_exp(d) @ R0) - energy(p0, so3_exp(-d) @ R0)) / (2 * h)
        assert r.elastic_energy > 0.0
        np.testing.assert_allclose(r.force, -grad_p, atol=2e-3 * np.abs(r.force).max())
        np.testing.assert_allclose(r.torque, -grad_r, atol=2e-3 * np.abs(r.torque).max())


def test_wrench_is_frame_covariant():
    """Moving the whole scene rigidly rotates the wrench with it (world axes in, world out)."""
    rel_p, rel_R = np.array([2e-3, -0.023, -1.5e-3]), rotation_zyx(0.003, -0.004, 0.002)
    v, w = np.array([0.01, 0.02, -0.01]), np.array([0.02, -0.01, 0.03])
    base = DEFAULT.evaluate(rel_p, rel_R, v, w, Z3, I3)
    Q = rotation_zyx(0.3, -0.2, 1.1)
    pf = np.array([0.1, 1.3, 0.9])
    moved = DEFAULT.evaluate(pf + Q @ rel_p, Q @ rel_R, Q @ v, Q @ w, pf, Q)
    assert base.max_contact_force > 1.0
    np.testing.assert_allclose(moved.force, Q @ base.force, atol=1e-9)
    np.testing.assert_allclose(moved.torque, Q @ base.torque, atol=1e-9)
    np.testing.assert_allclose(moved.pin_forces, base.pin_forces @ Q.T, atol=1e-9)
    np.testing.assert_allclose(moved.insertion_depth, base.insertion_depth, atol=1e-12)


def test_regularised_coulomb_friction_on_the_seated_face():
    params = DEFAULT.params
    for vx in (1e-4, 1e-3, 0.05):
        r = evaluate(DEFAULT, y=1e-4, v=np.array([vx, 0.0, 0.0]))
        fn = -r.force[1]
        np.testing.assert_allclose(fn, params.face_stiffness * 1e-4, rtol=1e-9)
        expected = -params.friction * fn * vx / math.hypot(vx, params.slip_velocity)
        np.testing.assert_allclose(r.force[0], expected, rtol=1e-9)
        assert r.force[0] * vx < 0.0 and abs(r.force[0]) <= params.friction * fn


def test_damping_opposes_approach():
    k = DEFAULT.params.face_stiffness
    still = evaluate(DEFAULT, y=1e-4)
    closing = evaluate(DEFAULT, y=1e-4, v=np.array([0.0, 0.01, 0.0]))
    np.testing.assert_allclose(still.force[1], -k * 1e-4)
    np.testing.assert_allclose(closing.force[1], -k * 1e-4 - DEFAULT.params.face_damping * 0.01)


def test_seated_diagnostics():
    r = evaluate(DEFAULT, y=0.5e-4)
    assert r.faces_seated and r.engaged.all()
    np.testing.assert_allclose(r.insertion_depth, G.pin_protrusion + 0.5e-4)
    np.testing.assert_allclose(r.face_gap, -0.5e-4)
    np.testing.assert_allclose(r.max_contact_force, DEFAULT.params.face_stiffness * 0.5e-4)
    np.testing.assert_allclose(r.face_force, r.force)


def test_bad_inputs_raise_robot_error():
    with pytest.raises(RobotError):
        evaluate_contact(DEFAULT, np.array([np.nan, 0, 0]), I3, Z3, Z3, Z3, I3)
    with pytest.raises(RobotError):
        evaluate_contact(DEFAULT, Z3, 1.1 * I3, Z3, Z3, Z3, I3)
    with pytest.raises(RobotError):
        evaluate_contact(DEFAULT, np.zeros(2), I3, Z3, Z3, Z3, I3)
    with pytest.raises(RobotError):
        evaluate_contact(DEFAULT, Z3, I3, Z3, Z3, Z3, np.diag([1.0, 1.0, -1.0]) * 2)
    for bad in (
        {"pin_stiffness": 0.0},
        {"face_stiffness": -1.0},
        {"friction": math.nan},
        {"n_face_points": 2},
        {"n_face_points": 12.0},
        {"damping_ratio": -0.1},
    ):
        with pytest.raises(RobotError):
            ContactParams(**bad)
    with pytest.raises(RobotError):
        ContactModel(G, "not params")


def test_default_stiffness_is_stable_at_one_millisecond():
    p = DEFAULT.params
    dt, m = 1e-3, p.effective_mass
    assert math.sqrt(6 * 2 * p.pin_stiffness / m) * dt < 0.2  # 12 wall points pressing
    assert math.sqrt(p.face_stiffness / m) * dt < 0.1
    assert (12 * p.pin_damping + p.face_damping) * dt / m < 1.0


def test_tilted_tip_edge_below_the_face_is_caught_with_the_tip_centre_above_it():
    """Pin H1 (on +X, unaffected axially by RX): tip centre 5 um in front of the face, tilted
    1 deg, so its tip edge dips r_tip sin(1 deg) = 29 um into the face beside the hole."""
    r = evaluate(FRICTIONLESS, x=12e-3, y=-G.pin_protrusion - 5e-6, rx=1.0 * DEG)
    assert r.insertion_depth[0] == 0.0
    dip = G.pin_tip_radius * math.sin(1.0 * DEG) - 5e-6
    np.testing.assert_allclose(
        -r.pin_forces[0, 1], FRICTIONLESS.params.pin_stiffness * dip, rtol=0.02
    )
