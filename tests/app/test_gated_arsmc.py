"""app/lower/gated_arsmc.py's fused substep against the general path it short-cuts: the gate's
definitions (app.lower.safety) around control.arsmc.arsmc_step. It may answer OK only where the
general path lets the same forces through, and then with exactly its forces and state."""

import warnings

import numpy as np
import pytest

from app.lower.gated_arsmc import OK, gated_arsmc
from app.lower.safety import GateLimits, SafetyParams, gate_violation, substep_violation
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from control.arsmc import ArsmcParams, ArsmcState, arsmc_step, kernel_gains
from control.errors import ControlError
from robot.geometry import StewartGeometry

G = StewartGeometry()
LIM = GateLimits.for_geometry(G, SafetyParams())
PARAMS = ArsmcParams.paper_defaults()
DT = 1e-3
ZERO6 = np.zeros(6)


def _general(x, x_dot, l_d, ld_dot, l_dd, u_ff, m_hat):
    """(u, s, Mhat) when the general path lets the command through, else None."""
    if substep_violation(LIM, x, x_dot, None, l_d, ld_dot) is not None:
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            u, state, s = arsmc_step(
                PARAMS, ArsmcState(m_hat), x, x_dot, l_d, ld_dot, l_dd, u_ff, DT
            )
    except ControlError:
        return None
    if gate_violation(LIM, u, l_d, ld_dot) is not None:
        return None
    return u, s, state.m_hat


def _inputs(rng):
    mid = 0.5 * (LIM.length_min + LIM.length_max)
    half = 0.5 * (LIM.length_max - LIM.length_min)
    x = mid + half * rng.uniform(-1.05, 1.05, 6)
    l_d = x + rng.normal(scale=2e-3, size=6)
    x_dot = LIM.max_speed * rng.uniform(-1.05, 1.05, 6)
    ld_dot = x_dot + rng.normal(scale=0.01, size=6)
    l_dd = rng.normal(scale=0.5, size=6)
    u_ff = rng.normal(scale=0.6 * LIM.max_force, size=6)
    m_hat = rng.uniform(PARAMS.m_min, PARAMS.m_max, 6)
    arrays = [x, x_dot, l_d, ld_dot, l_dd, u_ff, m_hat]
    if rng.random() < 0.1:
        arrays[int(rng.integers(7))][int(rng.integers(6))] = rng.choice([np.nan, np.inf])
    return arrays


def test_fused_answer_equals_the_general_path():
    rng = np.random.default_rng(31)
    counts = {"ok": 0, "refused": 0}
    for _ in range(6000):
        args = _inputs(rng)
        out = [np.full(6, -1.0) for _ in range(3)]
        status = gated_arsmc(LIM._bounds, *args, ZERO6, *kernel_gains(PARAMS, DT), *out)
        ref = _general(*args)
        assert (status == OK) == (ref is not None), (status, args)
        if ref is None:
            counts["refused"] += 1
            continue
        counts["ok"] += 1
        for got, want in zip(out, ref, strict=True):  # u, s, Mhat: the same arithmetic
            np.testing.assert_array_equal(got, want)
    assert counts["ok"] > 1000 and counts["refused"] > 1000, counts


@pytest.mark.parametrize("t_start", [0.5, 9.0])
def test_loop_with_and_without_the_batched_path_runs_the_same(t_start):
    """A docking stretch (approach, then pins in the holes) with the batched substeps
    (app/lower/substep_kernel.py in StewartPlant.run_steps) and with the general path alone, substep
    by substep: the same plant states, ARSMC state, phase and records to the bit."""
    loops = [DockingLoop(LoopConfig(scenario="docking")) for _ in range(2)]
    loops[1].lower._batched_substeps = lambda *a: (0, None)
    for loop in loops:
        loop.submit(Command.make("run"))
    for _ in range(round(t_start / 0.005) + 100):
        for loop in loops:
            loop.tick()
    a, b = (loop.plant.snapshot() for loop in loops)
    for name in a._fields:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(loops[0].arsmc.state.m_hat, loops[1].arsmc.state.m_hat)
    assert loops[0].faults == loops[1].faults == []
    assert loops[0].phase == loops[1].phase
    ra, rb = (loop.record for loop in loops)
    for name in ra.__dataclass_fields__ if hasattr(ra, "__dataclass_fields__") else ra._fields:
        va, vb = getattr(ra, name), getattr(rb, name)
        if isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb, err_msg=name)
        else:
            assert va == vb, name


@pytest.mark.parametrize("how", ["finite 1", "finite 4", "closure check"])
def test_a_divergence_leaves_the_same_loop_on_both_paths(monkeypatch, how):
    """The plant diverges at the same step on the batched and on the general path (its
    finiteness check fails at the 1st or the 4th substep of a tick, or the loop-closure check
    at the tick's last substep fails and returns to the checkpoint): the same plant state,
    ARSMC state, commanded forces, phase and faults."""
    from dataclasses import replace

    import robot.plant as plant_module

    results = []
    for batched in (True, False):
        loop = DockingLoop(LoopConfig(scenario="docking"))
        if not batched:
            loop.lower._batched_substeps = lambda *a: (0, None)
        loop.submit(Command.make("run"))
        for _ in range(1801):  # 9 s, the pins in the holes; the next tick ends on a check
            loop.tick()
        plant = loop.plant
        if how == "closure check":
            sim = plant.sim
            plant.sim = replace(sim, max_constraint_residual=1e-30)
            loop.tick()
            plant.sim = sim
        else:
            calls, good, at = {"n": 0}, plant_module.closed_chain_step, int(how.split()[1])

            def failing(*args, good=good, calls=calls, at=at):
                calls["n"] += 1
                return False if calls["n"] == at else good(*args)

            monkeypatch.setattr(plant_module, "closed_chain_step", failing)
            loop.tick()
            monkeypatch.setattr(plant_module, "closed_chain_step", good)
        results.append(
            (
                plant.snapshot(),
                loop.arsmc.state.m_hat.copy(),
                loop.lower._u.copy(),
                loop.lower._sliding.copy(),
                [np.array(c) for c in loop.last_command],
                loop.phase,
                list(loop.faults),
            )
        )
    (a, *ra), (b, *rb) = results
    for name in a._fields:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for x, y in zip(ra[:3], rb[:3], strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(ra[3], rb[3], strict=True):
        np.testing.assert_array_equal(x, y)
    assert ra[4:] == rb[4:]
    assert "plant_diverged" in ra[5]
    if how == "closure check":
        assert a.step_count == 9000  # back at the last checked state (step 9000)
