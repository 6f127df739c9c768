"""Physics of the closed-chain plant: statics, energy, feedback motion, end-stops, wrenches."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robot.errors import PlantDivergedError, RobotError, UnreachablePoseError
from robot.geometry import StewartGeometry
from robot.kinematics import inverse_kinematics, jacobian, pose_to_matrix
from robot.nominal import NominalModel
from robot.plant import StewartPlant
from robot.plant_params import FrictionParams, SimulationParams, TruePlantParams

GEOMETRY = StewartGeometry()
POSES = (
    (0.0, 0.0, 0.65, 0.0, 0.0, 0.0),
    (0.03, -0.02, 0.70, 0.05, -0.04, 0.10),
    (-0.04, 0.03, 0.60, -0.06, 0.05, -0.15),
)
G = 9.81


@pytest.fixture(scope="module")
def nominal():
    return NominalModel(GEOMETRY)


def _pd_run(plant, nominal, pose_of_t, duration, kp=5e4, kd=2e3, control_dt=5e-3):
    """Leg-space PD + nominal gravity feed-forward at 200 Hz (zero-order hold) on the plant.

    Returns the largest loop-closure residual seen (checked every 50 ms) [m].
    """
    ratio = round(control_dt / plant.dt)
    worst = 0.0
    forces = np.zeros(6)
    n = round(duration / plant.dt)
    for k in range(n):
        if k % ratio == 0:
            p_d, R_d = pose_to_matrix(pose_of_t(plant.time))
            p, R = plant.platform_pose()
            error = inverse_kinematics(GEOMETRY, p_d, R_d) - plant.leg_lengths
            forces = nominal.gravity_leg_forces(p, R) + kp * error - kd * plant.leg_velocities
        plant.step(forces)
        if k % 50 == 0:
            worst = max(worst, plant.constraint_residual())
    return max(worst, plant.constraint_residual())


def _smooth(a, b, t0, t1):
    a, b = np.asarray(a, float), np.asarray(b, float)

    def pose(t):
        s = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
        return a + (3 * s**2 - 2 * s**3) * (b - a)

    return pose


# -- statics --------------------------------------------------------------------------------
@pytest.mark.parametrize("pose", POSES)
def test_nominal_gravity_forces_hold_the_ideal_plant(pose, nominal):
    plant = StewartPlant(GEOMETRY, TruePlantParams.ideal())
    p, R = pose_to_matrix(pose)
    plant.reset(p, R)
    f = nominal.gravity_leg_forces(p, R)
    plant.step(f)
    ddq = plant.snapshot().ddq
    assert np.abs(ddq[18:]).max() < 1e-9  # platform (free-flyer) acceleration
    assert np.abs(ddq).max() < 1e-9  # every joint of the closed chain
    # massless-leg statics J^T f0 = weight wrench (platform + payload at their joint COM)
    body = plant.chain.model.inertias[plant.chain.idx.platform_joint]
    weight = np.array([0.0, 0.0, body.mass * G])
    wrench = np.concatenate([weight, np.cross(R @ body.lever, weight)])
    f0 = np.linalg.solve(jacobian(GEOMETRY, p, R).T, wrench)
    ratio = f.sum() / f0.sum()
    print(f"pose {pose}: leg-mass effect on holding forces: x{ratio:.3f}")
    assert 1.08 < ratio < 1.25  # 28 kg of legs under a 68 kg top: about +14 %


@pytest.mark.parametrize("pose", POSES)
def test_constraint_forces_balance_weights(pose, nominal):
    plant = StewartPlant(GEOMETRY, TruePlantParams.ideal())
    p, R = pose_to_matrix(pose)
    plant.reset(p, R)
    f = nominal.gravity_leg_forces(p, R)
    plant.step(f)
    links = plant.leg_link_forces()  # on the platform, world axes
    body = plant.chain.model.inertias[plant.chain.idx.platform_joint]
    weight = np.array([0.0, 0.0, -body.mass * G])
    # platform: sum of link forces + weight = 0 and moments about its origin balance
    np.testing.assert_allclose(links.sum(axis=0), -weight, atol=1e-8)
    r = (R @ GEOMETRY.platform_points.T).T
    moment = np.cross(r, links).sum(axis=0) + np.cross(R @ body.lever, weight)
    np.testing.assert_allclose(moment, 0.0, atol=1e-8)
    # each rod, along its axis: actuator force f_i - link force . u + rod weight . u = 0
    u = (r + p - GEOMETRY.base_points) / inverse_kinematics(GEOMETRY, p, R)[:, None]
    rod_weight = GEOMETRY.rod_mass * np.array([0.0, 0.0, -G])
    np.testing.assert_allclose(f - (links * u).sum(axis=1) + u @ rod_weight, 0.0, atol=1e-8)
    # whole moving system: base reactions = total weight (legs included)
    total = body.mass + 6 * (GEOMETRY.cross_mass + GEOMETRY.cylinder_mass + GEOMETRY.rod_mass)
    legs = GEOMETRY.cross_mass + GEOMETRY.cylinder_mass + GEOMETRY.rod_mass
    base_reactions = links.sum(axis=0) + 6 * legs * np.array([0.0, 0.0, G])
    np.testing.assert_allclose(base_reactions, [0.0, 0.0, total * G], atol=1e-8)


# -- energy ---------------------------------------------------------------------------------
def test_free_motion_conserves_kinetic_energy():
    params = TruePlantParams.ideal(gravity=(0.0, 0.0, 0.0))
    plant = StewartPlant(GEOMETRY, params)
    p, R = pose_to_matrix(POSES[0])
    v0, w0 = np.array([0.012, -0.008, 0.01]), np.array([0.03, -0.02, 0.04])
    plant.reset(p, R, v0, w0)
    v, w = plant.platform_twist()
    np.testing.assert_allclose(np.concatenate([v, w]), np.concatenate([v0, w0]), atol=1e-10)
    # leg rates from the Jacobian
    np.testing.assert_allclose(plant.leg_velocities, jacobian(GEOMETRY, p, R) @ np.r_[v0, w0])
    e0 = plant.kinetic_energy()
    worst_residual = 0.0
    for k in range(2000):
        plant.step(np.zeros(6))
        assert not plant.end_stop_contact.any()
        if k % 100 == 0:
            worst_residual = max(worst_residual, plant.constraint_residual())
    drift = abs(plant.kinetic_energy() - e0) / e0
    print(f"kinetic energy drift over 2 s: {drift:.2e}, residual {worst_residual:.2e} m")
    assert drift < 5e-3
    assert worst_residual < 1e-6
    assert np.linalg.norm(plant.platform_pose()[0] - p) > 0.02  # it really moved


# -- feedback motion -------------------------------------------------------------------------
def test_leg_pd_holds_and_moves_between_poses(nominal):
    plant = StewartPlant(GEOMETRY)  # true plant: heavier payload, offset COM, friction
    a, b = np.array(POSES[0]), np.array(POSES[1])
    go = _smooth(a, b, 0.2, 1.7)
    back = _smooth(b, a, 2.2, 3.7)
    residual = _pd_run(plant, nominal, lambda t: go(t) if t < 2.0 else back(t), 2.0)
    p, R = plant.platform_pose()
    p_b, R_b = pose_to_matrix(b)
    assert np.linalg.norm(p - p_b) < 1e-3
    assert (
        np.abs(inverse_kinematics(GEOMETRY, p, R) - inverse_kinematics(GEOMETRY, p_b, R_b)).max()
        < 5e-4
    )
    residual = max(residual, _pd_run(plant, nominal, back, 2.0))
    p, _ = plant.platform_pose()
    assert np.linalg.norm(p - a[:3]) < 1e-3
    assert np.linalg.norm(plant.platform_twist()[0]) < 1e-3
    assert residual < 1e-6


@pytest.mark.slow
def test_sixty_seconds_of_motion_keep_the_loops_closed(nominal):
    plant = StewartPlant(GEOMETRY)
    rng = np.random.default_rng(3)
    home = np.array(POSES[0])
    waypoints = [home] + [
        home + rng.uniform(-1, 1, 6) * [0.04, 0.04, 0.03, 0.06, 0.06, 0.1] for _ in range(11)
    ]
    segments = [
        _smooth(waypoints[i], waypoints[(i + 1) % 12], 5.0 * i, 5.0 * i + 4.0) for i in range(12)
    ]
    residual = _pd_run(plant, nominal, lambda t: segments[min(int(t // 5.0), 11)](t), 60.0)
    print(f"60 s loop-closure residual: {residual:.2e} m")
    assert residual < 1e-6
    assert np.linalg.norm(plant.platform_pose()[0] - home[:3]) < 1e-3


def test_load_acceleration_matches_finite_differences(nominal):
    plant = StewartPlant(GEOMETRY)
    go = _smooth(POSES[0], POSES[2], 0.0, 0.4)
    _pd_run(plant, nominal, go, 0.2)
    positions, accelerations = [], []
    for _ in range(3):
        plant.step(plant.leg_forces_applied)
        motion = plant.load_motion()
        positions.append(motion.com_position)
        accelerations.append(motion.com_acceleration)
    # load_motion() is the state each step started from: positions x_k, x_k+1, x_k+2 and
    # semi-implicit Euler gives (x_k+2 - 2 x_k+1 + x_k) / dt^2 = a_k+1
    fd = (positions[2] - 2 * positions[1] + positions[0]) / plant.dt**2
    np.testing.assert_allclose(fd, accelerations[1], atol=2e-3 * max(1.0, np.abs(fd).max()))


# -- end-stops, resets, bad input --------------------------------------------------------------
def test_end_stop_stops_a_leg_driven_past_its_stroke(nominal):
    plant = StewartPlant(GEOMETRY)
    l_max = GEOMETRY.leg_length_max[0]
    targets = GEOMETRY.home_leg_lengths.copy()
    targets[0] = l_max + 0.03
    forces = np.zeros(6)
    longest = 0.0
    for k in range(1500):
        if k % 5 == 0:
            p, R = plant.platform_pose()
            forces = nominal.gravity_leg_forces(p, R) + 5e4 * (targets - plant.leg_lengths)
            forces -= 2e3 * plant.leg_velocities
        plant.step(forces)
        longest = max(longest, plant.leg_lengths[0])
    assert plant.end_stop_contact[0] and not plant.end_stop_contact[1:].any()
    assert plant.end_stop_forces[0] < -1000.0  # pushes back against the actuator
    penetration = plant.stroke_penetration()[0]
    k_stop = plant.params.end_stop.stiffness
    # static penetration ~ (net axial push) / stiffness; never beyond the saturated force
    assert 0.0 < penetration < GEOMETRY.max_leg_force / k_stop
    assert longest - l_max < 1.2 * GEOMETRY.max_leg_force / k_stop
    assert abs(-plant.end_stop_forces[0] / k_stop - penetration) < 2e-4
    assert plant.constraint_residual() < 1e-6


@pytest.mark.parametrize(
    "pose",
    [
        (0.0, 0.0, 0.85, 0.0, 0.0, 0.0),  # legs beyond their stroke
        (0.0, 0.0, 0.65, 0.0, 0.0, 1.2),  # joint angles
        (0.0, 0.0, np.nan, 0.0, 0.0, 0.0),
    ],
)
def test_reset_refuses_unreachable_poses_and_keeps_state(pose):
    plant = StewartPlant(GEOMETRY)
    plant.step(np.full(6, 100.0))
    before = plant.snapshot()
    with pytest.raises(UnreachablePoseError):
        plant.reset(*pose_to_matrix(pose))
    assert plant.snapshot() is before


def test_reset_places_the_platform_at_rest():
    plant = StewartPlant(GEOMETRY)
    p, R = pose_to_matrix(POSES[2])
    plant.reset(p, R)
    p2, R2 = plant.platform_pose()
    np.testing.assert_allclose(p2, p, atol=1e-14)
    np.testing.assert_allclose(R2, R, atol=1e-14)
    np.testing.assert_allclose(plant.leg_lengths, inverse_kinematics(GEOMETRY, p, R), atol=1e-12)
    assert plant.constraint_residual() < 1e-12 and plant.time == 0.0
    assert not np.any(plant.platform_twist()[0]) and not np.any(plant.leg_velocities)
    face, _ = plant.face_pose()
    np.testing.assert_allclose(face, p + R @ GEOMETRY.face_in_platform)


@pytest.mark.parametrize(
    ("forces", "wrench"),
    [
        (np.array([np.nan, 0, 0, 0, 0, 0]), None),
        (np.zeros(6), np.array([0, 0, np.inf, 0, 0, 0])),
        (np.zeros(5), None),
        (np.zeros(6), np.zeros(3)),
    ],
)
def test_bad_step_input_is_refused_without_changing_state(forces, wrench):
    plant = StewartPlant(GEOMETRY)
    before = plant.snapshot()
    with pytest.raises(RobotError):
        plant.step(forces, wrench)
    assert plant.snapshot() is before


def test_divergence_keeps_the_last_good_state():
    plant = StewartPlant(GEOMETRY)
    before = plant.snapshot()
    with pytest.raises(PlantDivergedError):
        plant.step(np.zeros(6), np.array([1e200, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert plant.snapshot() is before
    strict = StewartPlant(GEOMETRY, sim=SimulationParams(max_constraint_residual=1e-300))
    start = strict.snapshot()
    with pytest.raises(PlantDivergedError, match="residual"):
        for _ in range(20):
            strict.step(np.full(6, 500.0))
    assert strict.snapshot() is start  # back to the last checked state


def test_snapshot_restore_is_exact(nominal):
    plant = StewartPlant(GEOMETRY)
    forces = nominal.gravity_leg_forces(*plant.platform_pose()) + 50.0 * np.arange(6)
    for _ in range(20):
        plant.step(forces)
    snap = plant.snapshot()
    for _ in range(30):
        plant.step(forces)
    q_after, t_after = plant.q.copy(), plant.time
    plant.restore(snap)
    assert plant.time == pytest.approx(0.020)
    for _ in range(30):
        plant.step(forces)
    np.testing.assert_array_equal(plant.q, q_after)
    assert plant.time == t_after
    with pytest.raises(RobotError):
        plant.restore("not a snapshot")


def test_friction_and_saturation_are_applied():
    params = TruePlantParams(friction=FrictionParams(viscous=100.0, coulomb=20.0))
    plant = StewartPlant(GEOMETRY, params)
    plant.reset(GEOMETRY.home_position, np.eye(3), v_origin=np.array([0.0, 0.0, 0.05]))
    rates = plant.leg_velocities
    plant.step(np.array([5000.0, -5000.0, 0.0, 0.0, 0.0, 0.0]))
    limit = GEOMETRY.max_leg_force
    np.testing.assert_allclose(plant.leg_forces_applied, [limit, -limit, 0, 0, 0, 0])
    expected = -100.0 * rates - 20.0 * np.tanh(rates / params.friction.velocity_scale)
    np.testing.assert_allclose(plant.friction_forces, expected)
    assert np.all(plant.friction_forces < 0.0)  # all legs extend in a pure heave up


# -- external wrench ---------------------------------------------------------------------------
@pytest.mark.parametrize("pose", POSES[1:])
def test_face_wrench_equals_its_transfer_to_the_platform_origin(pose):
    params = TruePlantParams.ideal(gravity=(0.0, 0.0, 0.0))
    plant = StewartPlant(GEOMETRY, params)
    p, R = pose_to_matrix(pose)
    plant.reset(p, R)
    face_wrench = np.array([40.0, -25.0, 60.0, 5.0, -3.0, 2.0])
    plant.step(np.zeros(6), face_wrench)
    ddq = plant.snapshot().ddq
    # the same wrench through Pinocchio's own frame Jacobians (local-world-aligned): at the
    # end face as given, and moved to the platform origin (T_o = T + (p_face - p_o) x F)
    chain = plant.chain
    model = chain.model
    data = model.createData()
    pin.initConstraintDynamics(model, data, chain.cms, chain.cds)
    q, v = plant.snapshot().prev_q, np.zeros(model.nv)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    face = data.oMf[model.getFrameId("end_face")].translation
    origin = data.oMf[model.getFrameId("platform")].translation
    np.testing.assert_allclose(origin, p, atol=1e-14)
    f = face_wrench[:3]
    origin_wrench = np.concatenate([f, face_wrench[3:] + np.cross(face - origin, f)])
    prox = pin.ProximalSettings(1e-12, 0.0, 1)
    for frame_name, wrench in (("end_face", face_wrench), ("platform", origin_wrench)):
        J = pin.getFrameJacobian(model, data, model.getFrameId(frame_name), pin.LOCAL_WORLD_ALIGNED)
        tau = J.T @ wrench
        expected = pin.constraintDynamics(model, data, q, v, tau, chain.cms, chain.cds, prox)
        np.testing.assert_allclose(ddq, expected, atol=1e-9)
    assert np.abs(ddq[18:]).max() > 0.1


def test_close_loops_projects_back_onto_the_loops():
    plant = StewartPlant(GEOMETRY)
    chain = plant.chain
    p, R = pose_to_matrix(POSES[2])
    q = chain.configuration(p, R)
    assert chain.constraint_residual(q) < 1e-14
    rng = np.random.default_rng(5)
    q_bad = pin.integrate(chain.model, q, 1e-5 * rng.standard_normal(chain.model.nv))
    closed, residual = chain.close_loops(q_bad)
    assert residual == pytest.approx(chain.constraint_residual(q_bad), rel=1e-9)
    assert residual > 1e-6 and chain.constraint_residual(closed) < 1e-14
    np.testing.assert_array_equal(closed[18:], q_bad[18:])  # the platform pose is kept


def test_compiled_close_loops_equals_the_numpy_reference():
    """ChainModel.close_loops (kernel) against close_loops_numpy on perturbed configurations
    (drift from 1e-9 to 1e-3 in every joint, the free-flyer included)."""
    plant = StewartPlant(GEOMETRY)
    chain = plant.chain
    rng = np.random.default_rng(17)
    for i, pose in enumerate(POSES * 20):
        q = chain.configuration(*pose_to_matrix(pose))
        q_bad = pin.integrate(
            chain.model, q, 10.0 ** rng.uniform(-9, -3) * rng.standard_normal(chain.model.nv)
        )
        closed, residual = chain.close_loops(q_bad)
        closed_ref, residual_ref = chain.close_loops_numpy(q_bad)
        assert residual == pytest.approx(residual_ref, rel=1e-9, abs=1e-15), i
        np.testing.assert_allclose(closed, closed_ref, rtol=0.0, atol=1e-14)
        np.testing.assert_array_equal(closed[18:], q_bad[18:])
        assert chain.constraint_residual(closed) < 1e-14


def test_violent_motion_with_per_step_projection_keeps_the_loops_closed(nominal):
    """Saturated step commands: drift stays below 1e-6 m when checked every step."""
    plant = StewartPlant(GEOMETRY, sim=SimulationParams(check_every=1))
    residual = _pd_run(plant, nominal, lambda t: POSES[1], 0.5)
    residual = max(residual, _pd_run(plant, nominal, lambda t: POSES[2], 0.5))
    assert residual < 2e-7
    assert np.abs(plant.leg_forces_applied).max() <= GEOMETRY.max_leg_force
