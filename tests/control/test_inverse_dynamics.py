"""Inverse-dynamics baseline: exact nominal model -> e'' + K_Dt e' + K_Pt e = 0."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from control.errors import ControlError, ParameterError
from control.inverse_dynamics import InverseDynamicsParams, inverse_dynamics_step

N = 6
C = 20.0


def _mass_matrix():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(N, N))
    return a @ a.T + 15.0 * np.eye(N)  # SPD, coupled [kg]


def _bias(x, v):
    """Nonlinear leg-space bias force [N]: gravity-like, friction-like, coupling."""
    return 300.0 + 50.0 * np.sin(3.0 * x) + 8.0 * v + 2.0 * np.roll(v, 1) ** 2


def _reference(t):
    w = np.arange(1, N + 1) * 0.7
    return 0.8 + 0.01 * np.sin(w * t), 0.01 * w * np.cos(w * t), -0.01 * w**2 * np.sin(w * t)


def _closed_form(e0, de0, t):
    """e'' + 2c e' + c^2 e = 0: e = (e0 + (de0 + c e0) t) exp(-c t)."""
    return (e0 + (de0 + C * e0) * t[:, None]) * np.exp(-C * t)[:, None]


@pytest.mark.parametrize("diagonal", [False, True])
def test_exact_model_gives_critically_damped_error_dynamics(diagonal):
    params = InverseDynamicsParams.paper_defaults()
    m = np.diag(np.diag(_mass_matrix())) if diagonal else _mass_matrix()
    m_nom = np.diag(m).copy() if diagonal else m

    def rhs(t, y):
        x, v = y[:N], y[N:]
        x_d, v_d, a_d = _reference(t)
        u = inverse_dynamics_step(params, x, v, x_d, v_d, a_d, m_nom, _bias(x, v))
        return np.concatenate([v, np.linalg.solve(m, u - _bias(x, v))])  # plant M x'' + n = u

    x_d0, v_d0, _ = _reference(0.0)
    e0 = np.array([3e-3, -2e-3, 1e-3, 0.0, 4e-3, -1e-3])
    de0 = np.array([0.0, 0.05, -0.02, 0.03, 0.0, 0.01])
    t = np.linspace(0.0, 0.5, 101)
    sol = solve_ivp(
        rhs, (0.0, 0.5), np.concatenate([x_d0 - e0, v_d0 - de0]), t_eval=t, rtol=1e-11, atol=1e-13
    )
    e = np.array([_reference(tk)[0] for tk in t]) - sol.y[:N].T
    np.testing.assert_allclose(e, _closed_form(e0, de0, t), rtol=0, atol=1e-9)


def test_model_error_breaks_the_ideal_error_dynamics():
    """A 20 % inertia error leaves a tracking error: what the ARSMC's adaptation is for."""
    params = InverseDynamicsParams.paper_defaults()
    m = _mass_matrix()

    def rhs(t, y):
        x, v = y[:N], y[N:]
        x_d, v_d, a_d = _reference(t)
        u = inverse_dynamics_step(params, x, v, x_d, v_d, a_d, 0.8 * m, _bias(x, v))
        return np.concatenate([v, np.linalg.solve(m, u - _bias(x, v))])

    x_d0, v_d0, _ = _reference(0.0)
    sol = solve_ivp(rhs, (0.0, 1.0), np.concatenate([x_d0, v_d0]), rtol=1e-9, atol=1e-12)
    e_end = _reference(sol.t[-1])[0] - sol.y[:N, -1]
    assert np.abs(e_end).max() > 1e-6


def test_gains_and_formula():
    p = InverseDynamicsParams.critically_damped(C)
    assert (p.kp, p.kd) == (C * C, 2 * C) == (400.0, 40.0)
    assert InverseDynamicsParams.paper_defaults() == InverseDynamicsParams()
    m = _mass_matrix()
    x, v, xd, vd, ad = (np.full(N, val) for val in (0.1, 0.2, 0.3, 0.5, 0.7))
    n_nom = np.arange(N, dtype=float)
    u = inverse_dynamics_step(p, x, v, xd, vd, ad, m, n_nom)
    np.testing.assert_allclose(u, m @ (ad + p.kd * (vd - v) + p.kp * (xd - x)) + n_nom, rtol=1e-14)


@pytest.mark.parametrize(
    "kwargs", [{"kp": 0.0}, {"kd": -1.0}, {"kp": math.nan}, {"kd": math.inf}, {"kp": True}]
)
def test_invalid_params_raise(kwargs):
    with pytest.raises(ParameterError):
        InverseDynamicsParams(**kwargs)
    with pytest.raises(ParameterError):
        InverseDynamicsParams.critically_damped(0.0)


def test_bad_inputs_raise():
    p = InverseDynamicsParams()
    z = np.zeros(N)
    with pytest.raises(ControlError):
        inverse_dynamics_step(p, z, z, z, z, z, np.eye(5), z)
    with pytest.raises(ControlError):
        inverse_dynamics_step(p, z, z, z, z, z, np.ones(N), np.zeros((N, N)))
    bad = z.copy()
    bad[0] = np.nan
    with pytest.raises(ControlError):
        inverse_dynamics_step(p, bad, z, z, z, z, np.ones(N), z)
