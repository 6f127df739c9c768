"""MCAP recording beside the loop: every tick and the audit trail read back, drops counted,
unfinished files read linearly and repaired, and a SIGKILL loses at most the last second."""

from __future__ import annotations

import os
import shutil
import signal
import time

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader

from app.sessions import channels as C
from app.sessions.loop_tap import RECORD_START, RECORD_STOP
from app.sessions.reading import info, read_linear, repair
from app.sessions.recorder import Recorder, RecorderParams, RecordingError
from app.upper.loop import LoopConfig
from app.upper.messages import Command
from app.upper.runtime import ProcessRuntime, Runtime


@pytest.fixture(scope="module")
def runtime():
    return Runtime(LoopConfig(sensor_noise=False), speed=0.0, run=True)


def _ticks(path):
    return read_linear(path).payloads(C.TICK_TOPIC)


def test_every_tick_and_every_command_is_read_back(runtime, tmp_path):
    path = tmp_path / "r.mcap"
    runtime.submit(Command.make(RECORD_START, client="viser-1", path=str(path)))
    records = []
    for k in range(300):
        if k == 100:
            runtime.submit(Command.make("admittance", client="viser-1", beta=1.5))
            runtime.submit(Command.make("arsmc", client="viser-2", eta=-1.0))  # refused
        if k == 200:
            runtime.submit(Command.make("estop", client="viser-2"))
        runtime.step_once()
        records.append(runtime.loop.record)
    runtime.submit(Command.make(RECORD_STOP, client="viser-1"))
    runtime.step_once()
    ticks = _ticks(path)
    first = ticks[0]["tick"]
    assert [m["tick"] for m in ticks] == list(range(first, first + 300))  # in order, no gap
    for msg, rec in zip(ticks, records, strict=True):  # JSON floats read back bit for bit
        assert msg["t"] == rec.t
        assert msg["face_actual"] == rec.face_actual.tolist()
        assert msg["leg_forces"] == rec.leg_forces.tolist()
    log_ns = [m["timestamp"]["sec"] * 10**9 + m["timestamp"]["nsec"] for m in ticks]
    assert set(np.diff(log_ns)) == {5_000_000}  # the timeline is sim time, 5 ms a tick
    events = read_linear(path).payloads(C.EVENT_TOPIC)
    commands = [e for e in events if e["kind"] == "command"]
    beta = next(e for e in commands if e["command"] == "admittance")
    assert beta["accepted"] and beta["client"] == "viser-1"
    assert beta["changes"] == [["admittance.beta", 1.2, 1.5]]
    refused = next(e for e in commands if e["command"] == "arsmc")
    assert not refused["accepted"] and "eta" in refused["reason"]
    assert any(e["kind"] == "fault" and e["detail"] == "estop" for e in events)
    assert any(e["kind"] == "run_state" and e["detail"] == "running -> estop" for e in events)
    stop = [e for e in events if e["kind"] == "note"][-1]
    assert stop["detail"] == "recording stopped" and stop["client"] == "viser-1"
    meta = read_linear(path).metadata
    assert meta["run"]["seed"] == "0" and "admittance.beta" in meta["parameters"]
    assert meta["versions"]["mcap"] == "1.6.0" and "payload_mass" in meta["geometry"]
    assert dict(runtime.latest().recording)["closed"] is True


@pytest.mark.parametrize("bad", ["x.txt", "nodir/x.mcap", "", None, 3])
def test_a_bad_recording_path_is_refused_and_nothing_is_created(runtime, tmp_path, bad):
    before = set(os.listdir(tmp_path))
    runtime.loop.last_refusal = ""
    path = str(tmp_path / bad) if isinstance(bad, str) and bad else bad
    runtime.submit(Command.make(RECORD_START, path=path))
    runtime.step_once()
    assert runtime.session.recorder is None
    assert "record_start" in runtime.loop.last_refusal
    assert set(os.listdir(tmp_path)) == before


