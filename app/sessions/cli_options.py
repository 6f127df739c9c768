"""The session options every run command takes (``--preset``, ``--record``), added by one
helper so the command line has one place that knows them."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from app.sessions.presets import PAPER_DEFAULTS_NAME, Preset, PresetError, load, paper_defaults
from app.sessions.recorder import RecordingError
from app.sessions.session import SessionOptions, activate


def add_session_options(parser: argparse.ArgumentParser, record: bool = True) -> None:
    """``--preset FILE``, and ``--record PATH.mcap`` unless ``record`` is False (a command
    with no loop to record)."""
    parser.add_argument(
        "--preset",
        default=None,
        metavar="FILE",
        help=f"start from this preset's parameters (TOML; or '{PAPER_DEFAULTS_NAME}')",
    )
    if not record:
        return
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


def read_session_options(args: argparse.Namespace) -> SessionOptions:
    """Read and check the options: PresetError or RecordingError before anything starts."""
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
    return options


def apply_session_options(args: argparse.Namespace) -> SessionOptions:
    """:func:`read_session_options`, made the active ones for the headless runs that follow."""
    options = read_session_options(args)
    activate(options)
    return options


def with_session_options(handler: Callable[[argparse.Namespace], int]) -> Callable:
    """``handler`` run under the command line's session options (refused with exit code 2
    on a bad preset or recording path, before it starts); the options end with it."""

    def run(args: argparse.Namespace) -> int:
        try:
            apply_session_options(args)
        except (PresetError, RecordingError) as exc:
            print(f"refused: {exc}", file=sys.stderr)
            return 2
        try:
            return handler(args)
        finally:
            activate(SessionOptions())

    return run


__all__ = [
    "PresetError",
    "RecordingError",
    "add_session_options",
    "apply_session_options",
    "read_preset",
    "read_session_options",
    "with_session_options",
]
