"""control/arsmc.py's compiled step against the previous numpy implementation.

``ref_step`` below is arsmc_step as it was before (numpy throughout). The compiled step does the
same IEEE operations in the same order; only the sigmoid's tanh comes from libm instead of
numpy's SIMD kernel (at most 1 ulp apart), so s and Mhat of one step are bit-identical and u
agrees to ~eta * 1e-16, and closed-loop runs agree to 1e-12.
"""

import math
import warnings

import numpy as np
import pytest

from control import arsmc
from control.arsmc import ArsmcController, ArsmcParams, ArsmcState, arsmc_step
from control.errors import ControlError


def ref_step(params, state, x, x_dot, x_d, x_d_dot, x_d_ddot, u_ff, dt):
    """The previous arsmc_step, verbatim."""
    if not dt > 0.0 or not math.isfinite(dt):
        raise ControlError(f"dt must be finite and > 0 [s], got {dt!r}")
    p = params
    m_hat = state.m_hat
    try:
        e_dot = np.subtract(x_d_dot, x_dot)
        s = e_dot + p.c * np.subtract(x_d, x)
        w = x_d_ddot + p.c * e_dot
        u = m_hat * w + p.k * s + p.eta * np.tanh(0.5 * p.a * s) + u_ff
    except ValueError as exc:
        raise ControlError(f"ARSMC inputs must have shape {m_hat.shape}: {exc}") from None
    if u.shape != m_hat.shape:
        raise ControlError(f"inputs must have shape {m_hat.shape}, got {u.shape}")
    if not math.isfinite(u @ u):
        raise ControlError("non-finite ARSMC input")
    m_hat = np.minimum(np.maximum(m_hat + (p.upsilon * dt) * (s * w), p.m_min), p.m_max)
    return u, ArsmcState(m_hat), s


