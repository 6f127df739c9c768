"""The ``stewart-dock`` command line: one subcommand per job."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence


def _cmd_assets(args: argparse.Namespace) -> int:
    from robot.urdf import write_assets

    for path in write_assets():
        print(path)
    return 0


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, Callable]]:
    parser = argparse.ArgumentParser(
        prog="stewart-dock",
        description="Compliant segment docking with a Stewart platform: console and experiments.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    handlers: dict[str, Callable] = {}

    sub.add_parser("assets", help="regenerate the URDF and meshes in assets/")
    handlers["assets"] = _cmd_assets
    return parser, handlers


def main(argv: Sequence[str] | None = None) -> int:
    parser, handlers = build_parser()
    args = parser.parse_args(argv)
    return handlers[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
