"""The tick on which the sensor's tare completes starts the admittance: with a payload far off
the nominal one, that tick's end-face wrench must already be tared (the payload error removed
with the zero drift), or FVDAC sees it as a step (130 N at -25 %) and the reference leaps:
tracking at -25 % and +50 % payload latched `gate_speed` at t = 0.2 s before the fix."""

from __future__ import annotations

import numpy as np
import pytest

from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from robot.plant_params import TruePlantParams


@pytest.mark.parametrize("factor", [0.75, 1.5])
def test_the_first_admittance_tick_after_the_tare_sees_no_payload_error(factor):
    loop = DockingLoop(
        LoopConfig(scenario="tracking"), plant_params=TruePlantParams(payload_mass_factor=factor)
    )
    loop.submit(Command.make("run"))
    first = None
    while loop.t < 0.4:
        taring = loop.sensing.taring
        loop.tick()
        if taring and not loop.sensing.taring:
            first = loop.record  # the tick the tare completed on
    assert first is not None and loop.faults == []
    # at rest on that tick: what remains is the sensor's noise through the 10 Hz filter
    # (well under a newton), not the payload error of (factor - 1) * m * g
    payload_error = abs(factor - 1.0) * loop.geometry.payload_mass * 9.81
    assert payload_error > 100.0
    assert np.abs(first.wrench_face[:3]).max() < 0.02 * payload_error
    assert np.abs(first.x_e[:3]).max() < 1e-6  # [m]
    assert np.abs(first.x_e[3:]).max() < 1e-5  # [rad]
