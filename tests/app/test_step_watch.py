"""The step-response readout (app/upper/step_watch.py) on the real loop and on synthetic records."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from app.upper.step_watch import StepWatch
from control.admittance import AdmittanceParams
from control.errors import ParameterError
from control.step_metrics import step_metrics

DT = 0.005


@pytest.fixture(scope="module")
def stepped():
    """A 20 N X step with the paper's gains on the real loop, every tick's record kept."""
    loop = DockingLoop(LoopConfig())
    loop.submit(Command.make("run"))
    records = []
    for _ in range(100):  # the tare (0.2 s) and a settled hold
        loop.tick()
        records.append(loop.record)
    loop.submit(Command.make("inject", profile="step", wrench=(20.0, 0, 0, 0, 0, 0)))
    while not loop.step_watch.readouts and loop.t < 10.0:
        loop.tick()
        records.append(loop.record)
    return loop, records


def reference_metrics(records, t_end, axis=0, k_p=8000.0):
    """Rise time and overshoot of x_e from the tick records alone (control/step_metrics)."""
    w = np.array([r.wrench_injected[axis] for r in records])
    i = int(np.flatnonzero(np.diff(w) != 0.0)[0])  # records[i] is the last tick before
    window = [r for r in records[i:] if r.t <= t_end + 1e-12]
    t = np.array([r.t for r in window]) - window[0].t
    y = np.array([r.x_e[axis] for r in window]) - window[0].x_e[axis]
    return window[0].t, step_metrics(t, y, (w[-1] - w[i]) / k_p)


def test_readout_of_a_20_n_step_matches_step_metrics_on_the_tick_records(stepped):
    loop, records = stepped
    (r,) = loop.step_watch.readouts
    t_step, ref = reference_metrics(records, r.t_end)
    assert r.axis == 0 and r.dq == 20.0
    assert r.t_step == pytest.approx(t_step, abs=1e-12)
    assert r.static == pytest.approx(20.0 / 8000.0)  # Q / K_P: 2.5 mm at K_P = 8 N/mm
    assert r.rise_s == pytest.approx(ref.rise_time_s, abs=DT)
    assert r.overshoot_pct == pytest.approx(ref.overshoot_pct, abs=0.5)
    # closed because x_e stayed inside the 2 % band for the hold time: it settled at Q / K_P
    assert r.settling_s is not None and r.t_end - r.t_step < 8.0
    assert abs(r.offset) <= 0.02 * r.static
    assert dict(r.gains)["K_Pc"] == 8.0 and dict(r.gains)["beta"] == 1.2


def test_snapshot_carries_the_readouts(stepped):
    from app.upper.runtime import snapshot_of

    loop, _ = stepped
    snap = snapshot_of(loop)
    assert snap.step_readouts == loop.step_watch.readouts
    assert snap.step_active is None  # closed, nothing open


def _record(t, wx, x):
    z = np.zeros(6)
    w = z.copy()
    w[0] = wx
    xe = z.copy()
    xe[0] = x
    return SimpleNamespace(t=t, wrench_injected=w, x_e=xe, face_actual=xe.copy())


def _params():
    return AdmittanceParams.paper_defaults()


def test_a_ramp_is_one_step_from_its_first_tick_and_a_small_change_is_none():
    """First-order response x = (w / K_P)(1 - exp(-t / tau)) to a ramped 10 N, then a 0.3 N
    nudge that is no step: one readout, time zero at the tick before the ramp."""
    params = _params()
    k_p = float(params.K_Pc[0])
    watch = StepWatch(settle_hold_s=0.5, max_window_s=5.0)
    tau, t, x, out = 0.1, 0.0, 0.0, []
    for k in range(1200):
        t = k * DT
        w = 0.0 if t < 1.0 else min(10.0, 10.0 * (t - 1.0 + DT) / 0.05)  # 10 ticks of ramp
        if t >= 4.0:
            w = 10.3
        x += DT / tau * (w / k_p - x)
        out.append(watch.observe(_record(t, w, x), params))
    (r,) = watch.readouts
    assert [o for o in out if o is not None] == [r]
    assert r.t_step == pytest.approx(1.0 - DT)
    assert r.dq == pytest.approx(10.0) and r.static == pytest.approx(10.0 / k_p)
    # first order: 10-90 % rise tau ln 9 (plus the 50 ms ramp's spread), no overshoot
    assert r.rise_s == pytest.approx(tau * math.log(9.0), abs=0.03)
    assert r.overshoot_pct == pytest.approx(0.0, abs=1e-9)
    assert watch.active is None


def test_a_held_stiff_axis_gets_no_metrics_and_bad_settings_are_refused():
    params = _params()
    from dataclasses import replace

    stiff = replace(params, compliant=(False,) * 6)
    watch = StepWatch(settle_hold_s=0.2, max_window_s=0.5)
    for k in range(200):
        watch.observe(_record(k * DT, 0.0 if k < 10 else 20.0, 0.0), stiff)
    (r,) = watch.readouts
    assert r.rise_s is None and r.overshoot_pct is None and math.isnan(r.static)
    for bad in (dict(threshold=0.0), dict(band=1.5), dict(keep=0), dict(max_window_s=0.1)):
        with pytest.raises(ParameterError):
            StepWatch(**bad)
