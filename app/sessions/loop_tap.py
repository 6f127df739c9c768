"""The session tap of a loop owner (the runtime thread, the isolated child, a headless run):
recording start/stop commands, the audit trail of every command the loop applies, and one
queued tick per tick while recording. It reads the loop; it never edits its internals (the
loop calls :meth:`SessionTap.audit` around each command through ``DockingLoop.command_tap``).

The owner calls :meth:`before_tick` and :meth:`after_tick` around ``loop.tick()`` in its own
thread, so the recorder sits beside the loop in the loop's process, whichever process that is.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import importlib.metadata
import json
import platform
from collections import deque

from app.sessions.recorder import Recorder, RecorderParams, RecordingError
from app.upper.messages import Command

RECORD_START, RECORD_STOP = "record_start", "record_stop"
SESSION_KINDS = frozenset((RECORD_START, RECORD_STOP))
PACKAGES = ("stewart-dock", "numpy", "scipy", "pin", "numba", "viser", "mcap", "matplotlib")
STATUS_EVERY = 20  # ticks between two status refreshes (0.1 s)


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _jsonable(value):
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, bool | int | float | str) or value is None:
        return value
    return str(value)


def loop_metadata(loop, label: str, extra: dict | None = None) -> dict[str, dict[str, str]]:
    """The recording's metadata records: run, parameters, geometry, versions."""
    from app.upper.runtime import loop_params

    cfg = loop.config
    run = {
        "label": label,
        "started_at": dt.datetime.now(dt.UTC).isoformat(),
        "seed": str(cfg.seed),
        "scenario": loop.scenario.name,
        "control_dt_s": repr(cfg.control_dt),
        "plant_dt_s": repr(cfg.plant_dt),
        "config": json.dumps(_jsonable(cfg)),
        "start_tick": str(loop.tick_count),
        "start_t_s": repr(loop.t),
        # the poses the experiments' figures measure from [m, rad]
        "start_face_pose": json.dumps(_jsonable(loop.scenario.start_face_pose)),
        "home_face_pose": json.dumps(_jsonable(loop.cell.home_face_pose)),
    }
    run.update({k: str(v) for k, v in (extra or {}).items()})
    params = {k: json.dumps(_jsonable(v)) for k, v in loop_params(loop)}
    geometry = {k: json.dumps(v) for k, v in _jsonable(loop.geometry).items()}
    return {"run": run, "parameters": params, "geometry": geometry, "versions": package_versions()}


def _changes(before, after) -> list:
    from app.console.specs import normalise_param, same_value

    a, b = dict(before), dict(after)
    return [
        [k, _jsonable(normalise_param(a.get(k))), _jsonable(normalise_param(v))]
        for k, v in b.items()
        if not same_value(normalise_param(a.get(k)), normalise_param(v))
    ]


def _now_iso() -> str:
    return dt.datetime.now(dt.UTC).isoformat()


class SessionTap:
    """Recording and the audit trail for one loop owner."""

    def __init__(self, params: RecorderParams | None = None, label: str = "console") -> None:
        self.params = params or RecorderParams()
        self.label = label
        self._inbox: deque = deque()
        self.recorder: Recorder | None = None
        self.status: tuple[tuple[str, object], ...] = ()
        self.last_error = ""
        self._loop = None
        self._last_record = None
        self._state: tuple | None = None
        self._ticks = 0

    # -- commands -------------------------------------------------------------------------
    @staticmethod
    def takes(command) -> bool:
        return isinstance(command, Command) and command.kind in SESSION_KINDS

    def submit(self, command: Command) -> None:
        """Queue a recording command (any thread); applied at the owner's next tick."""
        self._inbox.append(command)

    def start(self, loop, path, client: str | None = None, extra: dict | None = None) -> None:
        """Start recording into ``path`` now (owner thread). RecordingError: nothing started."""
        if self.recorder is not None:
            raise RecordingError(f"already recording to {self.recorder.path}")
        self.attach(loop)
        self.recorder = Recorder(path, loop_metadata(loop, self.label, extra), self.params)
        self._last_record = loop.record  # the ticks from now on
        self._state = (loop.run_state, tuple(loop.faults))
        self._note(loop, {"kind": "note", "client": client, "detail": f"recording to {path}"})
        self._refresh()

    def stop(self, loop=None, client: str | None = None) -> None:
        rec = self.recorder
        if rec is None:
            return
        if loop is not None:
            self._note(loop, {"kind": "note", "client": client, "detail": "recording stopped"})
        self.recorder = None
        rec.close()
        self.status = (*rec.status(), ("closed", True))

    def close(self) -> None:
        self.stop(self._loop)

    def _handle(self, loop, command: Command) -> None:
        try:
            if command.kind == RECORD_START:
                self.start(loop, command.get("path"), command.client)
            else:
                self.stop(loop, command.client)
            self.last_error = ""
        except RecordingError as exc:
            self.last_error = str(exc)
            loop.last_refusal = f"{command.kind}: {exc}"

    # -- the owner's hooks ----------------------------------------------------------------
    def attach(self, loop) -> None:
        if self._loop is not loop:
            self._loop = loop
            loop.command_tap = self.audit

    def before_tick(self, loop) -> None:
        self.attach(loop)
        while self._inbox:
            self._handle(loop, self._inbox.popleft())

    def after_tick(self, loop, lateness_ms: float = 0.0) -> None:
        rec = self.recorder
        if rec is None:
            return
        record = loop.record
        if record is not None and record is not self._last_record:
            self._last_record = record
            rec.tick(loop.tick_count, loop.run_state, lateness_ms, record)
        state = (loop.run_state, tuple(loop.faults))
        if state != self._state:
            self._state_change(loop, state)
        self._ticks += 1
        if self._ticks % STATUS_EVERY == 0:
            self._refresh()

    def _refresh(self) -> None:
        rec = self.recorder
        self.status = rec.status() if rec is not None else self.status

    def _note(self, loop, event: dict) -> None:
        if self.recorder is not None:
            self.recorder.event(loop.t, {"t": loop.t, "wall_time": _now_iso(), **event})

    def _state_change(self, loop, state: tuple) -> None:
        old_state, old_faults = self._state
        self._state = state
        if state[0] != old_state:
            self._note(loop, {"kind": "run_state", "detail": f"{old_state} -> {state[0]}"})
        for fault in state[1]:
            if fault not in old_faults:
                self._note(loop, {"kind": "fault", "detail": fault})

    def audit(self, loop, command, apply) -> None:
        """Apply ``command`` through ``apply`` and, while recording, write who asked what,
        the parameters it changed (old, new) or why it was refused. Re-raises a refusal."""
        if self.recorder is None:
            apply(command)
            return
        from app.upper.runtime import loop_params

        before = loop_params(loop)
        event = {
            "kind": "command",
            "command": str(getattr(command, "kind", command)),
            "client": getattr(command, "client", None),
            "lease_holder": getattr(command, "holder", None),
            "args": {str(k): _jsonable(v) for k, v in getattr(command, "args", ())},
        }
        try:
            apply(command)
        except (ValueError, TypeError) as exc:
            self._note(loop, {**event, "accepted": False, "reason": str(exc)})
            raise
        self._note(
            loop, {**event, "accepted": True, "changes": _changes(before, loop_params(loop))}
        )
