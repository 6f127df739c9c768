"""Closed-form responses of the two-term fractional admittance law (paper Eqs. 13-23, corrected).

One axis of FVDAC (paper Eq. 13) with constant coefficients:

    M D^p x + K D^q x = Q(t),   Caputo derivatives, 1 < p <= 2, 0 < q <= 1 (so p > q),

M [N*s^p/m] the desired inertia, K [N*s^q/m] the damping K_D(alpha) held constant, x [m] the
compliant offset, Q [N] the interaction force. With L{D^p x} = s^p X - s^(p-1) x0 - s^(p-2) v0
and L{D^q x} = s^q X - s^(q-1) x0 (paper Eqs. 12, 14):

    X(s) = [M s^(p-1) x0 + M s^(p-2) v0 + K s^(q-1) x0 + Q(s)] / (M s^p + K s^q)    (Eq. 15)

Write a = p - q in (0, 2) and lam = K/M [s^-a]. Every term is inverted with

    L{t^(b-1) E_{a,b}(-lam t^a)} = s^(a-b) / (s^a + lam)                              (Eq. 18)

after dividing numerator and denominator by M s^q:

    x0 terms:  (M s^(p-1) + K s^(q-1)) / (M s^p + K s^q) = 1/s exactly   ->  x0
               (separately, M s^(p-1)/(...) -> E_{a,1}(-lam t^a) and
                K s^(q-1)/(...) -> lam t^a E_{a,a+1}(-lam t^a); they sum to 1 by
                E_{a,1}(z) = 1 + z E_{a,a+1}(z): the initial offset simply stays)
    v0 term:   M s^(p-2) / (M s^p + K s^q) = s^(a-2)/(s^a + lam)  ->  v0 t E_{a,2}(-lam t^a)
    forcing:   1 / (M s^p + K s^q) = (1/M) s^(-q)/(s^a + lam)
               ->  g(t) = (1/M) t^(p-1) E_{a,p}(-lam t^a)   (impulse response [m/(N*s)])

so x(t) = x0 + v0 t E_{a,2}(-lam t^a) + (g * Q)(t), and for a constant force Q switched on at
t = 0 the convolution is x_Q(t) = (Q/M) t^p E_{a,p+1}(-lam t^a), whose rate is
(Q/M) t^(p-1) E_{a,p}(-lam t^a) = Q g(t). For p = 2, q = 1 these reduce to the solution of
M x'' + K x' = Q: x = x0 + (M v0/K)(1 - e^(-K t/M)) + (Q/K)(t - (M/K)(1 - e^(-K t/M))).

What the paper prints instead (all fixed above):
- Eq. 19 inverts M s^(p-1) x0/(M s^p + K s^q) as (M/K) x0 t^(q-p) E_{q-p,q-p+1}(-(M/K) t^(q-p)):
  the first Mittag-Leffler parameter q - p is negative (E_{a,b} needs a > 0; the series
  is a formal expansion in s^(p-q), not a transform pair) and the prefactor/argument use M/K
  in place of K/M. Correct: x0 E_{p-q,1}(-(K/M) t^(p-q)).
- Eqs. 20 and 21 have the same left-hand side (the K s^(q-1) x0 term) and differ only in the
  argument t^(q-p) vs t^(p-q): Eq. 21 is right, Eq. 20 is a corrupted duplicate, and the
  v0 term M s^(p-2) v0/(...) is never inverted. Correct: v0 t E_{p-q,2}(-(K/M) t^(p-q)).
- Eq. 22 gives the kernel (1/K) t^(q-1) E_{q-p,q}(-(M/K) t^(q-p)), again with the negative
  parameter q - p. Correct: (1/M) t^(p-1) E_{p-q,p}(-(K/M) t^(p-q)).
- Eq. 23 assembles the wrong pieces (its v0 term (M/K) v0 t^(q-p+1) E_{q-p,q-p+2}(...) has the
  same defect) and drops a '+' between its two lines. Correct: x(t) above, the x0 pieces of
  Eqs. 19 and 21 summing to the constant x0.

Verified in tests/control/test_closed_form.py against the integer-order solution, a numerical
Laplace inversion of X(s) and the fractional ODE itself evaluated by quadrature.
"""

from __future__ import annotations

import math

import numpy as np

from control.errors import ParameterError
from control.mittag_leffler import mittag_leffler