def test_an_existing_file_is_never_overwritten(tmp_path):
    path = tmp_path / "r.mcap"
    path.write_bytes(b"keep")
    with pytest.raises(RecordingError, match="exists"):
        Recorder(path, {})
    assert path.read_bytes() == b"keep"


def test_a_full_queue_drops_counts_and_says_so_in_the_file(runtime, tmp_path):
    path = tmp_path / "d.mcap"
    rec = Recorder(path, {}, RecorderParams(queue_limit=3, poll_period=1.0, flush_period=1.0))
    record = runtime.step_once() and runtime.loop.record
    for k in range(10):
        rec.tick(k, "running", 0.0, record)
    assert rec.dropped == 7 and dict(rec.status())["dropped"] == 7
    rec.close()
    read = read_linear(path)
    assert len(read.payloads(C.TICK_TOPIC)) == 3
    drops = [e for e in read.payloads(C.EVENT_TOPIC) if e["kind"] == "drop"]
    assert len(drops) == 1 and drops[0]["detail"].startswith("7 item(s) dropped")


def test_an_unfinished_file_is_read_linearly_and_repaired(runtime, tmp_path):
    path = tmp_path / "u.mcap"
    runtime.submit(Command.make(RECORD_START, path=str(path)))
    for _ in range(200):
        runtime.step_once()
    time.sleep(0.4)  # past a flush
    copy = tmp_path / "copy.mcap"
    shutil.copy(path, copy)  # what a crash leaves: no summary, no footer
    runtime.submit(Command.make(RECORD_STOP))
    runtime.step_once()
    with open(copy, "rb") as f, pytest.raises(McapError):  # the indexed reader wants a footer
        make_reader(f).get_summary()
    found = info(copy)
    assert not found["finished"] and found["channels"][C.TICK_TOPIC]["messages"] >= 150
    fixed = repair(copy, tmp_path / "fixed.mcap")
    with open(fixed, "rb") as f:
        reader = make_reader(f)
        stats = reader.get_summary().statistics
        assert stats.message_count == len(read_linear(copy).messages)
        # indexed: a time range is found by the chunk index, in order
        t = [m.log_time for _, _, m in reader.iter_messages(topics=[C.TICK_TOPIC])]
    assert t == sorted(t) and info(fixed)["finished"]


def test_sigkill_of_the_recording_process_loses_at_most_the_last_second(tmp_path):
    """The loop and its recorder in the isolated child (ProcessRuntime), paced at real time,
    killed with SIGKILL: every tick up to within 1 s of the kill is in the file, no gap."""
    path = tmp_path / "k.mcap"
    rt = ProcessRuntime(LoopConfig(sensor_noise=False), speed=1.0, run=True)
    try:
        rt.start()
        rt.submit(Command.make(RECORD_START, path=str(path)))
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            snap = rt.latest()
            if dict(snap.recording).get("ticks", 0) > 400:
                break
            time.sleep(0.01)
        time.sleep(0.5)
        seen = rt.latest().tick  # a tick the loop has done before the kill
        os.kill(rt._child.proc.pid, signal.SIGKILL)
        rt._child.proc.join(10.0)
    finally:
        rt.stop()
    ticks = [m["tick"] for m in _ticks(path)]
    assert ticks == list(range(ticks[0], ticks[-1] + 1))  # in order, no gap
    assert ticks[-1] >= seen - round(1.0 / 0.005), (ticks[-1], seen)


def test_recording_shows_duration_and_size_in_the_snapshot(runtime, tmp_path):
    path = tmp_path / "s.mcap"
    runtime.submit(Command.make(RECORD_START, path=str(path)))
    for _ in range(100):
        runtime.step_once()
    time.sleep(0.4)
    for _ in range(21):
        runtime.step_once()
    status = dict(runtime.latest().recording)
    assert status["path"] == str(path) and status["dropped"] == 0
    assert 0 < status["bytes"] <= path.stat().st_size
    assert status["duration_s"] == pytest.approx((status["ticks"] - 1) * 0.005)
    runtime.submit(Command.make(RECORD_STOP))
    runtime.step_once()
    assert np.isclose(info(path)["duration_s"], 120 * 0.005)
