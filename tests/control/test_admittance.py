"""Admittance family (classical, VDAC, FVDAC): units, alpha forms, masks, retuning, validation,
and the vanishing-damping finding of DESIGN.md section 5."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control import admittance as ad
from control import fractional as fr
from control.errors import ParameterError, SensorDataError
from control.laplace import talbot

H = 0.005
FZ = np.array([0.0, 0.0, 20.0, 0.0, 0.0, 0.0])  # 20 N along Z (paper, Fig. 8a)
TZ = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0])  # 2 N*m about Z (Fig. 8b)


def _run(ctrl, wrench, n):
    outs = [ctrl.step(wrench) for _ in range(n)]
    return {f: np.array([getattr(o, f) for o in outs]) for f in ad.AdmittanceOutput._fields}


def test_paper_defaults_are_converted_once_to_si_and_back():
    p = ad.AdmittanceParams.paper_defaults()
    deg = 180.0 / math.pi
    np.testing.assert_allclose(p.M_D, [5e3, 5e3, 5e3, 0.6 * deg, 0.6 * deg, 0.6 * deg])
    np.testing.assert_allclose(p.K_Dc, [5e3, 5e3, 5e3, 10 * deg, 10 * deg, 10 * deg])
    np.testing.assert_allclose(p.K_Pc, [8e3] * 3 + [8 * deg] * 3)
    assert (p.beta, p.gamma, p.order, p.damping, p.alpha_form) == (
        1.2, 0.9, "fractional", "variable", "paper",
    )  # fmt: skip
    back = p.to_paper_units()
    np.testing.assert_allclose(back["M_D"], [5, 5, 5, 0.6, 0.6, 0.6])
    np.testing.assert_allclose(back["K_Dc"], [5, 5, 5, 10, 10, 10])
    np.testing.assert_allclose(back["K_Pc"], [8] * 6)
    assert p.compliant == ad.ALL_COMPLIANT


def test_si_response_is_the_paper_unit_response_rescaled():
    """20 N on Z, fixed damping: x_e [m] * 1000 = the law solved in N, mm, s; 2 N*m on RZ:
    x_e [rad] * 180/pi = the law solved in N*m, deg, s."""
    p = ad.AdmittanceParams.paper_defaults(damping="fixed")
    out = _run(ad.AdmittanceController(p), FZ + TZ, 400)
    for axis, mass, kd, q, scale in ((2, 5.0, 5.0, 20.0, 1e3), (5, 0.6, 10.0, 2.0, 180 / math.pi)):
        plan = fr.make_plan(mass, 8.0, 1.2, 0.9, H)
        state, ref = fr.initial_state(plan), []
        for _ in range(400):
            state = fr.fractional_step(plan, state, np.array([kd]), np.array([q]))
            ref.append(state.x[0])
        np.testing.assert_allclose(out["x_e"][:, axis] * scale, ref, rtol=1e-11, atol=1e-14)
    # and against the Laplace inversion of the SI law (x_inf = 20 N / 8000 N/m = 2.5 mm)
    t = np.arange(1, 401) * H
    ref_si = talbot(lambda s: 20.0 / (s * (5e3 * s**1.2 + 5e3 * s**0.9 + 8e3)), t)
    assert np.max(np.abs(out["x_e"][:, 2] - ref_si)) < 2e-4 * 2.5e-3


def test_integer_fixed_is_the_classical_law():
    """Eq. 8: 5 x'' + 5 x' + 8 x = 20 (paper units) has the closed form of a damped oscillator."""
    p = ad.AdmittanceParams.paper_defaults(order="integer", damping="fixed")
    out = _run(ad.AdmittanceController(p), FZ, 2000)
    t = np.arange(1, 2001) * H
    w0, zeta = math.sqrt(8 / 5), 5 / (2 * math.sqrt(40))
    wd = w0 * math.sqrt(1 - zeta**2)
    exact = 2.5e-3 * (
        1 - np.exp(-zeta * w0 * t) * (np.cos(wd * t) + zeta * w0 / wd * np.sin(wd * t))
    )
    assert np.max(np.abs(out["x_e"][:, 2] - exact)) < 1e-6 * 2.5e-3
    rate = 2.5e-3 * np.exp(-zeta * w0 * t) * (w0**2 / wd) * np.sin(wd * t)
    assert np.max(np.abs(out["x_e_dot"][:, 2] - rate)) < 1e-5 * np.max(rate)


