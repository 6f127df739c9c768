"""``stewart-dock console --replay PATH.mcap``: a RuntimeLike that plays a recording.

:class:`TickSource` finds the tick at any sim time: in a finished file through its chunk index
(``make_reader``: one chunk read and decoded per seek, a few ms in a 10-minute file,
benchmarks/recording.py), in an unfinished one from a linear read held in memory (repair it
for long files). :class:`ReplayRuntime` turns the tick at its play position into the same
:class:`~app.upper.messages.Snapshot` the live loop publishes (the platform pose from the face pose
and the geometry, exactly as the loop places it), so the console's scene and plots run
unchanged. Nothing it is sent moves anything: every command is refused with the reason.
"""

from __future__ import annotations

import bisect
import json
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader

from app.sessions import channels as C
from app.sessions.reading import RecordingReadError, read_linear
from app.upper.messages import Command, Snapshot
from app.upper.quaternions import rotation_wxyz

RATES = (0.25, 1.0, 4.0)
REPLAY_REFUSAL = "this console replays a recording: controls that move the robot are disabled"
_TICK_NS = 5_000_000


class TickSource:
    """The tick messages of one recording, by sim time."""

    def __init__(self, path) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self._file = None
        self._reader = None
        self._linear: list[tuple[int, bytes]] | None = None
        try:
            self._file = open(self.path, "rb")
        except OSError as exc:
            raise RecordingReadError(f"cannot read {self.path}: {exc.strerror or exc}") from None
        try:
            self._reader = make_reader(self._file)
            summary = self._reader.get_summary()
            if summary is None:
                raise McapError("no summary")
            self.metadata = {m.name: dict(m.metadata) for m in self._reader.iter_metadata()}
            first = self._first(None)
            last = self._first(None, reverse=True)
            self.events = [
                json.loads(m.data) for _, _, m in self._reader.iter_messages(topics=[C.EVENT_TOPIC])
            ]
            self.finished = True
        except McapError:  # unfinished: read it linearly once
            self._file.close()
            self._file = self._reader = None
            read = read_linear(self.path)
            self.metadata = read.metadata
            self._linear = [(lt, d) for topic, lt, _, d in read.messages if topic == C.TICK_TOPIC]
            self.events = read.payloads(C.EVENT_TOPIC)
            if not self._linear:
                raise RecordingReadError(f"{self.path} holds no tick") from None
            first = json.loads(self._linear[0][1])
            last = json.loads(self._linear[-1][1])
            self._times = [lt for lt, _ in self._linear]
            self.finished = False
        self.first, self.last = first, last
        self.t_first, self.t_last = float(first["t"]), float(last["t"])
        self._ns0 = _log_ns(first) - round(self.t_first * 1e9)

    def _first(self, start_ns: int | None, reverse: bool = False) -> dict:
        kwargs = {} if start_ns is None else {"starting_at": start_ns}
        for _, _, m in self._reader.iter_messages(topics=[C.TICK_TOPIC], reverse=reverse, **kwargs):
            return json.loads(m.data)
        raise RecordingReadError(f"{self.path} holds no tick")

    def at(self, t: float) -> dict:
        """The tick at sim time ``t`` [s] (the first at or after it; clamped to the ends)."""
        t = min(max(float(t), self.t_first), self.t_last)
        ns = self._ns0 + round(t * 1e9)
        with self._lock:
            if self._linear is not None:
                i = min(bisect.bisect_left(self._times, ns), len(self._linear) - 1)
                return json.loads(self._linear[i][1])
            try:
                return self._first(ns)
            except RecordingReadError:
                return self.last

    def window(self, t0: float, t1: float, every: int = 1) -> list[dict]:
        """Ticks with sim time in [t0, t1] (every ``every``-th)."""
        lo, hi = self._ns0 + round(t0 * 1e9), self._ns0 + round(t1 * 1e9)
        with self._lock:
            if self._linear is not None:
                i, j = bisect.bisect_left(self._times, lo), bisect.bisect_right(self._times, hi)
                return [json.loads(d) for _, d in self._linear[i:j:every]]
            out = []
            msgs = self._reader.iter_messages(topics=[C.TICK_TOPIC], starting_at=lo, ending_at=hi)
            for k, (_, _, m) in enumerate(msgs):
                if k % every == 0:
                    out.append(json.loads(m.data))
            return out

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def _log_ns(tick: dict) -> int:
    return int(tick["timestamp"]["sec"]) * 1_000_000_000 + int(tick["timestamp"]["nsec"])


