"""ARSMC on 1-DOF masses per leg: Lyapunov decrease, sliding, bounded adaptation, tracking."""

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from control import arsmc
from control.arsmc import ArsmcController, ArsmcParams, ArsmcState, arsmc_step
from control.errors import ControlError, ParameterError

M_TRUE = np.array([12.0, 20.0, 20.0, 28.0, 35.0, 60.0])  # [kg], unknown to the controller
PHASE = np.linspace(0.0, 2.5, 6)


def _disturbance(t):
    """Bounded unknown force [N]: |3 sin + 1| <= D = 4 < eta = 5."""
    return 3.0 * np.sin(7.0 * t + PHASE) + 1.0


def _reference(t):
    amp = 0.01  # [m]
    return (
        amp * np.sin(2 * t + PHASE),
        2 * amp * np.cos(2 * t + PHASE),
        -4 * amp * np.sin(2 * t + PHASE),
    )


def _simulate(params, dt, t_end, e0=0.004, m_true=M_TRUE):
    """Plant M x'' = u + Delta, u held over each tick (ZOH), integrated exactly per tick."""
    n = m_true.shape[0]
    state = arsmc.initial_state(params, n)
    x_d, v_d, _ = _reference(0.0)
    x, v = x_d - e0, v_d.copy()
    ff = np.zeros(n)
    rows = []
    for i in range(round(t_end / dt)):
        t = i * dt
        x_d, v_d, a_d = _reference(t)
        u, new_state, s = arsmc_step(params, state, x, v, x_d, v_d, a_d, ff, dt)
        m_tilde = m_true - state.m_hat
        v_lyap = 0.5 * m_true * s**2 + m_tilde**2 / (2 * params.upsilon)
        rows.append((t, s, x_d - x, state.m_hat, v_lyap))
        acc = (u + _disturbance(t + 0.5 * dt)) / m_true
        x, v = x + v * dt + 0.5 * acc * dt**2, v + acc * dt
        state = new_state
    t, s, e, m_hat, v_lyap = (np.array(c) for c in zip(*rows, strict=True))
    return t, s, e, m_hat, v_lyap


def test_lyapunov_function_does_not_increase_with_sign_like_switching():
    # a huge: G = sgn; eta = 5 >= D = 4; true M inside [m_min, m_max].
    params = ArsmcParams(upsilon=1e4, a=1e9, dead_zone=0.0)  # V is written in s, not s_delta
    incs = []
    for dt in (2e-4, 1e-4):
        _, s, e, m_hat, v_lyap = _simulate(params, dt, 0.6)
        # Any increase is a discretisation effect (at the first crossing of s = 0): tiny,
        # and shrinking like dt^2 (halving dt divides it by ~4).
        inc = np.max(np.diff(v_lyap, axis=0), axis=0)
        assert np.all(inc < 2e-5 * v_lyap[0])
        incs.append(inc.max())
        assert np.all((m_hat >= params.m_min) & (m_hat <= params.m_max))
        # On the surface: |s| of the order of one tick's switching step 2 eta dt / M.
        assert np.all(np.abs(s[-500:]) < 2 * params.eta * dt / M_TRUE)
        assert np.abs(e[-500:]).max() < 1e-5
    assert incs[1] < 0.4 * incs[0]


def test_paper_sigmoid_keeps_s_in_its_boundary_layer():
    params = ArsmcParams.paper_law()
    _, s, e, m_hat, v_lyap = _simulate(params, 1e-4, 0.8)
    # Outside the layer V' <= 0; the layer is where k |s| + eta tanh(a |s| / 2) < D.
    d_bound = 4.0
    grid = np.linspace(0.0, 1e-3, 100001)
    width = grid[
        np.argmax(params.k * grid + params.eta * np.tanh(0.5 * params.a * grid) >= d_bound)
    ]
    assert np.abs(s[-2000:]).max() < 1.2 * width
    outside = np.abs(s[:-1]) > 3 * width
    # (up to the O(dt^2) mismatch of the Euler adaptation step)
    assert np.all(np.diff(v_lyap, axis=0)[outside] < 1e-5 * v_lyap[0].min())
    assert np.all((m_hat >= params.m_min) & (m_hat <= params.m_max))
    assert np.abs(e[-2000:]).max() < 1.2 * width / params.c


def test_projection_keeps_estimate_in_bounds_when_true_mass_is_outside():
    # the paper's upsilon, no dead zone: fast adaptation
    params = ArsmcParams(upsilon=1e8, m_min=25.0, m_max=40.0, m_hat0=30.0, dead_zone=0.0)
    _, _, e, m_hat, _ = _simulate(params, 2e-4, 0.8, m_true=np.full(6, 15.0))
    assert np.all((m_hat >= 25.0) & (m_hat <= 40.0))
    assert np.isclose(m_hat.min(), 25.0) and np.isclose(m_hat.max(), 40.0)  # both bounds hit
    assert np.abs(e[-1000:]).max() < 1e-4  # the robust terms still track


