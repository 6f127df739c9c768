"""StewartPlant.run_steps (batched steps, forces from the caller) against StewartPlant.step:
the same states to the bit across loop-closure checks, and the same state after a stop or
an exception part-way."""

from __future__ import annotations

import numpy as np
import pytest

from robot.errors import PlantDivergedError
from robot.nominal import NominalModel
from robot.plant import StewartPlant
from robot.plant_kernel import generalized_forces


def _forces_of(plant, commands, wrenches, stop_at=None, raise_at=None):
    """A run_steps callback filling the plant's own force kernel with commands[k]."""

    def forces(q, v, k, tau, legs, stops, wrench):
        if k == stop_at:  # a refused attempt may have written its buffers: harmless
            legs[:], stops[:], wrench[:] = np.nan, True, np.nan
            return False
        if k == raise_at:
            raise PlantDivergedError("injected")
        wrench[:] = wrenches[k]
        return generalized_forces(commands[k], wrench, q, v, *plant.force_constants[:3],
                                  plant.force_constants[4], tau, legs, stops)  # fmt: skip

    return forces


def _pair(seed, n):
    plants = [StewartPlant() for _ in range(2)]
    for plant in plants:
        plant.reset(plant.geometry.home_position, np.eye(3), [0.0, 0.03, -0.01], [0.05, 0.0, 0.1])
    g = NominalModel(plants[0].geometry).gravity_leg_forces(*plants[0].platform_pose())
    rng = np.random.default_rng(seed)
    commands = g + rng.normal(scale=200.0, size=(n, 6))
    wrenches = rng.normal(scale=20.0, size=(n, 6))
    return plants, commands, wrenches


def _assert_same(a, b):
    sa, sb = a.snapshot(), b.snapshot()
    for name in sa._fields:
        np.testing.assert_array_equal(getattr(sa, name), getattr(sb, name), err_msg=name)
        value = getattr(sa, name)
        if isinstance(value, np.ndarray):
            assert not value.flags.writeable, name
    np.testing.assert_array_equal(a.face_pose()[0], b.face_pose()[0])
    a.load_wrench_in_sensor()  # the sensor's view of the last step works on the batched state
    np.testing.assert_array_equal(a.load_wrench_in_sensor(), b.load_wrench_in_sensor())


@pytest.mark.parametrize("n, batch", [(23, 5), (40, 7), (10, 10)])
def test_batched_steps_equal_single_steps(n, batch):
    """Across several loop-closure checks (every 10th step) and batch boundaries."""
    (batched, single), commands, wrenches = _pair(n, n)
    for k in range(n):
        single.step(commands[k], wrenches[k])
    done = 0
    while done < n:
        m = min(batch, n - done)
        f = _forces_of(batched, commands[done:], wrenches[done:])
        assert batched.run_steps(m, f) == m
        done += m
    _assert_same(batched, single)


def test_a_stop_or_an_exception_leaves_the_last_step_taken():
    (batched, single), commands, wrenches = _pair(1, 12)
    for k in range(3):
        single.step(commands[k], wrenches[k])
    assert batched.run_steps(8, _forces_of(batched, commands, wrenches, stop_at=3)) == 3
    _assert_same(batched, single)
    for k in range(3, 5):
        single.step(commands[k], wrenches[k])
    with pytest.raises(PlantDivergedError):
        batched.run_steps(8, _forces_of(batched, commands[3:], wrenches[3:], raise_at=2))
    _assert_same(batched, single)
    assert batched.run_steps(5, _forces_of(batched, commands, wrenches, stop_at=0)) == 0
    _assert_same(batched, single)
