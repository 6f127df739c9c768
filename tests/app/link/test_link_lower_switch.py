"""The lower computer's rules on when a command takes effect (docs/protocol.md 1 and 3.3): from
the first 1 ms servo substep that starts after it arrived, within the period of the State it
answers; late (counted missed, applied at the next boundary) when it arrived after the
period's last substep started; an E-stop from the substep after its arrival."""

import sys
from pathlib import Path

import pytest

from app.link.errors import LinkConfigError
from app.link.lower_rules import LowerConfig
from app.link.protocol import DriveState, Flag, Mode

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_link_lower_rules import LIMITS, T_NS, UPPER, Bench


def _arrive(b: Bench, data, offset_ns: int):
    """``data`` arriving ``offset_ns`` after the newest State was sent (at b.now - T)."""
    return b.rules.receive(data, UPPER, b.now - T_NS + offset_ns)


@pytest.mark.parametrize(
    ("offset_us", "substep"),
    [(0, 0), (1, 1), (999, 1), (1000, 1), (1001, 2), (2600, 3), (4000, 4)],
)
def test_a_run_command_takes_effect_from_the_first_substep_starting_after_its_arrival(
    offset_us, substep
):
    b = Bench()
    b.arm()
    target, v = (0.601,) * 6, (0.01,) * 6
    assert _arrive(b, b.command(length=target, rate=v), offset_us * 1000) is None
    switch = b.rules.switch()
    assert switch.substep == substep and switch.setpoint.length == target
    assert switch.setpoint.command.echo == b.state.sequence and b.rules.switch() is None
    applied, missed = b.rules.counts().applied, b.rules.counts().missed
    sp = b.tick()  # the next boundary continues from it (coasting), nothing missed
    assert sp.command is None and sp.drive_state is DriveState.RUN
    assert sp.length == pytest.approx(switch.setpoint.at(0.005)[0]) and sp.rate == v
    counts = b.rules.counts()
    assert (counts.applied, counts.missed, counts.late) == (applied, missed, 0)
    assert b.state.applied_echo == switch.setpoint.command.echo
    assert b.state.rtt_us == offset_us


def test_a_command_after_the_last_substep_started_is_late_counted_missed_and_applied_next():
    b = Bench()
    b.arm()
    before = b.rules.counts()
    assert _arrive(b, b.command(length=(0.602,) * 6), 4_001_000) is None
    assert b.rules.switch() is None
    sp = b.tick()  # applied at the next boundary, for that period
    assert sp.command is not None and sp.length == (0.602,) * 6
    counts = b.rules.counts()
    assert counts.late == 1 and counts.missed == before.missed + 1
    assert counts.applied == before.applied + 1 and b.state.missed == counts.missed
    # and the one after it, on time, is applied within its period again
    assert _arrive(b, b.command(length=(0.603,) * 6), 1_500_000) is None
    assert b.rules.switch().substep == 2
    b.tick()
    assert b.rules.counts().late == 1 and b.rules.counts().missed == before.missed + 1


def test_no_command_is_a_missed_period_that_coasts_as_before():
    b = Bench()
    b.arm()
    missed = b.rules.counts().missed
    assert b.rules.switch() is None
    assert b.tick().command is None and b.rules.counts().missed == missed + 1


def test_hold_and_arming_from_hold_and_commands_while_estopped():
    b = Bench()
    b.arm()
    assert _arrive(b, b.command(mode=Mode.HOLD), 1_000_000) is None
    assert b.rules.switch() is None  # a HOLD takes effect at the boundary, from the pose there
    assert b.tick().drive_state is DriveState.HOLD and b.rules.counts().late == 0
    held = b.setpoints[-1].length
    b.tick()
    assert _arrive(b, b.command(flags=Flag.ARM, length=held), 2_000_000) is None
    switch = b.rules.switch()  # re-arming is a RUN command: within the period
    assert switch.substep == 2 and b.rules.drive_state is DriveState.RUN
    b.tick()
    assert _arrive(b, b.command(mode=Mode.ESTOP), 500_000) is None
    switch = b.rules.switch()  # the E-stop from the substep after its arrival
    assert switch.substep == 1 and switch.setpoint.drive_state is DriveState.ESTOP
    assert b.rules.switch() is None  # once
    assert b.tick().drive_state is DriveState.ESTOP
    assert _arrive(b, b.command(mode=Mode.HOLD, flags=Flag.CLEAR_ESTOP), 1_000_000) is None
    assert b.rules.switch() is None  # while E-stopped everything waits for the boundary
    assert b.tick().drive_state is DriveState.HOLD


def test_an_estop_after_the_period_s_command_switches_again_later_in_the_period():
    b = Bench()
    b.arm()
    assert _arrive(b, b.command(), 1_200_000) is None
    assert b.rules.switch().substep == 2
    assert _arrive(b, b.command(mode=Mode.ESTOP), 3_500_000) is not None  # a second answer
    switch = b.rules.switch()  # ... but an E-stop all the same
    assert switch.substep == 4 and switch.setpoint.drive_state is DriveState.ESTOP
    missed = b.rules.counts().missed
    assert b.tick().drive_state is DriveState.ESTOP and b.rules.counts().missed == missed


def test_substeps_is_validated():
    for bad in (0, -1, 2.5, True):
        with pytest.raises(LinkConfigError):
            LowerConfig(peer=UPPER, limits=LIMITS, substeps=bad)


def test_at_the_boundary_timing_a_run_command_waits_for_the_next_boundary_and_is_not_late():
    b = Bench(apply_at="boundary")
    b.arm()
    assert _arrive(b, b.command(length=(0.602,) * 6), 4_500_000) is None
    assert b.rules.switch() is None  # applied at the next boundary, as the first timing did
    sp = b.tick()
    assert sp.length == (0.602,) * 6 and b.rules.counts().late == 0
    assert _arrive(b, b.command(mode=Mode.ESTOP), 1_000_000) is None
    assert b.rules.switch().substep == 1  # an E-stop still stops within the period
    with pytest.raises(LinkConfigError):
        LowerConfig(peer=UPPER, limits=LIMITS, apply_at="soon")
