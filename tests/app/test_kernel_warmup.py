"""DockingLoop compiles (or loads from numba's cache) every kernel specialization its ticks use
while it is constructed, not in a tick: a paced loop (the console) would read a first call's
compile or cache load (50 ms - 2 s) as overruns and fault.

Checked in a fresh interpreter (this test process may already hold the specializations other
tests made): the count of compiled signatures of every numba dispatcher in robot/, control/
and app/ must not change over a docking run (the damping law switched on the way), the
last-resort hold after an internal error, an E-stop hold and a run on the general path.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r"""
import importlib, json, pkgutil
from numba.core.registry import CPUDispatcher
import numpy as np
import app, control, robot
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command

def dispatchers():
    found = {}
    for pkg in (robot, control, app):
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if ".console" in info.name:
                continue
            for value in vars(importlib.import_module(info.name)).values():
                if isinstance(value, CPUDispatcher):
                    found[value.py_func.__module__ + "." + value.py_func.__qualname__] = value
    return found

loop = DockingLoop(LoopConfig(scenario="docking"))
kernels = dispatchers()
before = {name: len(d.signatures) for name, d in kernels.items()}
loop.submit(Command.make("run"))
for k in range(3400):  # the whole docking, batched substeps, the damping law switched twice
    if k in (600, 900):
        loop.submit(Command.make("controllers", damping="fixed" if k == 600 else "variable"))
    loop.tick()
    if k == 800:
        switched = loop.admittance_params.damping
docked = loop.phase.value
loop.arsmc.commit(loop.arsmc.state.m_hat * np.nan, loop.arsmc.s)  # internal_error: safe hold
for _ in range(20):
    loop.tick()
held = loop.faults
loop.submit(Command.make("estop"))
for _ in range(100):  # held: the last-resort servo on the general path
    loop.tick()
general = DockingLoop(LoopConfig(scenario="docking"))
general.lower._batched_substeps = lambda *a: (0, None)  # every substep on the general path
general.submit(Command.make("run"))
for _ in range(1200):
    general.tick()
new = {n: len(d.signatures) - before[n] for n, d in kernels.items()}
new = {n: k for n, k in new.items() if k}
print(json.dumps({"new": new, "docked": docked, "kernels": len(kernels),
                  "faults": general.faults, "held": held, "switched": switched}))
"""


def test_no_kernel_is_compiled_or_loaded_in_a_tick():
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["kernels"] >= 15  # the scan found the project's kernels
    assert result["docked"] == "docked" and result["faults"] == []
    assert "internal_error" in result["held"] and result["switched"] == "fixed"
    assert result["new"] == {}, f"specializations made during ticks: {result['new']}"
