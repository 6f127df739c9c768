"""Nominal leg-space dynamics against finite differences of the closed chain's energies."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robot.closed_chain_kernel import LEG_POINT
from robot.errors import RobotError
from robot.geometry import StewartGeometry
from robot.kinematics import (
    forward_kinematics,
    inverse_kinematics,
    jacobian,
    pose_to_matrix,
    so3_exp,
)
from robot.nominal import NominalModel
from robot.plant import StewartPlant
from robot.plant_params import FrictionParams, TruePlantParams

GEOMETRY = StewartGeometry()
POSES = (
    (0.0, 0.0, 0.65, 0.0, 0.0, 0.0),
    (0.03, -0.02, 0.70, 0.05, -0.04, 0.10),
    (-0.04, 0.03, 0.60, -0.06, 0.05, -0.15),
)


@pytest.fixture(scope="module")
def nominal():
    return NominalModel(GEOMETRY)


def _config_at_lengths(nominal, lengths, p0, R0):
    p, R = forward_kinematics(GEOMETRY, lengths, p0, R0)
    return nominal.chain.configuration(p, R)


@pytest.mark.parametrize("pose", POSES)
def test_leg_space_basis_spans_the_loop_velocities(pose, nominal):
    chain = nominal.chain
    p, R = pose_to_matrix(pose)
    q = chain.configuration(p, R)
    S = chain.leg_space_basis(q)
    np.testing.assert_allclose(chain.constraint_jacobian(q) @ S, 0.0, atol=1e-12)
    np.testing.assert_allclose(S[chain.idx.prismatic_v], np.eye(6), atol=1e-14)
    # finite differences of the closed-form configuration along a platform twist
    twist = np.array([0.02, -0.01, 0.03, 0.2, -0.1, 0.15])
    eps = 1e-6
    q_plus = chain.configuration(p + eps * twist[:3], so3_exp(eps * twist[3:]) @ R)
    q_minus = chain.configuration(p - eps * twist[:3], so3_exp(-eps * twist[3:]) @ R)
    v_fd = pin.difference(chain.model, q_minus, q_plus) / (2 * eps)
    np.testing.assert_allclose(S @ (jacobian(GEOMETRY, p, R) @ twist), v_fd, atol=1e-8)


@pytest.mark.parametrize("pose", POSES)
def test_gravity_forces_are_the_potential_energy_gradient(pose, nominal):
    """f_i = dV/dl_i: the work the legs do quasi-statically is the potential energy gained."""
    model, data = nominal.chain.model, nominal.chain.model.createData()
    p, R = pose_to_matrix(pose)
    lengths = inverse_kinematics(GEOMETRY, p, R)
    eps = 1e-6
    grad = np.empty(6)
    for i in range(6):
        dl = np.zeros(6)
        dl[i] = eps
        v_plus = pin.computePotentialEnergy(
            model, data, _config_at_lengths(nominal, lengths + dl, p, R)
        )
        v_minus = pin.computePotentialEnergy(
            model, data, _config_at_lengths(nominal, lengths - dl, p, R)
        )
        grad[i] = (v_plus - v_minus) / (2 * eps)
    np.testing.assert_allclose(nominal.gravity_leg_forces(p, R), grad, rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize("pose", POSES)
def test_leg_inertia_gives_the_kinetic_energy(pose, nominal):
    model, data = nominal.chain.model, nominal.chain.model.createData()
    p, R = pose_to_matrix(pose)
    lengths = inverse_kinematics(GEOMETRY, p, R)
    L = nominal.leg_inertia(p, R)
    np.testing.assert_allclose(L, L.T, atol=1e-12)
    assert np.linalg.eigvalsh(L).min() > 1.0  # [kg]
    rates = np.array([0.05, -0.03, 0.02, 0.04, -0.01, 0.03])
    eps = 1e-6
    q0 = nominal.chain.configuration(p, R)
    q_plus = _config_at_lengths(nominal, lengths + eps * rates, p, R)
    q_minus = _config_at_lengths(nominal, lengths - eps * rates, p, R)
    v = pin.difference(model, q_minus, q_plus) / (2 * eps)
    energy = 0.5 * v @ pin.crba(model, data, q0) @ v
    assert 0.5 * rates @ L @ rates == pytest.approx(energy, rel=1e-6)


@pytest.mark.parametrize("pose", POSES[1:])
def test_bias_forces_follow_lagrange_equations(pose, nominal):
    """h_i = sum_jk (dL_ij/dl_k - 1/2 dL_jk/dl_i) ld_j ld_k for the leg-space inertia L(l)."""
    p, R = pose_to_matrix(pose)
    lengths = inverse_kinematics(GEOMETRY, p, R)
    eps = 1e-5
    dL = np.empty((6, 6, 6))  # dL[k] = dL/dl_k
    for k in range(6):
        dl = np.zeros(6)
        dl[k] = eps
        plus = forward_kinematics(GEOMETRY, lengths + dl, p, R)
        minus = forward_kinematics(GEOMETRY, lengths - dl, p, R)
        dL[k] = (nominal.leg_inertia(*plus) - nominal.leg_inertia(*minus)) / (2 * eps)
    rates = np.array([0.05, -0.03, 0.02, 0.04, -0.01, 0.03])
    expected = np.einsum("kij,j,k->i", dL, rates, rates) - 0.5 * np.einsum(
        "ijk,j,k->i", dL, rates, rates
    )
    twist = np.linalg.solve(jacobian(GEOMETRY, p, R), rates)
    bias = nominal.bias_leg_forces(p, R, twist[:3], twist[3:])
    np.testing.assert_allclose(bias, expected, atol=1e-4 * np.abs(expected).max())
    # quadratic in the velocity
    np.testing.assert_allclose(
        nominal.bias_leg_forces(p, R, 2 * twist[:3], 2 * twist[3:]), 4 * bias, rtol=1e-8
    )
    np.testing.assert_allclose(
        nominal.bias_leg_forces(p, R, np.zeros(3), np.zeros(3)), 0.0, atol=1e-8
    )


def test_leg_space_equation_of_motion_matches_the_plant(nominal):
    """Lambda ldd + h + g = f for the plant with the nominal parameters (no friction)."""
    plant = StewartPlant(GEOMETRY, TruePlantParams.ideal())
    p, R = pose_to_matrix(POSES[1])
    v0, w0 = np.array([0.03, -0.02, 0.01]), np.array([0.1, 0.05, -0.08])
    plant.reset(p, R, v0, w0)
    f = nominal.gravity_leg_forces(p, R) + np.array([30.0, -20.0, 10.0, 0.0, 25.0, -15.0])
    plant.step(f)
    ldd = plant.snapshot().ddq[plant.chain.idx.prismatic_v]
    lhs = (
        nominal.leg_inertia(p, R) @ ldd
        + nominal.bias_leg_forces(p, R, v0, w0)
        + nominal.gravity_leg_forces(p, R)
    )
    np.testing.assert_allclose(lhs, f, atol=1e-6)


def test_true_plant_differs_from_the_nominal_model(nominal):
    params = TruePlantParams(friction=FrictionParams(0.0, 0.0))  # heavier payload only
    plant = StewartPlant(GEOMETRY, params)
    p, R = plant.platform_pose()
    plant.step(nominal.gravity_leg_forces(p, R))
    a_z = plant.snapshot().ddq[plant.chain.idx.ff_v + 2]
    assert a_z < -0.05  # the extra 4 % of payload sinks the platform


def test_cache_and_tolerance():
    exact = NominalModel(GEOMETRY)
    p, R = pose_to_matrix(POSES[1])
    a = exact.leg_dynamics(p, R)
    assert exact.leg_dynamics(p.copy(), R.copy()) is a
    assert exact.leg_dynamics(p + 1e-9, R) is not a
    loose = NominalModel(GEOMETRY, cache_tolerance=1e-6)
    b = loose.leg_dynamics(p, R)
    assert loose.leg_dynamics(p + 5e-7, R) is b
    assert loose.leg_dynamics(p + 5e-6, R) is not b
    with pytest.raises(ValueError, match="read-only"):
        a.inertia[0, 0] = 1.0  # cached arrays are read-only
    with pytest.raises(RobotError):
        NominalModel(GEOMETRY, cache_tolerance=-1.0)


@pytest.mark.parametrize(
    ("p", "R"),
    [
        (np.array([0.0, 0.0, np.nan]), np.eye(3)),
        (np.array([0.0, 0.0, 0.65]), 2.0 * np.eye(3)),
        (np.array([0.0, 0.65]), np.eye(3)),
    ],
)
def test_bad_poses_are_refused(p, R, nominal):
    with pytest.raises(RobotError):
        nominal.gravity_leg_forces(p, R)


@pytest.mark.parametrize(
    "bad",
    ["nan p", "inf R", "scaled R", "sheared R", "reflection"],
)
def test_a_bad_pose_is_refused_and_the_cache_kept(bad):
    """A non-finite pose, a matrix that is not orthonormal (to 1e-6) or a reflection raise
    RobotError; the terms cached from the last good pose are kept."""
    model = NominalModel(GEOMETRY)
    p, R = GEOMETRY.home_position.copy(), np.eye(3)
    good = model.leg_dynamics(p, R)
    if bad == "nan p":
        p[1] = np.nan
    elif bad == "inf R":
        R[2, 0] = np.inf
    elif bad == "scaled R":
        R = R * (1.0 + 2e-6)
    elif bad == "sheared R":
        R[0, 1] = 2e-6
    else:
        R = np.diag([1.0, 1.0, -1.0])
    with pytest.raises(RobotError):
        model.leg_dynamics(p, R)
    assert model.leg_dynamics(GEOMETRY.home_position, np.eye(3)) is good
    model.leg_dynamics(GEOMETRY.home_position, np.eye(3) * (1.0 + 4e-7))  # within 1e-6: fine


@pytest.mark.parametrize("pose", POSES)
def test_terms_equal_the_pinocchio_jacobian_path(pose, nominal):
    """The cached (q, S, dynamics) from the analytic-Jacobian kernel against Pinocchio's loop
    Jacobian, S solved from it (ChainModel.basis_from_jacobian) and numpy products, 1e-12
    relative."""
    chain = nominal.chain
    p, R = pose_to_matrix(pose)
    q, S, dyn = nominal._evaluate(p, R)
    assert np.array_equal(q, chain.configuration(p, R))
    data = chain.model.createData()
    M = pin.crba(chain.model, data, q)
    g = pin.computeGeneralizedGravity(chain.model, data, q)
    S_r = chain.basis_from_jacobian(chain.constraint_jacobian(q))  # LAPACK solve of Jc S = 0
    M_full = np.triu(M) + np.triu(M, 1).T
    inertia_r, gravity_r = S_r.T @ M_full @ S_r, S_r.T @ g
    for x, ref in ((S, S_r), (dyn.inertia, inertia_r), (dyn.gravity_forces, gravity_r)):
        assert np.linalg.norm(x - ref) <= 1e-12 * np.linalg.norm(ref)


def test_a_singular_configuration_is_refused_and_the_cache_kept():
    """The kernel's False (here: constants whose six platform points coincide, so the leg
    rates do not determine the platform twist) is RobotError; the cached terms are kept."""
    model = NominalModel(GEOMETRY)
    p, R = GEOMETRY.home_position.copy(), np.eye(3)
    good = model.leg_dynamics(p, R)
    consts = model._consts.copy()
    model._consts[:6, LEG_POINT : LEG_POINT + 3] = 0.0  # every platform point at the origin
    with pytest.raises(RobotError, match="singular closed-chain configuration"):
        model.leg_dynamics(p + 1e-3, R)
    model._consts[:] = consts
    assert model.leg_dynamics(p, R) is good
