"""Step metrics against analytic first- and second-order responses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from control.errors import ParameterError
from control.step_metrics import (
    overshoot_pct,
    peak_time,
    rise_time,
    settling_time,
    step_metrics,
)

ZETA, WN = 0.3, 2.0  # [1], [rad/s]
WD = WN * math.sqrt(1 - ZETA**2)


def second_order(t):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    return 1 - np.exp(-ZETA * WN * t) * (
        np.cos(WD * t) + ZETA / math.sqrt(1 - ZETA**2) * np.sin(WD * t)
    )


def _analytic_settling(band):
    """Last time |y - 1| = band, located on a fine grid and refined by brentq."""
    t = np.linspace(0, 40, 400_001)
    out = np.flatnonzero(np.abs(second_order(t) - 1) > band)
    k = out[-1]
    return brentq(lambda s: abs(second_order(s) - 1) - band, t[k], t[k + 1], xtol=1e-13)


def test_second_order_metrics():
    t = np.arange(0, 30, 1e-3)
    y = second_order(t)
    t_peak = math.pi / WD
    rise = brentq(lambda s: second_order(s) - 0.9, 0, t_peak) - brentq(
        lambda s: second_order(s) - 0.1, 0, t_peak
    )
    metrics = step_metrics(t, y, 1.0)
    assert metrics.rise_time_s == pytest.approx(rise, abs=1e-6)
    expected_os = 100 * math.exp(-ZETA * math.pi / math.sqrt(1 - ZETA**2))
    assert metrics.overshoot_pct == pytest.approx(expected_os, abs=1e-4)
    assert metrics.settling_time_s == pytest.approx(_analytic_settling(0.02), abs=1e-6)
    assert settling_time(t, y, 1.0, band=0.05) == pytest.approx(_analytic_settling(0.05), abs=1e-6)
    # the first maximum of an underdamped second-order step is at pi / omega_d
    assert peak_time(t, y, 1.0) == pytest.approx(t_peak, abs=1e-6)
    # sampled at 50 ms the parabola finds it to ~1 ms (the largest sample alone: 25 ms)
    assert peak_time(t[::50], -3.0 * y[::50], -3.0) == pytest.approx(t_peak, abs=1e-3)


@pytest.mark.parametrize("scale", [2.5e-3, -0.7])
def test_metrics_are_scale_and_sign_invariant(scale):
    t = np.arange(0, 30, 1e-2)
    y = second_order(t)
    assert step_metrics(t, scale * y, scale) == pytest.approx(step_metrics(t, y, 1.0))


def test_first_order_metrics():
    tau = 0.4
    t = np.arange(0, 5, 1e-3)
    y = 3.0 * (1 - np.exp(-t / tau))
    assert rise_time(t, y, 3.0) == pytest.approx(tau * math.log(9), abs=1e-6)
    assert overshoot_pct(y, 3.0) == 0.0
    assert settling_time(t, y, 3.0) == pytest.approx(tau * math.log(50), abs=1e-6)


def test_unsettled_and_unrisen_records_give_none():
    t = np.arange(0, 10, 1e-2)
    undamped = 1 - np.cos(t)
    assert settling_time(t, undamped, 1.0) is None
    assert overshoot_pct(undamped, 1.0) == pytest.approx(100.0, abs=1e-2)
    assert rise_time(t, 0.5 * (1 - np.exp(-t)), 1.0) is None


@pytest.mark.parametrize(
    ("t", "y", "final"),
    [
        ([0, 1, 2], [0, 1], 1.0),
        ([0, 1, 1], [0, 1, 1], 1.0),
        ([0, 1, 2], [0, math.nan, 1], 1.0),
        ([0, 1, 2], [0, 1, 1], 0.0),
        ([0, 1, 2], [0, 1, 1], math.inf),
    ],
)
def test_bad_inputs_raise(t, y, final):
    with pytest.raises(ParameterError):
        step_metrics(t, y, final)
