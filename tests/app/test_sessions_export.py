"""Export of a recording: one table per channel with unit-named columns, and the figures."""

from __future__ import annotations

import numpy as np
import pyarrow.csv as pc
import pyarrow.parquet as pq
import pytest

from app.cli import main
from app.sessions.loop_tap import RECORD_START, RECORD_STOP
from app.upper.loop import LoopConfig
from app.upper.messages import Command
from app.upper.runtime import Runtime


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "r.mcap"
    rt = Runtime(LoopConfig(scenario="tracking", sensor_noise=False), speed=0.0, run=True)
    rt.submit(Command.make(RECORD_START, path=str(path)))
    faces = []
    for k in range(240):
        if k == 50:
            rt.submit(Command.make("admittance", client="viser-3", K_Pc=(4.0,) * 6))
        rt.step_once()
        faces.append(rt.loop.record.face_actual.copy())
    rt.submit(Command.make(RECORD_STOP))
    rt.step_once()
    return path, np.array(faces)


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_export_writes_unit_named_tables_and_the_figures(recording, tmp_path, fmt):
    path, faces = recording
    out = tmp_path / fmt
    assert main(["recording", "export", str(path), "--format", fmt, "--out", str(out)]) == 0
    read = pq.read_table if fmt == "parquet" else pc.read_csv
    ticks = read(out / f"tick.{fmt}")
    assert ticks.num_rows == len(faces)
    for k, axis in enumerate(("x", "y", "z", "rx", "ry", "rz")):
        unit = "m" if k < 3 else "rad"
        column = np.asarray(ticks.column(f"face_actual {axis} [{unit}]"))
        np.testing.assert_array_equal(column, faces[:, k])  # exact through JSON and the table
    np.testing.assert_allclose(np.diff(np.asarray(ticks.column("t [s]"))), 0.005, atol=1e-12)
    assert "leg_forces leg6 [N]" in ticks.column_names and "phase" in ticks.column_names
    events = read(out / f"events.{fmt}").to_pylist()
    change = next(e for e in events if e["command"] == "admittance")
    assert (
        change["client"] == "viser-3"
        and "admittance.K_Pc" in change["changes [parameter, old, new] (json)"]
    )
    meta = read(out / f"metadata.{fmt}").to_pylist()
    assert {"record": "run", "key": "scenario", "value": "tracking"} in meta
    for png in ("wrench_pose.png", "alpha_damping_x.png", "tracking.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_export_of_a_missing_file_is_refused(tmp_path, capsys):
    assert main(["recording", "export", str(tmp_path / "none.mcap"), "--out", str(tmp_path)]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_recording_info_and_repair_on_the_command_line(recording, tmp_path, capsys):
    path, faces = recording
    assert main(["recording", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "finished (indexed)" in text and f"{len(faces)} messages" in text
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # a crash mid-write
    assert main(["recording", "info", str(cut)]) == 0
    assert "unfinished" in capsys.readouterr().out
    fixed = tmp_path / "fixed.mcap"
    assert main(["recording", "repair", str(cut), "--out", str(fixed)]) == 0
    assert main(["recording", "info", str(fixed)]) == 0
    assert "finished (indexed)" in capsys.readouterr().out
    assert main(["recording", "repair", str(cut), "--out", str(fixed)]) == 2  # never overwrites
