"""robot/closed_chain_kernel.py against Pinocchio: ``pin.constraintDynamics`` (ddq and
``data.lambda_c``) and ``pin.integrate``, at the plant's rest state, at random states near the
loops' closure (consistent and inconsistent velocities, large leg forces) and with the loops
slightly open (Baumgarte position and velocity terms active).

Agreement: ddq to 1e-12 of the larger of |ddq_ref| and the unconstrained |M^-1 (tau - nle)|
(the loops' position error differs from Pinocchio's by one rounding of ~1 m coordinates, which
Kp = 1e4 turns into ~1e-12 m/s^2: at rest under the hold forces ddq nearly cancels and its own
relative error is ~2e-12, while on that scale it is ~1e-14); lambda norm-wise relative to 1e-12
(measured ~1e-14); v_new to 1e-14 of max(1 m/s, |v_ref|) (the 100 kN cases reach tens of m/s),
q_new to 1e-14 absolute; and q_new is ``pin.integrate(q, v_new dt)`` to the bit.

``leg_space_terms`` (S, S^T M S, S^T g from the same analytic loop Jacobians) against
``pin.getConstraintsJacobian``, S solved from it and numpy products: 1e-12 norm-wise relative
(measured ~1e-15), J S = 0 to round-off, the prismatic rows of S exactly the identity; False
at singular and non-finite inputs.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from robot.closed_chain_kernel import (
    LEG_POINT,
    closed_chain_constants,
    closed_chain_step,
    integrate_free_flyer,
    leg_space_terms,
)
from robot.geometry import StewartGeometry
from robot.kinematics import pose_to_matrix
from robot.nominal import NominalModel
from robot.pin_model import ChainModel
from robot.plant import StewartPlant
from robot.plant_params import SimulationParams, TruePlantParams

REL = 1e-9  # norm-wise relative: the mutation tests' scale (a dropped term is far above it)
TIGHT = 1e-12  # _check: ddq on its scale (see the module docstring), lambda relative
ABS = 1e-14  # q_new: absolute; v_new: relative to max(1 m/s, |v_ref|)
OPEN = 1e-5  # loop opening of the "slightly open" states [m]


class Setup:
    """The chain as StewartPlant builds it (default geometry, true plant, simulation params),
    its kernel constants, a second pin.Data for crba/nonLinearEffects, and the rest state."""

    def __init__(self):
        geometry, params, sim = StewartGeometry(), TruePlantParams(), SimulationParams()
        self.chain = ChainModel(
            geometry,
            payload=params.payload(geometry),
            gravity=params.gravity,
            baumgarte=(sim.baumgarte_kp, sim.baumgarte_kd),
        )
        self.dt = sim.dt
        self.geometry = geometry
        self.consts = closed_chain_constants(self.chain)
        self.data = self.chain.model.createData()
        self.prox = pin.ProximalSettings(1e-12, 0.0, 1)
        plant = StewartPlant()
        st = plant.snapshot()
        self.rest = (np.array(st.q), np.array(st.v))
        hold = NominalModel(geometry).gravity_leg_forces(*plant.platform_pose())
        self.hold_tau = np.zeros(self.chain.model.nv)
        self.hold_tau[self.chain.idx.prismatic_v] = hold

    def reference(self, q, v, tau):
        """(ddq, lambda, v_new, q_new) as StewartPlant._integrate computes them."""
        c = self.chain
        ddq = pin.constraintDynamics(c.model, c.data, q, v, tau, c.cms, c.cds, self.prox).copy()
        lam = c.data.lambda_c.copy()
        v_new = v + ddq * self.dt
        q_new = pin.integrate(c.model, q, v_new * self.dt)
        return ddq, lam, v_new, q_new

    def kernel(self, q, v, tau, M=None, nle=None, consts=None):
        """(ok, ddq, lambda, v_new, q_new) from crba + nonLinearEffects + the kernel."""
        model = self.chain.model
        if M is None:
            M = pin.crba(model, self.data, q)
        if nle is None:
            nle = pin.nonLinearEffects(model, self.data, q, v)
        q_new, v_new, ddq, lam = np.empty(25), np.empty(24), np.empty(24), np.empty(18)
        consts = self.consts if consts is None else consts
        ok = closed_chain_step(q, v, tau, M, nle, *consts, self.dt, q_new, v_new, ddq, lam)
        return ok, ddq, lam, v_new, q_new


@pytest.fixture(scope="module")
def setup() -> Setup:
    return Setup()


def _rel(x, ref) -> float:
    return float(np.linalg.norm(x - ref) / np.linalg.norm(ref))


def _check(setup, q, v, tau) -> tuple[float, float, float, float]:
    """Assert the kernel matches Pinocchio at (q, v, tau); return the four deviations."""
    ddq_r, lam_r, v_r, q_r = setup.reference(q, v, tau)
    ok, ddq, lam, v_new, q_new = setup.kernel(q, v, tau)
    assert ok
    M = pin.crba(setup.chain.model, setup.data, q)
    nle = pin.nonLinearEffects(setup.chain.model, setup.data, q, v)
    scale = max(np.linalg.norm(ddq_r), np.linalg.norm(np.linalg.solve(M, tau - nle)))
    errs = (
        float(np.linalg.norm(ddq - ddq_r) / scale),
        _rel(lam, lam_r),
        float(np.abs(v_new - v_r).max()),
        float(np.abs(q_new - q_r).max()),
    )
    assert errs[0] <= TIGHT and errs[1] <= TIGHT, errs
    errs = (*errs[:2], errs[2] / max(1.0, float(np.abs(v_r).max())), errs[3])
    assert errs[2] <= ABS and errs[3] <= ABS, errs
    # the integration itself is Pinocchio's to the bit
    assert np.array_equal(q_new, pin.integrate(setup.chain.model, q, v_new * setup.dt))
    return errs


def _pose_state(setup, rng):
    """A closed configuration a few mm / degrees from home (legs re-solved by close_loops)."""
    c = setup.chain
    p = setup.geometry.home_position + rng.uniform(-0.005, 0.005, 3)
    R = Rotation.from_rotvec(np.radians(rng.uniform(-3.0, 3.0, 3))).as_matrix()
    q = c.configuration(p, R)
    q[: c.idx.ff_q] += rng.normal(scale=1e-4, size=c.idx.ff_q)  # legs off, then re-closed
    q, _ = c.close_loops(q)
    assert c.close_loops(q)[1] < 1e-12
    return q


def _tau(setup, rng, large: bool):
    """Random generalized forces: leg forces around the gravity hold (large: of order 100 kN, as
    end-stops give), small passive-joint torques, a random platform wrench."""
    c = setup.chain
    tau = setup.hold_tau.copy()
    tau[c.idx.prismatic_v] += rng.normal(scale=1e5 if large else 3e3, size=6)
    passive = np.setdiff1d(np.arange(c.idx.ff_v), c.idx.prismatic_v)
    tau[passive] += rng.normal(scale=1.0, size=passive.size)
    tau[c.idx.ff_v :] += rng.normal(scale=300.0, size=6)
    return tau


def test_mass_matrix_is_block_diagonal(setup):
    rng = np.random.default_rng(5)
    model = setup.chain.model
    blocks = np.zeros((24, 24), dtype=bool)
    for i in range(6):
        blocks[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = True
    blocks[18:, 18:] = True
    for _ in range(5):
        M = pin.crba(model, setup.data, _pose_state(setup, rng))
        assert np.all(np.triu(M)[~blocks] == 0.0)


def test_rest_state(setup):
    q, v = setup.rest
    for tau in (np.zeros(24), setup.hold_tau):
        _check(setup, q, v, tau)
    # sign and frame of lambda: under the hold forces the platform's weight loads the legs,
    # the loop force on each leg tip points back along the leg (c1 z = leg axis), in c1 axes
    _, _, lam, _, _ = setup.kernel(q, v, setup.hold_tau)
    axial = lam.reshape(6, 3)[:, 2]
    assert np.all(axial < 0.0)


@pytest.mark.parametrize("kind", ["consistent", "inconsistent"])
def test_random_states_near_closure(setup, kind):
    rng = np.random.default_rng(1 if kind == "consistent" else 2)
    worst = np.zeros(4)
    for k in range(40):
        q = _pose_state(setup, rng)
        if kind == "consistent":
            v = setup.chain.twist_to_velocity(
                q, rng.normal(scale=0.2, size=3), rng.normal(scale=0.5, size=3)
            )
        else:
            v = rng.normal(scale=0.2, size=24)
        worst = np.maximum(worst, _check(setup, q, v, _tau(setup, rng, large=k % 2 == 1)))
    assert np.all(worst[:2] <= REL)


def test_slightly_open_loops(setup):
    """Loops open by ~1e-5 m (prismatic joints and universal angles off the closure) and
    velocities off the loops' null space: Kp e and Kd de are a visible part of the result."""
    rng = np.random.default_rng(3)
    c = setup.chain
    for k in range(20):
        q = _pose_state(setup, rng)
        q[c.idx.prismatic_q] += rng.choice([-1.0, 1.0], 6) * OPEN
        q[c.idx.u1_v] += rng.normal(scale=OPEN, size=6)
        residual = c.close_loops(q)[1]
        assert 0.5 * OPEN < residual < 3 * OPEN
        v = c.twist_to_velocity(q, rng.normal(scale=0.1, size=3), rng.normal(scale=0.2, size=3))
        v[c.idx.prismatic_v] += rng.normal(scale=1e-3, size=6)  # de ~ 1e-3 m/s
        _check(setup, q, v, _tau(setup, rng, large=k % 2 == 0))


