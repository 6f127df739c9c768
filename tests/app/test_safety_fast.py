"""The compiled fast path of app/lower/safety.py against the plain definitions of the checks.

The reference functions below are the numpy definitions the gate had before the fast path
(with the one fix that an unconvertible input, e.g. a string, is a non-finite command rather
than a crash). The fast path may only ever answer "no fault", and only where they do too.
"""

import math

import numpy as np
import pytest

from app.lower import safety
from app.lower.safety import (
    GateLimits,
    SafetyParams,
    gate_violation,
    state_violation,
    substep_violation,
)
from robot.geometry import StewartGeometry

G = StewartGeometry()
LIM = GateLimits.for_geometry(G, SafetyParams())
ZERO6 = np.zeros(6)


# -- the plain definitions ------------------------------------------------------------------
def ref_vec6(a):
    if type(a) is not np.ndarray or a.dtype != np.float64:
        try:
            a = np.asarray(a, dtype=float)
        except (TypeError, ValueError, OverflowError):
            return None
    return a if a.shape == (6,) else None


def ref_gate(lim, u, l_d, ld_dot):
    u, l_d, ld_dot = ref_vec6(u), ref_vec6(l_d), ref_vec6(ld_dot)
    if u is None or l_d is None or ld_dot is None:
        return "gate_non_finite"
    if not math.isfinite(u.sum() + l_d.sum() + ld_dot.sum()):
        return "gate_non_finite"
    if (l_d < lim.length_min).any() or (l_d > lim.length_max).any():
        return "gate_stroke"
    if abs(ld_dot).max() > lim.max_speed:
        return "gate_speed"
    if abs(u).max() > lim.max_force:
        return "gate_force"
    return None


def ref_state(lim, x, x_dot):
    x, x_dot = ref_vec6(x), ref_vec6(x_dot)
    if x is None or x_dot is None or not math.isfinite(x.sum() + x_dot.sum()):
        return "state_non_finite"
    if (x < lim.length_min).any() or (x > lim.length_max).any():
        return "leg_end_stop"
    if abs(x_dot).max() > lim.max_speed:
        return "leg_overspeed"
    return None


def ref_substep(lim, x, x_dot, u, l_d, ld_dot):
    bad = ref_state(lim, x, x_dot) or ref_gate(lim, ZERO6, l_d, ld_dot)
    if bad is None and u is not None:
        bad = ref_gate(lim, u, l_d, ld_dot)
    return bad


# -- random inputs --------------------------------------------------------------------------
def _finite_bounds(lim, kind):
    """(lo, hi) per element for a slot of this kind, finite stand-ins where a limit is not."""
    cap = 1.0  # wide, finite, for infinite or NaN limits
    if kind == "length":
        lo = np.broadcast_to(np.asarray(lim.length_min, dtype=float), (6,))
        hi = np.broadcast_to(np.asarray(lim.length_max, dtype=float), (6,))
        lo = np.where(np.isfinite(lo), np.maximum(lo, -1e300), -cap)
        hi = np.where(np.isfinite(hi), np.minimum(hi, 1e300), cap)
        return lo, hi
    v = float(lim.max_speed if kind == "rate" else lim.max_force)
    v = min(abs(v), 1e300) if math.isfinite(v) else cap
    return np.full(6, -v), np.full(6, v)


def _slot(rng, lim, kind):
    """One argument: mostly a valid (6,) float64 array inside its limits, sometimes a
    violation, a boundary value, a non-finite or huge element, or another type or shape."""
    lo, hi = _finite_bounds(lim, kind)
    a = rng.uniform(lo, hi)
    r = rng.random()
    if r < 0.55:
        return a
    i = rng.integers(6)
    if r < 0.63:  # exactly on a bound (inside) or one ulp beyond it (outside)
        a[i] = lo[i] if rng.random() < 0.5 else hi[i]
        if rng.random() < 0.5:
            a[i] = np.nextafter(a[i], -np.inf if a[i] == lo[i] else np.inf)
        return a
    if r < 0.70:  # clearly outside
        a[i] = hi[i] + rng.uniform(0.0, 1.0) * (hi[i] - lo[i] + 1.0)
        a[i] *= rng.choice([-1.0, 1.0]) if kind != "length" else 1.0
        return a
    if r < 0.80:
        a[i] = rng.choice([np.nan, np.inf, -np.inf])
        return a
    if r < 0.85:  # finite but huge: the definitions sum, so this may overflow
        a[i] = rng.choice([1e308, -1e308, 1e200, 1.7e308])
        if rng.random() < 0.5:
            a[(i + 1) % 6] = a[i]
        return a
    odd = [
        lambda: a.tolist(),
        lambda: tuple(a),
        lambda: a[:5].copy(),
        lambda: a.reshape(6, 1),
        lambda: np.r_[a, 0.0][::-1][::-1][:6],  # a view
        lambda: np.repeat(a, 2)[::2],  # non-contiguous
        lambda: _readonly(a),
        lambda: a.astype(np.float32),
        lambda: np.round(a).astype(np.int64),
        lambda: a.astype(">f8"),
        lambda: float(a[0]),
        lambda: "abc",
        lambda: [str(v) for v in a],  # numeric strings convert
        lambda: ["x"] * 6,
        lambda: None,
        lambda: [1.0, 2.0, [3.0]],
        lambda: np.array([]),
    ]
    return odd[rng.integers(len(odd))]()