def impulse_response(t, M: float, K: float, p: float, q: float):
    """Impulse response g(t) = (1/M) t^(p-1) E_{p-q,p}(-(K/M) t^(p-q)) [m/(N*s)].

    Args:
        t: times [s], >= 0, any shape.
        M: inertia coefficient [N*s^p/m], > 0.
        K: damping coefficient [N*s^q/m], >= 0.
        p: order of the inertia term, 1 < p <= 2.
        q: order of the damping term, 0 < q <= 1.
    """
    t, a, lam = _prepare(t, M, K, p, q)
    return _out(t ** (p - 1.0) * mittag_leffler(-lam * t**a, a, p) / M)


def step_response(t, M: float, K: float, Q: float, p: float, q: float):
    """Response x(t) [m] to a constant force Q [N] applied at t = 0, from rest at x = 0.

    x(t) = (Q/M) t^p E_{p-q,p+1}(-(K/M) t^(p-q)); arguments as in `impulse_response`.
    """
    t, a, lam = _prepare(t, M, K, p, q)
    Q = _finite(Q, "Q")
    return _out(Q / M * t**p * mittag_leffler(-lam * t**a, a, p + 1.0))


def step_velocity(t, M: float, K: float, Q: float, p: float, q: float):
    """Rate dx/dt [m/s] of `step_response`: (Q/M) t^(p-1) E_{p-q,p}(-(K/M) t^(p-q))."""
    t, a, lam = _prepare(t, M, K, p, q)
    Q = _finite(Q, "Q")
    return _out(Q / M * t ** (p - 1.0) * mittag_leffler(-lam * t**a, a, p))


def free_response(t, M: float, K: float, p: float, q: float, x0: float, v0: float):
    """Unforced response x(t) [m] from x(0) = x0 [m], x'(0) = v0 [m/s].

    x(t) = x0 + v0 t E_{p-q,2}(-(K/M) t^(p-q)): the offset x0 is kept, the rate v0 decays.
    """
    t, a, lam = _prepare(t, M, K, p, q)
    x0, v0 = _finite(x0, "x0"), _finite(v0, "v0")
    return _out(x0 + v0 * t * mittag_leffler(-lam * t**a, a, 2.0))


def free_velocity(t, M: float, K: float, p: float, q: float, v0: float):
    """Rate dx/dt [m/s] of `free_response`: v0 E_{p-q,1}(-(K/M) t^(p-q))."""
    t, a, lam = _prepare(t, M, K, p, q)
    v0 = _finite(v0, "v0")
    return _out(v0 * mittag_leffler(-lam * t**a, a, 1.0))


def response(t, M: float, K: float, Q: float, p: float, q: float, x0=0.0, v0=0.0):
    """Full response x(t) [m] to a constant force Q [N] from x(0) = x0, x'(0) = v0.

    The corrected paper Eq. 23 for constant Q: `free_response` + `step_response`.
    """
    return free_response(t, M, K, p, q, x0, v0) + step_response(t, M, K, Q, p, q)


def _prepare(t, M, K, p, q):
    """Validate the law's parameters and times; return (t array, a = p - q, lam = K/M)."""
    M, K, p, q = (_finite(v, n) for v, n in ((M, "M"), (K, "K"), (p, "p"), (q, "q")))
    if M <= 0.0:
        raise ParameterError(f"M must be > 0 [N*s^p/m], got {M!r}")
    if K < 0.0:
        raise ParameterError(f"K must be >= 0 [N*s^q/m], got {K!r}")
    if not 1.0 < p <= 2.0:
        raise ParameterError(f"p must satisfy 1 < p <= 2, got {p!r}")
    if not 0.0 < q <= 1.0:
        raise ParameterError(f"q must satisfy 0 < q <= 1, got {q!r}")
    t_arr = np.asarray(t)
    if np.iscomplexobj(t_arr) or not np.issubdtype(t_arr.dtype, np.number):
        raise ParameterError("t must be real [s]")
    t_arr = t_arr.astype(float)
    if not np.all(np.isfinite(t_arr)) or np.any(t_arr < 0.0):
        raise ParameterError("t must be finite and >= 0 [s]")
    return t_arr, p - q, K / M


def _finite(value, name: str) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a real number, got {value!r}") from exc
    if not math.isfinite(value):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return value


def _out(x: np.ndarray):
    x = np.asarray(x, dtype=float)
    return float(x) if x.ndim == 0 else x
