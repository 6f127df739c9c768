"""Fast-L1 solver of M D^beta x + K_D D^gamma x + K_P x = Q against independent references.

References: numerical Laplace inversion (fixed Talbot) of the transformed law, the exact
solution of the integer-order law, the Mittag-Leffler closed forms (control.closed_form), a
manufactured smooth solution with time-varying damping, and the O(n^2) direct L1 sums the
exponential memory replaces.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import control.mittag_leffler
from control import closed_form as cf
from control import fractional as fr
from control.errors import ParameterError
from control.laplace import talbot

H = 0.005  # [s] control tick
# The paper's FVDAC Z axis in paper units (N, mm, s): x_inf = 20 / 8 = 2.5 mm.
M, K, KP, Q = 5.0, 5.0, 8.0, 20.0


def _run(plan, n, damping, force, state=None):
    """Trajectory (n+1, n_axes) of x, and the final state; damping/force: arrays or f(i)."""
    state = fr.initial_state(plan) if state is None else state
    xs = [state.x.copy()]
    for i in range(n):
        k = damping(i) if callable(damping) else damping
        q = force(i) if callable(force) else force
        state = fr.fractional_step(plan, state, k, q)
        xs.append(state.x.copy())
    return np.array(xs), state


def _step_reference(t, beta=1.2, gamma=0.9, kp=KP):
    """x(t) = L^-1{Q / (s (M s^beta + K s^gamma + K_P))}, x(0) = 0."""
    t = np.asarray(t, dtype=float)
    out = np.zeros_like(t)
    pos = t > 0
    out[pos] = talbot(lambda s: Q / (s * (M * s**beta + K * s**gamma + kp)), t[pos])
    return out


def test_mittag_leffler_is_reexported():
    assert fr.mittag_leffler is control.mittag_leffler.mittag_leffler


@pytest.mark.parametrize("a", [1e-6, 0.01, 0.1, 0.2, 0.5, 0.9, 0.999])
def test_soe_kernel_relative_accuracy(a):
    kernel = fr.SoeKernel(H / 4, 86400.0)
    t = np.geomspace(kernel.t_min, kernel.t_max, 2000)
    approx = np.exp(-np.outer(t, kernel.nodes)) @ kernel.weights(a)
    exact = t ** (-a) / math.gamma(1.0 - a)
    assert np.max(np.abs(approx / exact - 1.0)) < 1e-9
    assert kernel.nodes.size < 80


def test_soe_kernel_vanishes_at_integer_order():
    assert not np.any(fr.SoeKernel(H / 4, 100.0).weights(1.0))


def test_step_response_against_laplace_inversion():
    """Paper law 5 D^1.2 x + 5 D^0.9 x + 8 x = 20 from rest: error <= 2e-4 of x_inf on [0, 10] s."""
    plan = fr.make_plan(M, KP, 1.2, 0.9, H)
    n = 2000
    xs, _ = _run(plan, n, np.array([K]), np.array([Q]))
    t = np.arange(n + 1) * H
    err = np.abs(xs[:, 0] - _step_reference(t)) / (Q / KP)
    assert err.max() <= 2e-4
    assert err[20:].max() <= 5e-5  # after the t^beta onset the scheme is far tighter


def test_one_substep_is_consistent_but_coarser_at_onset():
    plan = fr.make_plan(M, KP, 1.2, 0.9, H, substeps=1)
    xs, _ = _run(plan, 400, np.array([K]), np.array([Q]))
    t = np.arange(401) * H
    err = np.abs(xs[:, 0] - _step_reference(t)) / (Q / KP)
    assert err.max() < 3e-4
    assert err[20:].max() < 5e-5


def test_six_axes_are_independent():
    """Vectorised axes with different laws each match their own scalar solve."""
    mass = np.array([5.0, 3.0, 0.6, 1.0, 2.0, 5.0])
    kp = np.array([8.0, 0.0, 8.0, 30.0, 1.0, 8.0])
    kd = np.array([5.0, 2.0, 10.0, 0.0, 3.0, 5.0])
    q = np.array([20.0, -3.0, 2.0, 1.0, 0.0, -20.0])
    xs6, _ = _run(fr.make_plan(mass, kp, 1.4, 0.6, H), 100, kd, q)
    for i in range(6):
        xs1, _ = _run(fr.make_plan(mass[i], kp[i], 1.4, 0.6, H), 100, kd[i : i + 1], q[i : i + 1])
        np.testing.assert_allclose(xs6[:, i], xs1[:, 0], rtol=1e-13, atol=1e-15)


def _integer_exact(t):
    """5 x'' + 5 x' + 8 x = 20 from rest (underdamped, zeta = 0.395)."""
    w0 = math.sqrt(KP / M)
    zeta = K / (2.0 * math.sqrt(KP * M))
    wd = w0 * math.sqrt(1.0 - zeta**2)
    return (
        Q / KP * (1 - np.exp(-zeta * w0 * t) * (np.cos(wd * t) + zeta * w0 / wd * np.sin(wd * t)))
    )


