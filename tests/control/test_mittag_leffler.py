"""Mittag-Leffler function: closed-form identities and an independent high-precision reference.

The reference is computed here without mpmath: the power series summed in ``decimal``
arithmetic with enough digits to absorb its cancellation (Gamma by Stirling's series with
exact Bernoulli numbers), and, where the series is impractical (|z|^(1/alpha) >= 60, z < 0),
the pole residues plus the asymptotic expansion -sum z^-k / Gamma(beta - alpha k), whose
smallest term is then below 1e-25.

Accuracy criterion (the brief's): relative error <= 1e-10, or absolute error <= 1e-12 where
the function is that close to zero.
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext
from fractions import Fraction
from functools import cache

import numpy as np
import pytest
from scipy.special import erfc, erfcx, rgamma

from control.errors import ParameterError
from control.mittag_leffler import mittag_leffler

REL_TOL = 1e-10
ABS_TOL = 1e-12


# ----------------------------------------------------------------------------- reference
@cache
def _bernoulli_even(n_max: int) -> tuple[Fraction, ...]:
    """B_2, B_4, ..., B_{2 n_max} exactly (sum_{k<=m} C(m+1, k) B_k = 0)."""
    b = [Fraction(1)]
    for m in range(1, 2 * n_max + 1):
        b.append(-sum(math.comb(m + 1, k) * b[k] for k in range(m)) / (m + 1))
    return tuple(b[2 * n] for n in range(1, n_max + 1))


def _dec_pi() -> Decimal:
    """pi to the current context precision (series of the decimal module's documentation)."""
    with localcontext() as ctx:
        ctx.prec += 2
        three = Decimal(3)
        lasts, t, s, n, na, d, da = 0, three, 3, 1, 0, 0, 24
        while s != lasts:
            lasts = s
            n, na = n + na, na + 8
            d, da = d + da, da + 32
            t = (t * n) / d
            s += t
    return +s


def _dec_gamma(x: Decimal, digits: int) -> Decimal:
    """Gamma(x), x > 0, to about `digits` digits: shift up, then Stirling's series."""
    with localcontext() as ctx:
        ctx.prec = digits + 10
        y_min = Decimal(2 * digits + 20)
        shift = max(0, math.ceil(y_min - x))
        y = x + shift
        prod = Decimal(1)
        for i in range(shift):
            prod *= x + i
        lg = (y - Decimal("0.5")) * y.ln() - y + (2 * _dec_pi()).ln() / 2
        small = Decimal(10) ** (-(digits + 8))
        for n, b2n in enumerate(_bernoulli_even(digits // 3 + 20), start=1):
            term = Decimal(b2n.numerator) / Decimal(b2n.denominator)
            term /= (2 * n) * (2 * n - 1) * y ** (2 * n - 1)
            lg += term
            if abs(term) < small:
                break
        return lg.exp() / prod


def _exact(value: float) -> Fraction:
    frac = Fraction(value).limit_denominator(1000)
    if float(frac) != value:
        raise ValueError(f"reference needs a rational parameter, got {value}")
    return frac


@cache
def _base_gammas(alpha: float, beta: float, digits: int) -> tuple[Decimal, ...]:
    """Gamma(beta + alpha j), j = 0..den(alpha)-1, to `digits` digits."""
    a, b = _exact(alpha), _exact(beta)
    return tuple(
        _dec_gamma(Decimal((b + a * j).numerator) / Decimal((b + a * j).denominator), digits)
        for j in range(a.denominator)
    )


def _ml_series(z: float, alpha: float, beta: float) -> float:
    """sum_k z^k / Gamma(alpha k + beta) in decimal arithmetic (alpha, beta rational)."""
    a, b = _exact(alpha), _exact(beta)
    m, n = a.numerator, a.denominator
    x = abs(z) ** (1.0 / alpha)  # E(|z|) ~ exp(x): the size of the largest term
    digits = int(x / math.log(10) + 50) if z < 0 else 50
    with localcontext() as ctx:
        ctx.prec = digits
        ctx.Emax, ctx.Emin = 10**7, -(10**7)
        zd = Decimal(z)  # exact value of the double
        gam = [+g for g in _base_gammas(alpha, beta, 50 * (digits // 50 + 1))]
        total, zk = Decimal(0), Decimal(1)
        stop = Decimal(10) ** (-40)
        for k in range(10**6):
            arg = Decimal((b + a * k).numerator) / Decimal((b + a * k).denominator)
            g = gam[k % n]
            term = zk / g
            total += term
            if float(a) * k > x + 2 and abs(term) <= stop * max(abs(total), Decimal(10) ** -30):
                break
            for i in range(m):  # Gamma(arg + m) = Gamma(arg) * arg (arg+1) ... (arg+m-1)
                g *= arg + i
            gam[k % n] = g
            zk *= zd
        return float(total)


def _ml_asymptotic(z: float, alpha: float, beta: float) -> float:
    """Residues of the principal-sheet poles + asymptotic series, z < 0, |z|^(1/alpha) >= 60."""
    a, b = _exact(alpha), _exact(beta)
    x = abs(z) ** (1.0 / alpha)
    total = 0.0j
    k_range = range(math.ceil(-alpha / 2 - 0.5), math.floor(alpha / 2 - 0.5) + 1)
    for k in k_range:
        ang = (math.pi + 2 * math.pi * k) / alpha
        if abs(ang) < math.pi * (1 - 1e-14):
            total += np.exp((1 - beta) * (math.log(x) + 1j * ang) + x * np.exp(1j * ang)) / alpha
    # |1/Gamma(beta - alpha k)| <= Gamma(1 - beta + alpha k) / pi bounds the omitted tail.
    terms, envelope = [], math.inf
    for k in range(1, 20000):
        if alpha * k > beta:
            bound = math.exp(math.lgamma(1 - beta + alpha * k) - k * math.log(-z)) / math.pi
            if bound > envelope:  # the divergent part begins
                break
            envelope = bound
        terms.append(-(z ** (-k)) * rgamma(float(b - a * k)))
        if envelope < 1e-30:
            break
    if envelope > 1e-25:
        raise ValueError(f"asymptotic series not accurate at z={z} (tail {envelope:.1e})")
    return total.real + math.fsum(terms)


def reference(z: float, alpha: float, beta: float) -> float:
    if z < 0 and abs(z) ** (1.0 / alpha) >= 60:
        return _ml_asymptotic(z, alpha, beta)
    return _ml_series(z, alpha, beta)


def _within(value, ref) -> np.ndarray:
    err = np.abs(np.asarray(value) - np.asarray(ref))
    return (err <= REL_TOL * np.abs(ref)) | (err <= ABS_TOL)


# ----------------------------------------------------------------------------- identities
Z = np.linspace(-1000.0, 5.0, 4001)
Z_NONZERO = Z[Z != 0.0]


def test_reference_itself_matches_closed_forms():
    for z in (-30.0, -2.5, 0.7, 5.0):
        assert _ml_series(z, 1.0, 1.0) == pytest.approx(math.exp(z), rel=1e-15)
    for z in (-7.0, -0.3, 0.7, 5.0):
        assert _ml_series(z, 0.5, 1.0) == pytest.approx(_erfc_identity(np.array(z)), rel=1e-14)
    assert _ml_series(-1000.0, 2.0, 1.0) == pytest.approx(math.cos(math.sqrt(1000)), rel=1e-14)
    assert _ml_asymptotic(-900.0, 0.5, 1.0) == pytest.approx(erfcx(900.0), rel=1e-14)
    assert _ml_asymptotic(-1000.0, 1.0, 2.0) == pytest.approx(np.expm1(-1000) / -1000, rel=1e-15)


def _erfc_identity(z: np.ndarray) -> np.ndarray:
    """E_{1/2,1}(z) = exp(z^2) erfc(-z)."""
    z = np.asarray(z, dtype=float)
    return np.where(z < 0, erfcx(np.abs(z)), np.exp(np.clip(z, 0.0, 26.0) ** 2) * erfc(-z))


@pytest.mark.parametrize(
    ("alpha", "beta", "exact", "z"),
    [
        (1.0, 1.0, np.exp, Z),
        (
            2.0,
            1.0,
            lambda z: np.where(z < 0, np.cos(np.sqrt(np.abs(z))), np.cosh(np.sqrt(np.abs(z)))),
            Z,
        ),
        (0.5, 1.0, _erfc_identity, Z),
        (1.0, 2.0, lambda z: np.expm1(z) / z, Z_NONZERO),
        (
            2.0,
            2.0,
            lambda z: np.where(
                z < 0,
                np.sin(np.sqrt(np.abs(z))) / np.sqrt(np.abs(z)),
                np.sinh(np.sqrt(np.abs(z))) / np.sqrt(np.abs(z)),
            ),
            Z_NONZERO,
        ),
    ],
    ids=["E11=exp", "E21=cos", "E05=erfcx", "E12=expm1/z", "E22=sinc"],
)
def test_closed_form_identities(alpha, beta, exact, z):
    value, ref = mittag_leffler(z, alpha, beta), exact(z)
    ok = _within(value, ref)
    assert ok.all(), f"worst at z={z[~ok][:5]}: {value[~ok][:5]} vs {ref[~ok][:5]}"


def test_small_argument_and_zero():
    assert mittag_leffler(0.0, 0.7, 1.5) == pytest.approx(rgamma(1.5), rel=1e-15)
    z = np.array([-1e-9, 1e-9, -1e-4, 1e-4])
    first_terms = rgamma(1.5) + z * rgamma(2.2) + z**2 * rgamma(2.9)
    np.testing.assert_allclose(mittag_leffler(z, 0.7, 1.5), first_terms, rtol=1e-12)


@pytest.mark.parametrize(("alpha", "beta"), [(0.25, 0.6), (0.8, 1.0), (1.37, 1.63), (1.95, 2.2)])
def test_recurrence_in_beta(alpha, beta):
    """E_{a,b}(z) = 1/Gamma(b) + z E_{a,a+b}(z), across the series/contour switch at |z| = 0.5."""
    z = np.concatenate((-np.geomspace(1e-3, 1000.0, 60), np.geomspace(1e-3, 5.0, 30)))
    z = z[(z <= 0) | (np.abs(z) ** (1.0 / alpha) < 700.0)]
    lhs = mittag_leffler(z, alpha, beta)
    rhs = rgamma(beta) + z * mittag_leffler(z, alpha, alpha + beta)
    scale = np.abs(rgamma(beta)) + np.abs(z * mittag_leffler(z, alpha, alpha + beta))
    np.testing.assert_array_less(np.abs(lhs - rhs), 1e-13 * np.maximum(scale, 1.0))


def test_shape_and_scalar():
    assert isinstance(mittag_leffler(-1.0, 0.5), float)
    z = np.linspace(-5, 1, 12).reshape(3, 4)
    out = mittag_leffler(z, 1.3, 2.0)
    assert out.shape == (3, 4)
    np.testing.assert_array_equal(out.ravel(), mittag_leffler(z.ravel(), 1.3, 2.0))


def test_overflow_is_inf():
    # E_{0.1,1}(2) ~ 10 exp(2^10): beyond float64.
    assert mittag_leffler(2.0, 0.1) == math.inf


@pytest.mark.parametrize(
    ("alpha", "beta"),
    [(0.0, 1.0), (-1.0, 1.0), (math.nan, 1.0), (1.0, 0.0), (1.0, math.inf), (1.0, 6.5)],
)
def test_bad_parameters_raise(alpha, beta):
    with pytest.raises(ParameterError):
        mittag_leffler(1.0, alpha, beta)


@pytest.mark.parametrize("z", [math.nan, [1.0, math.inf], 1.0 + 2.0j, "x"])
def test_bad_argument_raises(z):
    with pytest.raises(ParameterError):
        mittag_leffler(z, 0.5, 1.0)


# ----------------------------------------------------------------------------- grid
ALPHAS = (0.1, 0.3, 0.5, 0.7, 0.9, 1.2, 1.5, 1.8, 2.0)
BETAS = (0.5, 1.0, 1.5, 2.0, 3.0)
Z_NEG = -np.geomspace(1e-3, 1000.0, 21)
Z_POS = np.array([1e-3, 0.1, 0.5, 1.0, 1.5, 2.5, 5.0])


def _grid_points(alpha: float) -> np.ndarray:
    z = np.concatenate((Z_NEG, [-1.0, -7.5, -60.0, -333.3], Z_POS))
    return z[(z <= 0) | (np.abs(z) ** (1.0 / alpha) < 700.0)]  # skip float64 overflow


@pytest.mark.parametrize("alpha", ALPHAS)
def test_grid_against_high_precision_reference(alpha):
    for beta in BETAS:
        z = _grid_points(alpha)
        value = mittag_leffler(z, alpha, beta)
        ref = np.array([reference(zi, alpha, beta) for zi in z])
        ok = _within(value, ref)
        assert ok.all(), f"beta={beta}: z={z[~ok]}, got {value[~ok]}, want {ref[~ok]}"
