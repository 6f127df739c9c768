"""Live-plot history: fixed 'seconds ago' grid, resampling, reset, units, status line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.console.plots import CHARTS, History, LivePlots, snapshot_row
from app.console.status import status_markdown
from app.upper.messages import Snapshot


class FakeGui:
    def __init__(self):
        self.plots = []

    def add_uplot(self, data, series, **kwargs):
        handle = type("H", (), {})()
        handle.data, handle.series, handle.kwargs = data, series, kwargs
        self.plots.append(handle)
        return handle


def test_history_resamples_linearly_and_holds_before_the_first_sample():
    h = History(capacity=8, width=1)
    for k in range(5):
        h.append(0.1 * k, np.array([10.0 * k]))
    ago = np.array([-1.0, -0.25, -0.05, 0.0])
    np.testing.assert_allclose(h.resample(ago)[:, 0], [0.0, 15.0, 35.0, 40.0])
    for k in range(5, 20):  # wrap around the ring
        h.append(0.1 * k, np.array([10.0 * k]))
    np.testing.assert_allclose(h.resample(np.array([-0.7, 0.0]))[:, 0], [120.0, 190.0])
    assert np.all(History(4, 2).resample(ago) == 0.0)


def test_plots_have_a_fixed_x_range_and_one_series_per_column():
    gui = FakeGui()
    plots = LivePlots(gui, window=5.0, points=51)
    assert len(gui.plots) == len(CHARTS)
    for handle in gui.plots:
        assert handle.kwargs["scales"]["x"]["range"] == (-5.0, 0.0)
        assert handle.kwargs["scales"]["x"]["auto"] is False
        assert len(handle.series) == len(handle.data)
    for data in plots.data():
        np.testing.assert_allclose(data[0], np.linspace(-5.0, 0.0, 51))


def test_sample_appends_on_advance_and_clears_on_reset():
    plots = LivePlots(FakeGui(), window=1.0, points=11)
    alpha = np.linspace(0.1, 0.6, 6)
    for k in range(1, 101):
        assert plots.sample(Snapshot(tick=k, t=0.005 * k, alpha=tuple(alpha * k / 100)))
    assert not plots.sample(Snapshot(tick=100, t=0.5))  # same time: no new sample
    alpha_chart = plots.data()[0]
    np.testing.assert_allclose([s[-1] for s in alpha_chart[1:]], alpha)
    assert plots.sample(Snapshot(tick=1, t=0.005))  # a reset: time went back
    assert plots.history.count == 1


def test_channels_are_converted_to_the_operator_units():
    snap = Snapshot(
        x_e=(0.001, 0.0, 0.0, math.radians(1.0), 0.0, 0.0),
        damping=(5000.0, 0, 0, math.degrees(10.0), 0, 0),
        stroke_usage=(0.5, 0, 0, 0, 0, 0),
    )
    row = snapshot_row(snap)
    gui = FakeGui()
    plots = LivePlots(gui)
    plots.sample(snap)
    data = dict(zip((c.title for c in CHARTS), plots.data(), strict=True))
    assert data["compliant offset x_e [mm, deg]"][1][-1] == pytest.approx(1.0)
    assert data["compliant offset x_e [mm, deg]"][4][-1] == pytest.approx(1.0)
    assert data["damping K_D(alpha) [N*s^g/mm, N*m*s^g/deg]"][1][-1] == pytest.approx(5.0)
    assert data["damping K_D(alpha) [N*s^g/mm, N*m*s^g/deg]"][4][-1] == pytest.approx(10.0)
    assert data["stroke used [%]"][1][-1] == pytest.approx(50.0)
    assert np.all(np.isfinite(row))


def test_status_line_names_state_timing_phase_and_faults():
    snap = Snapshot(
        t=12.345,
        run_state="estop",
        real_time_factor=0.98,
        lateness_p50_ms=0.4,
        lateness_p99_ms=7.25,
        overruns=3,
        docking_phase="insertion",
        faults=("estop",),
        last_refusal="beta: out of range",
    )
    text = status_markdown(snap, "gamma = 2 is outside (0, 1)", clients=2)
    for part in (
        "12.35 s",
        "RTF 0.98",
        "p50 0.4",
        "p99 7.2",
        "overruns while running 3",
        "insertion",
        "E-STOP",
        "estop",
        "beta: out of range",
        "gamma = 2",
        "connected: 2",
    ):
        assert part in text, part
    assert "RTF -" in status_markdown(Snapshot(real_time_factor=math.nan))


def test_inertia_chart_shows_the_true_inertia_beside_the_estimate():
    snap = Snapshot(inertia_estimate=(10.0,) * 6, inertia_true=(70.0, 71, 72, 73, 74, 75.0))
    plots = LivePlots(FakeGui())
    plots.sample(snap)
    data = dict(zip((c.title for c in CHARTS), plots.data(), strict=True))
    series = data["inertia estimate / true (dashed) [kg]"]
    assert len(series) == 13  # x, six estimates, six true values
    assert [s[-1] for s in series[1:7]] == [10.0] * 6
    assert [s[-1] for s in series[7:]] == pytest.approx([70.0, 71, 72, 73, 74, 75])