def _t6(values) -> tuple:
    return tuple(0.0 if v is None else float(v) for v in values)


def recorded_geometry(metadata: dict):
    """The StewartGeometry a recording was made with (its metadata), else the default."""
    from robot.geometry import StewartGeometry

    fields = metadata.get("geometry", {})
    try:
        values = {k: json.loads(v) for k, v in fields.items()}
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        return StewartGeometry(**values)
    except (TypeError, ValueError):
        return StewartGeometry()


def recorded_cell(metadata: dict, geometry):
    from app.upper.world import DockingCell, Misalignment

    try:
        config = json.loads(metadata.get("run", {}).get("config", "{}"))
        mis = Misalignment(**config.get("misalignment", {}))
    except (TypeError, ValueError):
        mis = Misalignment()
    return DockingCell(geometry=geometry, misalignment=mis)


class ReplayRuntime:
    """Plays ``path`` (optionally beside ``compare``, a second recording for the plots)."""

    def __init__(self, path, compare=None, clock: Callable[[], float] = time.monotonic) -> None:
        from robot.kinematics import pose_to_matrix

        self._pose_to_matrix = pose_to_matrix
        self.source = TickSource(path)
        self.compare = TickSource(compare) if compare is not None else None
        self.geometry = recorded_geometry(self.source.metadata)
        self._cell = recorded_cell(self.source.metadata, self.geometry)
        run = self.source.metadata.get("run", {})
        self.scenario = run.get("scenario", "hold")
        self._params0 = {
            k: _tupled(json.loads(v)) for k, v in self.source.metadata.get("parameters", {}).items()
        }
        self._changes = sorted(
            (float(e.get("t", 0.0)), e["changes"])
            for e in self.source.events
            if e.get("kind") == "command" and e.get("accepted") and e.get("changes")
        )
        # the fault list's history from the audit trail: a latched fault adds its name, the
        # loop's fresh start (clear, reset, new scenario: the run state back to paused or
        # running out of estop or fault) empties it, as DockingLoop._start does
        self._fault_events = [
            (float(e.get("t", 0.0)), e["kind"], str(e.get("detail", "")))
            for e in self.source.events
            if e.get("kind") in ("fault", "run_state")
        ]
        self._clock = clock
        self._lock = threading.Lock()
        self.playing = False
        self.rate = 1.0
        self._t0, self._wall0 = self.source.t_first, clock()
        self.last_refusal = ""
        self._cache: tuple[int, Snapshot] | None = None

    # -- RuntimeLike ----------------------------------------------------------------------
    def submit(self, command: Command) -> None:
        if not isinstance(command, Command):
            raise TypeError(f"expected a Command, got {type(command).__name__}")
        self.last_refusal = f"{command.kind}: {REPLAY_REFUSAL}"

    def latest(self) -> Snapshot:
        tick = self.source.at(self.position())
        if self._cache is not None and self._cache[0] == tick["tick"]:
            if self._cache[1].last_refusal == self.last_refusal:
                return self._cache[1]
        snap = self.snapshot(tick)
        self._cache = (tick["tick"], snap)
        return snap

    def fixed_face_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self._cell.fixed_face()

    def start(self) -> None:
        pass

    def stop(self) -> None:
        self.source.close()
        if self.compare is not None:
            self.compare.close()

    # -- playing ----------------------------------------------------------------------------
    def position(self) -> float:
        """Sim time [s] being shown."""
        with self._lock:
            if not self.playing:
                return self._t0
            t = self._t0 + (self._clock() - self._wall0) * self.rate
            if t >= self.source.t_last:  # the end: stop there
                self.playing, self._t0 = False, self.source.t_last
                return self._t0
            return t

    def seek(self, t: float) -> float:
        t = min(max(float(t), self.source.t_first), self.source.t_last)
        with self._lock:
            self._t0, self._wall0 = t, self._clock()
        return t

    def play(self) -> None:
        t = self.position()
        with self._lock:
            if t >= self.source.t_last:
                t = self.source.t_first
            self._t0, self._wall0, self.playing = t, self._clock(), True

    def pause(self) -> None:
        t = self.position()
        with self._lock:
            self._t0, self.playing = t, False

    def set_rate(self, rate: float) -> None:
        if rate not in RATES:
            raise ValueError(f"rate must be one of {RATES}, got {rate!r}")
        t = self.position()
        with self._lock:
            self._t0, self._wall0, self.rate = t, self._clock(), float(rate)

    # -- snapshots --------------------------------------------------------------------------
    def params_at(self, t: float) -> tuple[tuple[str, object], ...]:
        """The parameters running at sim time ``t``: the recorded start set with every
        accepted change up to ``t`` (the audit trail)."""
        params = dict(self._params0)
        for t_change, changes in self._changes:
            if t_change > t:
                break
            for key, _old, new in changes:
                params[key] = _tupled(new)
        return tuple(params.items())

    def faults_at(self, t: float) -> tuple[str, ...]:
        """The loop's latched faults at sim time ``t``, from the recorded events."""
        faults: list[str] = []
        for t_event, kind, detail in self._fault_events:
            if t_event > t:
                break
            if kind == "fault":
                if detail not in faults:
                    faults.append(detail)
            else:
                old, _, new = detail.partition(" -> ")
                if old in ("estop", "fault") and new in ("paused", "running"):
                    faults.clear()
        return tuple(faults)

    def snapshot(self, m: dict) -> Snapshot:
        face = np.array(_t6(m["face_actual"]))
        p_face, R = self._pose_to_matrix(face)
        p = p_face - R @ self.geometry.face_in_platform
        w, x, y, z = rotation_wxyz(R)
        ref = np.array(_t6(m["face_reference"]))
        return Snapshot(
            tick=int(m["tick"]),
            t=float(m["t"]),
            run_state=m["run_state"],
            scenario=self.scenario,
            last_refusal=self.last_refusal,
            platform_position=tuple(float(v) for v in p),
            platform_quat_wxyz=(float(w), float(x), float(y), float(z)),
            face_pose=tuple(face.tolist()),
            planned_face_pose=tuple(ref.tolist()),
            leg_lengths=_t6(m["leg_lengths"]),
            stroke_usage=_t6(m["stroke_usage"]),
            leg_forces=_t6(m["leg_forces"]),
            wrench_raw=_t6(m["wrench_raw"]),
            wrench_filtered=_t6(m["wrench_filtered"]),
            wrench_face=_t6(m["wrench_face"]),
            wrench_injected=_t6(m["wrench_injected"]),
            x_e=_t6(m["x_e"]),
            alpha=_t6(m["alpha"]),
            damping=_t6(m["damping"]),
            tracking_error=tuple((ref - face).tolist()),
            sliding=_t6(m["sliding"]),
            inertia_estimate=_t6(m["inertia_estimate"]),
            docking_phase=m["phase"],
            contact_force_max=float(m["contact_force_max"]),
            pin_depths=_t6(m["pin_depths"]),
            params=self.params_at(float(m["t"])),
            faults=self.faults_at(float(m["t"])),
        )


def _tupled(value):
    if isinstance(value, list):
        return tuple(_tupled(v) for v in value)
    return value