def test_discrete_update_equals_eq35_projection_then_clip():
    params = ArsmcParams(upsilon=3e6, m_min=2.0, m_max=50.0, dead_zone=0.0)
    rng = np.random.default_rng(0)
    dt = 0.005
    for _ in range(200):
        m_hat = rng.choice([2.0, 50.0, 10.0, 49.999, 2.001], size=6)
        args = [rng.normal(scale=1e-3, size=6) for _ in range(5)]
        _, new, s = arsmc_step(params, ArsmcState(m_hat), *args, np.zeros(6), dt)
        _, x_dot, _, x_d_dot, x_d_ddot = args
        rate = params.upsilon * s * (x_d_ddot + params.c * (x_d_dot - x_dot))
        rate = np.where(
            (m_hat >= params.m_max) & (rate > 0) | (m_hat <= params.m_min) & (rate < 0), 0.0, rate
        )
        ref = np.clip(m_hat + dt * rate, params.m_min, params.m_max)
        np.testing.assert_allclose(new.m_hat, ref, rtol=1e-15, atol=0)


def test_paper_defaults_track_at_the_5_ms_tick():
    params = ArsmcParams.paper_defaults()
    m_true = np.array([15.0, 20.0, 30.0, 40.0, 60.0, 90.0])
    _, _, e, m_hat, _ = _simulate(params, 0.005, 4.0, m_true=m_true)
    assert np.abs(e[-300:]).max() < 1e-4  # < 0.1 mm on a 10 mm, 2 rad/s reference
    assert np.all((m_hat >= params.m_min) & (m_hat <= params.m_max))


def test_feed_forward_is_added_and_covers_a_large_known_load():
    params = ArsmcParams.paper_defaults()
    gravity = np.full(6, 400.0)  # a known load far beyond eta: the nominal model's job
    args = [np.full(6, 0.1), np.zeros(6), np.full(6, 0.1005), np.zeros(6), np.zeros(6)]
    u0, _, _ = arsmc_step(params, arsmc.initial_state(params), *args, np.zeros(6), 0.005)
    u1, _, _ = arsmc_step(params, arsmc.initial_state(params), *args, gravity, 0.005)
    np.testing.assert_allclose(u1 - u0, gravity, atol=1e-9)
    assert np.all(u0 > 0)  # leg shorter than desired -> positive force extends it


def test_sigmoid_is_eq36_without_overflow():
    a = 1e4
    s = np.linspace(-5e-4, 5e-4, 41)
    g = arsmc.sigmoid(a, s)
    np.testing.assert_allclose(g, (1 - np.exp(-a * s)) / (1 + np.exp(-a * s)), atol=1e-15)
    with warnings.catch_warnings():  # the printed form would overflow exp(-a s) here
        warnings.simplefilter("error")
        g = arsmc.sigmoid(a, np.array([-1e3, -1.0, 1.0, 1e3]))
    np.testing.assert_array_equal(g, [-1, -1, 1, 1])


def test_paper_units_conversion():
    p = ArsmcParams.paper_defaults()
    assert (p.c, p.k, p.eta, p.upsilon, p.a) == (20.0, 2000.0, 5.0, 5e5, 1e4)
    assert (p.m_max, p.dead_zone) == (200.0, 1.5e-3)
    assert p == ArsmcParams()
    law = ArsmcParams.paper_law()
    assert (law.upsilon, law.m_max, law.dead_zone) == (1e8, 100.0, 0.0)
    assert ArsmcParams.from_paper_units(**law.to_paper_units()) == law
    back = p.to_paper_units()
    assert (back["c"], back["k"], back["eta"], back["upsilon"], back["a"]) == (
        20.0,
        2.0,
        5.0,
        0.5,
        10.0,
    )
    assert back["dead_zone"] == pytest.approx(1.5)
    assert ArsmcParams.from_paper_units(**back) == p


@pytest.mark.parametrize(
    "kwargs",
    [
        {"c": 0.0},
        {"k": -1.0},
        {"eta": 0.0},
        {"upsilon": -1.0},  # 0 is allowed: Mhat fixed
        {"dead_zone": -1e-3},
        {"a": -1.0},
        {"c": math.nan},
        {"k": math.inf},
        {"m_min": 0.0},
        {"m_min": -1.0, "m_hat0": 1.0},
        {"m_min": 50.0, "m_max": 50.0, "m_hat0": 50.0},
        {"m_min": 60.0, "m_max": 50.0},
        {"m_hat0": 0.5},
        {"m_hat0": 201.0},
        {"eta": True},
    ],
)
def test_invalid_params_raise(kwargs):
    with pytest.raises(ParameterError):
        ArsmcParams(**kwargs)


