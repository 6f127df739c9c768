"""The compiled step arithmetic (robot/plant_kernel.py) against the NumPy/Pinocchio definitions."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robot.errors import RobotError
from robot.plant import StewartPlant
from robot.plant_kernel import generalized_forces, quaternion_matrix, state_frames
from robot.plant_params import EndStopParams, FrictionParams


def _forces(plant, f_cmd, wrench, q, v, limits=None):
    """(tau, (actuator, friction, end-stop), contact) from the kernel."""
    out = (np.zeros(plant.chain.model.nv), np.empty((3, 6)), np.zeros(6, dtype=bool))
    limits = plant._limits if limits is None else limits
    generalized_forces(
        f_cmd, wrench, q, v, plant._layout, limits, plant._R0, plant._face_in_platform, *out
    )
    return out


def _frames(plant, q, v):
    c = plant.chain
    rows = np.empty((9, 3))
    state_frames(
        q, v, c.idx.ff_q, c.idx.ff_v, plant._R0, plant._p0, plant.geometry.face_in_platform, rows
    )
    return rows


@pytest.fixture(scope="module")
def plant() -> StewartPlant:
    return StewartPlant()


def _random_state(plant, rng):
    """A configuration with random free-flyer pose and strokes (some past the stops), random v."""
    c = plant.chain
    q = pin.randomConfiguration(c.model, -np.ones(c.model.nq), np.ones(c.model.nq))
    f = c.idx.ff_q
    q[f : f + 3] = 0.05 * rng.standard_normal(3)
    quat = rng.standard_normal(4)
    q[f + 3 : f + 7] = quat / np.linalg.norm(quat)
    q[c.idx.prismatic_q] = rng.uniform(-0.12, 0.12, 6)  # half stroke 0.1 m: some beyond it
    v = rng.standard_normal(c.model.nv) * 0.05
    return q, v


def _reference_tau(plant, f_cmd, wrench, q, v):
    """tau from the parameter classes' own formulas and Pinocchio's SE3 algebra."""
    c, params = plant.chain, plant.params
    h = 0.5 * plant.geometry.stroke
    lim = params.force_limit(plant.geometry)
    rates, stroke = v[c.idx.prismatic_v], q[c.idx.prismatic_q]
    f_act = np.clip(f_cmd, -lim, lim)
    f_fric = params.friction.forces(rates)
    f_stop, contact = params.end_stop.forces(stroke, rates, -h, h)
    tau = np.zeros(c.model.nv)
    tau[c.idx.prismatic_v] = f_act + f_fric + f_stop
    oMp = c.model.jointPlacements[c.idx.platform_joint] * pin.XYZQUATToSE3(
        q[c.idx.ff_q : c.idx.ff_q + 7]
    )
    # the wrench at the face centre in world axes (frame B = (I, p_face)) -> world -> platform
    p_face = oMp.act(plant.geometry.face_in_platform)
    at_face = pin.Force(wrench[:3], wrench[3:])
    local = oMp.actInv(pin.SE3(np.eye(3), p_face).act(at_face))
    f = c.idx.ff_v
    tau[f : f + 6] = local.vector
    return tau, f_act, f_fric, f_stop, contact


def test_generalized_forces_match_the_parameter_formulas(plant):
    rng = np.random.default_rng(7)
    worst = 0.0
    n_stop = 0
    for _ in range(300):
        q, v = _random_state(plant, rng)
        f_cmd = rng.uniform(-3000.0, 3000.0, 6)  # beyond the force limit on some legs
        wrench = rng.standard_normal(6) * 50.0
        got = _forces(plant, f_cmd, wrench, q, v)
        ref = _reference_tau(plant, f_cmd, wrench, q, v)
        tau, (f_act, f_fric, f_stop), contact = got
        for g, r in zip((tau, f_act, f_fric, f_stop), ref[:4], strict=True):
            worst = max(worst, float(np.abs(g - r).max() / (1.0 + np.abs(r).max())))
        np.testing.assert_array_equal(contact, ref[4])
        n_stop += int(contact.sum())
    assert worst < 1e-12
    assert n_stop > 100  # the end-stop branch was exercised


def test_zero_wrench_leaves_the_platform_unforced(plant):
    rng = np.random.default_rng(3)
    q, v = _random_state(plant, rng)
    tau = _forces(plant, np.zeros(6), np.zeros(6), q, v)[0]
    f = plant.chain.idx.ff_v
    np.testing.assert_array_equal(tau[f : f + 6], 0.0)


def test_no_friction_and_no_stop_inside_the_stroke():
    """With zero friction the kernel passes the saturated command straight through."""
    plant = StewartPlant()
    limits = plant._limits.copy()
    limits[1:3] = 0.0  # viscous, Coulomb
    q, v = plant.q.copy(), np.full(plant.chain.model.nv, 0.3)
    f_cmd = np.array([100.0, -200.0, 5000.0, -5000.0, 0.0, 1.0])
    tau, (f_act, f_fric, f_stop), contact = _forces(plant, f_cmd, np.zeros(6), q, v, limits)
    lim = plant.params.force_limit(plant.geometry)
    np.testing.assert_array_equal(f_act, np.clip(f_cmd, -lim, lim))
    np.testing.assert_array_equal(f_fric, 0.0)
    np.testing.assert_array_equal(f_stop, 0.0)
    assert not contact.any()
    np.testing.assert_array_equal(tau[plant.chain.idx.prismatic_v], f_act)


def test_quaternion_matrix_is_pinocchios():
    rng = np.random.default_rng(11)
    for _ in range(200):
        x = rng.standard_normal(4)
        x /= np.linalg.norm(x)
        R = quaternion_matrix(*x)
        ref = pin.Quaternion(x[3], x[0], x[1], x[2]).toRotationMatrix()
        np.testing.assert_allclose(R, ref, rtol=0, atol=1e-15)


def test_state_frames_match_pinocchio_kinematics(plant):
    """Pose from forwardKinematics, twist from the platform joint's spatial velocity."""
    c = plant.chain
    rng = np.random.default_rng(5)
    face = plant.geometry.face_in_platform
    for _ in range(100):
        q, v = _random_state(plant, rng)
        rows = _frames(plant, q, v)
        p, R, v_o, w, p_face, offset, v_face = rows[0], rows[1:4], *rows[4:]
        pin.forwardKinematics(c.model, c.data, q, v)
        oMp = c.data.oMi[c.idx.platform_joint]
        np.testing.assert_allclose(R, oMp.rotation, atol=1e-14)
        np.testing.assert_allclose(p, oMp.translation, atol=1e-14)
        nu = pin.getVelocity(c.model, c.data, c.idx.platform_joint, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(v_o, nu.linear, atol=1e-13)
        np.testing.assert_allclose(w, nu.angular, atol=1e-13)
        np.testing.assert_allclose(p_face, p + R @ face, atol=1e-14)
        np.testing.assert_allclose(offset, R @ face, atol=1e-14)
        np.testing.assert_allclose(v_face, v_o + np.cross(w, R @ face), atol=1e-13)


def test_friction_kernel_formula_is_the_parameter_class():
    """The kernel's friction is FrictionParams.forces, also at the regularisation scale."""
    plant = StewartPlant()
    fr: FrictionParams = plant.params.friction
    stop: EndStopParams = plant.params.end_stop
    assert plant._limits[1:4].tolist() == [fr.viscous, fr.coulomb, fr.velocity_scale]
    assert plant._limits[5:7].tolist() == [stop.stiffness, stop.damping]
    rates = np.array([-1.0, -2e-3, -1e-6, 0.0, 2e-3, 0.5])
    q, v = plant.q.copy(), np.zeros(plant.chain.model.nv)
    v[plant.chain.idx.prismatic_v] = rates
    f_fric = _forces(plant, np.zeros(6), np.zeros(6), q, v)[1][1]
    np.testing.assert_allclose(f_fric, fr.forces(rates), rtol=1e-15, atol=1e-15)


def test_non_finite_command_is_refused_and_changes_nothing():
    plant = StewartPlant()
    before = plant.snapshot()
    for f, w in ((np.r_[np.nan, np.zeros(5)], None), (np.zeros(6), np.r_[np.zeros(5), np.inf])):
        with pytest.raises(RobotError, match="finite"):
            plant.step(f, w)
        assert plant.snapshot() is before


def _random_poses(plant, n, seed):
    from robot.kinematics import pose_to_matrix

    rng = np.random.default_rng(seed)
    home = plant.geometry.home_position
    for i in range(n):
        # small tilts, and whole turns (Eigen's quaternion branches other than trace > 0)
        angles = rng.normal(scale=0.1 if i % 2 else 2.0, size=3)
        yield pose_to_matrix(np.concatenate([home + rng.normal(scale=0.02, size=3), angles]))


def test_configuration_kernel_equals_the_numpy_and_pinocchio_formulation():
    plant = StewartPlant()
    chain = plant.chain
    for p, R in _random_poses(plant, 1000, 12):
        q, ref = chain.configuration(p, R), chain.configuration_numpy(p, R)
        np.testing.assert_allclose(q, ref, rtol=0.0, atol=1e-15)
        assert chain.constraint_residual(q) < 1e-14


def test_leg_space_terms_equal_the_basis_and_its_products():
    """The nominal model's compiled S, S^T M S and S^T g against ChainModel.leg_space_basis
    and numpy products, at poses through the workspace."""
    from robot.nominal import NominalModel

    plant = StewartPlant()
    nominal = NominalModel(plant.geometry)
    chain = nominal.chain
    zero = np.zeros(chain.model.nv)
    prox = pin.ProximalSettings(1e-12, 0.0, 1)
    compared = 0
    for p, R in _random_poses(plant, 60, 13):
        try:
            dyn = nominal.leg_dynamics(p, R)
        except RobotError:  # outside the workspace: the reference refuses it too
            continue
        q = chain.configuration(p, R)
        pin.constraintDynamics(chain.model, chain.data, q, zero, zero, chain.cms, chain.cds, prox)
        S = chain.leg_space_basis(q)
        np.testing.assert_allclose(dyn.inertia, S.T @ chain.data.M @ S, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(dyn.gravity_forces, S.T @ chain.data.nle, rtol=1e-12, atol=1e-9)
        compared += 1
    assert compared >= 30
