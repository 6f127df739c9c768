"""The ``stewart-dock`` command line: one subcommand per job.

- ``console``: the operator console (viser) on the simulated plant; the README's run command.
- ``experiment NAME --out DIR``: the paper's experiments, headless, each with only its own
  options (app/experiments/commands.py).
- ``demo``: a headless run of the docking loop with a one-screen summary.
- ``bench NAME``: one of the benchmarks under benchmarks/.
- ``assets``: regenerate the URDF and meshes in assets/.
- ``link-proxy``: a loopback UDP impairment proxy for the upper/lower link (docs/protocol.md).
- ``lower-sim``: the simulated robot as a lower computer behind the link (app/link/lower_sim.py).
"""

from __future__ import annotations

import argparse
import os
import runpy
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from app.experiments.commands import add_experiment_parser

TOKEN_ENV = "STEWART_DOCK_TOKEN"
BENCH_DIR = Path(__file__).resolve().parent.parent / "benchmarks"


def _cmd_assets(args: argparse.Namespace) -> int:
    from robot.urdf import write_assets

    for path in write_assets():
        print(path)
    return 0


def _loop_config(args: argparse.Namespace):
    from app.upper.loop import LoopConfig
    from app.upper.world import Misalignment

    mis = Misalignment.parse(args.misalignment) if args.misalignment else Misalignment()
    return LoopConfig(
        scenario=args.scenario,
        order=args.order,
        damping=args.damping,
        motion=args.controller,
        misalignment=mis,
        seed=args.seed,
    )


def runtime_class(args: argparse.Namespace):
    """The console's runtime: the loop in its own process (a thread inside the viser process
    jitters: p99 lateness 2.4-3.7 ms with one browser, issue 14), or with ``--in-process``
    in a thread of the console process."""
    from app.upper.runtime import ProcessRuntime, Runtime

    return Runtime if args.in_process else ProcessRuntime


def _cmd_console(args: argparse.Namespace) -> int:
    from app.console import run_console

    token = args.token or os.environ.get(TOKEN_ENV) or None
    loopback = args.host in ("127.0.0.1", "localhost", "::1")
    if not loopback and not token:
        print(
            f"refusing to serve on {args.host} without an access token: pass --token or set "
            f"{TOKEN_ENV}",
            file=sys.stderr,
        )
        return 2
    from app.console.access import check_token
    from app.sessions.cli_options import PresetError, RecordingError, read_session_options
    from app.sessions.console_start import session_runtime_factory

    try:
        check_token(token)  # before the server binds its port
    except ValueError as exc:
        print(f"stewart-dock console: {exc}", file=sys.stderr)
        return 2
    try:
        options = read_session_options(args)
    except (PresetError, RecordingError) as exc:
        print(f"refused: {exc}", file=sys.stderr)
        return 2
    config = _loop_config(args)
    robot = _robot(args)
    if robot is None:
        return 2
    cls = runtime_class(args)
    # --robot udp: the loop's owner (its process by default, or the console's thread) binds
    # --listen and drives the lower computer; its States pace the loop
    link = {"robot": robot} if robot.over_link else {}
    factory = session_runtime_factory(lambda: cls(config, speed=args.speed, **link), options)
    if args.replay or args.compare:
        from app.sessions.replay_start import replay_factory

        factory = replay_factory(args.replay, args.compare)
        if factory is None:
            return 2
    from app.link.errors import LinkError

    try:
        run_console(
            args.host,
            args.port,
            token,
            factory,
            preset_dir=args.preset_dir,
            record_dir=args.record_dir,
        )
    except LinkError as exc:  # --robot udp and no lower computer answering
        print(f"stewart-dock console: {exc}", file=sys.stderr)
        return 2
    # the console, its loop (and its process) and the server are stopped: end here, without
    # the interpreter's final collection of a large heap (seconds on a loaded machine)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _robot(args: argparse.Namespace):
    """The console's --robot options checked together (None, with the reason on stderr)."""
    from app.link.errors import LinkConfigError
    from app.link.robot_options import robot_options

    try:
        robot = robot_options(args)
    except LinkConfigError as exc:
        print(f"stewart-dock console: {exc}", file=sys.stderr)
        return None
    if robot.over_link and args.speed != 1.0:
        print(
            "stewart-dock console: --speed does not apply with --robot udp: the lower "
            "computer's clock paces the loop",
            file=sys.stderr,
        )
        return None
    return robot


def _cmd_demo(args: argparse.Namespace) -> int:
    from app.experiments import docking

    docking.run(Path(args.out), compliance="on", misalignment=args.misalignment, seed=args.seed)
    return 0


def _cmd_preset(args: argparse.Namespace) -> int:
    from app.sessions.cli_options import PresetError, read_preset
    from app.sessions.presets import describe, paper_defaults, save

    try:
        if args.action == "show":
            print(describe(read_preset(args.file)))
        else:  # defaults: write the built-in preset to FILE, to edit
            import getpass
            from dataclasses import replace

            from app.sessions.presets import now_utc

            preset = replace(paper_defaults(), saved_by=getpass.getuser(), saved_at=now_utc())
            print(save(args.file, preset))
    except PresetError as exc:
        print(f"refused: {exc}", file=sys.stderr)
        return 2
    return 0


