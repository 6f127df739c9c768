"""Sensing pipeline: statics of tare, gravity compensation and the end-face transfer;
filter behaviour in the stream; bad samples rejected with the state unchanged."""

import math

import numpy as np
import pytest
import scipy.signal

from control import butterworth as bw
from control import sensing
from control.errors import ControlError, ParameterError, SensorDataError
from control.rotations import matrix_to_rpy, rpy_to_matrix, skew

G_WORLD = np.array([0.0, 0.0, -9.81])
MASS = 52.68
COM = np.array([0.02, 0.45, -0.08])  # [m] in sensor axes
FACE = np.array([0.01, 0.95, -0.12])  # [m] in sensor axes


def _params(**kw):
    base = {"load_mass": MASS, "load_com": COM, "r_sensor_to_face": FACE}
    return sensing.SensingParams(**(base | kw))


def _tilts(n, seed=0, max_angle=0.6):
    rng = np.random.default_rng(seed)
    return [rpy_to_matrix(*rng.uniform(-max_angle, max_angle, 3)) for _ in range(n)]


def _reading(r, f_env_s=None, t_env_s=None, bias=None):
    """What the sensor reads (the convention), from the load's statics.

    Forces on the load beyond the sensor: gravity m g at the COM, the environment's
    (f_env, t_env) at the face, and the sensor's -reading. The load is at rest, so the
    reading (load on sensor, at the sensor origin) is their sum moved there by moment balance.
    """
    f_env_s = np.zeros(3) if f_env_s is None else f_env_s
    t_env_s = np.zeros(3) if t_env_s is None else t_env_s
    f_g = MASS * (r.T @ G_WORLD)
    force = f_g + f_env_s
    torque = np.cross(COM, f_g) + t_env_s + np.cross(FACE, f_env_s)
    return np.concatenate([force, torque]) + (0.0 if bias is None else bias)


def _paper_transfer(f, t, d):
    """Paper Eqs. 5-7 as printed: + on every term (d = OO' components)."""
    return np.array(
        [
            t[0] + f[1] * d[2] + f[2] * d[1],
            t[1] + f[0] * d[2] + f[2] * d[0],
            t[2] + f[0] * d[1] + f[1] * d[0],
        ]
    )


# --- statics -------------------------------------------------------------------------


def test_gravity_compensation_zeroes_the_load_weight_in_tilted_orientations():
    for k, r in enumerate(_tilts(8)):
        pipe = sensing.SensingPipeline(_params())
        out = pipe.step(_reading(r), k, r)
        np.testing.assert_allclose(out.compensated, 0.0, atol=1e-11)
        np.testing.assert_allclose(out.filtered, 0.0, atol=1e-11)
        np.testing.assert_allclose(out.q_i, 0.0, atol=1e-11)
        np.testing.assert_allclose(out.tared, _params().gravity_wrench(r), atol=1e-12)


def test_gravity_compensation_can_be_switched_off():
    r = _tilts(1, seed=3)[0]
    out = sensing.SensingPipeline(_params(gravity_compensation=False)).step(_reading(r), 0, r)
    np.testing.assert_allclose(out.compensated, out.tared, atol=0)
    np.testing.assert_allclose(out.compensated[:3], MASS * (r.T @ G_WORLD), atol=1e-12)


