"""Presets: the whole tunable parameter set in a human-editable TOML file, in the paper's units.

A preset holds every parameter the console tunes (:data:`app.console.specs.PARAMS` except the
scenario, which is a run choice, not a gain) under ``[kind]`` tables named like the commands
that set them (``[admittance] beta = 1.2``), with a schema version, a name, a free-text note,
and who saved it when. Values are checked by the console's own specs (the same ranges the
server enforces on a slider) and then by the parameter dataclasses' own checks
(:class:`~control.admittance.AdmittanceParams`, :class:`~control.arsmc.ArsmcParams`), so a
preset the loop would refuse is refused here first. A refused file raises
:class:`PresetError` naming the field and the allowed range, and nothing changes.

A file cut short mid-value or mid-table fails to parse or misses a field; one cut exactly after
a complete line that holds every field cannot be told from a whole one (no checksum: the file
is for people to edit), which is why every write here is atomic.

Writes are atomic: a temporary file in the same directory, fsync, ``os.replace``, fsync of the
directory; a crash mid-save leaves the old file or the new one, never half of one.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import tempfile
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from app.console.specs import (
    AXES,
    PARAM_BY_KEY,
    PARAMS,
    ConsoleInputError,
    ParamSpec,
    check_relations,
    same_value,
)
from app.upper.messages import Command
from control.admittance import AdmittanceParams
from control.arsmc import ArsmcParams
from control.errors import ParameterError

SCHEMA_VERSION = 1
PRESET_KEYS: tuple[str, ...] = tuple(p.key for p in PARAMS if p.kind != "scenario")
HEADER_FIELDS = ("schema", "name", "note", "saved_by", "saved_at")
PAPER_DEFAULTS_NAME = "paper defaults"
MAX_TEXT = 4000  # [characters] of a name, note or author


class PresetError(ValueError):
    """A preset is refused (unreadable, unknown or missing field, wrong type, out of range,
    newer schema); the message names the field and what is allowed."""


def _allowed(spec: ParamSpec) -> str:
    if spec.shape == "scalar":
        return f"{spec.interval.text()} {spec.unit}".rstrip()
    if spec.shape == "axes":
        return (
            f"X, Y, Z in {spec.interval.text()} {spec.unit}; "
            f"RX, RY, RZ in {spec.interval_rot.text()} {spec.unit_rot}"
        )
    if spec.shape == "choice":
        return " | ".join(spec.choices)
    if spec.shape == "bool":
        return "true | false"
    return "6 booleans [X, Y, Z, RX, RY, RZ]"


def validate_values(values: Mapping[str, object], source: str = "preset") -> dict[str, object]:
    """Every key of :data:`PRESET_KEYS` parsed to its canonical type, else PresetError."""
    unknown = sorted(set(values) - set(PRESET_KEYS))
    if unknown:
        known = ", ".join(PRESET_KEYS)
        raise PresetError(f"{source}: unknown field {unknown[0]!r} (known: {known})")
    missing = [k for k in PRESET_KEYS if k not in values]
    if missing:
        spec = PARAM_BY_KEY[missing[0]]
        raise PresetError(f"{source}: missing field {missing[0]!r} (allowed: {_allowed(spec)})")
    out: dict[str, object] = {}
    for key in PRESET_KEYS:
        spec = PARAM_BY_KEY[key]
        try:
            out[key] = spec.parse(values[key])
        except ConsoleInputError as exc:
            raise PresetError(f"{source}: {key}: {exc} (allowed: {_allowed(spec)})") from None
    for key in ("arsmc.m_min", "arsmc.m_max"):
        try:
            check_relations(key, out[key], out)
        except ConsoleInputError as exc:
            raise PresetError(f"{source}: {key}: {exc}") from None
    m_hat0 = ArsmcParams().m_hat0  # the loop keeps its initial estimate within the bounds
    if not out["arsmc.m_min"] <= m_hat0 <= out["arsmc.m_max"]:
        raise PresetError(
            f"{source}: arsmc.m_min, arsmc.m_max = {out['arsmc.m_min']:g}, "
            f"{out['arsmc.m_max']:g} kg must bracket the initial inertia estimate "
            f"{m_hat0:g} kg (allowed: m_min in (0, {m_hat0:g}], m_max in [{m_hat0:g}, 1000])"
        )
    # the loop's own checks, on the values it would build (app/upper/loop.py, app/upper/tuning.py)
    try:
        adm = {k.split(".", 1)[1]: v for k, v in out.items() if k.startswith("admittance.")}
        adm["compliant"] = adm.pop("mask")
        AdmittanceParams.from_paper_units(
            adm.pop("M_D"),
            adm.pop("K_Dc"),
            adm.pop("K_Pc"),
            order=out["controllers.order"],
            damping=out["controllers.damping"],
            **adm,
        )
        ArsmcParams.from_paper_units(
            **{k.split(".", 1)[1]: v for k, v in out.items() if k.startswith("arsmc.")}
        )
    except ParameterError as exc:
        raise PresetError(f"{source}: {exc}") from None
    return out


def _text(source: str, field: str, value) -> str:
    if not isinstance(value, str):
        raise PresetError(f"{source}: {field} must be a string, got {value!r}")
    if len(value) > MAX_TEXT:
        raise PresetError(f"{source}: {field} is longer than {MAX_TEXT} characters")
    return value


@dataclass(frozen=True)
class Preset:
    """A validated parameter set (paper units) with its header.

    Attributes:
        name: what the operator calls it.
        values: ``(key, value)`` for every key of :data:`PRESET_KEYS`, in that order, in the
            console's canonical types (floats, 6-tuples, strings, bools).
        note: free text.
        saved_by: who saved it (a console client, or the user at the command line).
        saved_at: when, ISO 8601 UTC.
    """

    name: str
    values: tuple[tuple[str, object], ...]
    note: str = ""
    saved_by: str = ""
    saved_at: str = ""

    def __post_init__(self) -> None:
        for field in ("name", "note", "saved_by", "saved_at"):
            _text("preset", field, getattr(self, field))
        checked = validate_values(dict(self.values), f"preset {self.name!r}")
        object.__setattr__(self, "values", tuple(checked.items()))

    def as_dict(self) -> dict[str, object]:
        return dict(self.values)

    def __getitem__(self, key: str):
        return self.as_dict()[key]


def paper_defaults() -> Preset:
    """The built-in preset: the paper's "Experimental settings" (the specs' defaults)."""
    return Preset(
        PAPER_DEFAULTS_NAME,
        tuple((k, PARAM_BY_KEY[k].default) for k in PRESET_KEYS),
        note="M_D, K_Dc, K_Pc, beta, gamma and the ARSMC gains of the paper",
        saved_by="stewart-dock",
    )


def now_utc() -> str:
    return dt.datetime.now(dt.UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")


def from_running(
    running: Mapping[str, object], name: str, note: str = "", saved_by: str = ""
) -> Preset:
    """The running parameter set (``app.console.specs.params_view`` of a snapshot) as a preset."""
    return Preset(
        name,
        tuple((k, running[k]) for k in PRESET_KEYS if k in running),
        note=note,
        saved_by=saved_by,
        saved_at=now_utc(),
    )


# -- reading ----------------------------------------------------------------------------------
def loads(text: str, source: str = "preset") -> Preset:
    """A preset from TOML text, else PresetError (nothing else is raised)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PresetError(f"{source}: not valid TOML (truncated or mistyped?): {exc}") from None
    schema = data.get("schema")
    if isinstance(schema, bool) or not isinstance(schema, int):
        raise PresetError(f"{source}: schema must be an integer version, got {schema!r}")
    if schema > SCHEMA_VERSION:
        raise PresetError(
            f"{source}: schema {schema} is newer than this stewart-dock reads "
            f"(1..{SCHEMA_VERSION}): update stewart-dock"
        )
    if schema < 1:
        raise PresetError(f"{source}: schema must be in [1, {SCHEMA_VERSION}], got {schema}")
    values: dict[str, object] = {}
    header = {}
    for key, value in data.items():
        if key in HEADER_FIELDS:
            header[key] = value
        elif isinstance(value, dict):
            for arg, v in value.items():
                values[f"{key}.{arg}"] = v
        else:
            raise PresetError(
                f"{source}: unknown field {key!r} (header fields: {', '.join(HEADER_FIELDS)})"
            )
    if "name" not in header:
        raise PresetError(f"{source}: missing field 'name' (a string)")
    texts = {f: _text(source, f, header.get(f, "")) for f in HEADER_FIELDS[1:]}
    checked = validate_values(values, source)
    return Preset(values=tuple(checked.items()), **texts)