def test_controller_rejects_bad_input_and_keeps_state():
    ctl = ArsmcController(ArsmcParams(), n_legs=6)
    z = np.zeros(6)
    ctl.step(z, z, np.full(6, 1e-3), z, z, z, 0.005)
    before = ctl.state.m_hat.copy()
    bad = z.copy()
    bad[3] = np.nan
    for args, dt in [
        ((bad, z, z, z, z, z), 0.005),
        ((z, z, z, z, z, z), 0.0),
        ((z[:5],) + (z,) * 5, 0.005),
    ]:
        with pytest.raises(ControlError), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ctl.step(*args, dt)
        np.testing.assert_array_equal(ctl.state.m_hat, before)


def test_retune_keeps_estimate_clipped_and_reset_restores_it():
    ctl = ArsmcController(ArsmcParams(), n_legs=6)
    ctl.state = ArsmcState(np.array([1.0, 5.0, 10.0, 30.0, 80.0, 100.0]))
    ctl.retune(ArsmcParams(m_min=4.0, m_max=40.0, m_hat0=20.0))
    np.testing.assert_array_equal(ctl.state.m_hat, [4.0, 5.0, 10.0, 30.0, 40.0, 40.0])
    ctl.reset()
    np.testing.assert_array_equal(ctl.state.m_hat, np.full(6, 20.0))
    with pytest.raises(ParameterError):
        ArsmcController(ArsmcParams(), n_legs=0)


def test_dead_zone_freezes_the_estimate_inside_and_adapts_on_s_minus_delta_outside():
    """Mhat' = upsilon s_delta w, s_delta = s - delta sat(s / delta): no change while
    |s| <= delta; outside, exactly the increment of the published law on s -+ delta."""
    p = ArsmcParams(upsilon=1e6, dead_zone=1e-3)
    law = replace(p, dead_zone=0.0)
    dt, m0 = 1e-3, ArsmcState(np.full(6, 50.0))
    x, x_dot, x_d_ddot = np.full(6, 0.5), np.zeros(6), np.full(6, 0.3)
    for e_dot in (0.0, 4e-4, -9e-4, 1e-3, -1e-3):  # |s| <= delta (e = 0: s = e')
        args = (x, x_dot, x, np.full(6, e_dot), x_d_ddot, np.zeros(6), dt)
        _, new, s = arsmc_step(p, m0, *args)
        np.testing.assert_array_equal(new.m_hat, m0.m_hat)
    for e_dot in (3e-3, -2.5e-3):
        args = (x, x_dot, x, np.full(6, e_dot), x_d_ddot, np.zeros(6), dt)
        u, new, s = arsmc_step(p, m0, *args)
        u_law, _, _ = arsmc_step(law, m0, *args)
        np.testing.assert_array_equal(u, u_law)  # the control law itself is unchanged
        w = x_d_ddot + p.c * e_dot
        s_delta = s - np.sign(s) * p.dead_zone
        np.testing.assert_allclose(new.m_hat, m0.m_hat + dt * p.upsilon * s_delta * w, rtol=1e-14)


def test_dead_zone_stops_the_drift_an_unknown_force_drives():
    """1-DOF masses, a persistently exciting reference (2 rad/s, 10 mm), a bounded unknown
    force. Without a dead zone the unknown force keeps driving the estimate (it still moves by
    5 % or more over the last 2 s); with the dead zone it stops once |s| stays near the zone
    (under 1 % over the last 2 s), inside its bounds, and tracking is as good. The price of
    any dead zone: the estimate stops where it is, not at the true mass (here up to 45 % off;
    docs/adaptation.md reports the same on the robot)."""
    free = ArsmcParams(upsilon=3e6, dead_zone=0.0, m_max=100.0)
    zoned = ArsmcParams(upsilon=3e6, dead_zone=2e-4, m_max=100.0)
    _, _, e_free, m_free, _ = _simulate(free, 1e-3, 12.0)
    _, _, e, m_hat, _ = _simulate(zoned, 1e-3, 12.0)

    def drift(m):
        return np.abs(m[-1] - m[-2000]) / m[-1]

    assert drift(m_free).max() > 0.05
    assert np.all(drift(m_hat) < 0.01)
    assert np.all((m_hat >= zoned.m_min) & (m_hat <= zoned.m_max))
    assert np.abs(e[-2000:]).max() < 1e-4
    assert np.abs(e_free[-2000:]).max() < 1e-4