def test_tare_in_tilted_orientations_recovers_the_bias():
    bias = np.array([3.0, -7.5, 12.0, 0.4, -0.9, 0.25])
    n = 12
    pipe = sensing.SensingPipeline(_params(tare_samples=n))
    pipe.tare()
    tilts = _tilts(n, seed=1)
    for k, r in enumerate(tilts):
        assert pipe.taring
        out = pipe.step(_reading(r, bias=bias), k, r)
    assert not pipe.taring
    # The completing tick reports with the new bias, consistently across its outputs: its
    # sample's tared reading is the load's gravity alone, the filter output as if the new
    # bias had always been subtracted (a unit-DC-gain filter of compensated readings at
    # rest in changing tilts sees the constant bias alone, so with it removed: zero).
    np.testing.assert_allclose(out.tared, _reading(r, bias=bias) - pipe.state.bias, atol=1e-12)
    np.testing.assert_allclose(out.tared, _params().gravity_wrench(r), atol=1e-10)
    np.testing.assert_allclose(out.compensated, 0.0, atol=1e-10)
    np.testing.assert_allclose(out.filtered, 0.0, atol=1e-9)
    np.testing.assert_allclose(out.q_i, 0.0, atol=1e-9)
    f, t = out.filtered[:3], out.filtered[3:]
    np.testing.assert_allclose(
        out.q_i, np.concatenate([r @ f, r @ (t - np.cross(FACE, f))]), atol=1e-12
    )
    np.testing.assert_allclose(pipe.state.bias, bias, atol=1e-11)
    # A new orientation after the tare: zero output at once (filter state shifted by the tare).
    r = _tilts(1, seed=9)[0]
    out = pipe.step(_reading(r, bias=bias), n, r)
    np.testing.assert_allclose(out.tared, _params().gravity_wrench(r), atol=1e-11)
    np.testing.assert_allclose(out.filtered, 0.0, atol=1e-10)


def test_tare_with_noise_averages_it_out():
    bias = np.array([1.0, 2.0, -3.0, 0.1, 0.2, -0.3])
    n = 400
    rng = np.random.default_rng(5)
    pipe = sensing.SensingPipeline(_params(tare_samples=n))
    pipe.tare()
    tilts = _tilts(n, seed=2)
    noise = rng.normal(scale=0.5, size=(n, 6))
    for k, r in enumerate(tilts):
        pipe.step(_reading(r, bias=bias) + noise[k], k, r)
    np.testing.assert_allclose(pipe.state.bias, bias + noise.mean(axis=0), atol=1e-10)


def test_face_transfer_recovers_the_contact_wrench_and_the_paper_form_does_not():
    rng = np.random.default_rng(7)
    for k, r in enumerate(_tilts(5, seed=4)):
        f_env_w, t_env_w = rng.normal(scale=30.0, size=3), rng.normal(scale=5.0, size=3)
        f_env_s, t_env_s = r.T @ f_env_w, r.T @ t_env_w
        out = sensing.SensingPipeline(_params()).step(_reading(r, f_env_s, t_env_s), k, r)
        np.testing.assert_allclose(out.q_i, np.concatenate([f_env_w, t_env_w]), atol=1e-10)
        # The paper's Eqs. 5-7 applied to the compensated reading, with either sign of OO'.
        f_s, t_s = out.compensated[:3], out.compensated[3:]
        for d in (-FACE, FACE):
            assert np.linalg.norm(_paper_transfer(f_s, t_s, d) - t_env_s) > 1.0


def test_face_transfer_is_the_moment_transfer_rule():
    out = sensing.SensingPipeline(_params(load_mass=0.0)).step(
        np.array([10.0, -20.0, 30.0, 1.0, 2.0, 3.0]), 0, np.eye(3)
    )
    f, t = out.filtered[:3], out.filtered[3:]
    np.testing.assert_allclose(out.q_i[3:], t + np.cross(-FACE, f), atol=1e-12)


# --- filter in the stream ------------------------------------------------------------


def test_pipeline_filter_equals_sosfilt_initialised_from_the_first_sample():
    p = _params(filter_order=4, cutoff_hz=8.0)
    pipe = sensing.SensingPipeline(p)
    rng = np.random.default_rng(11)
    tilts = _tilts(300, seed=6, max_angle=0.2)
    x = rng.normal(scale=5.0, size=(300, 6))
    comp, filt = [], []
    for k, r in enumerate(tilts):
        out = pipe.step(_reading(r) + x[k], k, r)
        comp.append(out.compensated)
        filt.append(out.filtered)
    comp = np.array(comp)
    sos = bw.design_sos(p.butterworth)
    zi = scipy.signal.sosfilt_zi(sos)[:, :, None] * comp[0]
    ref, _ = scipy.signal.sosfilt(sos, comp, axis=0, zi=zi)
    np.testing.assert_allclose(np.array(filt), ref, rtol=0, atol=1e-11)
    np.testing.assert_allclose(comp, x, atol=1e-10)


