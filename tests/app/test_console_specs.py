"""Server-side validation of every operator control: crafted values are refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.console.specs import (
    PARAMS,
    ConsoleInputError,
    DragSpring,
    Interval,
    check_relations,
    params_view,
    same_value,
)
from app.upper.messages import Snapshot

CRAFTED = (math.nan, math.inf, -math.inf, "1.5", b"1", None, True, [1.0], {"v": 1})


def _good(spec):
    return spec.default


def _bad_values(spec):
    """Values each control must refuse, beyond the generic crafted ones."""
    if spec.shape == "scalar":
        iv = spec.interval
        out = [iv.hi * 10 + 1, iv.lo - 1, 1e300, -1e300]
        if iv.lo_open:
            out.append(iv.lo)
        if iv.hi_open:
            out.append(iv.hi)
        return out + list(CRAFTED)
    if spec.shape == "axes":
        d = list(spec.default)
        out = []
        for k in range(6):
            for v in (math.nan, math.inf, 1e9, -1e9, "2"):
                bad = list(d)
                bad[k] = v
                out.append(tuple(bad))
        return [*out, tuple(d[:5]), (*d, 1.0), "abcdef", None, 5.0]
    if spec.shape == "choice":
        return ["", "bogus", spec.choices[0].upper(), 1, None, (spec.choices[0],)]
    if spec.shape == "bool":
        return [1, 0, "true", None, math.nan]
    if spec.shape == "mask":
        return [(True,) * 5, (1, 0, 1, 1, 1, 1), "TTTTTT", None, (True,) * 7]
    raise AssertionError(spec.shape)


@pytest.mark.parametrize("spec", PARAMS, ids=lambda s: s.key)
def test_every_control_accepts_its_default_and_refuses_crafted_values(spec):
    assert same_value(spec.parse(_good(spec)), spec.default)
    for bad in _bad_values(spec):
        with pytest.raises(ConsoleInputError):
            spec.parse(bad)


def test_open_interval_bounds_of_the_fractional_orders():
    beta = next(p for p in PARAMS if p.key == "admittance.beta")
    gamma = next(p for p in PARAMS if p.key == "admittance.gamma")
    for v in (1.0, 2.0, 0.999, 2.0001):
        with pytest.raises(ConsoleInputError):
            beta.parse(v)
    for v in (0.0, 1.0, -0.1):
        with pytest.raises(ConsoleInputError):
            gamma.parse(v)
    assert beta.parse(np.float32(1.5)) == pytest.approx(1.5)
    assert gamma.parse(np.int64(0) + 0.25) == 0.25


def test_integer_interval_refuses_fractions_and_returns_int():
    iv = Interval(1, 10, integer=True)
    assert iv.parse("n", 3.0) == 3 and isinstance(iv.parse("n", 3.0), int)
    for v in (2.5, 0, 11, math.nan):
        with pytest.raises(ConsoleInputError):
            iv.parse("n", v)


def test_inertia_bounds_must_stay_ordered():
    current = {"arsmc.m_min": 1.0, "arsmc.m_max": 100.0}
    check_relations("arsmc.m_min", 99.0, current)
    with pytest.raises(ConsoleInputError):
        check_relations("arsmc.m_min", 100.0, current)
    with pytest.raises(ConsoleInputError):
        check_relations("arsmc.m_max", 0.5, current)


def test_commands_carry_the_parsed_value_and_bundle_siblings():
    order = next(p for p in PARAMS if p.key == "controllers.order")
    current = {"controllers.damping": "fixed", "controllers.motion": "arsmc"}
    cmd = order.command("integer", current, client="viser-1")
    assert cmd.kind == "controllers" and cmd.client == "viser-1"
    assert dict(cmd.args) == {"order": "integer", "damping": "fixed", "motion": "arsmc"}
    beta = next(p for p in PARAMS if p.key == "admittance.beta")
    assert dict(beta.command(1.5, {}, None).args) == {"beta": 1.5}


def test_params_view_reads_dotted_and_unique_bare_keys():
    snap = Snapshot(
        scenario="docking",
        params=(("admittance.beta", np.float64(1.3)), ("upsilon", 50), ("mask", [True] * 6)),
    )
    view = params_view(snap)
    assert view["scenario.name"] == "docking"
    assert view["admittance.beta"] == 1.3 and view["arsmc.upsilon"] == 50
    assert view["admittance.mask"] == (True,) * 6


def test_drag_spring_is_a_capped_linear_spring():
    spring = DragSpring(k_force=2.0, k_torque=0.2, max_force=150.0, max_torque=15.0)
    R = np.eye(3)
    w = spring.pull([0.003, 0.0, -0.001], R, [0.0, 0.0, 0.0], R)  # 3 mm, -1 mm
    np.testing.assert_allclose(w, [6.0, 0.0, -2.0, 0.0, 0.0, 0.0], atol=1e-9)
    c, s = math.cos(math.radians(5.0)), math.sin(math.radians(5.0))
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    w = spring.pull([0, 0, 0], Rz, [0, 0, 0], R)  # 5 deg about Z -> 1 N*m
    np.testing.assert_allclose(w, [0, 0, 0, 0, 0, 1.0], atol=1e-9)
    w = spring.pull([1.0, 0, 0], R, [0, 0, 0], R)  # 1 m away: capped at 150 N
    assert np.linalg.norm(w[:3]) == pytest.approx(150.0)
    with pytest.raises(ConsoleInputError):
        DragSpring(k_force=math.nan)
