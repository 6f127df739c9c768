"""Replay: the snapshots a recording plays back are the live loop's, play/pause/rate/scrub on
sim time, nothing it is sent moves anything, and the console disables its robot controls."""

from __future__ import annotations

import numpy as np
import pytest

from app.console.server import build_console
from app.sessions.loop_tap import RECORD_START, RECORD_STOP
from app.sessions.replay import REPLAY_REFUSAL, ReplayRuntime
from app.upper.loop import LoopConfig
from app.upper.messages import Command
from app.upper.runtime import Runtime

_SAME = ("face_pose", "planned_face_pose", "leg_lengths", "leg_forces", "x_e", "alpha", "damping")


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "r.mcap"
    rt = Runtime(LoopConfig(scenario="tracking", sensor_noise=False), speed=0.0, run=True)
    rt.submit(Command.make(RECORD_START, path=str(path)))
    live = []
    for k in range(400):
        if k == 200:
            rt.submit(Command.make("admittance", client="viser-1", beta=1.6))
        live.append(rt.step_once())
    rt.submit(Command.make(RECORD_STOP))
    rt.step_once()
    return path, live


def test_the_replayed_snapshot_is_the_live_one(recorded):
    path, live = recorded
    replay = ReplayRuntime(path)
    for snap in live[::37]:
        played = replay.snapshot(replay.source.at(snap.t))
        assert played.tick == snap.tick and played.t == snap.t
        # the platform placed from the face pose and the geometry, as the loop places it
        np.testing.assert_allclose(played.platform_position, snap.platform_position, atol=1e-12)
        np.testing.assert_allclose(played.platform_quat_wxyz, snap.platform_quat_wxyz, atol=1e-12)
        for name in _SAME:
            assert getattr(played, name) == getattr(snap, name), name
        np.testing.assert_allclose(played.tracking_error, snap.tracking_error, atol=1e-15)
    assert dict(replay.params_at(0.5))["admittance.beta"] == 1.2
    assert dict(replay.params_at(live[-1].t))["admittance.beta"] == 1.6  # from the audit trail
    replay.stop()


def test_play_pause_rate_and_scrub_run_on_sim_time(recorded):
    path, _live = recorded
    clock = Clock()
    replay = ReplayRuntime(path, clock=clock)
    t_first, t_last = replay.source.t_first, replay.source.t_last
    assert replay.latest().t == t_first
    replay.set_rate(0.25)
    replay.play()
    clock.now += 2.0
    assert replay.position() == pytest.approx(t_first + 0.5)
    replay.set_rate(4.0)
    clock.now += 0.25
    assert replay.position() == pytest.approx(t_first + 1.5)
    replay.pause()
    clock.now += 5.0
    assert replay.latest().t == pytest.approx(t_first + 1.5, abs=0.005)
    assert replay.seek(99.0) == t_last and replay.seek(-1.0) == t_first
    replay.play()
    clock.now += 10.0
    assert replay.position() == t_last and not replay.playing  # stops at the end
    with pytest.raises(ValueError):
        replay.set_rate(2.0)
    replay.stop()


def test_nothing_sent_to_a_replay_moves_anything(recorded):
    path, _ = recorded
    replay = ReplayRuntime(path)
    before = replay.latest()
    replay.submit(Command.make("run", client="viser-1"))
    after = replay.latest()
    assert REPLAY_REFUSAL in after.last_refusal and after.tick == before.tick
    with pytest.raises(TypeError):
        replay.submit("run")
    replay.stop()


@pytest.fixture(scope="module")
def server():
    import viser

    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def test_a_console_on_a_replay_disables_its_robot_controls_and_compares(server, recorded, tmp_path):
    path, _live = recorded
    replay = ReplayRuntime(path, compare=path)
    console = build_console(
        server, replay, environment_map=False, start=False, preset_dir=tmp_path, record_dir=tmp_path
    )
    panel = console.replay
    assert panel is not None and all(h.disabled for h in panel.disabled)
    assert (
        console.panel.buttons["run"].disabled and console.panel.widgets["admittance.beta"].disabled
    )
    t = panel.scrub(1.5)
    times, _ = console.plots.history.ordered()
    assert times[0] >= 0.0 and times[-1] == pytest.approx(1.5, abs=0.005) and len(times) > 50
    ago, mine, theirs = panel.compare_data(t)
    seen = np.isfinite(mine)
    # every grid instant inside the recording, up to the instant itself; the same file twice
    assert np.array_equal(seen, t + ago >= replay.source.t_first) and seen[-1]
    assert np.array_equal(mine[seen], theirs[seen])
    console.update()
    assert console.scene is not None
    replay.stop()


def test_the_replay_shows_the_faults_the_loop_had(tmp_path):
    """The fault list of every replayed tick equals the live snapshot's: none, the E-stop
    latched, none again after the operator's clear (from the recorded events)."""
    path = tmp_path / "f.mcap"
    rt = Runtime(LoopConfig(scenario="tracking", sensor_noise=False), speed=0.0, run=True)
    rt.submit(Command.make(RECORD_START, path=str(path)))
    live = []
    for k in range(300):
        if k == 60:
            rt.submit(Command.make("estop", client="viser-1"))
        if k == 240:  # held still since the E-stop: at rest
            rt.submit(Command.make("clear_estop", client="viser-1"))
            rt.submit(Command.make("run", client="viser-1"))
        live.append(rt.step_once())
    rt.submit(Command.make(RECORD_STOP))
    rt.step_once()
    faults = [snap.faults for snap in live]
    assert faults[0] == () and "estop" in faults[100] and faults[-1] == ()  # all three seen
    replay = ReplayRuntime(path)
    for snap in live:
        played = replay.snapshot(replay.source.at(snap.t))
        assert played.tick == snap.tick and played.faults == snap.faults, snap.t
    replay.stop()