def _outcome(step, *args):
    """(u, Mhat, s) or the error raised, as (type, message)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            u, state, s = step(*args)
    except Exception as exc:  # compared, not hidden: both must refuse
        return type(exc), str(exc)
    return np.asarray(u), np.asarray(state.m_hat), np.asarray(s)


def _closed_loop(step, params, m_true, dt, n_steps, feed_forward):
    """ARSMC on M x'' = u + Delta per leg (Delta bounded, smooth), exact ZOH per tick."""
    n = m_true.shape[0]
    phase = np.linspace(0.0, 2.5, n)
    state = arsmc.initial_state(params, n)
    x, v = np.full(n, 0.7), np.zeros(n)
    rows = []
    for i in range(n_steps):
        t = i * dt
        x_d = 0.7 + 0.01 * np.sin(2.0 * t + phase)
        v_d = 0.02 * np.cos(2.0 * t + phase)
        a_d = -0.04 * np.sin(2.0 * t + phase)
        ff = feed_forward + 0.5 * np.cos(3.0 * t + phase)
        u, state, s = step(params, state, x, v, x_d, v_d, a_d, ff, dt)
        rows.append(np.concatenate([u, s, state.m_hat, x, v]))
        acc = (u - feed_forward + 3.0 * np.sin(7.0 * t + phase) + 1.0) / m_true
        x, v = x + v * dt + 0.5 * acc * dt * dt, v + acc * dt
    return np.array(rows)


@pytest.mark.parametrize(
    "params, m_true, dt",
    [
        (ArsmcParams.paper_law(), np.array([12.0, 20.0, 20.0, 28.0, 35.0, 60.0]), 1e-3),
        # fast adaptation that rides both projection bounds
        (
            ArsmcParams(upsilon=1e8, m_min=25.0, m_max=40.0, m_hat0=30.0, dead_zone=0.0),
            np.full(6, 15.0),
            1e-3,
        ),
        (
            ArsmcParams(upsilon=1e4, a=1e9, dead_zone=0.0),
            np.array([15.0, 30.0, 45.0, 60.0, 75.0, 90.0]),
            5e-3,
        ),
        (ArsmcParams.paper_law(), np.array([20.0]), 1e-3),  # 1 DOF
    ],
)
def test_closed_loop_run_equals_the_previous_implementation(params, m_true, dt):
    ff = np.linspace(300.0, 500.0, m_true.shape[0])  # the nominal gravity forces [N]
    new = _closed_loop(arsmc_step, params, m_true, dt, 3000, ff)
    ref = _closed_loop(ref_step, params, m_true, dt, 3000, ff)
    assert np.all(np.isfinite(ref))
    np.testing.assert_allclose(new, ref, rtol=0.0, atol=1e-12)
    n = m_true.shape[0]
    m_hat = ref[:, 2 * n : 3 * n]
    assert np.all((m_hat >= params.m_min) & (m_hat <= params.m_max))


def test_controller_sequence_equals_the_previous_implementation():
    """The stateful wrapper over 2000 ticks of random-walk inputs (no plant)."""
    params = ArsmcParams.paper_law()  # the previous implementation's law (no dead zone)
    ctl = ArsmcController(params)
    state = arsmc.initial_state(params)
    rng = np.random.default_rng(3)
    for _ in range(2000):
        args = [0.7 + rng.normal(scale=1e-3, size=6)] + [
            rng.normal(scale=sc, size=6) for sc in (1e-2, 1e-3, 1e-2, 1e-1, 1e2)
        ]
        args[2] = args[2] + 0.7
        u = ctl.step(*args, 1e-3)
        u_ref, state, s_ref = ref_step(params, state, *args, 1e-3)
        np.testing.assert_allclose(u, u_ref, rtol=0.0, atol=1e-12)
        np.testing.assert_array_equal(ctl.s, s_ref)
        np.testing.assert_allclose(ctl.state.m_hat, state.m_hat, rtol=0.0, atol=1e-12)


def _random_args(rng, n):
    """Inputs of one step; sometimes another type, shape, a huge or a non-finite value."""
    scales = (1e-3, 1e-2, 1e-3, 1e-2, 1e-1, 1e2)
    args = [rng.normal(scale=sc, size=n) for sc in scales]
    args[0] += 0.7
    args[2] += 0.7
    if rng.random() < 0.5:
        i, j = rng.integers(6), rng.integers(n)
        kinds = [
            lambda a: a.tolist(),
            lambda a: float(a[0]),  # broadcasts
            lambda a: a[: n - 1] if n > 1 else a[:0],
            lambda a: a.reshape(n, 1),
            lambda a: a.astype(np.float32),
            lambda a: np.round(a * 1e3).astype(np.int64),
            lambda a: np.repeat(a, 2)[::2],  # non-contiguous float64
            lambda a: a.astype(">f8"),
            lambda a: _with(a, j, np.nan),
            lambda a: _with(a, j, rng.choice([np.inf, -np.inf])),
            lambda a: _with(a, j, rng.choice([1e200, -1e154, 3e153, 1e308])),
            lambda a: "abc",
        ]
        args[i] = kinds[rng.integers(len(kinds))](args[i])
    return args


def _with(a, j, value):
    a = a.copy()
    a[j] = value
    return a


@pytest.mark.parametrize("n", [6, 1, 3])
def test_single_steps_equal_the_previous_implementation_for_any_input(n):
    rng = np.random.default_rng(10 + n)
    params = ArsmcParams(upsilon=3e6, m_min=2.0, m_max=50.0, dead_zone=0.0)
    counts = {"value": 0, "error": 0}
    for _ in range(1500):
        m_hat = rng.choice([2.0, 50.0, 10.0, 49.999, 2.001], size=n)
        args = _random_args(rng, n)
        dt = rng.choice([0.005, 0.001, 1, np.float64(0.002)])
        new = _outcome(arsmc_step, params, ArsmcState(m_hat.copy()), *args, dt)
        ref = _outcome(ref_step, params, ArsmcState(m_hat.copy()), *args, dt)
        if isinstance(ref[0], type):
            # refused as before, now always with the project's own error (the previous code
            # let numpy's own exception escape for a string)
            assert new[0] is ControlError, (new, ref)
            counts["error"] += 1
            continue
        assert not isinstance(new[0], type), (new, ref)
        u, m_new, s = new
        u_ref, m_ref, s_ref = ref
        np.testing.assert_array_equal(s, s_ref)  # no tanh in s or Mhat: bit for bit
        np.testing.assert_array_equal(m_new, m_ref)
        np.testing.assert_allclose(u, u_ref, rtol=1e-15, atol=params.eta * 4.5e-16)
        assert u.dtype == m_new.dtype == s.dtype == np.float64
        counts["value"] += 1
    assert counts["value"] > 500 and counts["error"] > 50, counts


def test_bad_step_raises_and_returns_no_new_state():
    ctl = ArsmcController(ArsmcParams.paper_law())
    z = np.zeros(6)
    before = ctl.state
    huge = np.full(6, 1e160)  # finite, but u @ u overflows: refused as before
    for args in [(huge, z, z, z, z, z), (z, z, z, z, z, np.full(6, np.inf))]:
        with pytest.raises(ControlError, match="non-finite"), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ctl.step(*args, 0.001)
        assert ctl.state is before


def test_compiled_law_equals_the_interpreted_function():
    """arsmc.arsmc_legs is arsmc.arsmc_legs_py compiled: same results on seeded legs (clip bounds,
    saturated sigmoid, non-finite input included)."""
    rng = np.random.default_rng(21)
    for trial in range(400):
        n = int(rng.integers(1, 8))
        legs = [rng.normal(scale=sc, size=n) for sc in (1e-3, 1e-2, 1e-3, 1e-2, 1e-1, 1e2)]
        if trial % 10 == 0:
            legs[int(rng.integers(6))][int(rng.integers(n))] = rng.choice([np.nan, np.inf])
        m_hat = rng.choice([1.0, 100.0, 10.0, 99.99], size=n)
        rates = 10.0 ** rng.uniform(2, 7), 10.0 ** rng.uniform(3, 8)  # a / 2, upsilon dt
        dead_zone = rng.choice([0.0, 1e-4, 1e-3])  # [m/s]
        gains = (20.0, 2000.0, 5.0, *rates, 1.0, 100.0, dead_zone)
        out_c, out_p = [np.full(n, -1.0) for _ in range(3)], [np.full(n, -1.0) for _ in range(3)]
        finite_c = arsmc.arsmc_legs(*legs, m_hat, *gains, *out_c)
        finite_p = arsmc.arsmc_legs_py(*legs, m_hat, *gains, *out_p)
        assert finite_c == finite_p == bool(np.all(np.isfinite(legs)))
        if finite_p:
            for got, want in zip(out_c, out_p, strict=True):
                np.testing.assert_allclose(got, want, rtol=1e-15, atol=5.0 * 4.5e-16)