def _drift_free_reference(chain, prox, q, v, tau):
    """Pinocchio's (ddq, lambda) with the loops' drift term cancelled: a first call computes
    the drifts b1, b2 (c1 axes), a second one runs with the desired acceleration b1 - b2 that
    removes them from the constraint's right side (-b1 + b2 + Baumgarte + desired)."""
    model, data = chain.model, chain.data
    pin.constraintDynamics(model, data, q, v, tau, chain.cms, chain.cds, prox)
    for cd in chain.cds:
        drift = cd.contact1_acceleration_drift.linear - cd.contact2_acceleration_drift.linear
        cd.contact_acceleration_desired = pin.Motion(drift, np.zeros(3))
    ddq = pin.constraintDynamics(model, data, q, v, tau, chain.cms, chain.cds, prox).copy()
    for cd in chain.cds:
        cd.contact_acceleration_desired = pin.Motion.Zero()
    return ddq, data.lambda_c.copy()


def test_baumgarte_and_drift_terms_matter(setup):
    """The terms the kernel ports are visible at the tolerance, so a kernel dropping either
    fails the comparisons above: Pinocchio without the Baumgarte gains (a gain-free chain) and
    without the drift (cancelled by a desired acceleration) differ from the kernel by far more
    than REL; the kernel with zero gains matches the gain-free chain."""
    rng = np.random.default_rng(4)
    c = setup.chain
    gravity = c.model.gravity.linear
    other = ChainModel(c.geometry, payload=c.payload, gravity=gravity)
    free = ChainModel(c.geometry, payload=c.payload, gravity=gravity, baumgarte=(0.0, 0.0))
    (consts,) = setup.consts
    no_gains = consts.copy()
    no_gains[6, 12:14] = 0.0  # Kp, Kd
    for _ in range(6):
        q = _pose_state(setup, rng)
        q[c.idx.prismatic_q] += OPEN  # open loops: Kp e
        v = c.twist_to_velocity(q, rng.normal(scale=0.2, size=3), rng.normal(scale=0.5, size=3))
        v[c.idx.prismatic_v] += rng.normal(scale=1e-3, size=6)  # Kd de
        tau = _tau(setup, rng, large=False)
        ok, ddq, lam, _, _ = setup.kernel(q, v, tau)
        assert ok
        ddq_d, lam_d = _drift_free_reference(other, setup.prox, q, v, tau)
        assert _rel(ddq, ddq_d) > 1e3 * REL and _rel(lam, lam_d) > 1e3 * REL
        ddq_f = pin.constraintDynamics(
            free.model, free.data, q, v, tau, free.cms, free.cds, setup.prox
        ).copy()
        assert _rel(ddq, ddq_f) > 1e3 * REL and _rel(lam, free.data.lambda_c) > 1e3 * REL
        ok, ddq0, lam0, _, _ = setup.kernel(q, v, tau, consts=(no_gains,))
        assert ok
        assert _rel(ddq0, ddq_f) <= REL and _rel(lam0, free.data.lambda_c) <= REL