@pytest.mark.parametrize("substeps", [1, 2])
def test_integer_orders_are_second_order_exact_limit(substeps):
    errors = []
    for h in (0.01, 0.005):
        n = round(10.0 / h)
        xs, _ = _run(fr.make_plan(M, KP, 2.0, 1.0, h, substeps), n, np.array([K]), np.array([Q]))
        errors.append(np.max(np.abs(xs[:, 0] - _integer_exact(np.arange(n + 1) * h))) / 2.5)
    assert errors[1] < 3e-6
    assert 3.9 < errors[0] / errors[1] < 4.1  # second order


def test_integer_limit_is_the_trapezoidal_rule():
    """beta = 2, gamma = 1, one substep: identical to the trapezoidal rule on (x, x')."""
    h, n, kd = 0.01, 300, 5.0
    xs, _ = _run(fr.make_plan(M, KP, 2.0, 1.0, h, 1), n, np.array([kd]), np.array([Q]))
    A = np.array([[0.0, 1.0], [-KP / M, -kd / M]])
    b = np.array([0.0, Q / M])
    step = np.linalg.solve(np.eye(2) - h / 2 * A, np.eye(2) + h / 2 * A)
    forced = np.linalg.solve(np.eye(2) - h / 2 * A, h * b)
    z, ref = np.zeros(2), [0.0]
    for _ in range(n):
        z = step @ z + forced
        ref.append(z[0])
    np.testing.assert_allclose(xs[:, 0], ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize(("beta", "gamma"), [(1.2, 0.9), (1.5, 0.5), (2.0, 0.9), (1.2, 1.0)])
def test_two_term_law_against_mittag_leffler_closed_form(beta, gamma):
    """K_P = 0: x(t) = (Q/M) t^beta E_{beta-gamma,beta+1}(-(K/M) t^(beta-gamma))."""
    n = 2000
    xs, state = _run(fr.make_plan(M, 0.0, beta, gamma, H), n, np.array([K]), np.array([Q]))
    t = np.arange(n + 1) * H
    ref = cf.step_response(t, M, K, Q, beta, gamma)
    assert np.max(np.abs(xs[:, 0] - ref)) < 2e-5 * np.max(np.abs(ref))
    v_ref = cf.step_velocity(t[-1], M, K, Q, beta, gamma)
    assert abs(state.v[0] - v_ref) < 1e-4 * abs(v_ref)


def test_initial_state_is_a_caputo_initial_condition():
    """Free response from (x0, v0), K_P = 0: x = x0 + v0 t E_{a,2}(-(K/M) t^a)."""
    x0, v0, beta, gamma = 1.5, -4.0, 1.6, 0.7
    plan = fr.make_plan(M, 0.0, beta, gamma, H)
    state = fr.initial_state(plan, x0=[x0], v0=[v0])
    xs, _ = _run(plan, 1000, np.array([K]), np.array([0.0]), state)
    ref = cf.free_response(np.arange(1001) * H, M, K, beta, gamma, x0, v0)
    assert np.max(np.abs(xs[:, 0] - ref)) < 1e-5 * abs(v0)


def test_variable_damping_manufactured_solution_converges():
    """x = t^2 + t^3/2 solves the law for Q(t) built from its Caputo derivatives, with
    K_D(t) = 5 (1 + 0.8 sin 3t). One substep, Q and K_D at the tick midpoints: the L1 order
    2 - max(beta - 1, gamma) = 1.1 for smooth solutions."""
    beta, gamma = 1.2, 0.9

    def caputo(t, p):  # D^p (t^2 + t^3 / 2)
        return 2 * t ** (2 - p) / math.gamma(3 - p) + 3 * t ** (3 - p) / math.gamma(4 - p)

    def exact(t):
        return t**2 + 0.5 * t**3

    def kd(t):
        return 5.0 * (1 + 0.8 * np.sin(3 * t))

    errors = []
    for h in (0.01, 0.005):
        plan = fr.make_plan(M, KP, beta, gamma, h, substeps=1)
        n = round(2.0 / h)
        mid = (np.arange(n) + 0.5) * h
        force = M * caputo(mid, beta) + kd(mid) * caputo(mid, gamma) + KP * exact(mid)
        xs, _ = _run(
            plan, n, lambda i, h=h: np.array([kd((i + 0.5) * h)]), lambda i, f=force: f[i : i + 1]
        )
        errors.append(np.max(np.abs(xs[:, 0] - exact(np.arange(n + 1) * h))))
    assert errors[1] < 2e-4 * exact(2.0)
    assert math.log2(errors[0] / errors[1]) > 1.05


def test_two_substeps_equal_half_ticks_with_held_inputs():
    """The fused two-substep tick is algebraically the one-substep scheme at h/2."""
    kd = lambda i: np.array([5.0 * (1 + 0.5 * math.sin(0.05 * i)), 2.0])  # noqa: E731
    q = lambda i: np.array([20.0 * math.cos(0.02 * i), -3.0])  # noqa: E731
    mass, kp = np.array([5.0, 0.6]), np.array([8.0, 0.0])
    fused = fr.make_plan(mass, kp, 1.3, 0.7, H, substeps=2)
    fine = fr.make_plan(mass, kp, 1.3, 0.7, H / 2, substeps=1)
    np.testing.assert_allclose(fused.kernel.nodes, fine.kernel.nodes)
    xs2, s2 = _run(fused, 300, kd, q)
    xs1, s1 = _run(fine, 600, lambda i: kd(i // 2), lambda i: q(i // 2))
    np.testing.assert_allclose(xs2, xs1[::2], rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(s2.z, s1.z, rtol=1e-10, atol=1e-13)


def _direct_l1(u, h, a):
    """O(n^2) L1: Caputo derivative of order a of the piecewise-linear u at each midpoint."""
    n = u.size - 1
    du = np.diff(u)
    if a == 1.0:  # the first derivative of the interpolant
        return du / h
    out = np.empty(n)
    for k in range(1, n + 1):
        tau = (k - 0.5) * h  # midpoint of interval k
        left = tau - np.arange(k) * h  # tau - t_{j}, j = 0..k-1
        right = np.maximum(tau - np.arange(1, k + 1) * h, 0.0)
        w = (left ** (1 - a) - right ** (1 - a)) / math.gamma(2 - a) / h
        out[k - 1] = np.dot(w, du[:k])
    return out


@pytest.mark.parametrize("first", [(1.2, 0.9), (2.0, 1.0)], ids=["fractional", "integer"])
def test_memory_reproduces_direct_l1_sums_across_an_order_retune(first):
    """With one substep the scheme is: M L1_{beta-1}[v] + K L1_gamma[x] + K_P x_mid = Q at each
    midpoint. Check that residual with the O(n^2) sums, before and after retuning the orders
    at step 300 (also from integer order): the kept memory is the exact history, read with
    the new kernel."""
    h, n1, n2 = 0.01, 300, 300
    second = (1.7, 0.4)
    plan = fr.make_plan(M, KP, *first, h, substeps=1)
    state = fr.initial_state(plan)
    xs, vs = [0.0], [0.0]
    for i in range(n1 + n2):
        if i == n1:
            plan = fr.retune(plan, beta=second[0], gamma=second[1])
        force = np.array([Q * math.cos(0.01 * i)])
        state = fr.fractional_step(plan, state, np.array([K]), force)
        xs.append(state.x[0])
        vs.append(state.v[0])
    x, v = np.array(xs), np.array(vs)
    force = Q * np.cos(0.01 * np.arange(n1 + n2))
    for sl, (beta, gamma) in ((slice(0, n1), first), (slice(n1, n1 + n2), second)):
        lhs = (
            M * _direct_l1(v, h, beta - 1)[sl]
            + K * _direct_l1(x, h, gamma)[sl]
            + KP * 0.5 * (x[1:] + x[:-1])[sl]
        )
        np.testing.assert_allclose(lhs, force[sl], rtol=0, atol=1e-8 * Q)


def test_retune_is_bumpless():
    plan = fr.make_plan(M, KP, 1.2, 0.9, H)
    xs_a, state = _run(plan, 400, np.array([K]), np.array([Q]))
    retuned = fr.retune(plan, beta=1.8, gamma=0.3, mass=2.0, stiffness=20.0)
    assert retuned.kernel is plan.kernel
    xs_b, _ = _run(retuned, 3, np.array([K]), np.array([Q]), state)
    steps = np.diff(np.concatenate([xs_a[-3:, 0], xs_b[1:, 0]]))
    # x and x' continuous: the tick across the retune moves x by about v h, like the ticks
    # before it (a jump in x or x' would show as a step far from v h)
    v_h = state.v[0] * H
    assert abs(steps[2] - v_h) < 0.3 * abs(v_h)
    assert np.abs(steps).max() < 1.05 * abs(v_h)
    np.testing.assert_allclose(xs_b[0], state.x)


def test_restart_memory_equals_fresh_solve_from_the_current_state():
    plan = fr.make_plan(M, KP, 1.2, 0.9, H)
    _, state = _run(plan, 200, np.array([K]), np.array([Q]))
    cont, _ = _run(plan, 200, np.array([K]), np.array([Q]), fr.restart_memory(state))
    fresh, _ = _run(
        plan, 200, np.array([K]), np.array([Q]), fr.initial_state(plan, state.x, state.v)
    )
    np.testing.assert_allclose(cont, fresh, rtol=1e-14, atol=1e-15)


def test_no_error_growth_to_600_s():
    plan = fr.make_plan(M, KP, 1.2, 0.9, H)
    n = 120_000
    xs, _ = _run(plan, n, np.array([K]), np.array([Q]))
    idx = np.arange(118_000, n + 1, 50)
    err = np.abs(xs[idx, 0] - _step_reference(idx * H)) / (Q / KP)
    assert err.max() < 1e-6


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(beta=1.0),
        dict(beta=2.1),
        dict(beta=float("nan")),
        dict(gamma=0.0),
        dict(gamma=1.5),
        dict(h=0.0),
        dict(h=float("inf")),
        dict(substeps=3),
        dict(substeps=True),
        dict(mass=0.0),
        dict(mass=[5.0, -1.0]),
        dict(stiffness=-1.0),
        dict(mass=[5.0, 5.0], stiffness=[1.0, 2.0, 3.0]),
        dict(t_max=0.01),
    ],
)
def test_make_plan_rejects_bad_parameters(kwargs):
    args = dict(mass=M, stiffness=KP, beta=1.2, gamma=0.9, h=H) | kwargs
    with pytest.raises(ParameterError):
        fr.make_plan(**args)


def test_initial_state_rejects_bad_shapes_and_values():
    plan = fr.make_plan([5.0, 5.0], [8.0, 8.0], 1.2, 0.9)
    with pytest.raises(ParameterError):
        fr.initial_state(plan, x0=[1.0])
    with pytest.raises(ParameterError):
        fr.initial_state(plan, v0=[0.0, float("nan")])


@pytest.mark.parametrize("substeps", [1, 2])
@pytest.mark.parametrize("beta, gamma", [(1.2, 0.9), (1.7, 0.3), (2.0, 1.0)])
def test_compiled_step_equals_the_numpy_formulation(substeps, beta, gamma):
    """fractional_step (compiled) against fractional_step_numpy over 3000 ticks of six axes
    with variable damping, a switching force and a stiff (zero) axis, both fed their own
    state: the same trajectory to round-off."""
    mass = np.array([5.0, 5.0, 5.0, 0.2, 0.2, 0.2])
    plan = fr.make_plan(mass, np.array([8.0, 0.0, 8.0, 1.0, 0.5, 0.0]), beta, gamma, H, substeps)
    rng = np.random.default_rng(substeps)
    new = ref = fr.initial_state(plan, rng.normal(size=6) * 1e-3, rng.normal(size=6) * 1e-2)
    for i in range(3000):
        kd = 5.0 * (1.0 - np.tanh(rng.uniform(0, 2, 6)))
        q = np.where(i % 700 < 350, 20.0, -20.0) * np.array([1, 1, 1, 0.1, 0.1, 0]) + rng.normal(
            size=6
        )
        new = fr.fractional_step(plan, new, kd, q)
        ref = fr.fractional_step_numpy(plan, ref, kd, q)
        assert new.steps == ref.steps
    scale = np.abs(ref.z).max()
    np.testing.assert_allclose(new.z, ref.z, rtol=0.0, atol=1e-12 * scale)
    np.testing.assert_allclose(new.acc, ref.acc, rtol=0.0, atol=1e-10 * np.abs(ref.acc).max())
    np.testing.assert_allclose(new.hist, ref.hist, rtol=0.0, atol=1e-12 * np.abs(ref.hist).max())
