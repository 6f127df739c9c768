"""Streaming Butterworth: equal to scipy's sosfilt, and meets its designed magnitude response."""

import math

import numpy as np
import pytest
import scipy.signal

from control import butterworth as bw
from control.errors import ParameterError


def _stream(ss, z, x):
    ys = []
    for row in x:
        y, z = bw.step(ss, z, row)
        ys.append(y)
    return np.array(ys), z


@pytest.mark.parametrize(
    ("order", "cutoff"), [(1, 10.0), (2, 10.0), (3, 25.0), (4, 5.0), (6, 40.0)]
)
def test_matches_sosfilt_sample_for_sample(order, cutoff):
    params = bw.ButterworthParams(order, cutoff, 200.0)
    sos = bw.design_sos(params)
    ss = bw.state_space(sos)
    rng = np.random.default_rng(order)
    x = rng.normal(size=(400, 6)) * np.array([10, 20, 50, 1, 2, 3]) + 5.0
    zi = rng.normal(size=(sos.shape[0], 2, 6))  # any state, in sosfilt's own layout
    y_ref, zf_ref = scipy.signal.sosfilt(sos, x, axis=0, zi=zi)
    y, z = _stream(ss, zi.reshape(-1, 6).copy(), x)
    assert np.max(np.abs(y - y_ref)) < 1e-12 * np.max(np.abs(y_ref))
    assert np.max(np.abs(bw.as_sosfilt_zi(ss, z) - zf_ref)) < 1e-12 * np.max(np.abs(zf_ref))


@pytest.mark.parametrize("order", [1, 2, 5])
def test_steady_state_is_sosfilt_zi_and_has_no_transient(order):
    params = bw.ButterworthParams(order, 10.0, 200.0)
    ss = bw.state_space(bw.design_sos(params))
    x0 = np.array([1.0, -2.0, 30.0, 0.5, 0.0, -7.0])
    z = bw.steady_state(ss, x0)
    zi = scipy.signal.sosfilt_zi(ss.sos)[:, :, None] * x0
    np.testing.assert_allclose(bw.as_sosfilt_zi(ss, z), zi, rtol=0, atol=1e-14)
    y, _ = _stream(ss, z, np.tile(x0, (50, 1)))
    np.testing.assert_allclose(y, np.tile(x0, (50, 1)), rtol=0, atol=1e-12)


def _measured_gain(params, f_hz, seconds=4.0):
    """Amplitude ratio of a streamed sinusoid, fitted on the second half (transient gone)."""
    ss = bw.state_space(bw.design_sos(params))
    n = int(seconds * params.fs_hz)
    t = np.arange(n) / params.fs_hz
    x = np.sin(2 * np.pi * f_hz * t)
    y, _ = _stream(ss, np.zeros((ss.a.shape[0], 1)), x[:, None])
    half = slice(n // 2, n)
    basis = np.column_stack(
        [np.sin(2 * np.pi * f_hz * t[half]), np.cos(2 * np.pi * f_hz * t[half])]
    )
    coef, *_ = np.linalg.lstsq(basis, y[half, 0], rcond=None)
    return math.hypot(*coef)


@pytest.mark.parametrize("order", [2, 4])
def test_gain_at_cutoff_is_minus_3_01_db(order):
    params = bw.ButterworthParams(order, 10.0, 200.0)
    gain_db = 20 * math.log10(_measured_gain(params, params.cutoff_hz))
    assert gain_db == pytest.approx(-10 * math.log10(2.0), abs=0.01)  # -3.0103 dB


@pytest.mark.parametrize(("order", "f_stop"), [(2, 50.0), (2, 80.0), (4, 40.0)])
def test_stop_band_gain_matches_butterworth_design(order, f_stop):
    params = bw.ButterworthParams(order, 10.0, 200.0)
    measured_db = 20 * math.log10(_measured_gain(params, f_stop))
    # Prewarped digital Butterworth: |H|^2 = 1 / (1 + (tan(pi f/fs) / tan(pi fc/fs))^(2n)).
    designed_db = 20 * math.log10(bw.analytic_gain(params, f_stop))
    assert measured_db == pytest.approx(designed_db, abs=0.05)
    assert measured_db < -20.0


def test_analytic_gain_agrees_with_scipy_frequency_response():
    params = bw.ButterworthParams(3, 12.0, 200.0)
    f = np.array([1.0, 12.0, 30.0, 70.0])
    _, h = scipy.signal.sosfreqz(bw.design_sos(params), worN=f, fs=params.fs_hz)
    np.testing.assert_allclose(np.abs(h), [bw.analytic_gain(params, fi) for fi in f], rtol=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"order": 0},
        {"order": 9},
        {"order": 2.0},
        {"order": True},
        {"cutoff_hz": 0.0},
        {"cutoff_hz": 100.0},
        {"cutoff_hz": math.nan},
        {"fs_hz": -200.0},
        {"fs_hz": math.inf},
    ],
)
def test_invalid_design_raises(kwargs):
    with pytest.raises(ParameterError):
        bw.ButterworthParams(**kwargs)