def _readonly(a):
    a = a.copy()
    a.setflags(write=False)
    return a


def _limits_variants():
    lo, hi = np.asarray(LIM.length_min), np.asarray(LIM.length_max)
    lo_nan = lo.copy()
    lo_nan[3] = np.nan
    return [
        LIM,
        GateLimits(lo, hi, math.inf, math.inf),
        GateLimits(np.full(6, -math.inf), np.full(6, math.inf), 1e308, 1e308),
        GateLimits(lo_nan, hi, LIM.max_force, LIM.max_speed),
        GateLimits(float(lo.min()), float(hi.max()), LIM.max_force, LIM.max_speed),
        GateLimits(lo, hi, -1.0, LIM.max_speed),
        GateLimits(lo, hi, math.nan, LIM.max_speed),
        GateLimits(lo, hi, LIM.max_force, math.nan),
        GateLimits(list(lo), list(hi), 3000, 1),
    ]


@pytest.mark.parametrize("k", range(len(_limits_variants())))
def test_checks_equal_the_plain_definitions_on_random_inputs(k):
    lim = _limits_variants()[k]
    rng = np.random.default_rng(100 + k)
    seen = {}
    with np.errstate(all="ignore"):
        for _ in range(1500):
            x, l_d = _slot(rng, lim, "length"), _slot(rng, lim, "length")
            x_dot, ld_dot = _slot(rng, lim, "rate"), _slot(rng, lim, "rate")
            u = _slot(rng, lim, "force")
            expect = ref_gate(lim, u, l_d, ld_dot)
            assert gate_violation(lim, u, l_d, ld_dot) == expect
            assert state_violation(lim, x, x_dot) == ref_state(lim, x, x_dot)
            assert substep_violation(lim, x, x_dot, None, l_d, ld_dot) == ref_substep(
                lim, x, x_dot, None, l_d, ld_dot
            )
            both = ref_substep(lim, x, x_dot, u, l_d, ld_dot)
            assert substep_violation(lim, x, x_dot, u, l_d, ld_dot) == both
            seen[expect] = seen.get(expect, 0) + 1
            seen[both] = seen.get(both, 0) + 1
    if k == 0:  # the real limits: every outcome of both checks occurs
        names = {None, "gate_non_finite", "gate_stroke", "gate_speed", "gate_force"}
        names |= {"state_non_finite", "leg_end_stop", "leg_overspeed"}
        assert names <= set(seen), seen


def test_fast_kernel_is_exactly_the_closed_box_on_float_arrays():
    """True iff every length is in [lo, hi], every rate in [-v, v], every force in [-f, f]."""
    rng = np.random.default_rng(7)
    b = LIM._bounds
    lo, hi, v, f = b[:6], b[6:12], b[12], b[13]
    for _ in range(3000):
        args = [_slot(rng, LIM, kind) for kind in ("length", "rate", "length", "rate", "force")]
        if not all(type(a) is np.ndarray and a.dtype == np.float64 for a in args):
            continue
        if not all(a.ndim == 1 and a.dtype.isnative for a in args):
            continue
        x, x_dot, l_d, ld_dot, u = args
        box = all(a.shape == (6,) for a in args) and bool(
            np.all((lo <= x) & (x <= hi) & (lo <= l_d) & (l_d <= hi))
            and np.all((-v <= x_dot) & (x_dot <= v) & (-v <= ld_dot) & (ld_dot <= v))
            and np.all((-f <= u) & (u <= f))
        )
        assert safety.all_inside_kernel(b, x, x_dot, l_d, ld_dot, u) == box


