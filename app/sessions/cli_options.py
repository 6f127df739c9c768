"""The session options every run command takes (``--preset``, ``--record``), added by one
helper so the command line has one place that knows them."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.sessions.presets import PAPER_DEFAULTS_NAME, Preset, PresetError, load, paper_defaults
from app.sessions.recorder import RecordingError
from app.sessions.session import SessionOptions, activate


def add_session_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--preset",
        default=None,
        metavar="FILE",
        help=f"start from this preset's parameters (TOML; or '{PAPER_DEFAULTS_NAME}')",
    )
    parser.add_argument(
        "--record",
        default=None,
        metavar="PATH.mcap",
        help="record every tick and the audit trail to this new MCAP file",
    )


def read_preset(source: str) -> Preset:
    """The preset a command line names: a file, or the built-in ``paper defaults``."""
    if source.strip().lower() in (PAPER_DEFAULTS_NAME, "paper-defaults"):
        return paper_defaults()
    return load(Path(source))


def apply_session_options(args: argparse.Namespace) -> SessionOptions:
    """Read and check the options (PresetError on a bad preset, before anything starts) and
    make them the active ones for the headless runs that follow."""
    preset = read_preset(args.preset) if getattr(args, "preset", None) else None
    record = getattr(args, "record", None)
    if record:
        from app.sessions.recorder import check_path

        check_path(record)  # RecordingError (a PresetError's sibling) before anything runs
    options = SessionOptions(
        preset=preset,
        preset_source=args.preset or "",
        record=Path(record) if record else None,
    )
    activate(options)
    return options


__all__ = [
    "PresetError",
    "RecordingError",
    "add_session_options",
    "apply_session_options",
    "read_preset",
]