def test_paper_alpha_is_one_scalar_of_the_whole_wrench():
    """Eq. 9 adds N^2 and (N*m)^2: alpha = tanh(Q^T Q), saturated by any real contact force."""
    p = ad.AdmittanceParams.paper_defaults()
    q = np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.4])
    np.testing.assert_allclose(ad.alpha_of(p, q), np.full(6, math.tanh(0.25)))
    assert ad.alpha_of(p, [0, 0, 1.5, 0, 0, 0])[0] > 0.97
    assert np.all(ad.alpha_of(p, FZ) == 1.0)
    out = ad.AdmittanceController(p).step(q)
    np.testing.assert_allclose(out.K_D, (1 - math.tanh(0.25)) * p.K_Dc)


def test_normalised_alpha_is_per_axis_with_force_scales():
    p = ad.AdmittanceParams.paper_defaults(alpha_form="normalised")
    q = np.array([10.0, 0.0, 20.0, 0.0, 1.0, 2.0])
    expected = np.tanh(np.array([0.5, 0.0, 1.0, 0.0, 0.5, 1.0]) ** 2)
    np.testing.assert_allclose(ad.alpha_of(p, q), expected)
    out = ad.AdmittanceController(p).step(q)
    np.testing.assert_allclose(out.K_D, (1 - expected) * p.K_Dc)


def test_fixed_damping_ignores_alpha():
    p = ad.AdmittanceParams.paper_defaults(damping="fixed")
    out = ad.AdmittanceController(p).step(FZ)
    assert not out.alpha.any()
    np.testing.assert_array_equal(out.K_D, p.K_Dc)


def _oscillation_amplitudes(x, final, period_ticks):
    """Peak |x - final| in consecutive windows of one period."""
    dev = np.abs(x - final)
    n = dev.size // period_ticks
    return dev[: n * period_ticks].reshape(n, period_ticks).max(axis=1)


def test_vanishing_damping_leaves_integer_order_undamped_and_fractional_dissipative():
    """20 N on Z saturates Eq. 9 (alpha = 1, K_D = 0). Integer order: M x'' + K_P x = Q, an
    undamped oscillator about 2.5 mm (amplitude 2.5 mm, period 2 pi sqrt(M/K_P) = 4.97 s) for
    ever. Fractional beta = 1.2: M D^beta x + K_P x = Q still dissipates and settles."""
    period = round(2 * math.pi * math.sqrt(5 / 8) / H)
    n = 6 * period
    integer = ad.AdmittanceParams.paper_defaults(order="integer")
    out_i = _run(ad.AdmittanceController(integer), FZ, n)
    assert np.all(out_i["K_D"][:, 2] == 0.0)
    amp_i = _oscillation_amplitudes(out_i["x_e"][:, 2], 2.5e-3, period)
    np.testing.assert_allclose(amp_i, 2.5e-3, rtol=2e-3)  # no decay over six periods
    fractional = ad.AdmittanceParams.paper_defaults()
    out_f = _run(ad.AdmittanceController(fractional), FZ, n)
    amp_f = _oscillation_amplitudes(out_f["x_e"][:, 2], 2.5e-3, period)
    assert np.all(np.diff(amp_f) < 0)  # decays period after period
    assert amp_f[-1] < 0.03 * 2.5e-3


def test_stiff_axes_stay_at_zero_and_others_are_unaffected():
    wrench = np.array([5.0, 20.0, -3.0, 0.5, -0.2, 1.0])
    free = ad.AdmittanceParams.paper_defaults(damping="fixed")
    dock = free.replace(compliant=ad.DOCKING_COMPLIANCE)
    out_free = _run(ad.AdmittanceController(free), wrench, 200)
    out_dock = _run(ad.AdmittanceController(dock), wrench, 200)
    for f in ("x_e", "x_e_dot", "x_e_ddot"):
        assert not out_dock[f][:, 1].any()
        keep = [0, 2, 3, 4, 5]
        np.testing.assert_array_equal(out_dock[f][:, keep], out_free[f][:, keep])