@pytest.mark.parametrize(
    "slot, value, expect",
    [
        ("u", 3000.0, None),  # on the force limit: allowed
        ("u", -3000.0, None),
        ("u", np.nextafter(3000.0, np.inf), "gate_force"),
        ("rate", "v", None),
        ("rate", "-v+", "gate_speed"),
        ("length", "lo", None),
        ("length", "hi", None),
        ("length", "lo-", "gate_stroke"),
        ("length", "hi+", "gate_stroke"),
        ("u", np.nan, "gate_non_finite"),
        ("rate", -np.inf, "gate_non_finite"),
        ("length", np.inf, "gate_non_finite"),
        ("u", 1.7e308, "gate_force"),  # huge but its sums stay finite
    ],
)
def test_gate_boundaries_are_inclusive_and_one_ulp_beyond_is_a_fault(slot, value, expect):
    u, l_d, ld_dot = np.full(6, 100.0), np.array(G.home_leg_lengths), np.zeros(6)
    v = LIM.max_speed
    named = {
        "v": v,
        "-v+": np.nextafter(-v, -np.inf),
        "lo": LIM.length_min[4],
        "hi": LIM.length_max[4],
        "lo-": np.nextafter(LIM.length_min[4], -np.inf),
        "hi+": np.nextafter(LIM.length_max[4], np.inf),
    }
    target = {"u": u, "rate": ld_dot, "length": l_d}[slot]
    target[4] = named.get(value, value) if isinstance(value, str) else value
    assert gate_violation(LIM, u, l_d, ld_dot) == expect == ref_gate(LIM, u, l_d, ld_dot)


def test_precedence_state_then_reference_then_forces():
    home, z = np.array(G.home_leg_lengths), np.zeros(6)
    bad_x = home.copy()
    bad_x[0] = LIM.length_max[0] + 1e-3
    bad_l = home.copy()
    bad_l[1] = np.nan
    bad_u = np.full(6, 1e4)
    assert substep_violation(LIM, bad_x, z, bad_u, bad_l, z) == "leg_end_stop"
    assert substep_violation(LIM, home, z, bad_u, bad_l, z) == "gate_non_finite"
    assert substep_violation(LIM, home, z, bad_u, home, np.full(6, 1.0)) == "gate_speed"
    assert substep_violation(LIM, home, z, bad_u, home, z) == "gate_force"
    assert substep_violation(LIM, home, z, None, home, z) is None
    # a non-finite force with a reference out of the stroke: the reference is named first
    stroke = home.copy()
    stroke[2] = LIM.length_max[2] + 1e-3
    nan_u = np.full(6, np.nan)
    assert substep_violation(LIM, home, z, nan_u, stroke, z) == "gate_stroke"
    assert gate_violation(LIM, nan_u, stroke, z) == "gate_non_finite"  # alone: finiteness first


def test_unconvertible_inputs_are_non_finite_faults_not_crashes():
    home, z = np.array(G.home_leg_lengths), np.zeros(6)
    for bad in ("abc", None, ["x"] * 6, [1.0, [2.0]], object(), 10**400):
        assert gate_violation(LIM, bad, home, z) == "gate_non_finite"
        assert gate_violation(LIM, z, bad, z) == "gate_non_finite"
        assert state_violation(LIM, bad, z) == "state_non_finite"
        assert state_violation(LIM, home, bad) == "state_non_finite"
        if bad is not None:  # u=None means "no forces to check yet"
            assert substep_violation(LIM, home, z, bad, home, z) == "gate_non_finite"
        assert substep_violation(LIM, bad, z, None, home, z) == "state_non_finite"
    assert gate_violation(LIM, [100.0] * 6, list(home), (0.0,) * 6) is None  # sequences work


def test_limits_are_frozen_copies_so_later_edits_cannot_loosen_the_gate():
    lo, hi = np.asarray(LIM.length_min).copy(), np.asarray(LIM.length_max).copy()
    lim = GateLimits(lo, hi, LIM.max_force, LIM.max_speed)
    home, z = np.array(G.home_leg_lengths), np.zeros(6)
    out = home.copy()
    out[0] = hi[0] + 1e-3
    hi[:] = 10.0  # the caller's array, not the limits'
    assert gate_violation(lim, z, out, z) == "gate_stroke"
    assert not lim.length_max.flags.writeable
    np.testing.assert_array_equal(lim.length_max, LIM.length_max)
