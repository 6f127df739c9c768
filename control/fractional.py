"""Caputo fractional numerics for the admittance law, O(1) per step, accuracy that does not decay.

Solves, per axis and vectorised over the axes (arrays of shape (n_axes,)),

    M D^beta x + K_D(t) D^gamma x + K_P x = Q(t),   1 < beta <= 2,  0 < gamma <= 1,

with Caputo derivatives from t = 0, a given initial state (x(0), x'(0)) and K_D allowed to
change every tick (variable damping). Outputs x, x' and x''.

Method (and why)
----------------
* v = x' is a state next to x, so D^beta x = D^(beta-1) v; both fractional terms are Caputo
  derivatives of order a in (0, 1] of a piecewise-linear function (v resp. x): L1-type product
  integration, i.e. the *exact* Caputo derivative of the piecewise-linear interpolant.
* The equation is imposed at the midpoint of each step, with x' integrated by the trapezoidal
  rule and K_P x averaged. Imposing it at t_n instead acts as a half-step input delay. For
  a -> 1 the local L1 weight tends to 1/h and the history weights to 0, so beta = 2 and/or
  gamma = 1 reduce exactly to the trapezoidal rule (2nd order, A-stable) on M x'' + K_D x' +
  K_P x = Q.
* The history part of the L1 sum is kept as a sum of exponentials (fast L1, Jiang, Zhang,
  Zhang & Zhang 2017): t^-a / Gamma(1-a) ~ sum_j w_j(a) exp(-s_j t) on [h_sub/2, t_max];
  each exponential's memory obeys an exact one-step recurrence, so a step costs O(N) with N
  fixed (71), whatever the elapsed time, and the error does not grow with time.
* The SOE here departs from Jiang et al.'s Gauss-Jacobi/Gauss-Legendre construction: it uses
  t^-a / Gamma(1-a) = sin(pi a)/pi * int_0^inf exp(-t s) s^(a-1) ds, the substitution
  s = sigma * exp(u - exp(-u)) (McLean 2018, "Exponential sum approximations for t^-beta")
  and the trapezoidal rule in u, whose tail below the first node is lumped into a node at
  s = 0. The nodes s_j then do not depend on a, only the weights do: the memory states
  g_j(t) = int_0^t exp(-s_j (t - tau)) u'(tau) dtau are order-independent, so beta and gamma
  can be retuned live by swapping weights, keeping the exact history, and one set of nodes
  serves both terms. Relative kernel error < 1e-9 for every a in [1e-6, 1) over
  [h_sub/2, t_max] (tested), with N = 71 nodes for h = 5 ms, t_max = 24 h (Jiang et al.'s
  construction needs more nodes, and different ones per order).
* Each 5 ms tick is split into `substeps` (1 or 2, default 2) internal midpoint steps with Q
  and K_D held. The step response of a fractional law starts like t^beta, which a linear v
  resolves poorly on the first step: error 2.2e-4 of the final value at t = h with one
  substep, 1.9e-5 with two (benchmarks/fvdac.py). Both substeps are solved in closed form
  per axis, with one memory matrix product and one memory update per tick.
* Cost (benchmarks/fvdac.py, this 2-core machine): one 6-axis tick ~16 us median, the same
  after 1 h of simulated time (the arrays have fixed size; nothing grows). A plain
  Grunwald-Letnikov sum over the full history costs O(n) per tick and is first order
  (8e-4 here); with a short memory window it drifts instead.

Input convention: the Q (and K_D) passed to a tick are held constant over that tick's
interval (t_n, t_n + h] (zero-order hold of the newest sample). The x'' output is the mean
acceleration over the last substep.

Memory and retuning
-------------------
The state holds z = [x, x'], x'' and the memory `hist` of shape (2, n_axes, N): row 0 for v
(the beta term), row 1 for x (the gamma term). `retune(plan, beta=..., gamma=..., mass=...,
stiffness=...)` returns a plan on the same nodes and leaves the state alone: after it,
D^beta' is the Caputo derivative of the true past trajectory; x and x' are continuous, x''
may jump (a step of K_P is a step of the restoring force K_P x, to which the fractional rate
responds like t^(beta-1): continuous but fast; ramp K_P if that matters).
`restart_memory(state)` instead moves the Caputo lower terminal to now (memory forgotten,
the current x, x' become the initial conditions). Beyond t_max the kernel of the oldest
history loses relative accuracy gradually (default t_max = 24 h; the console soaks 1 h).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from control.errors import ParameterError
from control.mittag_leffler import mittag_leffler

__all__ = [
    "FractionalPlan",
    "FractionalState",
    "SoeKernel",
    "fractional_step",
    "fractional_step_numpy",
    "initial_state",
    "make_plan",
    "mittag_leffler",
    "restart_memory",
    "retune",
]

_DU = 0.4  # trapezoidal step in the substituted variable u
_U_MIN = -3.0  # first node; below it s < sigma * e^-23, lumped into the s = 0 node


def _check_order(name: str, a: float, lo: float, hi: float) -> float:
    a = float(a)
    if not (math.isfinite(a) and lo < a <= hi):
        raise ParameterError(f"{name} = {a!r} must lie in ({lo}, {hi}]")
    return a


@dataclass(frozen=True, eq=False)
class SoeKernel:
    """Order-independent sum-of-exponentials nodes for t^-a / Gamma(1-a) on [t_min, t_max] [s].

    `weights(a)` gives w (N,) with sum_j w_j exp(-nodes_j t) ~ t^-a / Gamma(1-a).
    nodes [1/s], nodes[0] = 0 carries the lumped tail of the quadrature.
    """

    t_min: float
    t_max: float
    nodes: np.ndarray = field(init=False, repr=False)
    _u: np.ndarray = field(init=False, repr=False)
    _log_s: np.ndarray = field(init=False, repr=False)
    _tail_u: np.ndarray = field(init=False, repr=False)
    _tail_log_s: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.t_min) and math.isfinite(self.t_max)):
            raise ParameterError("SOE interval must be finite")
        if not 0.0 < self.t_min < self.t_max:
            raise ParameterError(f"need 0 < t_min < t_max, got {self.t_min}, {self.t_max}")
        log_sigma = math.log(0.05 / self.t_max)
        u_max = math.log(40.0 / self.t_min) - log_sigma
        u = np.arange(_U_MIN, u_max + _DU / 2, _DU)
        tail_u = _U_MIN - _DU * np.arange(1, int(60 / _DU))
        log_s = log_sigma + u - np.exp(-u)
        tail_log_s = log_sigma + tail_u - np.exp(-tail_u)
        nodes = np.concatenate([[0.0], np.exp(log_s)])
        nodes.flags.writeable = False
        for name, value in [
            ("nodes", nodes),
            ("_u", u),
            ("_log_s", log_s),
            ("_tail_u", tail_u),
            ("_tail_log_s", tail_log_s),
        ]:
            object.__setattr__(self, name, value)

    def weights(self, a: float) -> np.ndarray:
        """Weights (N,) for order a in (0, 1]; all zero at a = 1 (the kernel vanishes)."""
        a = _check_order("a", a, 0.0, 1.0)
        if a == 1.0:
            return np.zeros_like(self.nodes)
        c = math.sin(math.pi * a) / math.pi * _DU
        w = c * np.exp(a * self._log_s) * (1.0 + np.exp(-self._u))
        w0 = c * np.sum(np.exp(a * self._tail_log_s) * (1.0 + np.exp(-self._tail_u)))
        return np.concatenate([[w0], w])


@dataclass(frozen=True, eq=False)
class FractionalPlan:
    """Precomputed coefficients of M D^beta x + K_D D^gamma x + K_P x = Q. Build with make_plan.

    mass M (n_axes,) [N*s^beta/m or N*m*s^beta/rad], stiffness K_P (n_axes,) [N/m or N*m/rad],
    h tick [s], substeps per tick, t_max SOE design horizon [s]. K_D and Q come per tick.
    """

    mass: np.ndarray
    stiffness: np.ndarray
    beta: float
    gamma: float
    h: float
    substeps: int
    t_max: float
    kernel: SoeKernel = field(repr=False)
    w_hist: np.ndarray = field(init=False, repr=False)  # (2, N, m) memory weights, substep i
    decay_tick: np.ndarray = field(init=False, repr=False)  # (N,) exp(-s h)
    feed: np.ndarray = field(init=False, repr=False)  # (2, m+1, N) memory gain of (v, dv_i)
    advance: np.ndarray = field(init=False, repr=False)  # (2, m+1): (x, v) gain of (v, dv_i)
    k_lin: np.ndarray = field(init=False, repr=False)  # (m+1, n): per-tick rows = K_D k + c
    c_lin: np.ndarray = field(init=False, repr=False)  # (m+1, n)
    m_col: np.ndarray = field(init=False, repr=False)  # (n, 1) mass
    inv_hs: np.ndarray = field(init=False, repr=False)  # (n,) 1 / substep
    ones: np.ndarray = field(init=False, repr=False)  # (n,)

    def __post_init__(self) -> None:
        """Closed forms of the m = 1 or 2 midpoint substeps (derivation in the comments)."""
        m = self.substeps
        hs, hs2 = self.h / m, self.h / (2 * m)
        s = self.kernel.nodes
        d = np.exp(-s * hs)
        # c_j = (1 - exp(-s hs)) / (s hs): memory gained from a unit increment over a substep
        c = np.ones_like(s)
        pos = s > 0
        c[pos] = -np.expm1(-s[pos] * hs) / (s[pos] * hs)
        powers = d[None, :] ** np.arange(m)[:, None]  # (m, N): d^i
        w_hist = np.empty((2, s.size, m))
        kappa, local = [], []
        for k, a in enumerate((self.beta - 1.0, self.gamma)):
            wt = self.kernel.weights(a) * np.exp(-s * hs / 2)  # kernel seen from the midpoint
            w_hist[k] = (wt[None, :] * powers).T
            kappa.append(float(np.sum(c * wt)))  # memory of the previous substep, this tick
            local.append((hs / 2) ** (1.0 - a) / (math.gamma(2.0 - a) * hs))
        (lv, lx), (kv, kx) = local, kappa
        M, KP = self.mass, self.stiffness
        # Substep: M (hv + lv dv) + K_D (hx + lx dx) + K_P (x + dx/2) = Q, dx = hs v + hs2 dv
        #   -> dv den = R - (M hv + K_D hx),  R = Q - K_P x - A v,
        #      den = K_D lx hs2 + M lv + K_P hs/4,  A = K_D lx hs + K_P hs2.
        # Second substep (m = 2) with v1 = v + dv0, x1 = x + dx0 and this tick's memory
        # hv1 += kv dv0, hx1 += kx dx0:
        #   dv1 den = R - k1 - B v - C dv0,  B = K_D kx hs + K_P hs,
        #                                    C = K_D (lx hs + kx hs2) + M kv + K_P hs.
        k_rows = [lx * hs, lx * hs2] + ([kx * hs, lx * hs + kx * hs2] if m == 2 else [])
        c_rows = [KP * hs2, M * lv + KP * (hs / 4)] + (
            [KP * hs, M * kv + KP * hs] if m == 2 else []
        )
        n = M.size
        if m == 1:
            feed = np.stack([[0 * c, c], [hs * c, hs2 * c]])
            advance = np.array([[hs, hs2], [0.0, 1.0]])
        else:  # dx0 = hs v + hs2 dv0, dx1 = hs v + hs dv0 + hs2 dv1; memory d c then c
            f0, f1 = d * c, c
            feed = np.stack([[0 * c, f0, f1], [hs * (f0 + f1), hs2 * f0 + hs * f1, hs2 * f1]])
            advance = np.array([[2 * hs, hs2 + hs, hs2], [0.0, 1.0, 1.0]])
        setf = functools.partial(object.__setattr__, self)
        setf("w_hist", w_hist)
        setf("decay_tick", d**m)
        setf("feed", feed)
        setf("advance", advance)
        setf("k_lin", np.array([np.full(n, k) for k in k_rows]))
        setf("c_lin", np.array([np.broadcast_to(r, (n,)) for r in c_rows]))
        setf("m_col", M[:, None].copy())
        setf("inv_hs", np.full(n, 1.0 / hs))
        setf("ones", np.ones(n))

    @property
    def n_nodes(self) -> int:
        return self.kernel.nodes.size

    @property
    def n_axes(self) -> int:
        return self.mass.size


def _axis_array(name: str, value, n_axes: int | None, positive: bool) -> np.ndarray:
    arr = np.array(value, dtype=float).reshape(-1) if np.ndim(value) else np.array([value], float)
    if n_axes is not None and arr.size == 1:
        arr = np.full(n_axes, arr[0])
    if n_axes is not None and arr.shape != (n_axes,):
        raise ParameterError(f"{name} must have shape ({n_axes},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ParameterError(f"{name} must be finite")
    if positive and not (arr > 0).all():
        raise ParameterError(f"{name} must be > 0")
    if not (arr >= 0).all():
        raise ParameterError(f"{name} must be >= 0")
    arr.flags.writeable = False
    return arr


def make_plan(
    mass,
    stiffness,
    beta: float,
    gamma: float,
    h: float = 0.005,
    substeps: int = 2,
    t_max: float = 86400.0,
) -> FractionalPlan:
    """Plan for M D^beta x + K_D D^gamma x + K_P x = Q; beta in (1, 2], gamma in (0, 1].

    mass > 0 and stiffness >= 0 are (n_axes,) arrays (or scalars for one axis) [SI];
    h tick [s]; t_max the horizon [s] over which the memory kernel is accurate.
    """
    beta = _check_order("beta", beta, 1.0, 2.0)
    gamma = _check_order("gamma", gamma, 0.0, 1.0)
    h = float(h)
    if not (math.isfinite(h) and h > 0):
        raise ParameterError(f"h = {h!r} must be finite and > 0")
    if isinstance(substeps, bool) or substeps not in (1, 2):
        raise ParameterError(f"substeps = {substeps!r} must be 1 or 2")
    if not (math.isfinite(t_max) and t_max > 10 * h):
        raise ParameterError(f"t_max = {t_max!r} must be finite and > 10 h")
    mass = _axis_array("mass", mass, None, positive=True)
    stiffness = _axis_array("stiffness", stiffness, mass.size, positive=False)
    kernel = SoeKernel(h / substeps / 2, float(t_max))
    return FractionalPlan(mass, stiffness, beta, gamma, h, int(substeps), float(t_max), kernel)


def retune(
    plan: FractionalPlan,
    *,
    mass=None,
    stiffness=None,
    beta: float | None = None,
    gamma: float | None = None,
) -> FractionalPlan:
    """New coefficients and/or orders on the same nodes, so any state's memory stays valid.

    The memory is kept as is (see the module docstring): x and x' are continuous.
    """
    beta = plan.beta if beta is None else _check_order("beta", beta, 1.0, 2.0)
    gamma = plan.gamma if gamma is None else _check_order("gamma", gamma, 0.0, 1.0)
    n = plan.n_axes
    mass = plan.mass if mass is None else _axis_array("mass", mass, n, positive=True)
    stiffness = (
        plan.stiffness if stiffness is None else _axis_array("stiffness", stiffness, n, False)
    )
    return FractionalPlan(
        mass, stiffness, beta, gamma, plan.h, plan.substeps, plan.t_max, plan.kernel
    )


class FractionalState(NamedTuple):
    """z = [x, x'] (2, n_axes) [m or rad, /s]; acc = x'' (n_axes,) [/s^2] (mean over the last
    substep); hist (2, n_axes, N) exponential memories of v' and x'; steps = ticks since 0."""

    z: np.ndarray
    acc: np.ndarray
    hist: np.ndarray
    steps: int

    @property
    def x(self) -> np.ndarray:
        return self.z[0]

    @property
    def v(self) -> np.ndarray:
        return self.z[1]


def initial_state(plan: FractionalPlan, x0=None, v0=None) -> FractionalState:
    """State at t = 0 with x(0) = x0, x'(0) = v0 ((n_axes,), default zero), no history (Caputo)."""
    n = plan.n_axes
    x = np.zeros(n) if x0 is None else np.array(x0, dtype=float).reshape(-1)
    v = np.zeros(n) if v0 is None else np.array(v0, dtype=float).reshape(-1)
    if x.shape != (n,) or v.shape != (n,):
        raise ParameterError(f"x0 and v0 must have shape ({n},)")
    if not (np.isfinite(x).all() and np.isfinite(v).all()):
        raise ParameterError("initial state must be finite")
    return FractionalState(np.stack([x, v]), np.zeros(n), np.zeros((2, n, plan.n_nodes)), 0)