def _cmd_recording(args: argparse.Namespace) -> int:
    from app.sessions.recording_cli import run_recording_command

    return run_recording_command(args)


def _cmd_bench(args: argparse.Namespace) -> int:
    script = BENCH_DIR / f"{args.name.replace('-', '_')}.py"
    if args.name.startswith("_") or not script.is_file():
        names = sorted(p.stem for p in BENCH_DIR.glob("*.py") if not p.stem.startswith("_"))
        print(f"unknown benchmark {args.name!r}; one of: {', '.join(names)}", file=sys.stderr)
        return 2
    sys.argv = [str(script), *args.rest]
    runpy.run_path(str(script), run_name="__main__")
    return 0


def _add_link_proxy(sub, handlers: dict[str, Callable]) -> None:
    from app.link import proxy

    p = sub.add_parser("link-proxy", help="loopback UDP impairment proxy for the upper/lower link")
    proxy.add_arguments(p)
    handlers["link-proxy"] = proxy.run_from_args


def _add_lower_sim(sub, handlers: dict[str, Callable]) -> None:
    from app.link import lower_sim

    p = sub.add_parser("lower-sim", help="the simulated robot as a lower computer over UDP")
    lower_sim.add_arguments(p)
    handlers["lower-sim"] = lower_sim.run_from_args


def _add_run_options(p: argparse.ArgumentParser, scenario: bool = True) -> None:
    if scenario:
        p.add_argument(
            "--scenario", default="hold", choices=("hold", "response", "tracking", "docking")
        )
    p.add_argument("--order", default="fractional", choices=("fractional", "integer"))
    p.add_argument("--damping", default="variable", choices=("variable", "fixed"))
    p.add_argument("--controller", default="arsmc", choices=("arsmc", "inverse-dynamics"))
    p.add_argument(
        "--misalignment",
        default=None,
        help="X,Z,RX,RY,RZ of the fixed segment [mm, mm, deg, deg, deg]",
    )
    p.add_argument("--seed", type=int, default=0)


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, Callable]]:
    from app.sessions.cli_options import add_session_options
    from app.sessions.recording_cli import add_recording_arguments

    parser = argparse.ArgumentParser(
        prog="stewart-dock",
        description="Compliant segment docking with a Stewart platform: console and experiments.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    handlers: dict[str, Callable] = {}

    p = sub.add_parser("console", help="start the operator console on the simulated plant")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument(
        "--token", default=None, help=f"access token (required beyond loopback; or set {TOKEN_ENV})"
    )
    p.add_argument(
        "--in-process",
        action="store_true",
        help="run the loop in a thread of the console process (default: its own process)",
    )
    p.add_argument(
        "--isolate",
        action="store_true",
        help="accepted for old command lines: the loop runs in its own process by default",
    )
    p.add_argument("--speed", type=float, default=1.0, help="sim speed x real time")
    _add_run_options(p)
    add_session_options(p)
    from app.link.robot_options import add_robot_options

    add_robot_options(p)  # --robot sim|udp --lower HOST:PORT --listen HOST:PORT
    p.add_argument("--preset-dir", default="presets", help="folder of the console's presets")
    p.add_argument("--record-dir", default="recordings", help="folder of Record in the console")
    p.add_argument("--replay", default=None, metavar="PATH.mcap", help="play a recording")
    p.add_argument(
        "--compare", default=None, metavar="PATH.mcap", help="with --replay: overlay this one"
    )
    handlers["console"] = _cmd_console

    handlers["experiment"] = add_experiment_parser(sub)  # --preset, --record on each

    p = sub.add_parser("preset", help="show a preset, or write the paper defaults to edit")
    p.add_argument("action", choices=("show", "defaults"))
    p.add_argument("file", help="preset TOML file (show: or 'paper defaults')")
    handlers["preset"] = _cmd_preset

    p = sub.add_parser("recording", help="inspect, repair or export an MCAP recording")
    add_recording_arguments(p)
    handlers["recording"] = _cmd_recording

    p = sub.add_parser("demo", help="headless docking run with a one-screen summary")
    p.add_argument("--out", default="out/demo")
    p.add_argument("--misalignment", default=None)
    p.add_argument("--seed", type=int, default=0)
    handlers["demo"] = _cmd_demo

    p = sub.add_parser("bench", help="run a benchmark script from benchmarks/")
    p.add_argument("name")
    p.add_argument("rest", nargs=argparse.REMAINDER)
    handlers["bench"] = _cmd_bench

    sub.add_parser("assets", help="regenerate the URDF and meshes in assets/")
    handlers["assets"] = _cmd_assets
    _add_link_proxy(sub, handlers)
    _add_lower_sim(sub, handlers)
    return parser, handlers


def main(argv: Sequence[str] | None = None) -> int:
    parser, handlers = build_parser()
    args = parser.parse_args(argv)
    return handlers[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
