"""EmbeddedLower.period_switching: a period whose leg references switch from one command to
another at substep j (the lower computer taking a command in the servo cycle after it
arrived), on the batched compiled path, against the readable per-substep formulation."""

import numpy as np
import pytest

from app.lower.embedded import EmbeddedLower
from app.lower.interface import LegCommand, LowerError
from app.upper.world import DockingCell

ZERO = np.zeros(6)


def _pair():
    cell = DockingCell()
    return EmbeddedLower(cell, seed=3), EmbeddedLower(cell, seed=3)


def _commands(lower, k):
    """Two different commands for period k near where the legs are: A rising, B falling."""
    legs = np.array(lower.measure().leg_lengths)
    a = LegCommand(legs + 1e-5 * k, np.full(6, 2e-3), np.full(6, 0.05))
    b = LegCommand(legs - 2e-5, np.linspace(-3e-3, 3e-3, 6), np.full(6, -0.08))
    return a, b


def _same(x: EmbeddedLower, y: EmbeddedLower):
    a, b = x.plant.snapshot(), y.plant.snapshot()
    for name, u, v in zip(a._fields, a, b, strict=True):
        np.testing.assert_array_equal(u, v, err_msg=name)
    np.testing.assert_array_equal(x.arsmc.state.m_hat, y.arsmc.state.m_hat)
    assert x.faults == y.faults == []


def _readable_period(lower, before: LegCommand, after: LegCommand, j: int, substeps=None):
    """The reference: one plant step per substep, ARSMC's readable step on the command in
    force at that substep (``before`` below ``j``, ``after`` from ``j``), its reference
    l + l' tau + l'' tau^2 / 2 and l' + l'' tau with tau from the period's start, the
    feed-forward of the nominal model at the period's start."""
    plant, h = lower.plant, lower.plant_dt
    dyn = lower.nominal.leg_dynamics(*plant.platform_pose())
    for k in range(lower.n_sub if substeps is None else substeps):
        c = before if k < j else after
        tau = k * h
        l_d = c.length_ref + tau * c.rate_ref + (0.5 * tau * tau) * c.accel_ref
        ld_dot = c.rate_ref + tau * c.accel_ref
        x, x_dot = plant.leg_lengths, plant.leg_velocities
        u = lower.arsmc.step(x, x_dot, l_d, ld_dot, c.accel_ref, dyn.gravity_forces, h)
        plant.step_in_contact(u, ZERO, lower.contact, *lower.fixed_face)


def test_switch_at_0_is_period_of_the_new_command_and_at_n_sub_of_the_old_one_to_the_bit():
    x, y = _pair()
    for k in range(6):
        a, b = _commands(x, k)
        y.measure()  # the sensor read as often on both (each read draws its noise)
        switch = 0 if k % 2 == 0 else x.n_sub
        mx = x.period_switching(a, b, switch, None)
        my = y.period(b if switch == 0 else a, None)
        _same(x, y)
        np.testing.assert_array_equal(mx.wrench_raw, my.wrench_raw)
        assert mx.time == my.time


@pytest.mark.parametrize("j", [1, 2, 4])
def test_switch_at_j_follows_one_command_for_j_substeps_then_the_other(j):
    x, y = _pair()
    for k in range(4):
        a, b = _commands(x, k)
        x.period_switching(a, b, j, None)
        _readable_period(y, a, b, j)
        _same(x, y)
    # and the switch matters: the same period unswitched ends elsewhere
    a, b = _commands(x, 9)
    x.period_switching(a, b, j, None)
    y.period(b, None)
    assert not np.array_equal(x.plant.snapshot().q, y.plant.snapshot().q)


def test_an_estop_at_the_switch_holds_the_legs_measured_there():
    x, y = _pair()
    a, _ = _commands(x, 0)
    estop = LegCommand(a.length_ref, ZERO, ZERO, mode="estop")
    x.period_switching(a, estop, 3, None)
    _readable_period(y, a, a, 5, substeps=3)  # the first three substeps, on ``a``
    assert x.drive == "estop"
    np.testing.assert_array_equal(x._hold_legs, y.plant.leg_lengths)


def test_a_bad_switch_is_refused_and_changes_nothing():
    x, y = _pair()
    a, b = _commands(x, 0)
    for bad in (-1, 6, 2.0, True, None):
        with pytest.raises(LowerError):
            x.period_switching(a, b, bad, None)
    with pytest.raises(LowerError):
        x.period_switching(a, "run", 2, None)
    _same(x, y)


def test_a_period_run_substep_by_substep_is_the_switched_period_to_the_bit():
    x, y = _pair()
    for k in range(3):
        a, b = _commands(x, k)
        y.measure()
        mx = x.period_switching(a, b, 3, None)
        y.begin_period(None)
        for end in (1, 2, 3):  # a lower computer stepping each substep at its start
            y.run_substeps(a, end)
        y.run_substeps(b, 5)
        my = y.end_period()
        _same(x, y)
        np.testing.assert_array_equal(mx.wrench_raw, my.wrench_raw)


def test_a_period_in_parts_is_run_in_order_and_ended_only_when_whole():
    x, y = _pair()
    a, _ = _commands(x, 0)
    with pytest.raises(LowerError):
        x.run_substeps(a, 2)  # no period begun
    x.begin_period(None)
    x.run_substeps(a, 2)
    with pytest.raises(LowerError):
        x.end_period()  # three substeps not run
    for bad in (1, 6, 2.5):
        with pytest.raises(LowerError):
            x.run_substeps(a, bad)
    x.run_substeps(a, 5)
    x.end_period()
    y.period(a, None)
    _same(x, y)
