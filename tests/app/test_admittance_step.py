"""The admittance-step experiment: files, columns, and numbers checked against references."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from app.experiments.admittance_step import run
from control.errors import ParameterError
from control.laplace import talbot
from control.step_metrics import step_metrics


def _read(out):
    with (out / "timeseries.csv").open() as f:
        rows = list(csv.reader(f))
    data = np.array(rows[1:], dtype=float)
    return rows[0], data, json.loads((out / "summary.json").read_text())


def test_fractional_fixed_z_step_files_and_values(tmp_path):
    summary = run("z", 20.0, "fractional", "fixed", 2.0, tmp_path)
    header, data, on_disk = _read(tmp_path)
    assert header == ["t", "x_e", "alpha", "damping"]
    assert data.shape == (401, 4)
    t, x_e = data[:, 0], data[:, 1]
    np.testing.assert_allclose(t, np.arange(401) * 0.005, atol=1e-12)
    assert x_e[0] == 0.0
    # the SI law 5000 D^1.2 x + 5000 D^0.9 x + 8000 x = 20 by Laplace inversion
    ref = talbot(lambda s: 20.0 / (s * (5e3 * s**1.2 + 5e3 * s**0.9 + 8e3)), t[1:])
    assert np.max(np.abs(x_e[1:] - ref)) < 2e-4 * 2.5e-3
    assert not data[:, 2].any()  # fixed damping: alpha = 0
    np.testing.assert_allclose(data[:, 3], 5000.0)
    assert on_disk == json.loads(json.dumps(summary))
    assert summary["final_value"] == pytest.approx(20.0 / 8000.0)
    assert summary["units"]["x_e"] == "m"
    metrics = step_metrics(t, x_e, summary["final_value"])
    assert summary["rise_time_s"] == pytest.approx(metrics.rise_time_s)
    assert summary["overshoot_pct"] == pytest.approx(metrics.overshoot_pct)
    assert summary["parameters"]["paper_units"]["K_Pc"] == [8.0] * 6
    assert (tmp_path / "response.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_integer_variable_never_settles(tmp_path):
    """Paper alpha saturates at 1 under 20 N: M x'' + K_P x = Q, undamped about Q / K_P."""
    summary = run("z", 20.0, "integer", "variable", 12.0, tmp_path)
    _, data, _ = _read(tmp_path)
    assert np.all(data[:, 2] == 1.0) and not data[:, 3].any()
    w = math.sqrt(8000.0 / 5000.0)
    exact = 2.5e-3 * (1 - np.cos(w * data[:, 0]))
    np.testing.assert_allclose(data[:, 1], exact, rtol=0, atol=2e-5 * 2.5e-3)
    assert summary["settling_time_s"] is None
    assert summary["overshoot_pct"] == pytest.approx(100.0, abs=0.01)


def test_rotation_axis_uses_rotational_gains(tmp_path):
    summary = run("RZ", 2.0, "integer", "fixed", 1.0, tmp_path)
    assert summary["axis"] == "rz"
    assert summary["final_value"] == pytest.approx(2.0 / (8.0 * 180.0 / math.pi))
    assert summary["units"]["x_e"] == "rad" and summary["units"]["wrench"] == "N*m"
    _, data, _ = _read(tmp_path)
    np.testing.assert_allclose(data[:, 3], 10.0 * 180.0 / math.pi)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(axis="w"),
        dict(wrench=0.0),
        dict(order="half"),
        dict(damping="none"),
        dict(duration=0.0),
    ],
)
def test_bad_arguments_raise(tmp_path, kwargs):
    args = dict(axis="z", wrench=20.0, order="fractional", damping="fixed", duration=1.0)
    with pytest.raises(ParameterError):
        run(**(args | kwargs), out_dir=tmp_path)
