"""Quintic assembly trajectory: exact way poses, C2 joins, derivatives = finite differences."""

import math

import numpy as np
import pytest

from control.errors import ControlError, ParameterError
from control.trajectory import QuinticTrajectory

WAY = np.array(
    [
        [0.0, 0.00, 0.60, 0.0, 0.0, 0.0],
        [0.01, 0.20, 0.62, 0.02, -0.01, 0.03],
        [0.00, 0.35, 0.61, 0.0, 0.0, 0.05],
        [0.00, 0.40, 0.61, 0.0, 0.0, 0.05],
    ]
)
DUR = np.array([2.0, 1.5, 3.0])


@pytest.fixture
def traj():
    return QuinticTrajectory(WAY, DUR)


def test_way_poses_are_hit_exactly_and_held_at_rest(traj):
    starts = np.concatenate([[0.0], np.cumsum(DUR)])
    for i, t in enumerate(starts):
        x, v, a = traj.sample(t)
        np.testing.assert_allclose(x, WAY[i], rtol=0, atol=1e-15)
        np.testing.assert_allclose(v, 0.0, atol=1e-14)
        np.testing.assert_allclose(a, 0.0, atol=1e-14)
    for t in (-1.0, traj.duration + 0.1, 1e6):
        x, v, a = traj.sample(t)
        np.testing.assert_array_equal(x, WAY[0] if t < 0 else WAY[-1])
        np.testing.assert_array_equal(v, 0.0)
        np.testing.assert_array_equal(a, 0.0)


def test_position_velocity_acceleration_continuous_at_joins(traj):
    eps = 1e-9
    for t_join in np.cumsum(DUR):
        before, after = traj.sample(t_join - eps), traj.sample(t_join + eps)
        for k, (b, a) in enumerate(zip(before, after, strict=True)):
            # A jump would survive eps -> 0; a continuous signal moves by O(eps * next derivative).
            np.testing.assert_allclose(b, a, atol=[1e-9, 1e-8, 1e-7][k])


def test_derivatives_match_central_differences(traj):
    h = 1e-5
    for t in np.linspace(0.05, traj.duration - 0.05, 37):
        x_m, v_m, _ = traj.sample(t - h)
        x_p, v_p, _ = traj.sample(t + h)
        _, v, a = traj.sample(t)
        np.testing.assert_allclose(v, (x_p - x_m) / (2 * h), rtol=0, atol=1e-9)
        np.testing.assert_allclose(a, (v_p - v_m) / (2 * h), rtol=0, atol=1e-8)


def test_minimum_jerk_peak_velocity(traj):
    """Quintic blend: peak speed 15/8 of the mean, reached mid-segment."""
    x, v, a = traj.sample(DUR[0] / 2)
    np.testing.assert_allclose(v, 1.875 * (WAY[1] - WAY[0]) / DUR[0], rtol=1e-12)
    np.testing.assert_allclose(x, 0.5 * (WAY[0] + WAY[1]), rtol=1e-12)
    np.testing.assert_allclose(a, 0.0, atol=1e-14)


def test_samples_are_independent_copies(traj):
    x, _, _ = traj.sample(100.0)
    x[:] = 7.0
    np.testing.assert_array_equal(traj.sample(100.0)[0], WAY[-1])


@pytest.mark.parametrize(
    ("way", "dur"),
    [
        (WAY[:1], DUR[:0]),
        (WAY[:, :5], DUR),
        (WAY, DUR[:2]),
        (np.where(WAY == 0.6, np.nan, WAY), DUR),
        (WAY, np.array([2.0, 0.0, 1.0])),
        (WAY, np.array([2.0, -1.0, 1.0])),
        (WAY, np.array([2.0, math.inf, 1.0])),
    ],
)
def test_invalid_construction_raises(way, dur):
    with pytest.raises(ParameterError):
        QuinticTrajectory(way, dur)


def test_non_finite_time_raises(traj):
    with pytest.raises(ControlError):
        traj.sample(math.nan)
