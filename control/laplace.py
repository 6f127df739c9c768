"""Numerical inverse Laplace transforms (fixed Talbot, Bromwich quadrature): independent
reference solutions for the fractional laws, used by the tests and benchmarks.

Abate & Valko, "Multi-precision Laplace transform inversion", Int. J. Numer. Meth. Engng 60
(2004): the Bromwich contour is deformed to s(theta) = r theta (cot theta + i),
-pi < theta < pi, r = 2 n / (5 t), and the trapezoidal rule with n nodes gives

    f(t) ~ (r/n) [ F(r) e^(r t) / 2
                   + sum_{k=1}^{n-1} Re( e^(t s_k) F(s_k) (1 + i sigma_k) ) ],
    theta_k = k pi / n, sigma_k = theta_k + (theta_k cot theta_k - 1) cot theta_k.

The contour wraps the negative real axis, so branch points at s = 0 (s^q, s^p) are allowed,
F(conj s) = conj F(s) (real f), and every other singularity must lie inside the contour,
which shrinks like 1/t: poles off the negative axis (s^p + lam s^q with p - q > 1) are missed
at large t -- use `bromwich` there. In
complex128 the round-off grows like e^(2n/5) eps; n = 20 gives about 1e-12 relative to the
size of f for the transfer functions used here.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.integrate import IntegrationWarning, quad


def talbot(F, t, n: int = 20) -> np.ndarray:
    """Approximate f(t) = L^-1{F}(t) for t > 0 (array); F is vectorised over complex s."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if np.any(t <= 0.0) or not np.all(np.isfinite(t)):
        raise ValueError("talbot needs finite t > 0")
    if n < 2:
        raise ValueError("talbot needs n >= 2 nodes")
    theta = np.arange(1, n) * np.pi / n
    cot = 1.0 / np.tan(theta)
    sigma = theta + (theta * cot - 1.0) * cot
    r = 2.0 * n / (5.0 * t)  # one contour per time
    s = r[:, None] * theta[None, :] * (cot[None, :] + 1j)
    body = np.exp(t[:, None] * s) * F(s) * (1.0 + 1j * sigma[None, :])
    first = 0.5 * np.exp(r * t) * F(r.astype(complex)).real
    return r / n * (first + body.real.sum(axis=1))


def bromwich(F, t, shift: float = 0.5, split: float = 40.0) -> np.ndarray:
    """Approximate f(t) = L^-1{F}(t) for t > 0 by quadrature of the Bromwich integral.

    For a real causal f, f(t) = (2 e^(c t) / pi) int_0^inf Re F(c + i w) cos(w t) dw on the
    line Re s = c = shift / t, right of every singularity of F (all in Re s <= 0 here). The
    range w < split / t is integrated by QAWO, the oscillatory tail by QAWF (scipy ``quad``
    with weight="cos"), both to ~1e-13 relative. Slower than `talbot` (a quadrature per
    time) but indifferent to where the poles lie: it is the reference where fixed Talbot's
    contour misses poles off the negative axis (the decaying oscillatory modes of
    s^p + lam s^q when p - q > 1, at large t).
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if np.any(t <= 0.0) or not np.all(np.isfinite(t)):
        raise ValueError("bromwich needs finite t > 0")
    out = np.empty_like(t)
    for i, ti in enumerate(t):
        c = shift / ti

        def re_f(w, c=c):
            return F(c + 1j * w).real

        with warnings.catch_warnings():  # QAWF's extrapolation may warn; accuracy is tested
            warnings.simplefilter("ignore", IntegrationWarning)
            head, _ = quad(
                re_f, 0.0, split / ti, weight="cos", wvar=ti, limit=500, epsabs=0.0, epsrel=1e-13
            )
            tail, _ = quad(
                re_f,
                split / ti,
                np.inf,
                weight="cos",
                wvar=ti,
                limlst=200,
                limit=500,
                epsabs=1e-13 * abs(head),
            )
        out[i] = 2.0 * np.exp(c * ti) / np.pi * (head + tail)
    return out
