"""The live strip: units of its channels, the axis it follows, the pinned reference, the
readout text."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.console.readout import newest_step, readout_markdown
from app.console.strip import FIELDS, LiveStrip, followed_axis, strip_row
from app.upper.messages import Command, Snapshot
from app.upper.step_watch import StepReadout


class FakeGui:
    def add_uplot(self, data, series, **kwargs):
        handle = type("H", (), {})()
        handle.data, handle.series = data, series
        handle.title = kwargs["title"]
        return handle


def snap(t, x_e_x=0.0, alpha_x=0.0):
    x_e = (x_e_x, 0.0, 0.0, 0.0, 0.0, math.radians(1.0))
    return Snapshot(
        t=t,
        x_e=x_e,
        alpha=(alpha_x, 0, 0, 0, 0, 0),
        damping=(5000.0, 0, 0, 0, 0, math.degrees(1.0)),  # 5 N*s^g/mm, 1 N*m*s^g/deg
        face_pose=(0.004, 0, 0, 0, 0, 0),
        planned_face_pose=(0.003, 0, 0, 0, 0, 0),
        wrench_face=(20.0, 0, 0, 0, 0, 2.0),
    )


def test_strip_row_is_in_the_papers_units_and_face_is_offset_from_the_plan():
    row = strip_row(snap(1.0, x_e_x=0.0025)).reshape(len(FIELDS), 6)
    col = dict(zip(FIELDS, row, strict=True))
    assert col["x_e"][0] == pytest.approx(2.5) and col["x_e"][5] == pytest.approx(1.0)
    assert col["damping"][0] == pytest.approx(5.0) and col["damping"][5] == pytest.approx(1.0)
    # face - compliant reference + x_e: 1 mm tracking error on top of x_e = 2.5 mm
    assert col["face_offset"][0] == pytest.approx(3.5)
    assert col["wrench_face"][5] == 2.0


@pytest.mark.parametrize(
    ("command", "axis"),
    [
        (Command.make("inject", wrench=(0.0, 0.0, 20.0, 0.0, 0.0, 0.0)), 2),
        (Command.make("inject", wrench=(5.0, 0.0, 0.0, 0.0, 1.0, 0.0)), 4),  # 1 N*m ~ 10 N
        (Command.make("inject", wrench=(0.0,) * 6), None),
        (Command.make("admittance", K_Dc=(5.0, 5.0, 5.0, 10.0, 7.0, 10.0)), 4),
        (Command.make("admittance", K_Pc=(1.0, 2.0, 8.0, 8.0, 8.0, 8.0)), None),  # two axes
        (Command.make("admittance", beta=1.3), None),
        (Command.make("run"), None),
    ],
)
def test_strip_follows_the_axis_worked_on(command, axis):
    current = {"admittance.K_Dc": (5.0, 5.0, 5.0, 10.0, 10.0, 10.0), "admittance.K_Pc": (8.0,) * 6}
    assert followed_axis(command, current) == axis


def test_pinned_response_is_aligned_on_the_newest_step_and_never_nan():
    strip = LiveStrip(FakeGui(), window=2.0, points=21)
    for k in range(40):  # a first response: x_e = t - 1 after a step at t = 1 s
        t = 0.1 * k
        strip.sample(snap(t, x_e_x=max(0.0, t - 1.0) * 1e-3))
    assert strip.pin(1.0, "pinned X")
    assert strip.offset_chart.series[-1]["show"] is True
    strip.sample(snap(0.0))  # a reset clears the live history, the pin stays
    for k in range(1, 31):
        strip.sample(snap(0.1 * k))  # the new response stays at 0
    strip.step_t = 2.0  # the newest step, 1 s before the newest sample
    _, offset = strip.data()
    since = 3.0 + strip.ago - 2.0
    expected = np.interp(since, np.arange(0.0, 2.95, 0.1), np.arange(0.0, 2.95, 0.1))
    np.testing.assert_allclose(offset[-1], expected, atol=1e-9)
    assert np.all(np.isfinite(offset[-1]))
    strip.set_axis(5)
    assert strip.alpha_chart.title.startswith("RZ") and "deg" in strip.offset_chart.title
    with pytest.raises(ValueError):
        strip.set_axis(6)


def test_readout_text_shows_metrics_in_paper_units_and_the_gain_table():
    r = StepReadout(
        axis=0,
        t_step=0.5,
        t_end=6.6,
        dq=20.0,
        static=0.0025,
        rise_s=1.03,
        overshoot_pct=7.6,
        settling_s=5.12,
        offset=3.6e-5,
        face_rise_s=0.56,
        face_overshoot_pct=61.0,
        face_settling_s=None,
        face_offset=0.00138,
        gains=(
            ("M_D", 5.0),
            ("K_Dc", 5.0),
            ("K_Pc", 8.0),
            ("beta", 1.2),
            ("gamma", 0.9),
            ("order", "fractional"),
            ("damping", "variable"),
        ),
    )
    text = readout_markdown((r,))
    parts = ("+20 N on X", "2.5 mm", "rise 1.030 s", "overshoot 7.6 %", "settling 5.12 s")
    parts += ("offset +0.036 mm", "settling - s", "| X | 5 | 5 | 8 | 1.2 | 0.9 | 1.030 | 7.6 |")
    for part in parts:
        assert part in text, part
    assert newest_step(Snapshot(step_readouts=(r,))) == (0.5, 6.6)
    assert newest_step(Snapshot(step_active=(7.0, 2))) == (7.0, None)
    assert "recording the step on **Z**" in readout_markdown((), (7.0, 2))