@pytest.mark.parametrize("f_hz", [10.0, 50.0])
def test_pipeline_magnitude_response(f_hz):
    p = sensing.SensingParams(filter_order=2, cutoff_hz=10.0, fs_hz=200.0)
    pipe = sensing.SensingPipeline(p)
    n = 800
    t = np.arange(n) / p.fs_hz
    amp = np.array([10.0, 20.0, 30.0, 1.0, 2.0, 3.0])
    y = np.array(
        [
            pipe.step(amp * np.sin(2 * np.pi * f_hz * tk), k, np.eye(3)).filtered
            for k, tk in enumerate(t)
        ]
    )
    half = slice(n // 2, n)
    basis = np.column_stack(
        [np.sin(2 * np.pi * f_hz * t[half]), np.cos(2 * np.pi * f_hz * t[half])]
    )
    coef, *_ = np.linalg.lstsq(basis, y[half], rcond=None)
    gain = np.hypot(coef[0], coef[1]) / amp
    np.testing.assert_allclose(gain, bw.analytic_gain(p.butterworth, f_hz), rtol=2e-3)
    if f_hz == 10.0:
        np.testing.assert_allclose(20 * np.log10(gain), -3.0103, atol=0.01)


def test_constant_input_has_no_start_up_transient():
    w = np.array([5.0, -3.0, 40.0, 0.2, -0.1, 0.05])
    pipe = sensing.SensingPipeline(sensing.SensingParams(frozen_ticks=0))
    for k in range(20):
        np.testing.assert_allclose(pipe.step(w, k, np.eye(3)).filtered, w, atol=1e-12)


def test_live_cutoff_retune_is_bumpless():
    pipe = sensing.SensingPipeline(sensing.SensingParams(cutoff_hz=10.0))
    rng = np.random.default_rng(3)
    for k in range(50):
        y_last = pipe.step(rng.normal(size=6) + 10.0, k, np.eye(3)).filtered
    new = sensing.SensingParams(cutoff_hz=3.0, filter_order=3)
    pipe.retune(new)
    x = rng.normal(size=6) + 10.0
    y = pipe.step(x, 50, np.eye(3)).filtered
    d = bw.state_space(bw.design_sos(new.butterworth)).d
    # Restarted at rest at y_last: the next output moves from y_last by D (x - y_last) only.
    np.testing.assert_allclose(y, y_last + d * (x - y_last), atol=1e-12)
    assert np.max(np.abs(y - y_last)) < 0.1 * np.max(np.abs(x - y_last))


# --- bad samples ---------------------------------------------------------------------


def _same_state(a, b):
    for fa, fb in zip(a, b, strict=True):
        if isinstance(fa, np.ndarray):
            np.testing.assert_array_equal(fa, fb)
        else:
            assert fa == fb


def _running_pipe(**kw):
    pipe = sensing.SensingPipeline(_params(**kw))
    rng = np.random.default_rng(0)
    r = np.eye(3)
    for k in range(10):
        pipe.step(_reading(r) + rng.normal(size=6), float(k), r)
    return pipe, r


@pytest.mark.parametrize(
    ("bad", "reason"),
    [
        (lambda w: np.where(np.arange(6) == 2, np.nan, w), "non_finite"),
        (lambda w: np.where(np.arange(6) == 4, -np.inf, w), "non_finite"),
    ],
)
def test_non_finite_sample_raises_and_keeps_state(bad, reason):
    pipe, r = _running_pipe()
    before = pipe.state
    with pytest.raises(SensorDataError) as info:
        pipe.step(bad(_reading(r)), 10.0, r)
    assert info.value.reason == reason
    _same_state(before, pipe.state)


def test_non_finite_orientation_raises():
    pipe, r = _running_pipe()
    before = pipe.state
    with pytest.raises(SensorDataError) as info:
        pipe.step(_reading(r), 10.0, np.full((3, 3), np.nan))
    assert info.value.reason == "non_finite"
    _same_state(before, pipe.state)


@pytest.mark.parametrize(
    ("stamp", "now"), [(9.0, None), (8.5, None), (10.0, 10.5), (math.nan, None)]
)
def test_stale_sample_raises_and_keeps_state(stamp, now):
    pipe, r = _running_pipe(max_age_s=0.2)
    before = pipe.state
    with pytest.raises(SensorDataError) as info:
        pipe.step(_reading(r) + 0.1, stamp, r, now=now)
    assert info.value.reason == ("non_finite" if math.isnan(stamp) else "stale")
    _same_state(before, pipe.state)
    pipe.step(_reading(r) + 0.1, 10.0, r, now=10.1)  # fresh enough: accepted


def test_frozen_sample_is_rejected_on_the_kth_repeat_only():
    k_frozen = 5
    pipe, r = _running_pipe(frozen_ticks=k_frozen)
    w = _reading(r) + 0.3
    for k in range(k_frozen - 1):
        pipe.step(w, 10.0 + k, r)
    before = pipe.state
    for k in range(3):  # stays frozen until the value changes
        with pytest.raises(SensorDataError) as info:
            pipe.step(w.copy(), 20.0 + k, r)
        assert info.value.reason == "frozen"
        _same_state(before, pipe.state)
    pipe.step(np.nextafter(w, np.inf), 30.0, r)  # one ulp of change is a live sensor


def test_frozen_check_can_be_disabled():
    pipe, r = _running_pipe(frozen_ticks=0)
    for k in range(20):
        pipe.step(_reading(r), 10.0 + k, r)


def test_saturated_sample_raises_and_keeps_state():
    pipe, r = _running_pipe(saturation=(600.0,) * 3 + (400.0,) * 3)
    before = pipe.state
    w = _reading(r)
    w[4] = -400.0
    with pytest.raises(SensorDataError) as info:
        pipe.step(w, 10.0, r)
    assert info.value.reason == "saturated"
    _same_state(before, pipe.state)


def test_bad_sample_during_tare_is_not_counted():
    bias = np.array([1.0, 0.0, 2.0, 0.0, 0.1, 0.0])
    pipe = sensing.SensingPipeline(_params(tare_samples=3))
    pipe.tare()
    r = np.eye(3)
    pipe.step(_reading(r, bias=bias), 0, r)
    with pytest.raises(SensorDataError):
        pipe.step(np.full(6, np.nan), 1, r)
    pipe.step(_reading(r, bias=bias) + 1e-9, 1, r)
    assert pipe.taring
    pipe.step(_reading(r, bias=bias) - 1e-9, 2, r)
    np.testing.assert_allclose(pipe.state.bias, bias, atol=1e-9)


def test_wrong_shapes_raise():
    pipe = sensing.SensingPipeline(_params())
    with pytest.raises(ControlError):
        pipe.step(np.zeros(5), 0, np.eye(3))
    with pytest.raises(ControlError):
        pipe.step(np.zeros(6), 0, np.eye(4))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"load_mass": -1.0},
        {"load_mass": math.nan},
        {"load_com": (0.0, math.inf, 0.0)},
        {"r_sensor_to_face": (0.0, 1.0)},
        {"gravity_world": (0.0, 0.0, math.nan)},
        {"tare_samples": 0},
        {"frozen_ticks": 1},
        {"frozen_ticks": -2},
        {"max_age_s": 0.0},
        {"saturation": (100.0,) * 5},
        {"saturation": (100.0,) * 5 + (0.0,)},
        {"saturation": (100.0,) * 5 + (math.nan,)},
        {"cutoff_hz": 150.0},
        {"filter_order": 0},
        {"gravity_compensation": 1},
    ],
)
def test_invalid_params_raise(kwargs):
    with pytest.raises(ParameterError):
        sensing.SensingParams(**kwargs)


# --- rotation helpers used above -----------------------------------------------------


def test_rpy_matrix_is_rz_ry_rx_and_round_trips():
    def rot(axis, angle):
        k = np.eye(3)[axis]
        return np.eye(3) + math.sin(angle) * skew(k) + (1 - math.cos(angle)) * skew(k) @ skew(k)

    rng = np.random.default_rng(1)
    for rx, ry, rz in rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(20, 3)):
        r = rpy_to_matrix(rx, ry, rz)
        np.testing.assert_allclose(r, rot(2, rz) @ rot(1, ry) @ rot(0, rx), atol=1e-14)
        np.testing.assert_allclose(matrix_to_rpy(r), (rx, ry, rz), atol=1e-12)
    v, w = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(skew(v) @ w, np.cross(v, w), atol=1e-15)
