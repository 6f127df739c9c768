"""The channels of a stewart-dock recording: topics, JSON-schema message definitions (Foxglove's
conventions: schema encoding ``jsonschema``, message encoding ``json``, a ``timestamp``
``{sec, nsec}``), and the encoding of one tick and one event.

A message's MCAP log time is the recording's start (wall clock, ns) plus the sim time of the
tick, so the timeline is sim time (exact, 5 ms a tick) on a real date; its publish time is the
wall clock when the loop produced it. World axes, SI units; each field's unit is in its schema
``description`` and, for export, in :data:`TICK_FIELDS`.
"""

from __future__ import annotations

import json

import numpy as np
import orjson

TICK_TOPIC = "/stewart_dock/tick"
EVENT_TOPIC = "/stewart_dock/events"
TICK_SCHEMA_NAME = "stewart_dock.Tick"
EVENT_SCHEMA_NAME = "stewart_dock.Event"
PROFILE = "stewart-dock"

_POSE = "[x, y, z [m], rx, ry, rz [rad]] (R = Rz Ry Rx)"
_WRENCH = "[Fx, Fy, Fz [N], Tx, Ty, Tz [N*m]]"
_AXES6 = ("x", "y", "z", "rx", "ry", "rz")
_LEGS6 = tuple(f"leg{i}" for i in range(1, 7))

# name -> (description, column names for export, unit of each column group)
TICK_FIELDS: dict[str, tuple[str, tuple[str, ...], tuple[str, str]]] = {
    "face_planned": (f"planned face pose {_POSE}", _AXES6, ("m", "rad")),
    "face_reference": (f"compliant reference face pose {_POSE}", _AXES6, ("m", "rad")),
    "face_actual": (f"actual face pose {_POSE}", _AXES6, ("m", "rad")),
    "leg_lengths": ("leg lengths [m]", _LEGS6, ("m", "m")),
    "leg_reference": ("leg length references [m]", _LEGS6, ("m", "m")),
    "leg_forces": ("leg forces [N]", _LEGS6, ("N", "N")),
    "stroke_usage": ("stroke use of each leg [-], +-1 at the ends", _LEGS6, ("1", "1")),
    "wrench_raw": (f"raw sensor wrench, sensor frame {_WRENCH}", _AXES6, ("N", "N*m")),
    "wrench_filtered": (f"filtered wrench {_WRENCH}", _AXES6, ("N", "N*m")),
    "wrench_face": (f"wrench at the end face {_WRENCH}", _AXES6, ("N", "N*m")),
    "wrench_contact": (f"contact wrench {_WRENCH}", _AXES6, ("N", "N*m")),
    "wrench_injected": (f"injected wrench {_WRENCH}", _AXES6, ("N", "N*m")),
    "x_e": ("compliant offset x_e [m, rad]", _AXES6, ("m", "rad")),
    "alpha": ("variable-damping factor alpha per axis [-]", _AXES6, ("1", "1")),
    "damping": (
        "damping K_D per axis [N*s^g/m, N*m*s^g/rad]",
        _AXES6,
        ("N*s^g/m", "N*m*s^g/rad"),
    ),
    "sliding": ("ARSMC sliding variable per leg [m/s]", _LEGS6, ("m/s", "m/s")),
    "inertia_estimate": ("ARSMC inertia estimate per leg [kg]", _LEGS6, ("kg", "kg")),
    "pin_depths": ("insertion depth of each pin [m]", _LEGS6, ("m", "m")),
}
TICK_SCALARS: dict[str, tuple[str, str]] = {
    "t": ("sim time [s]", "s"),
    "tick": ("tick number (sim time / 5 ms)", "1"),
    "contact_force_max": ("largest contact force [N]", "N"),
    "pin_lateral_max": ("largest lateral pin force [N]", "N"),
    "lateness_ms": ("how late the tick started against the wall clock [ms]", "ms"),
}
C_FIELDS = tuple(TICK_FIELDS)
TICK_STRINGS = {"phase": "docking phase", "run_state": "paused | running | estop | fault"}


def _vec(description: str) -> dict:
    return {
        "type": "array",
        "items": {"type": ["number", "null"]},
        "minItems": 6,
        "maxItems": 6,
        "description": description,
    }


_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer"}},
}

TICK_SCHEMA = {
    "title": TICK_SCHEMA_NAME,
    "description": "One 5 ms control tick of the docking loop (world axes, SI).",
    "type": "object",
    "properties": {
        "timestamp": {**_TIME, "description": "recording start + sim time"},
        **{k: {"type": "number", "description": d} for k, (d, _) in TICK_SCALARS.items()},
        **{k: {"type": "string", "description": d} for k, d in TICK_STRINGS.items()},
        **{k: _vec(d) for k, (d, _, _) in TICK_FIELDS.items()},
    },
}
EVENT_SCHEMA = {
    "title": EVENT_SCHEMA_NAME,
    "description": "The audit trail: operator commands (accepted or refused, with old and new "
    "values), E-stop, clear, faults, run-state changes, recording drops.",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "t": {"type": "number", "description": "sim time [s]"},
        "wall_time": {"type": "string", "description": "ISO 8601 UTC"},
        "kind": {"type": "string", "description": "command | fault | run_state | drop | note"},
        "command": {"type": "string"},
        "client": {"type": ["string", "null"], "description": "who sent it"},
        "lease_holder": {"type": ["string", "null"], "description": "who held control"},
        "args": {"type": "object"},
        "accepted": {"type": "boolean"},
        "reason": {"type": "string", "description": "why it was refused"},
        "changes": {
            "type": "array",
            "description": "[parameter, old, new] in the paper's units",
            "items": {"type": "array"},
        },
        "detail": {"type": "string"},
    },
}


def _fallback(value):
    """orjson's hook for what it does not encode natively (a non-contiguous or non-float
    array, a numpy scalar): plain floats, non-finite as null like orjson's own."""
    a = np.asarray(value, dtype=float)
    return [float(v) if np.isfinite(v) else None for v in a.reshape(-1)]


def stamp(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def tick_message(log_ns: int, tick: int, run_state: str, lateness_ms: float, record) -> bytes:
    """The JSON of one tick from the loop's TickRecord (NaN and inf as null). orjson writes
    each float's shortest repr that reads back bit for bit, ~13x faster than ``json``."""
    msg = {
        "timestamp": stamp(log_ns),
        "t": float(record.t),
        "tick": int(tick),
        "run_state": run_state,
        "phase": record.phase,
        "contact_force_max": float(record.contact_force_max),
        "pin_lateral_max": float(record.pin_lateral_max),
        "lateness_ms": float(lateness_ms),
    }
    for name in C_FIELDS:
        msg[name] = getattr(record, name)
    return orjson.dumps(msg, default=_fallback, option=orjson.OPT_SERIALIZE_NUMPY)


def event_message(log_ns: int, event: dict) -> bytes:
    return json.dumps(
        {"timestamp": stamp(log_ns), **event}, separators=(",", ":"), default=str
    ).encode()
