"""Closed-form responses of M D^p x + K D^q x = Q against independent references.

References: the exact solution of the integer-order law (p = 2, q = 1); numerical inversion of
X(s) written from the Laplace-transformed law itself (Eq. 15, with every x0 / v0 term kept
separately) by fixed Talbot and by Bromwich-line quadrature (control/laplace.py);
finite differences of the responses; and the fractional ODE evaluated with Caputo
derivatives by quadrature.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from control import closed_form as cf
from control.errors import ParameterError
from control.laplace import bromwich, talbot
from control.mittag_leffler import mittag_leffler

# (M [N*s^p/m], K [N*s^q/m], p, q). The first is the paper's M_D = K_D = 5 in N, mm, s.
LAWS = [
    (5e3, 5e3, 1.2, 0.9),
    (52.68, 300.0, 1.7, 0.5),
    (1.0, 10.0, 2.0, 0.3),
    (2.0, 0.5, 1.05, 1.0),
    (3.0, 0.0, 1.5, 0.5),  # K_D(alpha) = 0 when alpha -> 1
]
LAW_IDS = ["paper", "heavy", "p2", "p-near-1", "K0"]
Q = 20.0  # [N]
X0, V0 = 1.5e-3, -4e-3  # [m], [m/s]
T = np.geomspace(1e-3, 30.0, 30)


def _close(value, ref, tol=1e-8):
    np.testing.assert_allclose(value, ref, rtol=0, atol=tol * np.max(np.abs(ref)))


# ----------------------------------------------------------------------------- p = 2, q = 1
def test_integer_order_limit():
    M, K = 52.68, 300.0
    t = np.linspace(0.01, 3.0, 200)
    lam = K / M
    decay = -np.expm1(-lam * t)  # 1 - exp(-K t / M)
    np.testing.assert_allclose(
        cf.step_response(t, M, K, Q, 2.0, 1.0), Q / K * (t - decay / lam), rtol=1e-11
    )
    np.testing.assert_allclose(cf.step_velocity(t, M, K, Q, 2.0, 1.0), Q / K * decay, rtol=1e-12)
    np.testing.assert_allclose(cf.impulse_response(t, M, K, 2.0, 1.0), decay / K, rtol=1e-12)
    np.testing.assert_allclose(
        cf.free_response(t, M, K, 2.0, 1.0, X0, V0), X0 + V0 * decay / lam, rtol=1e-12
    )
    np.testing.assert_allclose(  # e^-x from E_{1,1}: ~1e-16 absolute accuracy
        cf.free_velocity(t, M, K, 2.0, 1.0, V0), V0 * np.exp(-lam * t), rtol=1e-12, atol=1e-18
    )
    np.testing.assert_allclose(
        cf.response(t, M, K, Q, 2.0, 1.0, X0, V0),
        X0 + V0 * decay / lam + Q / K * (t - decay / lam),
        rtol=1e-11,
    )


# ----------------------------------------------------------------------------- Laplace
def _transforms(M, K, p, q):
    """Laplace transforms built from Eq. 15 itself (every initial-condition term kept)."""

    def den(s):
        return M * s**p + K * s**q

    def free(s):
        return (M * s ** (p - 1) * X0 + M * s ** (p - 2) * V0 + K * s ** (q - 1) * X0) / den(s)

    return {
        "step": lambda s: Q / (s * den(s)),
        "step_velocity": lambda s: Q / den(s),  # s X(s) - x(0), x(0) = 0
        "impulse": lambda s: 1.0 / den(s),
        "free": free,
        "free_velocity": lambda s: s * free(s) - X0,
    }


def _closed_forms(t, M, K, p, q):
    return {
        "step": cf.step_response(t, M, K, Q, p, q),
        "step_velocity": cf.step_velocity(t, M, K, Q, p, q),
        "impulse": cf.impulse_response(t, M, K, p, q),
        "free": cf.free_response(t, M, K, p, q, X0, V0),
        "free_velocity": cf.free_velocity(t, M, K, p, q, V0),
    }


@pytest.mark.parametrize(("M", "K", "p", "q"), LAWS, ids=LAW_IDS)
def test_against_bromwich_quadrature(M, K, p, q):
    t = T[::2]
    closed = _closed_forms(t, M, K, p, q)
    for name, F in _transforms(M, K, p, q).items():
        _close(closed[name], bromwich(F, t), tol=1e-10)


@pytest.mark.parametrize(("M", "K", "p", "q"), [law for law in LAWS if law[2] - law[3] <= 1.0])
def test_against_talbot_inversion(M, K, p, q):
    """p - q <= 1: M s^p + K s^q has no zero on the principal sheet, Talbot applies for all t."""
    closed = _closed_forms(T, M, K, p, q)
    for name, F in _transforms(M, K, p, q).items():
        _close(closed[name], talbot(F, T), tol=1e-9)


def test_initial_offset_is_kept():
    """x0 terms of Eq. 15 sum to x0/s: with v0 = 0 and Q = 0 the offset neither moves nor decays."""
    M, K, p, q = LAWS[0]
    x = cf.free_response(T, M, K, p, q, X0, 0.0)
    np.testing.assert_array_equal(x, np.full_like(T, X0))
    separate = mittag_leffler(-(K / M) * T ** (p - q), p - q, 1.0) + (K / M) * T ** (
        p - q
    ) * mittag_leffler(-(K / M) * T ** (p - q), p - q, p - q + 1.0)
    np.testing.assert_allclose(separate, 1.0, rtol=0, atol=1e-13)


# ----------------------------------------------------------------------------- derivatives
@pytest.mark.parametrize(("M", "K", "p", "q"), LAWS, ids=LAW_IDS)
def test_velocities_are_time_derivatives(M, K, p, q):
    t = np.geomspace(0.05, 20.0, 25)
    h = 1e-4 * t

    def fd(f):  # fourth-order central difference
        return (8 * (f(t + h) - f(t - h)) - (f(t + 2 * h) - f(t - 2 * h))) / (12 * h)

    _close(cf.step_velocity(t, M, K, Q, p, q), fd(lambda s: cf.step_response(s, M, K, Q, p, q)))
    _close(
        cf.free_velocity(t, M, K, p, q, V0), fd(lambda s: cf.free_response(s, M, K, p, q, X0, V0))
    )
    np.testing.assert_allclose(
        Q * cf.impulse_response(t, M, K, p, q), cf.step_velocity(t, M, K, Q, p, q), rtol=1e-14
    )


def _caputo(smooth, power, order, t):
    """Caputo derivative from its defining integral, D x(t) = int_0^t (t-tau)^-order x^(n)(tau)
    dtau / Gamma(1 - order), with x^(n)(tau) = tau^power smooth(tau) (QUADPACK QAWS)."""
    val, err = quad(
        smooth, 0.0, t, weight="alg", wvar=(power, -order), limit=200, epsabs=0.0, epsrel=1e-12
    )
    assert err < 1e-10 * abs(val)
    return val / math.gamma(1.0 - order)


@pytest.mark.parametrize(("M", "K", "p", "q"), [LAWS[0], LAWS[1], (1.0, 2.0, 1.5, 0.7)])
@pytest.mark.parametrize("t", [0.3, 2.0, 7.0])
def test_fractional_ode_residual(M, K, p, q, t):
    """M D^p x + K D^q x = Q for the step response and = 0 for the free response."""
    a, lam = p - q, K / M

    def e(beta):
        return lambda tau: mittag_leffler(-lam * tau**a, a, beta)

    # step: x' = (Q/M) t^(p-1) E_{a,p}, x'' = (Q/M) t^(p-2) E_{a,p-1}
    d_q = Q / M * _caputo(e(p), p - 1.0, q, t)
    d_p = Q / M * _caputo(e(p - 1.0), p - 2.0, p - 1.0, t)
    assert M * d_p + K * d_q == pytest.approx(Q, rel=1e-10)
    # free: x' = v0 E_{a,1}, x'' = -v0 lam t^(a-1) E_{a,a}
    d_q = V0 * _caputo(e(1.0), 0.0, q, t)
    d_p = -V0 * lam * _caputo(e(a), a - 1.0, p - 1.0, t)
    assert abs(M * d_p + K * d_q) < 1e-10 * abs(M * d_p)


# ----------------------------------------------------------------------------- API
def test_shapes_and_scalars():
    M, K, p, q = LAWS[0]
    assert isinstance(cf.step_response(1.0, M, K, Q, p, q), float)
    assert cf.step_response(0.0, M, K, Q, p, q) == 0.0
    t = np.linspace(0.0, 2.0, 6).reshape(2, 3)
    assert cf.impulse_response(t, M, K, p, q).shape == (2, 3)


def test_pure_fractional_inertia_when_damping_vanishes():
    t = np.linspace(0.0, 5.0, 11)
    np.testing.assert_allclose(
        cf.step_response(t, 3.0, 0.0, Q, 1.5, 0.5), Q / 3.0 * t**1.5 / math.gamma(2.5), rtol=1e-14
    )


@pytest.mark.parametrize(
    ("M", "K", "p", "q"),
    [
        (0.0, 1.0, 1.5, 0.5),
        (-1.0, 1.0, 1.5, 0.5),
        (math.nan, 1.0, 1.5, 0.5),
        (1.0, -1.0, 1.5, 0.5),
        (1.0, 1.0, 1.0, 0.5),
        (1.0, 1.0, 2.1, 0.5),
        (1.0, 1.0, 1.5, 0.0),
        (1.0, 1.0, 1.5, 1.2),
        (1.0, math.inf, 1.5, 0.5),
    ],
)
def test_bad_parameters_raise(M, K, p, q):
    with pytest.raises(ParameterError):
        cf.step_response(1.0, M, K, Q, p, q)


@pytest.mark.parametrize("t", [-1.0, [0.0, math.nan], [1.0, math.inf]])
def test_bad_times_raise(t):
    with pytest.raises(ParameterError):
        cf.impulse_response(t, 1.0, 1.0, 1.5, 0.5)


def test_bad_force_and_initial_state_raise():
    with pytest.raises(ParameterError):
        cf.step_response(1.0, 1.0, 1.0, math.nan, 1.5, 0.5)
    with pytest.raises(ParameterError):
        cf.free_response(1.0, 1.0, 1.0, 1.5, 0.5, math.inf, 0.0)
