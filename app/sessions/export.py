"""``stewart-dock recording export``: one table per channel (Parquet or CSV) with unit-named
columns, plus the paper-style figures the experiments draw, from a recording (finished or not).

Tables: ``tick`` (one row a tick; a 6-vector becomes six columns such as ``face_actual rx
[rad]`` or ``leg_forces leg3 [N]``), ``events`` (the audit trail; args and changes as JSON
text) and ``metadata`` (record, key, value). Figures: the docking run's wrench and pose
(paper Fig. 11) and alpha and damping on X (Fig. 12), drawn by app/experiments/docking.py's
own plotting from the recorded ticks, and for a tracking run its Fig. 9 panel
(app/experiments/tracking.py).
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from app.sessions import channels as C
from app.sessions.reading import LinearRead, read_linear
from app.sessions.recorder import RecordingError
from app.upper.loop_config import TickRecord

FORMATS = ("csv", "parquet")
_EVENT_COLUMNS = (
    ("t", "t [s]"),
    ("wall_time", "wall_time"),
    ("kind", "kind"),
    ("command", "command"),
    ("client", "client"),
    ("lease_holder", "lease_holder"),
    ("accepted", "accepted"),
    ("reason", "reason"),
    ("args", "args (json)"),
    ("changes", "changes [parameter, old, new] (json)"),
    ("detail", "detail"),
)


def _column_unit(field: str, k: int) -> str:
    _, _, (unit_t, unit_r) = C.TICK_FIELDS[field]
    return unit_t if k < 3 else unit_r


def tick_columns(ticks: list[dict]) -> dict[str, np.ndarray]:
    """The tick channel as columns named with their units."""
    cols: dict[str, np.ndarray] = {}
    for name, (_, unit) in C.TICK_SCALARS.items():
        cols[f"{name} [{unit}]"] = np.array([m[name] for m in ticks], dtype=float)
    for name in C.TICK_STRINGS:
        cols[name] = np.array([m[name] for m in ticks], dtype=object)
    for name, (_, parts, _) in C.TICK_FIELDS.items():
        block = np.array([[np.nan if v is None else v for v in m[name]] for m in ticks], float)
        block = block.reshape(len(ticks), 6)
        for k, part in enumerate(parts):
            cols[f"{name} {part} [{_column_unit(name, k)}]"] = block[:, k]
    return cols


def event_columns(events: list[dict]) -> dict[str, list]:
    cols: dict[str, list] = {}
    for key, column in _EVENT_COLUMNS:
        values = [e.get(key) for e in events]
        if key in ("args", "changes"):
            values = [None if v is None else json.dumps(v) for v in values]
        cols[column] = values
    return cols


def metadata_columns(read: LinearRead) -> dict[str, list]:
    rows = [(n, k, v) for n, data in read.metadata.items() for k, v in data.items()]
    return {
        "record": [r[0] for r in rows],
        "key": [r[1] for r in rows],
        "value": [r[2] for r in rows],
    }


def tick_records(ticks: list[dict]) -> list[TickRecord]:
    """The loop's own TickRecords again, from the tick messages (NaN where null)."""
    out = []
    for m in ticks:
        vec = {
            name: np.array([np.nan if v is None else v for v in m[name]], dtype=float)
            for name in C.TICK_FIELDS
        }
        out.append(
            TickRecord(
                t=m["t"],
                contact_force_max=m["contact_force_max"],
                pin_lateral_max=m["pin_lateral_max"],
                phase=m["phase"],
                **vec,
            )
        )
    return out


def _write_table(columns: dict, path: Path, fmt: str) -> Path:
    import pyarrow as pa

    table = pa.table(
        {
            k: list(v) if isinstance(v, np.ndarray) and v.dtype == object else v
            for k, v in columns.items()
        }
    )
    if fmt == "parquet":
        import pyarrow.parquet as pq

        path = path.with_suffix(".parquet")
        pq.write_table(table, path)
    else:
        import pyarrow.csv as pc

        path = path.with_suffix(".csv")
        pc.write_csv(table, path)
    return path


def figures(read: LinearRead, ticks: list[dict], out: Path) -> list[Path]:
    """The experiments' figures drawn from the recorded ticks."""
    from app.experiments import docking, tracking

    if len(ticks) < 2:
        return []
    run = read.metadata.get("run", {})
    records = tick_records(ticks)
    start = np.array(json.loads(run.get("start_face_pose", "null")) or ticks[0]["face_planned"])
    home = np.array(json.loads(run.get("home_face_pose", "null")) or ticks[0]["face_planned"])
    # what the experiments' column builders read of their loop: the poses they measure from
    loop_view = SimpleNamespace(
        scenario=SimpleNamespace(start_face_pose=start), cell=SimpleNamespace(home_face_pose=home)
    )
    cols = docking._columns(records, loop_view)
    written = [out / "wrench_pose.png", out / "alpha_damping_x.png"]
    docking._plot_wrench_pose(written[0], cols)
    docking._plot_alpha(written[1], cols)
    if run.get("scenario") == "tracking":
        from app.experiments.recording import stack

        ref, act = stack(records, "face_reference"), stack(records, "face_actual")
        t_cols = {
            "t [s]": stack(records, "t"),
            "F_z applied [N]": stack(records, "wrench_injected")[:, 2],
            "F_z sensed at face [N]": stack(records, "wrench_face")[:, 2],
            "z reference [mm]": (ref[:, 2] - home[2]) * 1e3,
            "z actual [mm]": (act[:, 2] - home[2]) * 1e3,
            "tracking error [mm]": np.linalg.norm(ref[:, :3] - act[:, :3], axis=1) * 1e3,
        }
        written.append(out / "tracking.png")
        tracking._plot(written[-1], t_cols, run.get("label", "recording"))
    return written


def export(path, out, fmt: str = "parquet") -> list[Path]:
    """Write the tables and figures of recording ``path`` into folder ``out``."""
    if fmt not in FORMATS:
        raise RecordingError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    read = read_linear(path)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ticks = read.payloads(C.TICK_TOPIC)
    written = [
        _write_table(tick_columns(ticks), out / "tick", fmt),
        _write_table(event_columns(read.payloads(C.EVENT_TOPIC)), out / "events", fmt),
        _write_table(metadata_columns(read), out / "metadata", fmt),
    ]
    return written + figures(read, ticks, out)