def restart_memory(state: FractionalState) -> FractionalState:
    """Move the Caputo lower terminal to now: history forgotten, x and x' kept."""
    return state._replace(hist=np.zeros_like(state.hist))


def fractional_step(
    plan: FractionalPlan, state: FractionalState, damping: np.ndarray, force: np.ndarray
) -> FractionalState:
    """Advance one tick h. damping K_D >= 0 [N*s^gamma/m or N*m*s^gamma/rad] and force Q
    [N or N*m], both (n_axes,) float arrays, are held over the tick. Hot path: no validation
    here. Compiled (:func:`_step_kernel`, ~2 us against ~14 us for
    :func:`fractional_step_numpy`, which it equals to round-off)."""
    z, acc, hist = np.empty_like(state.z), np.empty(plan.n_axes), np.empty_like(state.hist)
    _step_kernel(
        state.z, state.hist, damping, force, plan.w_hist, plan.m_col, plan.k_lin, plan.c_lin,
        plan.ones, plan.stiffness, plan.inv_hs, plan.decay_tick, plan.feed, plan.advance,
        z, acc, hist,
    )  # fmt: skip
    return FractionalState(z, acc, hist, state.steps + 1)


@njit(cache=True, nogil=True)
def _step_kernel(z, hist, damping, force, w_hist, m_col, k_lin, c_lin, ones, stiffness, inv_hs,
                 decay_tick, feed, advance, z_out, acc_out, hist_out):  # fmt: skip
    """:func:`fractional_step_numpy`'s arithmetic axis by axis, into z_out (2, n), acc_out
    (n,) and hist_out (2, n, N); the number of substeps m is w_hist.shape[2] (1 or 2)."""
    n, n_nodes, m = z.shape[1], decay_tick.shape[0], w_hist.shape[2]
    ys = np.empty(m + 1)
    known = np.empty(m)
    for i in range(n):
        x, v, kd = z[0, i], z[1, i], damping[i]
        for j in range(m):  # memory terms seen by substep j: M hv_j + K_D hx_j
            hv = 0.0
            hx = 0.0
            for k in range(n_nodes):
                hv += hist[0, i, k] * w_hist[0, k, j]
                hx += hist[1, i, k] * w_hist[1, k, j]
            known[j] = m_col[i, 0] * hv + kd * hx
        inv_den = ones[i] / (kd * k_lin[1, i] + c_lin[1, i])
        resid = force[i] - stiffness[i] * x - (kd * k_lin[0, i] + c_lin[0, i]) * v
        dv = (resid - known[0]) * inv_den
        ys[0], ys[1] = v, dv
        if m == 2:
            lin2, lin3 = kd * k_lin[2, i] + c_lin[2, i], kd * k_lin[3, i] + c_lin[3, i]
            dv = (resid - known[1] - lin2 * v - lin3 * dv) * inv_den
            ys[2] = dv
        acc_out[i] = dv * inv_hs[i]
        for r in range(2):
            zr = z[r, i]
            for j in range(m + 1):
                zr += advance[r, j] * ys[j]
            z_out[r, i] = zr
            for k in range(n_nodes):
                fed = 0.0
                for j in range(m + 1):
                    fed += ys[j] * feed[r, j, k]
                hist_out[r, i, k] = hist[r, i, k] * decay_tick[k] + fed


