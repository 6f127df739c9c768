"""Injected wrench profiles: exact values in sim time, ramps instead of jumps, refusals."""

import numpy as np
import pytest

from app.upper.injection import InjectionError, WrenchInjector

W = np.array([20.0, 0.0, 0.0, 0.0, 0.0, 2.0])


def test_step_pulse_ramp_values():
    inj = WrenchInjector()
    inj.apply("step", W, t=1.0)
    assert np.allclose(inj.wrench(1.0), W) and np.allclose(inj.wrench(50.0), W)
    inj.apply("pulse", 2 * W, t=2.0, duration=0.5)
    assert np.allclose(inj.wrench(2.49), 2 * W) and np.allclose(inj.wrench(2.5), 0.0)
    inj.apply("ramp", W, t=3.0, duration=2.0)
    assert np.allclose(inj.wrench(4.0), 0.5 * W) and np.allclose(inj.wrench(9.0), W)


def test_release_and_drag_end_ramp_to_zero_without_a_jump():
    inj = WrenchInjector()
    inj.apply("step", W, t=0.0)
    inj.release(t=1.0)
    rt = inj.limits.release_time
    assert np.allclose(inj.wrench(1.0), W)
    assert np.allclose(inj.wrench(1.0 + rt / 2), W / 2)
    assert np.allclose(inj.wrench(1.0 + rt), 0.0)
    inj.drag(W, t=2.0, owner="a")
    inj.end_drag(t=2.0, owner="b")  # another client cannot end a's drag
    assert np.allclose(inj.wrench(2.0 + rt), W)
    inj.end_drag(t=3.0, owner="a")
    assert np.allclose(inj.wrench(3.0 + rt / 4), 0.75 * W)
    assert np.allclose(inj.wrench(3.0 + rt), 0.0)


def test_hold_freezes_the_ramp_in_progress():
    inj = WrenchInjector()
    inj.apply("ramp", W, t=0.0, duration=1.0)
    inj.apply("hold", None, t=0.25)
    assert np.allclose(inj.wrench(10.0), 0.25 * W)


@pytest.mark.parametrize(
    ("profile", "wrench", "duration"),
    [
        ("zap", W, 0.0),
        ("step", [np.nan, 0, 0, 0, 0, 0], 0.0),
        ("step", [np.inf, 0, 0, 0, 0, 0], 0.0),
        ("step", [1, 2, 3], 0.0),
        ("step", ["a"] * 6, 0.0),
        ("step", [1000, 0, 0, 0, 0, 0], 0.0),
        ("pulse", W, 0.0),
        ("ramp", W, float("nan")),
    ],
)
def test_bad_requests_are_refused_and_change_nothing(profile, wrench, duration):
    inj = WrenchInjector()
    inj.apply("step", W, t=0.0)
    with pytest.raises(InjectionError):
        inj.apply(profile, wrench, t=1.0, duration=duration)
    assert np.allclose(inj.wrench(5.0), W)


def test_wrenches_over_a_tick_equal_wrench_at_each_time():
    """The batched substeps' rows against wrench(t) per substep time, and both against the
    uncached sum of the two profiles, through steps, pulses ending inside a tick, ramps,
    releases and drags (the steady-state cache must follow every change)."""
    inj = WrenchInjector()
    rng = np.random.default_rng(9)
    h = 0.001
    for tick in range(3000):
        t0 = tick * 0.005
        if tick % 97 == 0:
            profile = ["step", "pulse", "ramp", "hold"][int(rng.integers(4))]
            duration = float(rng.choice([0.0023, 0.05, 0.3]))
            inj.apply(profile, rng.normal(scale=10.0, size=6), t0 + 0.0017, duration=duration)
        if tick % 131 == 0:
            inj.release(t0 + 0.0031)
        if tick % 173 == 0:
            inj.drag(rng.normal(scale=5.0, size=6), t0)
        if tick % 173 == 60:
            inj.end_drag(t0 + 0.002)
        times = [t0 + k * h for k in range(5)]
        rows = inj.wrenches(times)
        for k, t in enumerate(times):
            np.testing.assert_array_equal(rows[k], inj.wrench(t))
            np.testing.assert_array_equal(rows[k], inj.test_wrench(t) + inj._drag.value(t))


def test_the_steady_wrench_is_shared_read_only():
    """While nothing ramps one array is handed out: no caller can change what the next reads."""
    inj = WrenchInjector()
    inj.apply("step", W, t=1.0)
    w = inj.wrench(2.0)
    with pytest.raises(ValueError):
        w[0] = 1.0
    with pytest.raises(ValueError):
        inj.wrenches([2.0, 2.001])[0, 0] = 1.0
    np.testing.assert_array_equal(inj.wrench(3.0), W)


def test_a_callers_array_changed_later_changes_nothing():
    """The injector keeps copies: a wrench array the caller changes in place after apply or
    drag does not reach the applied (or cached) wrench."""
    inj = WrenchInjector()
    mine, pull = W.copy(), 0.5 * W
    inj.apply("step", mine, t=0.0)
    inj.drag(pull, t=0.0)
    expected = inj.wrench(1.0).copy()
    mine[:] = 99.0
    pull[:] = -7.0
    np.testing.assert_array_equal(inj.wrench(1.0), expected)
    np.testing.assert_array_equal(inj.wrench(2.0), 1.5 * W)
    with pytest.raises(ValueError):
        inj.test_wrench(2.0)[0] = 1.0