def test_bad_wrench_raises_and_leaves_state_unchanged():
    ctrl = ad.AdmittanceController(ad.AdmittanceParams.paper_defaults())
    ctrl.step(FZ)
    before = ctrl.state
    for bad in ([0, 0, math.nan, 0, 0, 0], [math.inf, 0, 0, 0, 0, 0], [0, 0, 1e200, 0, 0, 0]):
        with pytest.raises(SensorDataError):
            ctrl.step(bad)
        assert ctrl.state is before
    with pytest.raises(SensorDataError):
        ctrl.step([1.0, 2.0, 3.0])
    after = ctrl.step(FZ)
    ref = ad.AdmittanceController(ad.AdmittanceParams.paper_defaults())
    ref.step(FZ)
    np.testing.assert_array_equal(after.x_e, ref.step(FZ).x_e)


def _assert_continuous(x, v, k, h=H, v_tol=0.3):
    """No jump at tick k: x moves by about the rate times h, and the rate changes little."""
    dx = np.diff(x)
    assert abs(dx[k - 1]) <= 1.01 * h * max(abs(v[k - 1]), abs(v[k])) + 1e-12
    assert abs(v[k] - v[k - 1]) <= v_tol * abs(v[k - 1]) + 1e-12


@pytest.mark.parametrize(
    ("change", "v_tol"),
    [
        # a stiffness step is a step of the restoring force K_P x (here -24 N), to which the
        # fractional rate responds like t^(beta-1): continuous, but it turns within a tick
        (dict(K_Dc=[2e3, 2e3, 2e3, 5.0, 5.0, 5.0], K_Pc=[2e4] * 6), 1.5),
        (dict(beta=1.7, gamma=0.3), 0.3),
        (dict(order="integer"), 0.3),
        (dict(damping="fixed"), 0.3),
        (dict(alpha_form="normalised"), 0.3),
    ],
)
def test_retune_is_applied_at_the_next_tick_without_a_jump(change, v_tol):
    p = ad.AdmittanceParams.paper_defaults()
    ctrl = ad.AdmittanceController(p)
    first = _run(ctrl, FZ, 200)
    state = ctrl.state
    new = p.replace(**change)
    ctrl.retune(new)
    assert ctrl.params is p  # pending until the next tick
    second = _run(ctrl, FZ, 5)
    assert ctrl.params is new
    # the state is carried over untouched: the new law continues from it
    _, direct = ad.admittance_step(new, state, FZ)
    np.testing.assert_array_equal(second["x_e"][0], direct.x_e)
    x = np.concatenate([first["x_e"][:, 2], second["x_e"][:, 2]])
    v = np.concatenate([first["x_e_dot"][:, 2], second["x_e_dot"][:, 2]])
    _assert_continuous(x, v, 200, v_tol=v_tol)


def test_integer_to_fractional_switch_reads_the_memory_kept_meanwhile():
    """The memory is maintained in integer order too, so switching to fractional continues
    with the Caputo derivative of the whole past (not a restart), without a jump."""
    p = ad.AdmittanceParams.paper_defaults(damping="fixed")
    ctrl = ad.AdmittanceController(p.replace(order="integer"))
    first = _run(ctrl, FZ, 100)
    state = ctrl.state
    ctrl.retune(p)
    kept = _run(ctrl, FZ, 50)
    restarted = ad.AdmittanceState(fr.restart_memory(state.law))
    xs_restart = []
    for _ in range(50):
        restarted, out = ad.admittance_step(p, restarted, FZ)
        xs_restart.append(out.x_e[2])
    assert np.max(np.abs(kept["x_e"][:, 2] - xs_restart)) > 0.05 * 2.5e-3
    x = np.concatenate([first["x_e"][:, 2], kept["x_e"][:, 2]])
    v = np.concatenate([first["x_e_dot"][:, 2], kept["x_e_dot"][:, 2]])
    _assert_continuous(x, v, 100, v_tol=0.5)


