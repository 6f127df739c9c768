"""``stewart-dock recording info|repair|export PATH``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_recording_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=("info", "repair", "export"))
    p.add_argument("path", help="the .mcap recording (finished or not)")
    p.add_argument("--out", default=None, help="repair: the new file; export: the folder")
    p.add_argument("--format", default="csv", choices=("csv", "parquet"), help="export format")


def run_recording_command(args: argparse.Namespace) -> int:
    from app.sessions.reading import RecordingReadError, format_info, info, repair
    from app.sessions.recorder import RecordingError

    path = Path(args.path)
    try:
        if args.action == "info":
            print(format_info(info(path)))
        elif args.action == "repair":
            out = Path(args.out) if args.out else path.with_name(f"{path.stem}-repaired.mcap")
            print(repair(path, out))
        else:
            from app.sessions.export import export

            out = Path(args.out) if args.out else path.with_name(f"{path.stem}-export")
            for written in export(path, out, args.format):
                print(written)
    except (RecordingReadError, RecordingError) as exc:
        print(f"refused: {exc}", file=sys.stderr)
        return 2
    return 0