def test_lower_triangle_of_M_is_not_read(setup):
    rng = np.random.default_rng(6)
    q = _pose_state(setup, rng)
    v = rng.normal(scale=0.1, size=24)
    tau = _tau(setup, rng, large=False)
    M = pin.crba(setup.chain.model, setup.data, q).copy()
    clean = setup.kernel(q, v, tau, M=M.copy())
    M[np.tril_indices(24, -1)] = np.nan
    stale = setup.kernel(q, v, tau, M=M)
    assert clean[0] and stale[0]
    for a, b in zip(clean[1:], stale[1:], strict=True):
        assert np.array_equal(a, b)


def test_free_flyer_integration_is_pinocchio_to_the_bit(setup):
    """All branches of exp6/exp3 (Taylor below eps^(1/4), closed form above) and the sign flip."""
    rng = np.random.default_rng(7)
    model = setup.chain.model
    out = np.empty(25)
    for k in range(300):
        q = pin.randomConfiguration(model, -np.ones(25), np.ones(25))
        dq = rng.normal(scale=[1e-9, 1e-6, 1e-4, 1e-3, 1e-2, 0.3, 2.0][k % 7], size=24)
        integrate_free_flyer(q, dq, 18, out)
        assert np.array_equal(out[18:], pin.integrate(model, q, dq)[18:])


