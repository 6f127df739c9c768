"""Adaptive robust sliding-mode control (ARSMC) per leg, paper Eqs. 26-36, vectorised over legs.

Model per leg (Eq. 26), with x = leg length [m] and u = leg force [N], positive extending::

    M x'' = u + Delta,    |Delta + u_ff| <= D          (M > 0 unknown, constant)

``u_ff`` is the nominal-model feed-forward the app passes per tick: the leg-space nominal
bias/gravity force ``n_nom`` (the same nominal model the inverse-dynamics baseline gets, for
a fair comparison) and optionally the off-diagonal inertia coupling ``(M_nom - diag) x_d''``.
Only what the nominal model misses, ``Delta + u_ff``, must be covered by the robust term.

Sign derivation (corrects Eqs. 28 and 31)
-----------------------------------------
e = x_d - x,  s = e' + c e,  w = x_d'' + c e'   (Eq. 28 writes x_d where x_d'' is meant)::

    M s' = M (x_d'' - x'' + c e') = M w - u - Delta

Lyapunov function (Eq. 29) with Mtilde = M - Mhat (so Mtilde' = -Mhat')::

    V  = 1/2 M s^2 + 1/(2 upsilon) Mtilde^2
    V' = s (M w - u - Delta) - (1/upsilon) Mtilde Mhat'

Control law (Eq. 31 with the sign of the robust term corrected, plus the feed-forward)::

    u = Mhat w + k s + eta G(s) + u_ff

    V' = -k s^2 - eta s G(s) - s (Delta + u_ff) + Mtilde (s w - Mhat'/upsilon)

Adaptive law (Eq. 33): Mhat' = upsilon s w cancels the last term, leaving, for G = sgn,
``V' <= -k s^2 - (eta - D)|s| <= -k s^2`` when ``eta >= D``. Eq. 31's ``-eta sgn(s)`` would
give ``+eta |s|``, which no choice of eta can make negative. With the projection of Eq. 35
(Mhat' = 0 at M_max when the rate is > 0, at M_min when it is < 0) the term left over is
``Mtilde s w <= 0`` provided the true M lies in [M_min, M_max], so the bound survives.

With the sigmoid of Eq. 36, G(s) = (1 - e^{-a s})/(1 + e^{-a s}) = tanh(a s / 2) (computed
as tanh: no overflow), ``s G(s) = |s| tanh(a|s|/2)`` and V' <= 0 only outside the boundary
layer where ``k |s| + eta tanh(a |s| / 2) >= D``; s is ultimately bounded by that width.

Discretisation (one call per step dt, the loop's 1 ms substep): u uses the current Mhat; then
``Mhat <- clip(Mhat + dt * upsilon s w, M_min, M_max)``. For an explicit Euler step this clip
is exactly Eq. 35's projection followed by the clip (a rate pushing outward at a bound gives
an increment that the clip removes), so it is implemented as the clip alone.

Units. The paper's gains read in N, mm, s. With x in mm: s [mm/s], w [mm/s^2]. Converted
once to SI (s [m/s], w [m/s^2]): c = 20 1/s (unchanged); k = 2 N/(mm/s) = 2000 N*s/m;
eta = 5 N; a = 10 1/(mm/s) = 1e4 s/m. For Mhat in kg, Mhat' = upsilon s w means
upsilon [kg/s / (mm/s * mm/s^2)] = [kg*s^2/mm^2] = 1e6 [kg*s^2/m^2], so upsilon = 100 ->
1e8 kg*s^2/m^2 (a choice: reading Mhat in the paper's consistent N-mm mass unit, N*s^2/mm =
1000 kg, would give 1e11; reading the gains as SI would give 100). M_min, M_max, Mhat0 are
not in the paper: [1, 200] kg and 10 kg are our choice; the true per-leg effective inertia
(the diagonal of the plant's leg-space mass matrix) is ~73 kg with the nominal payload and
~97 kg with 50 % more, inside the bounds as the projection's guarantee needs.

The adaptation made meaningful (issue 17; :meth:`ArsmcParams.paper_law` is the law as
published). Measured with the paper's law (Upsilon = 100 in those units, 1e8 SI), the
estimate sits at a bound in half of the tracking task's leg-ticks and the tracking error does
not depend on it: holding still, |s| stands at up to ~1.4 mm/s on some legs (the friction
and payload force the nominal model misses, which k s and eta balance), and that standing s
times the noise in w (the reference acceleration FVDAC makes from the sensor noise) is a
random walk of Mhat (each 1 ms step adds upsilon dt s w: 1e5 kg per m^2/s^3 of s w at
upsilon = 1e8). Two changes, both standard:

- Upsilon's reading, from the adaptation's time scale. Near the surface s ~ Mtilde w / k,
  so Mtilde' = -upsilon <w^2> Mtilde / k: the estimate converges with tau = k / (upsilon
  <w^2>). On the leg-space exciting trajectory (app/experiments/adaptation.py: rest-to-rest
  leg steps of up to 2 mm in 0.4 s, RMS x_d'' ~ 0.03 m/s^2, <w^2> ~ 1e-3 m^2/s^4), upsilon =
  1e8 gives tau ~ 20 ms, as fast as the servo itself (1/c = 50 ms), and upsilon = 100 SI
  gives ~6 h. We take upsilon = 0.5 kg*s^2/mm^2 = 5e5 kg*s^2/m^2: tau ~ 4 s, ten times
  slower than the servo and a quarter of the 16 s run.
- A dead zone on s (Slotine and Li, Applied Nonlinear Control, 8.4; Ioannou and Sun, Robust
  Adaptive Control, 8.5): Mhat' = upsilon s_delta w with s_delta = s - delta sat(s / delta),
  delta = 1.5 mm/s, just above the largest |s| measured holding still under the sensor's
  noise (1.38-1.48 mm/s, two seeds, 3 s each). With V = 1/2 M s_delta^2 + Mtilde^2 /
  (2 upsilon) the argument above holds outside the zone with s_delta for s (the adaptive
  term cancels Mtilde s_delta w); inside it there is nothing about the inertia to learn,
  Mhat stands still and s is bounded by delta.

Discrete-time caveat: u acts on the velocity error with gain ``k + Mhat c``, so a tick dt
puts the velocity-loop pole near ``1 - (k + Mhat c) dt / M``; stability needs
``(k + Mhat c) dt / M < 2``. At dt = 5 ms with the paper's k = 2000 N*s/m, c = 20 1/s and
Mhat up to M_max = 100 kg that is M > 10 kg per leg (measured on a 1-DOF mass: 8 kg
diverges, 10 kg holds); a 1 ms tick relaxes it fivefold. Lower M_max or k for light legs.

Implementation: the loop calls this once per 1 ms substep with six legs, where numpy's
per-call overhead (~0.4 us per ufunc) outweighs the arithmetic. The law is therefore written
once, leg by leg on floats (:func:`arsmc_legs_py`), and compiled by numba (0.68, the project's
compiled-numerics library, DESIGN.md section 2's "numerical library of the field"): ~1.5 us
per call against ~7 us interpreted; tests compare the compiled and interpreted function and
the previous numpy formulation. Inputs are converted to float64 arrays of Mhat's shape first
(a scalar is repeated per leg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from control.errors import ControlError, ParameterError

_PER_MM = 1000.0  # paper length unit [mm] per SI unit [m]


@dataclass(frozen=True)
class ArsmcParams:
    """ARSMC gains, shared by all legs (SI). Defaults are :meth:`paper_defaults`.

    Attributes:
        c: Sliding-surface slope [1/s] (error pole -c on the surface).
        k: Linear reaching gain [N*s/m].
        eta: Robust (switching) gain [N]; must cover the unmodelled force bound D.
        upsilon: Inertia adaptation gain [kg*s^2/m^2] (the paper's Upsilon; not the
            fractional order gamma).
        a: Sigmoid steepness [s/m]; G(s) = tanh(a s / 2).
        m_min: Lower bound of the inertia estimate [kg], > 0.
        m_max: Upper bound of the inertia estimate [kg].
        m_hat0: Initial inertia estimate [kg], in [m_min, m_max].
        dead_zone: Width delta of the adaptation's dead zone on s [m/s], >= 0: Mhat adapts
            on s - delta sat(s / delta), not at all while |s| <= delta (0: the paper's law).
    """

    c: float = 20.0
    k: float = 2000.0
    eta: float = 5.0
    upsilon: float = 5e5
    a: float = 1e4
    m_min: float = 1.0
    m_max: float = 200.0
    m_hat0: float = 10.0
    dead_zone: float = 1.5e-3

    def __post_init__(self) -> None:
        for name in ("c", "k", "eta", "upsilon", "a", "m_min", "m_max", "m_hat0", "dead_zone"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ParameterError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ParameterError(f"{name} must be finite, got {value}")
            object.__setattr__(self, name, float(value))
        for name in ("c", "k", "eta", "a", "m_min"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("upsilon", "dead_zone"):  # upsilon = 0: Mhat fixed at m_hat0
            if getattr(self, name) < 0.0:
                raise ParameterError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.m_min >= self.m_max:
            raise ParameterError(f"m_min ({self.m_min}) must be < m_max ({self.m_max})")
        if not self.m_min <= self.m_hat0 <= self.m_max:
            raise ParameterError(
                f"m_hat0 ({self.m_hat0}) must be in [m_min, m_max] = [{self.m_min}, {self.m_max}]"
            )

    @classmethod
    def from_paper_units(
        cls,
        c: float = 20.0,
        eta: float = 5.0,
        k: float = 2.0,
        upsilon: float = 0.5,
        a: float = 10.0,
        m_min: float = 1.0,
        m_max: float = 200.0,
        m_hat0: float = 10.0,
        dead_zone: float = 1.5,
    ) -> ArsmcParams:
        """From the paper's units: c [1/s], eta [N], k [N/(mm/s)], upsilon [kg*s^2/mm^2],
        a [1/(mm/s)], masses [kg], dead_zone [mm/s]."""
        return cls(
            c=c,
            k=k * _PER_MM,
            eta=eta,
            upsilon=upsilon * _PER_MM**2,
            a=a * _PER_MM,
            m_min=m_min,
            m_max=m_max,
            m_hat0=m_hat0,
            dead_zone=dead_zone / _PER_MM,
        )

    @classmethod
    def paper_defaults(cls) -> ArsmcParams:
        """c = 20, eta = 5, k = 2, a = 10 (paper, "Experimental settings"), with the adaptation
        made meaningful: Upsilon = 0.5 kg*s^2/mm^2 and a 1.5 mm/s dead zone on s, Mhat in
        [1, 200] kg (see the module docstring; :meth:`paper_law` is the law as published)."""
        return cls.from_paper_units()

    @classmethod
    def paper_law(cls) -> ArsmcParams:
        """The law as published: Upsilon = 100 kg*s^2/mm^2, no dead zone, Mhat in [1, 100] kg
        (the project's defaults before issue 17)."""
        return cls.from_paper_units(upsilon=100.0, m_max=100.0, dead_zone=0.0)

    def to_paper_units(self) -> dict[str, float]:
        """The values in the paper's units (inverse of :meth:`from_paper_units`)."""
        return {
            "c": self.c,
            "eta": self.eta,
            "k": self.k / _PER_MM,
            "upsilon": self.upsilon / _PER_MM**2,
            "a": self.a / _PER_MM,
            "m_min": self.m_min,
            "m_max": self.m_max,
            "m_hat0": self.m_hat0,
            "dead_zone": self.dead_zone * _PER_MM,
        }


class ArsmcState(NamedTuple):
    """Adaptive state: per-leg inertia estimate Mhat [kg], shape (n_legs,)."""

    m_hat: np.ndarray


def initial_state(params: ArsmcParams, n_legs: int = 6) -> ArsmcState:
    return ArsmcState(np.full(n_legs, params.m_hat0))


def sigmoid(a: float, s: np.ndarray) -> np.ndarray:
    """Eq. 36, G(s) = (1 - e^{-a s}) / (1 + e^{-a s}) = tanh(a s / 2), overflow-free."""
    return np.tanh(0.5 * a * s)


_FLOAT64 = np.dtype(np.float64)


def _per_leg(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``value`` as a float64 array of ``shape`` (a scalar is repeated for every leg)."""
    if type(value) is np.ndarray and value.dtype is _FLOAT64 and value.shape == shape:
        return value  # the common case, without a conversion
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ControlError(f"ARSMC input {name} is not numeric: {exc}") from None
    if arr.shape != shape:
        if arr.ndim != 0:
            raise ControlError(f"ARSMC input {name} must have shape {shape}, got {arr.shape}")
        return np.full(shape, float(arr))
    return arr


def arsmc_legs_py(x, x_dot, x_d, x_d_dot, x_d_ddot, u_ff, m_hat, c, k, eta, half_a, gain, m_min,
             m_max, dead_zone, u, s, m_new):  # fmt: skip
    """The law, leg by leg, into ``u``, ``s`` and ``m_new``; False if ``u`` is not finite.

    Plain Python on 1-D arrays; :data:`arsmc_legs` is this same function compiled by numba (the
    loop calls it once per 1 ms substep, where interpreting it costs ~6 us against ~1 us for
    the compiled law alone).
    """
    u_squared = 0.0
    for i in range(m_hat.shape[0]):
        e_dot = x_d_dot[i] - x_dot[i]
        si = e_dot + c * (x_d[i] - x[i])
        wi = x_d_ddot[i] + c * e_dot
        ui = m_hat[i] * wi + k * si + eta * math.tanh(half_a * si) + u_ff[i]  # G: Eq. 36
        if si > dead_zone:  # s outside the dead zone, less its width (0: s itself)
            sd = si - dead_zone
        elif si < -dead_zone:
            sd = si + dead_zone
        else:
            sd = 0.0
        mi = m_hat[i] + gain * (sd * wi)
        u[i] = ui
        s[i] = si
        m_new[i] = min(max(mi, m_min), m_max)
        u_squared += ui * ui
    # u is linear in every input with a non-zero coefficient: non-finite iff one of them is
    # (or u is so large that its square overflows: refused too)
    return math.isfinite(u_squared)


arsmc_legs = njit(cache=True, nogil=True)(arsmc_legs_py)


def kernel_gains(params: ArsmcParams, dt: float) -> tuple[float, ...]:
    """(c, k, eta, a / 2, upsilon dt, M_min, M_max, dead zone): the gain arguments of
    :func:`arsmc_legs` for a tick ``dt`` [s] (not checked here)."""
    p = params
    return p.c, p.k, p.eta, 0.5 * p.a, p.upsilon * dt, p.m_min, p.m_max, p.dead_zone


def arsmc_step(
    params: ArsmcParams,
    state: ArsmcState,
    x: np.ndarray,
    x_dot: np.ndarray,
    x_d: np.ndarray,
    x_d_dot: np.ndarray,
    x_d_ddot: np.ndarray,
    u_ff: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, ArsmcState, np.ndarray]:
    """One control tick for all legs.

    Per leg: e' = x_d' - x', s = e' + c (x_d - x), w = x_d'' + c e',
    u = Mhat w + k s + eta G(s) + u_ff, Mhat <- clip(Mhat + upsilon dt s w, M_min, M_max).
    The legs are a handful: the arithmetic is :func:`arsmc_legs_py` compiled by numba (numpy's
    per-call overhead would dominate: ~7 us interpreted against ~1.5 us per step, conversions
    included).

    Args:
        params: Gains.
        state: Current Mhat (n_legs,).
        x, x_dot: Measured leg lengths [m] and rates [m/s].
        x_d, x_d_dot, x_d_ddot: Desired leg lengths [m], rates [m/s], accelerations [m/s^2].
        u_ff: Nominal-model feed-forward leg forces [N] (e.g. n_nom).
        dt: Tick [s] over which Mhat is integrated.
        (Each input has Mhat's shape, or is a scalar applied to every leg.)

    Returns:
        ``(u, new_state, s)``: leg forces [N] (positive extends), new state, sliding
        variable s [m/s].

    Raises:
        ControlError: non-positive dt, wrong shapes or non-finite inputs (state unchanged).
    """
    if not dt > 0.0 or not math.isfinite(dt):
        raise ControlError(f"dt must be finite and > 0 [s], got {dt!r}")
    m_hat = state.m_hat
    shape = m_hat.shape
    u, s, m_new = np.empty(shape), np.empty(shape), np.empty(shape)
    finite = arsmc_legs(
        _per_leg(x, shape, "x"),
        _per_leg(x_dot, shape, "x_dot"),
        _per_leg(x_d, shape, "x_d"),
        _per_leg(x_d_dot, shape, "x_d_dot"),
        _per_leg(x_d_ddot, shape, "x_d_ddot"),
        _per_leg(u_ff, shape, "u_ff"),
        m_hat, *kernel_gains(params, dt), u, s, m_new,
    )  # fmt: skip
    if not finite:
        raise ControlError("non-finite ARSMC input")
    return u, ArsmcState(m_new), s


class ArsmcController:
    """Thin stateful wrapper around :func:`arsmc_step`."""

    def __init__(self, params: ArsmcParams, n_legs: int = 6) -> None:
        if isinstance(n_legs, bool) or not isinstance(n_legs, int) or n_legs < 1:
            raise ParameterError(f"n_legs must be a positive integer, got {n_legs!r}")
        self.params = params
        self.state = initial_state(params, n_legs)
        self.s = np.zeros(n_legs)

    def step(self, x, x_dot, x_d, x_d_dot, x_d_ddot, u_ff, dt: float) -> np.ndarray:
        u, self.state, self.s = arsmc_step(
            self.params, self.state, x, x_dot, x_d, x_d_dot, x_d_ddot, u_ff, dt
        )
        return u

    def commit(self, m_hat: np.ndarray, s: np.ndarray) -> None:
        """Adopt a step computed elsewhere by :func:`arsmc_legs` with this controller's
        state and :func:`kernel_gains` (e.g. inside a caller's compiled substep): the new Mhat
        and s, float arrays of Mhat's shape."""
        shape = self.state.m_hat.shape
        m_hat, s = np.array(m_hat, dtype=float), np.array(s, dtype=float)
        if m_hat.shape != shape or s.shape != shape:
            raise ControlError(f"commit needs Mhat and s of shape {shape}")
        self.state = ArsmcState(m_hat)
        self.s = s

    def reset(self) -> None:
        """Mhat back to m_hat0."""
        self.state = initial_state(self.params, self.state.m_hat.shape[0])
        self.s = np.zeros_like(self.s)

    def retune(self, params: ArsmcParams) -> None:
        """New gains at a tick boundary; Mhat is kept (clipped into the new bounds)."""
        self.state = ArsmcState(np.clip(self.state.m_hat, params.m_min, params.m_max))
        self.params = params
