"""The per-leg PID position servo: its pole placement, its closed loop against the
continuous-time solution, its integral action and anti-windup, the compiled law against the
interpreted one, and its refusals."""

import math

import numpy as np
import pytest
from scipy import signal

from control.errors import ControlError, ParameterError
from control.position_servo import (
    PositionServo,
    PositionServoParams,
    PositionServoState,
    kernel_gains,
    position_legs,
    position_legs_py,
    position_step,
)

P = PositionServoParams(bandwidth_hz=10.0, zeta=0.7, inertia=73.0, force_limit=3000.0)
DT = 1e-3


def test_gains_place_the_closed_loop_poles_at_the_bandwidth():
    roots = np.sort_complex(np.roots([P.inertia, P.kd, P.kp, P.ki]))
    w, z = P.omega, P.zeta
    want = np.sort_complex(
        np.array(
            [
                -w,
                complex(-z * w, w * math.sqrt(1 - z * z)),
                complex(-z * w, -w * math.sqrt(1 - z * z)),
            ]
        )
    )
    np.testing.assert_allclose(roots, want, rtol=1e-9)
    assert P.omega == pytest.approx(2 * math.pi * 10.0)
    assert P.stable_at(DT) and not PositionServoParams(bandwidth_hz=2000.0).stable_at(DT)


def _mass_loop(params, n, ref, load, m, lock=None):
    """A 1-DOF mass m [kg] under the servo and a constant load [N] (semi-implicit Euler at
    DT); ``lock`` (time [s]) holds the mass fixed from then on (a blocked leg)."""
    servo = PositionServo(params, n_legs=1)
    x, v = np.zeros(1), np.zeros(1)
    xs, us, integrals = [], [], []
    for k in range(n):
        u = servo.step(x, v, np.array([ref(k * DT)]), np.zeros(1), np.zeros(1), DT)
        if lock is None or k * DT < lock:
            v = v + DT * (u - load) / m
            x = x + DT * v
        else:
            v = np.zeros(1)
        xs.append(x[0])
        us.append(u[0])
        integrals.append(servo.state.integral[0])
    return np.array(xs), np.array(us), np.array(integrals)


def test_closed_loop_step_follows_the_continuous_time_solution():
    """Reference step of 1 mm (its rate 0, so kd acts on the measured rate alone) on the
    design mass, no load: the response of (kp s + ki) / (m s^3 + kd s^2 + kp s + ki), to the
    integration's O(dt)."""
    n = 600
    x, _, _ = _mass_loop(P, n, lambda t: 1e-3, 0.0, P.inertia)
    sys = signal.lti([P.kp, P.ki], [P.inertia, P.kd, P.kp, P.ki])
    _, y = signal.step(sys, T=np.arange(n + 1) * DT)  # x[k] is the state at (k + 1) DT
    # the discrete loop is the continuous one shifted by about one tick: the difference is
    # bounded by the steepest slope times ~one tick
    slope = np.max(np.abs(np.diff(1e-3 * y))) / DT
    assert np.max(np.abs(x - 1e-3 * y[1:])) <= 1.2 * slope * DT
    np.testing.assert_allclose(x[300:], 1e-3 * y[301:], atol=2e-6)  # and once it has settled
    assert x[-1] == pytest.approx(1e-3, rel=1e-3)


def test_integral_action_removes_a_constant_load_the_feed_forward_misses():
    """150 N of load no feed-forward covers: a PD alone would sit at 150 N / kp; the PID
    returns to the reference and its integral carries the load (ki I = 150 N)."""
    x, u, integral = _mass_loop(P, 3000, lambda t: 0.0, 150.0, P.inertia)
    assert abs(x[-1]) < 1e-4 * 150.0 / P.kp
    assert u[-1] == pytest.approx(150.0, rel=1e-4)
    assert P.ki * integral[-1] == pytest.approx(150.0, rel=1e-3)


def test_a_blocked_leg_pushes_to_the_force_limit_and_the_integral_stops_there():
    """The reference moves 2 mm away from a leg that is locked: the force climbs to the
    limit and stays; the integral freezes when the output saturates (no wind-up), so once
    the reference comes back the force leaves the limit at the first tick."""
    ref = lambda t: 2e-3 if t < 1.0 else 0.0  # noqa: E731
    _, u, integral = _mass_loop(P, 1100, ref, 0.0, P.inertia, lock=0.002)
    sat = np.flatnonzero(u >= P.force_limit)
    assert sat.size > 0 and u.max() == P.force_limit
    first = sat[0]
    frozen = integral[first + 1 : 1000]
    np.testing.assert_array_equal(frozen, frozen[0])
    assert u[1000] < P.force_limit  # back out of saturation as soon as e changes sign


def test_compiled_law_equals_the_interpreted_reference():
    rng = np.random.default_rng(5)
    gains = kernel_gains(P, DT)
    for _ in range(500):
        x, x_d = rng.normal(0.5, 0.01, 6), rng.normal(0.5, 0.01, 6)
        x_dot, x_d_dot = rng.normal(0, 0.05, 6), rng.normal(0, 0.05, 6)
        u_ff, integral = rng.normal(0, 200, 6), rng.normal(0, 1e-4, 6)
        outs = [[np.empty(6) for _ in range(3)] for _ in range(2)]
        a = position_legs(x, x_dot, x_d, x_d_dot, u_ff, integral, *gains, *outs[0])
        b = position_legs_py(x, x_dot, x_d, x_d_dot, u_ff, integral, *gains, *outs[1])
        assert a == b
        for got, want in zip(*outs, strict=True):
            np.testing.assert_array_equal(got, want)
        assert np.all(np.abs(outs[0][0]) <= P.force_limit)


def test_bad_inputs_are_refused_and_change_nothing():
    servo = PositionServo(P)
    before = servo.state.integral.copy()
    for bad in ([np.nan] * 6, np.zeros(5), "x"):
        with pytest.raises(ControlError):
            servo.step(bad, np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), DT)
    with pytest.raises(ControlError):
        position_step(P, PositionServoState(np.zeros(6)), *[np.zeros(6)] * 5, 0.0)
    np.testing.assert_array_equal(servo.state.integral, before)
    for kwargs in (
        {"bandwidth_hz": 0.0},
        {"zeta": -1.0},
        {"inertia": math.nan},
        {"force_limit": True},
    ):
        with pytest.raises(ParameterError):
            PositionServoParams(**kwargs)