@pytest.mark.parametrize("where", ["q", "v", "tau", "M", "nle", "tau_inf"])
def test_non_finite_input_returns_false(setup, where):
    q, v = (a.copy() for a in setup.rest)
    tau = setup.hold_tau.copy()
    M = pin.crba(setup.chain.model, setup.data, q).copy()
    nle = pin.nonLinearEffects(setup.chain.model, setup.data, q, v).copy()
    if where == "q":
        q[4] = np.nan
    elif where == "v":
        v[20] = np.nan
    elif where == "tau":
        tau[2] = np.nan
    elif where == "tau_inf":
        tau[5] = np.inf
    elif where == "M":
        M[19, 22] = np.nan
    else:
        nle[7] = np.nan
    ok, *_ = setup.kernel(q, v, tau, M=M, nle=nle)
    assert not ok


def test_indefinite_mass_returns_false(setup):
    q, v = setup.rest
    M = pin.crba(setup.chain.model, setup.data, q).copy()
    M[18:, 18:] *= -1.0
    ok, *_ = setup.kernel(q, v, setup.hold_tau, M=M)
    assert not ok


def test_gimbal_lock_returns_false(setup):
    """Leg 0's universal joint at gimbal lock (RY at 90 degrees): its loop block L_0 is
    singular to round-off, which the determinant test alone accepts (~1e-17 column); the
    step refuses it instead of returning accelerations of ~1e16, and one degree away it
    still steps."""
    q, v = (a.copy() for a in setup.rest)
    q[1] = np.pi / 2
    ok, *_ = setup.kernel(q, v, setup.hold_tau)
    assert not ok
    q[1] = np.pi / 2 - np.radians(1.0)
    ok, ddq, *_ = setup.kernel(q, v, setup.hold_tau)
    assert ok and np.all(np.isfinite(ddq))


def test_argument_kinds(setup):
    """Read-only q and v (a state's), and data.M / data.nle as Pinocchio's own (column-major)
    views instead of the arrays crba / nonLinearEffects return: the same result to the bit."""
    rng = np.random.default_rng(8)
    model, data = setup.chain.model, setup.data
    q = _pose_state(setup, rng)
    v = rng.normal(scale=0.1, size=24)
    tau = _tau(setup, rng, large=False)
    plain = setup.kernel(q, v, tau)
    q.setflags(write=False)
    v.setflags(write=False)
    pin.crba(model, data, q)
    pin.nonLinearEffects(model, data, q, v)
    assert data.M.flags.f_contiguous
    views = setup.kernel(q, v, tau, M=data.M, nle=data.nle)
    assert plain[0] and views[0]
    for a, b in zip(plain[1:], views[1:], strict=True):
        assert np.array_equal(a, b)


def test_constants_refuse_another_tree():
    class Other:
        model = pin.buildSampleModelManipulator()
        cms = ()

    with pytest.raises(ValueError, match="not the Stewart tree"):
        closed_chain_constants(Other())


# -- leg_space_terms: S, S^T M S, S^T g from the analytic loop Jacobians ----------------------

TERMS_REL = 1e-12  # against the Pinocchio-Jacobian path, norm-wise relative (measured ~1e-15)


def _terms(setup, q, M=None, g=None, consts=None):
    """(ok, S, inertia, gravity) from crba + computeGeneralizedGravity + the kernel."""
    model = setup.chain.model
    M = pin.crba(model, setup.data, q).copy() if M is None else M
    g = pin.computeGeneralizedGravity(model, setup.data, q).copy() if g is None else g
    (consts,) = setup.consts if consts is None else consts
    S, inertia, gravity = np.empty((24, 6)), np.empty((6, 6)), np.empty(6)
    ok = leg_space_terms(q, M, g, consts, S, inertia, gravity)
    return ok, S, inertia, gravity


