"""Fault injection into the loop: every case reaches the safe state, no unsafe leg command
reaches the plant (benchmarks/fault_suite.py holds the cases and the independent monitor), and
the safety layer's pieces (app/lower/safety.py) do their maths."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from app.lower.safety import (
    GateLimits,
    OverrunWatchdog,
    SafetyError,
    SafetyParams,
    backoff_offset,
    gate_violation,
    hold_forces,
    hold_lengths,
    state_violation,
)
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from robot.geometry import StewartGeometry

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "fault_suite.py"
_spec = importlib.util.spec_from_file_location("fault_suite", _PATH)
suite = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("fault_suite", suite)
_spec.loader.exec_module(suite)


@pytest.mark.parametrize("group", suite.LOOP_CASES, ids=lambda g: g.__name__)
def test_every_injected_fault_reaches_the_safe_state_with_no_unsafe_command(group):
    results = group()
    assert results
    for r in results:
        assert r.unsafe == 0, (r.name, r.detail)
        assert r.safe, (r.name, r.detail)
        if r.kind == "data":
            assert r.latency is not None and r.latency <= 2, r.name
        if r.kind == "estop":
            assert r.latency == 1, r.name


def test_the_monitor_counts_what_the_gate_would_have_let_through():
    """The monitor is independent: with the gate bypassed, a NaN command is counted."""
    loop = suite.warm_loop(load=False)
    mon = suite.OutputMonitor(loop)
    loop.lower._batched_substeps = lambda *a: (0, None)  # the general path, where the gate sits
    loop.lower._gated_command = lambda *a: (np.full(6, np.nan), a[2], a[3])
    loop.tick()  # the plant refuses NaN (a fault); the monitor saw it first
    assert mon.unsafe == 1 and mon.reasons == ["non-finite force"]
    assert "command_rejected" in loop.faults


def test_summary_line_counts_cases_ticks_and_worst_latency():
    r = suite.CaseResult
    line = suite.summary(
        [
            r("a", True, 1, 10, 0, "", "data"),
            r("b", True, 2, 5, 0, "", "data"),
            r("c", True, 1, 7, 0, "", "estop"),
        ]
    )
    assert line.startswith("3 of 3 injected faults reached the safe state, 0 unsafe commands in 22")
    assert "2 ticks for data faults" in line and "1 for E-stop" in line


# -- app/lower/safety.py -------------------------------------------------------------------------
G = StewartGeometry()
P = SafetyParams()
LIM = GateLimits.for_geometry(G, P)


def test_gate_limits_keep_the_stroke_margin_inside_the_physical_stroke():
    slack = P.stroke_margin * 0.5 * G.stroke
    assert np.allclose(LIM.length_min - G.leg_length_min, slack)
    assert np.allclose(G.leg_length_max - LIM.length_max, slack)


@pytest.mark.parametrize(
    "u, dl, rate, expect",
    [
        (100.0, 0.0, 0.0, None),
        (math.nan, 0.0, 0.0, "gate_non_finite"),
        (100.0, math.inf, 0.0, "gate_non_finite"),
        (100.0, 0.0995, 0.0, "gate_stroke"),
        (100.0, -0.0995, 0.0, "gate_stroke"),
        (100.0, 0.0, 0.16, "gate_speed"),
        (3000.1, 0.0, 0.0, "gate_force"),
        (3000.0, 0.0989, 0.149, None),
    ],
)
def test_gate_names_the_first_violated_limit(u, dl, rate, expect):
    f, lengths, rates = np.full(6, 100.0), np.array(G.home_leg_lengths), np.zeros(6)
    f[2], rates[2] = u, rate
    lengths[2] += dl
    assert gate_violation(LIM, f, lengths, rates) == expect


def test_state_watchdog_flags_a_measured_leg_past_the_gated_stroke_or_too_fast():
    home = np.asarray(G.home_leg_lengths)
    assert state_violation(LIM, home, np.zeros(6)) is None
    assert state_violation(LIM, LIM.length_max + 1e-6, np.zeros(6)) == "leg_end_stop"
    assert state_violation(LIM, home, np.full(6, 0.2)) == "leg_overspeed"
    assert np.allclose(hold_lengths(LIM, G.leg_length_max), LIM.length_max)


def test_servo_hold_is_gravity_plus_critically_damped_pd_saturated_never_zero():
    home = np.asarray(G.home_leg_lengths)
    M, grav = np.diag(np.full(6, 20.0)), np.full(6, 150.0)
    at_rest = hold_forces(LIM, P, home, np.zeros(6), home, M, grav)
    assert np.allclose(at_rest, grav)  # at the hold point: exactly the gravity load
    e = 1e-3
    u = hold_forces(LIM, P, home - e, np.zeros(6), home, M, grav)
    assert np.allclose(u - grav, 20.0 * P.hold_bandwidth**2 * e)
    big = hold_forces(LIM, P, home - 1.0, np.zeros(6), home, M, grav)
    assert np.allclose(big, G.max_leg_force)
    nan_model = hold_forces(LIM, P, home - e, np.zeros(6), home, np.full((6, 6), np.nan), grav)
    assert np.all(np.isfinite(nan_model)) and np.all(nan_model > 0.0)


def test_backoff_is_quintic_rest_to_rest_and_its_rates_are_its_derivatives():
    D, T = 0.005, 0.5
    assert backoff_offset(0.0, D, T) == (0.0, 0.0, 0.0)
    d, v, a = backoff_offset(T, D, T)
    assert d == pytest.approx(D) and v == pytest.approx(0.0) and a == pytest.approx(0.0)
    assert backoff_offset(T / 2, D, T)[1] == pytest.approx(1.875 * D / T)
    h = 1e-6
    for t in (0.1, 0.23, 0.4):
        fd_v = (backoff_offset(t + h, D, T)[0] - backoff_offset(t - h, D, T)[0]) / (2 * h)
        fd_a = (backoff_offset(t + h, D, T)[1] - backoff_offset(t - h, D, T)[1]) / (2 * h)
        assert backoff_offset(t, D, T)[1] == pytest.approx(fd_v, rel=1e-6)
        assert backoff_offset(t, D, T)[2] == pytest.approx(fd_a, rel=1e-5)


def test_overrun_watchdog_trips_only_on_consecutive_late_ticks():
    w = OverrunWatchdog(3)
    assert [w.observe(m) for m in (1, 2, 0, 1, 1, 1)] == [False] * 5 + [True]
    assert w.total == 6


@pytest.mark.parametrize(
    "kw", [{"stroke_margin": 0.6}, {"overrun_limit": 0}, {"backoff_time": math.nan}]
)
def test_bad_safety_parameters_raise(kw):
    with pytest.raises(SafetyError):
        SafetyParams(**kw)


def test_clear_is_refused_while_backing_off_and_accepted_at_rest():
    loop = DockingLoop(LoopConfig(scenario="hold"))
    loop.submit(Command.make("run"))
    for _ in range(45):
        loop.tick()
    loop._fault("rigid_collision")
    loop._backoff = loop.t
    loop.submit(Command.make("clear_estop"))
    loop.tick()
    assert loop.run_state == "fault" and "at rest" in loop.last_refusal
    for _ in range(150):
        loop.tick()
    loop.submit(Command.make("clear_estop"))
    loop.tick()
    assert loop.run_state == "paused" and loop.faults == []
