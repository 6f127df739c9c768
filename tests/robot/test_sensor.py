"""Six-axis sensor: Newton-Euler on the load, statics on the plant, sampling, noise, range."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robot.errors import GeometryError, RobotError
from robot.geometry import StewartGeometry
from robot.kinematics import pose_to_matrix
from robot.nominal import NominalModel
from robot.plant import LoadMotion, StewartPlant
from robot.plant_params import PayloadSpec, TruePlantParams
from robot.sensor import SensorParams, SixAxisSensor, load_wrench_in_sensor

GEOMETRY = StewartGeometry()
TILTS = (
    (0.0, 0.0, 0.65, 0.0, 0.0, 0.0),
    (0.02, -0.01, 0.66, 0.12, 0.0, 0.0),
    (-0.01, 0.02, 0.64, 0.0, -0.12, 0.3),
    (0.0, 0.0, 0.68, 0.08, 0.08, -0.2),
)


@pytest.fixture(scope="module")
def nominal():
    return NominalModel(GEOMETRY)


def _ideal_sensor():
    return SixAxisSensor(np.random.default_rng(0), SensorParams.ideal())


def _static_reading(plant: StewartPlant, R: np.ndarray) -> np.ndarray:
    """(m g_s, r_com x m g_s) in sensor axes for the plant's true payload."""
    payload = plant.payload
    g_s = R.T @ np.asarray(plant.params.gravity)
    force = payload.mass * g_s
    return np.concatenate([force, np.cross(payload.com_in_sensor, force)])


@pytest.mark.parametrize("pose", TILTS)
def test_balanced_platform_reads_the_load_weight(pose, nominal):
    plant = StewartPlant(GEOMETRY, TruePlantParams.ideal())
    sensor = _ideal_sensor()
    p, R = pose_to_matrix(pose)
    plant.reset(p, R)
    f = nominal.gravity_leg_forces(p, R)
    for _ in range(5):  # to the first 5 ms boundary after t = 0
        plant.step(f)
    assert np.abs(plant.load_motion().com_acceleration).max() < 1e-9
    sample = sensor.read(plant)
    assert sample.time == pytest.approx(0.005)
    np.testing.assert_allclose(sample.wrench_in_sensor, _static_reading(plant, R), atol=1e-6)


@pytest.mark.parametrize("pose", TILTS[1:])
def test_true_payload_is_what_the_sensor_weighs(pose):
    plant = StewartPlant(GEOMETRY)  # +4 % mass, offset centre of mass
    p, R = pose_to_matrix(pose)
    plant.reset(p, R)
    reading = _ideal_sensor().read(plant).wrench_in_sensor  # at rest, t = 0
    np.testing.assert_allclose(reading, _static_reading(plant, R), atol=1e-9)
    nominal_weight = GEOMETRY.payload_mass * 9.81
    assert np.linalg.norm(reading[:3]) == pytest.approx(1.04 * nominal_weight, rel=1e-12)


def _holding_forces(plant: StewartPlant, nominal: NominalModel, contact: np.ndarray):
    """Leg forces that hold the (ideal) plant still against gravity and a face wrench."""
    chain = plant.chain
    data = chain.model.createData()
    pin.computeJointJacobians(chain.model, data, plant.q)
    pin.updateFramePlacements(chain.model, data)
    J_face = pin.getFrameJacobian(
        chain.model, data, chain.model.getFrameId("end_face"), pin.LOCAL_WORLD_ALIGNED
    )
    S = chain.leg_space_basis(plant.q)
    return nominal.gravity_leg_forces(*plant.platform_pose()) - S.T @ J_face.T @ contact


def test_static_contact_wrench_is_moved_to_the_sensor(nominal):
    """Platform held still against a contact wrench: the sensor reads weight + contact."""
    plant = StewartPlant(GEOMETRY, TruePlantParams.ideal())
    p, R = pose_to_matrix(TILTS[2])
    plant.reset(p, R)
    contact = np.array([15.0, -40.0, 25.0, 3.0, -2.0, 1.5])  # on the segment, at the face
    f = _holding_forces(plant, nominal, contact)
    for _ in range(5):
        plant.step(f, contact)
    assert np.abs(plant.snapshot().ddq).max() < 1e-8
    reading = _ideal_sensor().read(plant).wrench_in_sensor
    face_s = np.asarray(GEOMETRY.face_in_sensor)
    f_s, t_s = R.T @ contact[:3], R.T @ contact[3:]
    expected = _static_reading(plant, R) + np.concatenate([f_s, t_s + np.cross(face_s, f_s)])
    np.testing.assert_allclose(reading, expected, atol=1e-6)