def _random_pose(setup, rng, mm=5.0, deg=3.0):
    """A pose a few mm / degrees from home, as (p, R) (pose_to_matrix: R = Rz Ry Rx)."""
    offset = np.concatenate([rng.uniform(-mm, mm, 3) * 1e-3, np.radians(rng.uniform(-deg, deg, 3))])
    p, R = pose_to_matrix(offset)
    return setup.geometry.home_position + p, R


def test_leg_space_terms_equal_the_pinocchio_jacobian_path(setup):
    """S, S^T M S and S^T g against pin.getConstraintsJacobian, S solved from it
    (ChainModel.basis_from_jacobian) and numpy products at 40 poses near home and 4 farther
    out; J S = 0 with Pinocchio's Jacobian, the prismatic rows of S exactly the identity, the
    inertia exactly symmetric."""
    rng = np.random.default_rng(9)
    c = setup.chain
    poses = [_random_pose(setup, rng) for _ in range(40)]
    poses += [_random_pose(setup, rng, mm=40.0, deg=8.0) for _ in range(4)]
    worst = np.zeros(4)
    for p, R in poses:
        q = c.configuration(p, R)
        M = pin.crba(c.model, setup.data, q).copy()
        g = pin.computeGeneralizedGravity(c.model, setup.data, q).copy()
        jc = c.constraint_jacobian(q)
        S_r = c.basis_from_jacobian(jc)
        M_full = np.triu(M) + np.triu(M, 1).T
        inertia_r, gravity_r = S_r.T @ M_full @ S_r, S_r.T @ g
        ok, S, inertia, gravity = _terms(setup, q, M, g)
        assert ok
        errs = (
            _rel(S, S_r),
            _rel(inertia, inertia_r),
            _rel(gravity, gravity_r),
            float(np.abs(jc @ S).max() / (np.abs(jc).max() * np.abs(S).max())),
        )
        assert max(errs[:3]) <= TERMS_REL, errs
        assert errs[3] <= 1e-14, errs
        # the same element-wise, against each array's largest entry
        for x, ref in ((S, S_r), (inertia, inertia_r), (gravity, gravity_r)):
            assert np.abs(x - ref).max() <= TERMS_REL * np.abs(ref).max()
        assert np.array_equal(S[c.idx.prismatic_v], np.eye(6))
        assert np.array_equal(inertia, inertia.T)
        worst = np.maximum(worst, errs)
    assert np.all(worst[:3] <= TERMS_REL)


def test_leg_space_terms_do_not_read_the_lower_triangle_of_M(setup):
    rng = np.random.default_rng(10)
    q = setup.chain.configuration(*_random_pose(setup, rng))
    M = pin.crba(setup.chain.model, setup.data, q).copy()
    clean = _terms(setup, q, M=M.copy())
    M[np.tril_indices(24, -1)] = np.nan
    stale = _terms(setup, q, M=M)
    assert clean[0] and stale[0]
    for a, b in zip(clean[1:], stale[1:], strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("where", ["q", "M", "g", "g_inf"])
def test_leg_space_terms_non_finite_input_returns_false(setup, where):
    q = setup.rest[0].copy()
    M = pin.crba(setup.chain.model, setup.data, q).copy()
    g = pin.computeGeneralizedGravity(setup.chain.model, setup.data, q).copy()
    if where == "q":
        q[4] = np.nan
    elif where == "M":
        M[3, 4] = np.nan  # a leg block's upper triangle
    elif where == "g":
        g[20] = np.nan
    else:
        g[1] = np.inf
    assert not _terms(setup, q, M=M, g=g)[0]


@pytest.mark.parametrize("kind", ["gimbal_lock", "coincident_points", "zero_points"])
def test_leg_space_terms_singular_configuration_returns_false(setup, kind):
    """A leg's L_i singular: leg 0's universal joint at gimbal lock (RY at 90 degrees, its RX
    column of L vanishes to ~1e-17: the column-scaled determinant test alone accepts it). A
    singular: all six platform points made one (A of rank 3; to round-off) or the origin (A's
    angular columns exactly zero)."""
    q = setup.rest[0].copy()
    (consts,) = setup.consts
    consts = consts.copy()
    if kind == "gimbal_lock":
        q[1] = np.pi / 2
    elif kind == "coincident_points":
        consts[:6, LEG_POINT : LEG_POINT + 3] = consts[0, LEG_POINT : LEG_POINT + 3]
    else:
        consts[:6, LEG_POINT : LEG_POINT + 3] = 0.0
    assert not _terms(setup, q, consts=(consts,))[0]