def load(path) -> Preset:
    """The preset in file ``path``, else PresetError."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise PresetError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PresetError(f"{path}: not UTF-8 text: {exc}") from None
    return loads(text, str(path))


# -- writing ----------------------------------------------------------------------------------
def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        x = float(value)
        if not math.isfinite(x):
            raise PresetError(f"cannot write a non-finite number {value!r}")
        return repr(x)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise PresetError(f"cannot write {value!r} to TOML")


def dumps(preset: Preset) -> str:
    """The preset as TOML, one commented line per field with its unit and allowed range."""
    lines = [
        "# stewart-dock preset: the tunable parameter set in the paper's units",
        "# (N, mm, s for translation; N*m, deg, s for rotation). Edit freely: a value outside",
        "# the range in its comment is refused when the preset is loaded.",
        f"schema = {SCHEMA_VERSION}",
    ]
    for field in ("name", "note", "saved_by", "saved_at"):
        lines.append(f"{field} = {_toml_value(getattr(preset, field))}")
    kind = None
    for key, value in preset.values:
        spec = PARAM_BY_KEY[key]
        if spec.kind != kind:
            kind = spec.kind
            lines += ["", f"[{kind}]"]
        lines.append(f"{spec.arg} = {_toml_value(value)}  # {spec.label}: {_allowed(spec)}")
    return "\n".join(lines) + "\n"


def save(path, preset: Preset) -> Path:
    """Write ``preset`` to ``path`` atomically (temporary file in the same directory, fsync,
    rename, fsync of the directory). Returns the path."""
    path = Path(path)
    text = dumps(preset)
    if loads(text, str(path)) != preset:  # never write what would not read back the same
        raise PresetError(f"{path}: preset does not round-trip through TOML")
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    dir_fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return path


# -- comparing and applying -------------------------------------------------------------------
def diff(running: Mapping[str, object], preset: Preset) -> list[tuple[str, object, object]]:
    """``(key, running value, preset value)`` of every field that differs (round-off aside)."""
    return [
        (key, running.get(key), value)
        for key, value in preset.values
        if key not in running or not same_value(running[key], value)
    ]


def commands(
    preset: Preset,
    running: Mapping[str, object] | None = None,
    client: str | None = None,
    skip: tuple[str, ...] = (),
) -> list[Command]:
    """The Commands that bring the loop from ``running`` to ``preset``: only the kinds with a
    field that differs (all when ``running`` is None), as the console's panel would send them.

    The admittance order and damping law travel in the one ``admittance`` command, so the law
    gets one bumpless ramp (app/upper/tuning.py) from what it runs to the preset, not two in a row.
    ``skip`` names keys left as they run (an experiment keeps its own controllers and mask).
    """
    target = {k: v for k, v in preset.values if k not in skip}
    changed = (
        set(target) if running is None else {k for k, _, _ in diff(running, preset)} & set(target)
    )
    by_kind: dict[str, dict[str, object]] = {}
    for key in changed:
        kind, arg = key.split(".", 1)
        if key in ("controllers.order", "controllers.damping"):
            kind = "admittance"
        by_kind.setdefault(kind, {})[arg] = target[key]
    if "admittance" in by_kind:  # one ramp: send the whole admittance set
        for key, value in target.items():
            kind, arg = key.split(".", 1)
            if kind == "admittance" or key in ("controllers.order", "controllers.damping"):
                by_kind["admittance"][arg] = value
    if "arsmc" in by_kind:  # the bounds must arrive together (m_min < m_max)
        by_kind["arsmc"].update(
            {k.split(".", 1)[1]: v for k, v in target.items() if k.startswith("arsmc.")}
        )
    order = ("controllers", "admittance", "arsmc", "filter", "gravity_compensation")
    return [Command.make(kind, client=client, **by_kind[kind]) for kind in order if kind in by_kind]


def describe(preset: Preset) -> str:
    """The preset for a terminal: header, then one line per field in the paper's units."""
    lines = [
        f"preset   {preset.name}",
        f"note     {preset.note}",
        f"saved    {preset.saved_at or '-'} by {preset.saved_by or '-'}",
        f"schema   {SCHEMA_VERSION}",
    ]
    for key, value in preset.values:
        lines.append(f"  {key:<30} {format_value(PARAM_BY_KEY[key], value)}")
    return "\n".join(lines)


def format_value(spec: ParamSpec, value) -> str:
    """One value with its units (axes: translation and rotation parts)."""
    if spec.shape == "axes":
        t = ", ".join(f"{v:g}" for v in value[:3])
        r = ", ".join(f"{v:g}" for v in value[3:])
        return f"[{t}] {spec.unit}  [{r}] {spec.unit_rot}"
    if spec.shape == "mask":
        return " ".join(f"{a}={'on' if b else 'off'}" for a, b in zip(AXES, value, strict=True))
    if spec.shape == "scalar":
        return f"{value:g} {spec.unit}".rstrip()
    return str(value).lower() if isinstance(value, bool) else str(value)