def test_stiffening_a_displaced_axis_ramps_it_to_zero_smoothly():
    p = ad.AdmittanceParams.paper_defaults(damping="fixed")
    ctrl = ad.AdmittanceController(p)
    wrench = np.array([0.0, 20.0, 0.0, 0.0, 0.0, 0.0])
    first = _run(ctrl, wrench, 100)
    ctrl.retune(p.replace(compliant=ad.DOCKING_COMPLIANCE))
    n_ramp = round(ad.RELEASE_TIME / H)
    second = _run(ctrl, wrench, n_ramp + 20)
    x = np.concatenate([first["x_e"][:, 1], second["x_e"][:, 1]])
    v = np.concatenate([first["x_e_dot"][:, 1], second["x_e_dot"][:, 1]])
    _assert_continuous(x, v, 100)
    np.testing.assert_allclose(
        np.gradient(x, H)[101:-21], v[101:-21], rtol=0, atol=2e-3 * abs(v[99]) + 1e-6
    )
    assert np.all(second["x_e"][n_ramp - 1 :, 1] == 0.0)
    assert np.all(second["x_e_dot"][n_ramp - 1 :, 1] == 0.0)


def test_freeing_a_stiff_axis_starts_from_rest():
    dock = ad.AdmittanceParams.paper_defaults(compliant=ad.DOCKING_COMPLIANCE, damping="fixed")
    ctrl = ad.AdmittanceController(dock)
    wrench = np.array([0.0, 20.0, 0.0, 0.0, 0.0, 0.0])
    _run(ctrl, wrench, 50)
    ctrl.retune(dock.replace(compliant=ad.ALL_COMPLIANT))
    after = _run(ctrl, wrench, 200)
    fresh = _run(ad.AdmittanceController(dock.replace(compliant=ad.ALL_COMPLIANT)), wrench, 200)
    np.testing.assert_allclose(after["x_e"][:, 1], fresh["x_e"][:, 1], rtol=1e-12, atol=1e-18)


def test_reset_returns_to_rest():
    ctrl = ad.AdmittanceController(ad.AdmittanceParams.paper_defaults())
    a = _run(ctrl, FZ, 50)
    ctrl.reset()
    assert ctrl.time == 0.0
    b = _run(ctrl, FZ, 50)
    np.testing.assert_array_equal(a["x_e"], b["x_e"])


def test_explicit_state_step_equals_controller():
    p = ad.AdmittanceParams.paper_defaults(alpha_form="normalised")
    state = ad.initial_admittance_state(p, H)
    ctrl = ad.AdmittanceController(p, H)
    for i in range(30):
        q = FZ * math.sin(0.1 * i) + TZ
        state, out = ad.admittance_step(p, state, q, H)
        np.testing.assert_array_equal(out.x_e, ctrl.step(q).x_e)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(M_D=[5e3, 5e3, 5e3, 30, 30, 0.0]),
        dict(M_D=[5e3] * 5),
        dict(K_Dc=[5e3, -1, 5e3, 10, 10, 10]),
        dict(K_Pc=[8e3, 8e3, math.nan, 8, 8, 8]),
        dict(force_scale=[20, 20, 20, 2, 2, 0]),
        dict(beta=1.0),
        dict(beta=2.0),
        dict(gamma=1.0),
        dict(gamma=0.0),
        dict(beta=math.inf),
        dict(beta="1.2"),
        dict(order="fractal"),
        dict(damping="adaptive"),
        dict(alpha_form="tanh"),
        dict(compliant=(True,) * 5),
        dict(compliant=(1, 1, 1, 1, 1, 1)),
    ],
)
def test_parameters_are_validated(kwargs):
    base = dict(M_D=[5e3] * 3 + [34.4] * 3, K_Dc=[5e3] * 3 + [573] * 3, K_Pc=[8e3] * 3 + [458] * 3)
    with pytest.raises(ParameterError):
        ad.AdmittanceParams(**(base | kwargs))


def test_integer_order_accepts_its_own_limits():
    p = ad.AdmittanceParams.paper_defaults(order="integer", beta=2.0, gamma=1.0)
    assert p.solver_orders == (2.0, 1.0)
    assert ad.AdmittanceParams.paper_defaults(order="integer").solver_orders == (2.0, 1.0)
