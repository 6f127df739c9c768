"""Two-parameter Mittag-Leffler function E_{alpha,beta}(z) for real arguments.

    E_{alpha,beta}(z) = sum_k z^k / Gamma(alpha k + beta)

is evaluated by numerical inversion of its Laplace transform,

    E_{alpha,beta}(z) = L^{-1}[ s^(alpha-beta) / (s^alpha - z) ](t = 1),

on an optimal parabolic contour s(u) = mu (1 + i u)^2, following R. Garrappa, "Numerical
evaluation of two and three parameter Mittag-Leffler functions", SIAM J. Numer. Anal. 53(3),
2015, 1350-1369 (the OPC algorithm of his MATLAB ``ml.m``). The singularities of the transform
are the branch point s = 0 and the poles s_j = |z|^(1/alpha) exp(i (arg z + 2 pi j) / alpha)
of the principal sheet. The parabola of parameter mu is the level set phi(s) = mu of
phi(s) = (Re s + |s|) / 2, so the poles split the plane into regions; in each region the
step h, the parameter mu and the node count N are chosen to balance discretisation,
truncation and round-off error for a target of 1e-15, the region with the fewest nodes is
used, and the residues (1/alpha) s_j^(1-beta) exp(s_j) of the poles right of the contour are
added. Where no region reaches the target with N <= 200 the target is relaxed tenfold.

This is a vectorised re-implementation for real z: the pole layout depends on alpha and on
the sign of z only, so the parameters of all points are computed as arrays, and the conjugate
symmetry of the integrand halves the quadrature.

For |z| <= 0.5 the power series is summed instead (64 terms, well conditioned there).

Accuracy (measured in tests/control/test_mittag_leffler.py against a high-precision series /
asymptotic reference, alpha in [0.1, 2], beta in [0.5, 3], z in [-1000, 5]): the error is
absolute of order 1e-15 (1 + |E|), as in Garrappa's analysis, so it is relative (worst
measured 1.4e-13) wherever |E| is not tiny; exponentially small values such as
E_{1,1}(-30) = e^-30 carry only that absolute accuracy. For z > 0, E grows like
exp(z^(1/alpha)) / alpha and overflows float64 to +inf once z^(1/alpha) exceeds about 709
(e.g. alpha = 0.1 and z > 1.93). The contour's accuracy degrades for large beta (2.5e-10
relative at beta = 8, 1e-7 at beta = 10), so beta is limited to (0, 6].
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import rgamma

from control.errors import ParameterError

_LOG_EPS = math.log(np.finfo(float).eps)  # log of the unit round-off
_LOG_TARGET = math.log(1e-15)  # target accuracy of the contour quadrature
_MAX_NODES = 200  # beyond this many nodes the target is relaxed tenfold
_MAX_RELAX = 12
_TAYLOR_RADIUS = 0.5  # |z| <= this: power series (60 terms reach 0.5^60 < 1e-18)
_TAYLOR_TERMS = 64
MAX_BETA = 6.0  # beyond, the contour quadrature loses accuracy (see module docstring)


def mittag_leffler(z, alpha: float, beta: float = 1.0) -> np.ndarray | float:
    """Two-parameter Mittag-Leffler function E_{alpha,beta}(z), vectorised over real z.

    Args:
        z: real argument(s), any shape; must be finite.
        alpha: first parameter, finite and > 0.
        beta: second parameter, finite, in (0, MAX_BETA = 6].

    Returns:
        E_{alpha,beta}(z) with the shape of z (a float for a scalar z); +inf where the value
        overflows float64.

    Raises:
        ParameterError: alpha or beta not finite and positive, beta > 6, z complex or not
            finite.
    """
    alpha = _positive(alpha, "alpha")
    beta = _positive(beta, "beta")
    if beta > MAX_BETA:
        raise ParameterError(f"beta must be <= {MAX_BETA} for full accuracy, got {beta!r}")
    z_arr = np.asarray(z)
    if np.iscomplexobj(z_arr) or not np.issubdtype(z_arr.dtype, np.number):
        raise ParameterError("z must be a real number or array of real numbers")
    z_arr = z_arr.astype(float)
    if not np.all(np.isfinite(z_arr)):
        raise ParameterError("z must be finite")
    flat = z_arr.ravel()
    out = np.empty_like(flat)
    small = np.abs(flat) <= _TAYLOR_RADIUS
    out[small] = _taylor(flat[small], alpha, beta)
    for sign in (1.0, -1.0):
        sel = (sign * flat > _TAYLOR_RADIUS).nonzero()[0]
        if sel.size:
            out[sel] = _ml_one_sign(np.abs(flat[sel]), sign, alpha, beta)
    out = out.reshape(z_arr.shape)
    return float(out) if out.ndim == 0 else out


def _positive(value, name: str) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a real number, got {value!r}") from exc
    if not (math.isfinite(value) and value > 0.0):
        raise ParameterError(f"{name} must be finite and > 0, got {value!r}")
    return value


def _taylor(z: np.ndarray, alpha: float, beta: float) -> np.ndarray:
    """sum_k z^k / Gamma(alpha k + beta) for |z| <= 0.5, where the series is well conditioned.

    Horner's scheme on the first 64 coefficients (0.5^64 < 1e-19 bounds the rest).
    """
    coef = rgamma(alpha * np.arange(_TAYLOR_TERMS) + beta)
    out = np.full(z.shape, coef[-1])
    for c in coef[-2::-1]:
        out = out * z + c
    return out


def _pole_angles(sign: float, alpha: float) -> np.ndarray:
    """Arguments of the poles s_j of s^(alpha-beta)/(s^alpha - z) on the principal sheet.

    Sorted by c_j = (1 + cos angle_j) / 2, so that phi(s_j) = |z|^(1/alpha) c_j increases;
    poles on the branch cut (c_j = 0) are dropped, conjugate pairs share one c_j.
    """
    theta = 0.0 if sign > 0 else math.pi
    k_min = math.ceil(-alpha / 2 - theta / (2 * math.pi))
    k_max = math.floor(alpha / 2 - theta / (2 * math.pi))
    angles = np.array([(theta + 2 * math.pi * k) / alpha for k in range(k_min, k_max + 1)])
    angles = angles[np.abs(angles) < math.pi * (1.0 - 1e-14)]
    c = 0.5 * (1.0 + np.cos(angles))
    return angles[np.argsort(c, kind="stable")]


def _ml_one_sign(x_abs: np.ndarray, sign: float, alpha: float, beta: float) -> np.ndarray:
    """E_{alpha,beta}(sign * x_abs) for x_abs > 0 (one sign, so one pole layout)."""
    angles = _pole_angles(sign, alpha)
    c = 0.5 * (1.0 + np.cos(angles))
    r = x_abs ** (1.0 / alpha)  # modulus of every pole
    # Singularities: origin (strength p0) then the poles (strength 1); regions lie between.
    n_sing = 1 + angles.size
    phi = np.zeros((x_abs.size, n_sing + 1))
    phi[:, 1:n_sing] = r[:, None] * c[None, :]
    phi[:, n_sing] = np.inf
    p = np.array([max(0.0, -2.0 * (alpha - beta + 1.0))] + [1.0] * angles.size)
    q = np.array([1.0] * angles.size + [np.inf])
    # A region is usable if its left singularity is below the round-off threshold and it
    # is not empty (conjugate poles share phi).
    c_all = np.concatenate(([0.0], c, [np.inf]))
    distinct = c_all[1:] > c_all[:-1] * (1.0 + 1e-12) + 1e-300
    usable = (phi[:, :n_sing] < (_LOG_TARGET - _LOG_EPS)) & distinct[None, :]

    log_eps = np.full(x_abs.size, _LOG_TARGET)
    best_n = np.full(x_abs.size, np.inf)
    best_mu = np.zeros(x_abs.size)
    best_h = np.zeros(x_abs.size)
    best_j = np.zeros(x_abs.size, dtype=int)
    todo = np.ones(x_abs.size, dtype=bool)
    for _ in range(_MAX_RELAX):
        idx = todo.nonzero()[0]
        for j in range(n_sing):
            rows = idx[usable[idx, j]]
            if rows.size == 0:
                continue
            if j < n_sing - 1:
                mu, h, n = _params_bounded(
                    phi[rows, j], phi[rows, j + 1], p[j], q[j], log_eps[rows]
                )
            else:
                mu, h, n = _params_unbounded(phi[rows, j], p[j], log_eps[rows])
            better = n < best_n[rows]
            upd = rows[better]
            best_n[upd], best_mu[upd], best_h[upd], best_j[upd] = (
                n[better],
                mu[better],
                h[better],
                j,
            )
        todo = best_n > _MAX_NODES
        if not todo.any():
            break
        best_n[todo] = np.inf
        log_eps[todo] += math.log(10.0)
    else:
        raise ParameterError(
            f"Mittag-Leffler contour parameters not found for alpha={alpha}, beta={beta}"
        )

    integral = _contour_integral(sign * x_abs, alpha, beta, best_mu, best_h, best_n.astype(int))
    residues = np.zeros(x_abs.size)
    for j, ang in enumerate(angles, start=1):  # pole j lies right of contours of regions < j
        right = best_j < j
        if right.any():
            rr = r[right]
            log_mod = (1.0 - beta) * np.log(rr) + rr * math.cos(ang)
            phase = (1.0 - beta) * ang + rr * math.sin(ang)
            with np.errstate(over="ignore"):  # E overflows to +inf for large z > 0
                residues[right] += np.exp(log_mod) * np.cos(phase) / alpha
    return integral + residues


def _contour_integral(z, alpha, beta, mu, h, n):
    """(1/2 pi i) int e^s s^(alpha-beta)/(s^alpha - z) ds on s = mu (1 + i u)^2, trapezoid.

    For real z the integrand at -u is minus the conjugate of that at u, so only u >= 0 is
    summed: result = (h/pi) [mu e^mu F(mu) + sum_{k>=1} Im(e^s F(s) s'(u_k))].
    """
    out = np.empty(z.size)
    order = np.argsort(n, kind="stable")  # group by node count to limit padding
    for block in np.array_split(order, max(1, z.size // 256)):
        nmax = int(n[block].max())
        k = np.arange(1, nmax + 1, dtype=float)
        mu_b, h_b, z_b = mu[block, None], h[block, None], z[block, None]
        u = h_b * k[None, :]
        s = mu_b * (1.0 + 1j * u) ** 2
        ds = 2.0 * mu_b * (1j - u)
        log_s = np.log(s)
        f = np.exp(s + (alpha - beta) * log_s) / (np.exp(alpha * log_s) - z_b) * ds
        f[k[None, :] > n[block, None]] = 0.0
        m = mu[block]
        f0 = m * np.exp(m + (alpha - beta) * np.log(m)) / (m**alpha - z[block])
        out[block] = h[block] / math.pi * (f0 + f.imag.sum(axis=1))
    return out


def _params_bounded(phi_j, phi_j1, pj, qj, log_eps):
    """Optimal (mu, h, N) on a region phi_j < phi < phi_j1 (Garrappa 2015, Sec. 4.1)."""
    fac = 1.01
    f_max = np.exp(log_eps - _LOG_EPS)
    sq_j = np.sqrt(phi_j)
    threshold = 2.0 * np.sqrt(log_eps - _LOG_EPS)
    sq_j1 = np.minimum(np.sqrt(phi_j1), threshold - sq_j)
    ok = np.ones(phi_j.shape, dtype=bool)
    f_bar = np.ones(phi_j.shape)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if pj < 1e-14 and qj < 1e-14:
            sqb_j, sqb_j1 = sq_j, sq_j1
        elif pj < 1e-14:
            f_min = np.where(sq_j > 0, fac * (sq_j / (sq_j1 - sq_j)) ** qj, fac)
            ok = f_min < f_max
            f_bar = f_min + f_min / f_max * (f_max - f_min)
            fq = f_bar ** (-1.0 / qj)
            sqb_j, sqb_j1 = sq_j, (2.0 * sq_j1 - fq * sq_j) / (2.0 + fq)
        elif qj < 1e-14:
            f_min = fac * (sq_j1 / (sq_j1 - sq_j)) ** pj
            ok = f_min < f_max
            f_bar = f_min + f_min / f_max * (f_max - f_min)
            fp = f_bar ** (-1.0 / pj)
            sqb_j, sqb_j1 = (2.0 * sq_j + fp * sq_j1) / (2.0 - fp), sq_j1
        else:
            f_min = fac * (sq_j + sq_j1) / (sq_j1 - sq_j) ** max(pj, qj)
            ok = f_min < f_max
            f_min = np.maximum(f_min, 1.5)
            f_bar = f_min + f_min / f_max * (f_max - f_min)
            fp, fq = f_bar ** (-1.0 / pj), f_bar ** (-1.0 / qj)
            w = -phi_j1 / log_eps
            den = 2.0 + w - (1.0 + w) * fp + fq
            sqb_j = ((2.0 + w + fq) * sq_j + fp * sq_j1) / den
            sqb_j1 = (-(1.0 + w) * fq * sq_j + (2.0 + w - (1.0 + w) * fp) * sq_j1) / den
        le = log_eps - np.log(f_bar)
        w = -(sqb_j1**2) / le
        mu = (((1.0 + w) * sqb_j + sqb_j1) / (2.0 + w)) ** 2
        h = -2.0 * math.pi / le * (sqb_j1 - sqb_j) / ((1.0 + w) * sqb_j + sqb_j1)
        n = np.ceil(np.sqrt(1.0 - le / mu) / h)
    ok &= np.isfinite(n) & (n > 0) & (h > 0) & (mu > 0)
    return np.where(ok, mu, 0.0), np.where(ok, h, 0.0), np.where(ok, n, np.inf)


def _params_unbounded(phi_j, pj, log_eps):
    """Optimal (mu, h, N) on the right-unbounded region phi > phi_j (Garrappa 2015, Sec. 4.2)."""
    sq_j = np.sqrt(phi_j)
    phib = np.where(phi_j > 0, 1.01 * phi_j, 0.01)
    sqb = np.sqrt(phib)
    f_tar = 5.0
    n = np.zeros(phi_j.shape)
    a = np.zeros(phi_j.shape)
    sq_mu = np.zeros(phi_j.shape)
    active = np.ones(phi_j.shape, dtype=bool)
    for _ in range(100):
        le_phi = log_eps[active] / phib[active]
        n[active] = np.ceil(phib[active] / math.pi * (1 - 1.5 * le_phi + np.sqrt(1 - 2 * le_phi)))
        a[active] = math.pi * n[active] / phib[active]
        sq_mu[active] = (
            sqb[active] * np.abs(4 - a[active]) / np.abs(7 - np.sqrt(1 + 12 * a[active]))
        )
        if pj < 1e-14:
            break
        f_bar = ((sqb - sq_j) / sq_mu) ** (-pj)
        active &= ~((f_bar > 1.0) & (f_bar < 10.0))
        if not active.any():
            break
        sqb[active] = f_tar ** (-1.0 / pj) * sq_mu[active] + sq_j[active]
        phib[active] = sqb[active] ** 2
    mu = sq_mu**2
    h = (-3 * a - 2 + 2 * np.sqrt(1 + 12 * a)) / (4 - a) / n
    # Keep round-off under control: cap mu at the threshold where exp(mu) spoils accuracy.
    threshold = log_eps - _LOG_EPS
    big = mu > threshold
    if big.any():
        qq = 0.0 if abs(pj) < 1e-14 else f_tar ** (-1.0 / pj)
        phib2 = (qq * np.sqrt(mu) + sq_j) ** 2
        fix = big & (phib2 < threshold)
        w = np.sqrt(_LOG_EPS / (_LOG_EPS - log_eps))
        uu = np.sqrt(-phib2 / _LOG_EPS)
        with np.errstate(divide="ignore", invalid="ignore"):
            n_fix = np.ceil(w * log_eps / (2 * math.pi) / (uu * w - 1))
        mu = np.where(fix, threshold, mu)
        n = np.where(fix, n_fix, np.where(big, np.inf, n))
        h = np.where(fix, w / n_fix, np.where(big, 0.0, h))
    return mu, h, n