def _motion(**kw) -> LoadMotion:
    payload = PayloadSpec(10.0, (0.0, 0.0, 0.2), (0.3, 0.5, 0.4))
    base = dict(
        R_world_sensor=np.eye(3),
        sensor_position=np.zeros(3),
        face_position=np.array([0.0, 0.3, 0.2]),
        com_position=np.array([0.0, 0.0, 0.2]),
        com_acceleration=np.zeros(3),
        angular_velocity=np.zeros(3),
        angular_acceleration=np.zeros(3),
        gravity=np.zeros(3),
        face_wrench_world=np.zeros(6),
        payload=payload,
    )
    base.update(kw)
    return LoadMotion(**base)


def test_newton_euler_inertial_terms():
    # d'Alembert: accelerating the load by a pulls the sensor by -m a, with lever r x (-m a)
    a = np.array([1.0, -2.0, 0.5])
    w = load_wrench_in_sensor(_motion(com_acceleration=a))
    np.testing.assert_allclose(w[:3], -10.0 * a)
    np.testing.assert_allclose(w[3:], np.cross([0.0, 0.0, 0.2], -10.0 * a))
    # spin about a principal axis needs no torque; off-axis spin needs w x I w
    assert np.allclose(load_wrench_in_sensor(_motion(angular_velocity=[0.0, 3.0, 0.0])), 0.0)
    omega = np.array([1.0, 2.0, 0.0])
    w = load_wrench_in_sensor(_motion(angular_velocity=omega))
    np.testing.assert_allclose(w[3:], -np.cross(omega, np.diag([0.3, 0.5, 0.4]) @ omega))
    # angular acceleration, rotated sensor: torque -I w' expressed in sensor axes
    R = pose_to_matrix([0, 0, 0, 0.0, 0.0, np.pi / 2])[1]
    dw = np.array([0.0, 0.0, 2.0])
    w = load_wrench_in_sensor(_motion(R_world_sensor=R, angular_acceleration=R @ dw))
    np.testing.assert_allclose(w[3:], -np.diag([0.3, 0.5, 0.4]) @ dw, atol=1e-12)


def test_dynamic_reading_matches_momentum_rates_along_the_trajectory():
    """In motion, no contact: F = m (g - a_c) and T = r x F - dH/dt, with a_c and dH/dt taken
    independently by finite differences of the plant's states."""
    plant = StewartPlant(GEOMETRY, TruePlantParams.ideal())
    p, R = pose_to_matrix(TILTS[1])
    plant.reset(p, R, np.array([0.02, -0.03, 0.01]), np.array([0.2, -0.1, 0.3]))
    payload = plant.payload
    motions, momenta = [], []
    for _ in range(3):
        plant.step(np.array([180.0, 150.0, 120.0, 160.0, 170.0, 140.0]))
        motion = plant.load_motion()  # at the state this step started from
        motions.append(motion)
        I_world = motion.R_world_sensor @ payload.inertia_matrix @ motion.R_world_sensor.T
        momenta.append(I_world @ motion.angular_velocity)
    dt = plant.dt
    mid = motions[1]
    a_fd = (motions[2].com_position - 2 * mid.com_position + motions[0].com_position) / dt**2
    dH = (momenta[2] - momenta[0]) / (2 * dt)
    g = np.asarray(plant.params.gravity)
    force = payload.mass * (g - a_fd)
    torque = np.cross(mid.com_position - mid.sensor_position, force) - dH
    reading = load_wrench_in_sensor(mid)
    R_s = mid.R_world_sensor
    assert np.linalg.norm(mid.com_acceleration) > 0.5 and np.linalg.norm(dH) > 0.05
    np.testing.assert_allclose(R_s @ reading[:3], force, atol=2e-3 * np.abs(force).max())
    np.testing.assert_allclose(R_s @ reading[3:], torque, atol=2e-3 * np.abs(torque).max())


