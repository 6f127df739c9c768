"""Every console range is one the loop can run (issue 13 item 9): each tunable parameter at
both ends of its range (and inside) is applied by a real loop without a refusal, and a tick
after it leaves every output finite. ``filter cutoff = 1e-300`` passed the console's old
range (0, 100) Hz and was then refused by the loop as a singular matrix."""

from __future__ import annotations

import numpy as np

from app.console.specs import PARAMS, ConsoleInputError
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command


def _ends(iv, step: float) -> list[float]:
    """The extreme values a client may send: the ends, or just inside an open one."""
    lo = iv.lo + (1e-9 if iv.lo == 0 else abs(iv.lo) * 1e-9) if iv.lo_open else iv.lo
    hi = iv.hi * (1 - 1e-12) if iv.hi_open else iv.hi
    return [lo, 0.5 * (lo + hi), hi]


def _values(spec):
    if spec.shape == "scalar":
        return _ends(spec.interval, spec.step)
    if spec.shape == "axes":
        out = []
        for part, iv in ((0, spec.interval), (3, spec.interval_rot)):
            for v in _ends(iv, spec.step):
                d = list(spec.default)
                d[part : part + 3] = [v] * 3
                out.append(tuple(d))
        return out
    return []


def test_the_loop_runs_every_value_inside_every_console_range():
    loop = DockingLoop(LoopConfig(scenario="hold"))
    loop.submit(Command.make("run"))
    loop.tick()
    tried = 0
    for spec in PARAMS:
        for value in _values(spec):
            if spec.key in ("arsmc.m_min", "arsmc.m_max"):
                continue  # bounded by each other (check_relations), tested in test_console_specs
            try:
                parsed = spec.parse(value)
            except ConsoleInputError:
                raise AssertionError(f"{spec.key} = {value} inside its range is refused") from None
            loop.last_refusal = ""
            loop.submit(Command.make(spec.kind, **{spec.arg: parsed}))
            loop.tick()
            assert loop.last_refusal == "", (spec.key, value, loop.last_refusal)
            assert np.all(np.isfinite(loop.record.leg_forces)), (spec.key, value)
            tried += 1
            loop.submit(Command.make(spec.kind, **{spec.arg: spec.default}))
            loop.tick()
    assert tried > 40


def test_the_filter_cutoff_range_is_the_sliders_own():
    spec = next(p for p in PARAMS if p.key == "filter.cutoff_hz")
    for bad in (1e-300, 0.0, 0.4, 99.6, 100.0):
        try:
            spec.parse(bad)
        except ConsoleInputError:
            continue
        raise AssertionError(f"filter cutoff {bad} passes the console's range")