def fractional_step_numpy(
    plan: FractionalPlan, state: FractionalState, damping: np.ndarray, force: np.ndarray
) -> FractionalState:
    """Advance one tick h. damping K_D >= 0 [N*s^gamma/m or N*m*s^gamma/rad] and force Q
    [N or N*m], both (n_axes,), are held over the tick. The numpy formulation, the reference
    :func:`fractional_step` is tested against."""
    x, v = state.z
    mem = state.hist @ plan.w_hist  # (2, n_axes, m): memory terms seen by each substep
    known = plan.m_col * mem[0] + damping[:, None] * mem[1]  # M hv_i + K_D hx_i
    lin = damping * plan.k_lin + plan.c_lin  # rows A, den (, B, C)
    inv_den = plan.ones / lin[1]
    resid = force - plan.stiffness * x - lin[0] * v
    dv0 = (resid - known[:, 0]) * inv_den
    if plan.substeps == 1:
        ys = np.array((v, dv0))
        acc = dv0 * plan.inv_hs
    else:
        dv1 = (resid - known[:, 1] - lin[2] * v - lin[3] * dv0) * inv_den
        ys = np.array((v, dv0, dv1))
        acc = dv1 * plan.inv_hs
    hist = state.hist * plan.decay_tick + ys.T @ plan.feed
    return FractionalState(state.z + plan.advance @ ys, acc, hist, state.steps + 1)