def test_samples_only_on_5_ms_boundaries():
    plant = StewartPlant(GEOMETRY)
    sensor = SixAxisSensor(np.random.default_rng(1))
    first = sensor.read(plant)
    assert first.seq == 0 and first.time == 0.0
    assert sensor.read(plant) is first  # same boundary: no new sample
    f = NominalModel(GEOMETRY).gravity_leg_forces(*plant.platform_pose())
    seqs = []
    for _ in range(12):
        plant.step(f)
        seqs.append(sensor.read(plant).seq)
    assert seqs == [0, 0, 0, 0, 1, 1, 1, 1, 1, 2, 2, 2]
    assert sensor.last_sample.time == pytest.approx(0.010)


def test_noise_bias_and_determinism(nominal):
    params = SensorParams(period=1e-3)  # a sample every plant step

    def readings(seed):
        plant = StewartPlant(GEOMETRY, TruePlantParams.ideal())
        f = nominal.gravity_leg_forces(*plant.platform_pose())
        sensor = SixAxisSensor(np.random.default_rng(seed), params)
        errors = []
        for _ in range(400):
            plant.step(f)  # statically balanced: the true wrench stays the weight
            truth = load_wrench_in_sensor(plant.load_motion())
            errors.append(sensor.read(plant).wrench_in_sensor - truth)
        return np.array(errors)

    a, b = readings(7), readings(7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, readings(8))
    std = np.asarray(params.noise_std)
    np.testing.assert_allclose(a.mean(axis=0), params.bias, atol=4 * std.max() / np.sqrt(400))
    np.testing.assert_allclose(a.std(axis=0), std, rtol=0.2)


def test_saturation_clips_and_flags(nominal):
    plant = StewartPlant(GEOMETRY, TruePlantParams.ideal())
    sensor = _ideal_sensor()
    contact = np.array([0.0, -2000.0, 0.0, 0.0, 0.0, 0.0])  # pushes the face back along -Y
    f = _holding_forces(plant, nominal, contact)
    for _ in range(5):
        plant.step(f, contact)
    sample = sensor.read(plant)
    # FY = -2000 N and TX = 0.25 m * 2000 N = 500 N*m exceed the 1500 N / 150 N*m ranges
    np.testing.assert_array_equal(sample.saturated, [False, True, False, True, False, False])
    np.testing.assert_allclose(sample.wrench_in_sensor[[1, 3]], [-1500.0, 150.0])
    truth = load_wrench_in_sensor(plant.load_motion())
    np.testing.assert_allclose(sample.wrench_in_sensor[[0, 2, 4, 5]], truth[[0, 2, 4, 5]])


def test_bad_parameters_are_refused():
    with pytest.raises(GeometryError):
        SensorParams(noise_std=(-0.1, 0, 0, 0, 0, 0))
    with pytest.raises(GeometryError):
        SensorParams(measuring_range=(0.0, 1, 1, 1, 1, 1))
    with pytest.raises(GeometryError):
        SensorParams(period=0.0)
    with pytest.raises(RobotError):
        SixAxisSensor(rng=42)


def test_compiled_load_wrench_equals_newton_euler_of_the_load_motion():
    """StewartPlant.load_wrench_in_sensor (compiled) against load_wrench_in_sensor of
    load_motion(), over a violent run with a face wrench and a payload off its nominal."""
    params = TruePlantParams()
    for pose in TILTS:
        plant = StewartPlant(GEOMETRY, params)
        p, R = pose_to_matrix(pose)
        plant.reset(p, R, np.array([0.03, -0.02, 0.01]), np.array([0.3, -0.2, 0.25]))
        rng = np.random.default_rng(11)
        for k in range(60):
            forces = np.array([900.0, 600.0, 750.0, 820.0, 700.0, 650.0]) + rng.normal(0, 300, 6)
            plant.step(forces, rng.normal(scale=40.0, size=6) if k % 2 else None)
            want = load_wrench_in_sensor(plant.load_motion())
            got = plant.load_wrench_in_sensor()
            np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-11 * np.abs(want).max())
