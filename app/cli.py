"""The ``stewart-dock`` command line: one subcommand per job.

- ``console``: the operator console (viser) on the simulated plant; the README's run command.
- ``experiment NAME --out DIR``: the paper's experiments, headless.
- ``demo``: a headless run of the docking loop with a one-screen summary.
- ``bench NAME``: one of the benchmarks under benchmarks/.
- ``assets``: regenerate the URDF and meshes in assets/.
"""

from __future__ import annotations

import argparse
import os
import runpy
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

TOKEN_ENV = "STEWART_DOCK_TOKEN"
BENCH_DIR = Path(__file__).resolve().parent.parent / "benchmarks"


def _cmd_assets(args: argparse.Namespace) -> int:
    from robot.urdf import write_assets

    for path in write_assets():
        print(path)
    return 0


def _loop_config(args: argparse.Namespace):
    from app.loop import LoopConfig
    from app.world import Misalignment

    mis = Misalignment.parse(args.misalignment) if args.misalignment else Misalignment()
    return LoopConfig(
        scenario=args.scenario,
        order=args.order,
        damping=args.damping,
        motion=args.controller,
        misalignment=mis,
        seed=args.seed,
    )


def _cmd_console(args: argparse.Namespace) -> int:
    from app.console import run_console
    from app.runtime import ProcessRuntime, Runtime

    token = args.token or os.environ.get(TOKEN_ENV) or None
    loopback = args.host in ("127.0.0.1", "localhost", "::1")
    if not loopback and not token:
        print(
            f"refusing to serve on {args.host} without an access token: pass --token or set "
            f"{TOKEN_ENV}",
            file=sys.stderr,
        )
        return 2
    from app.sessions.cli_options import PresetError, RecordingError, read_session_options
    from app.sessions.console_start import session_runtime_factory

    try:
        options = read_session_options(args)
    except (PresetError, RecordingError) as exc:
        print(f"refused: {exc}", file=sys.stderr)
        return 2
    config = _loop_config(args)
    cls = ProcessRuntime if args.isolate else Runtime
    factory = session_runtime_factory(lambda: cls(config, speed=args.speed), options)
    if args.replay or args.compare:
        from app.sessions.replay_start import replay_factory

        factory = replay_factory(args.replay, args.compare)
        if factory is None:
            return 2
    run_console(
        args.host,
        args.port,
        token,
        factory,
        preset_dir=args.preset_dir,
        record_dir=args.record_dir,
    )
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from app.experiments import docking

    docking.run(Path(args.out), compliance="on", misalignment=args.misalignment, seed=args.seed)
    return 0


def _cmd_experiment(args: argparse.Namespace) -> int:
    from app.experiments import admittance_step, docking, response, tables, tracking

    out = Path(args.out)
    name = args.name
    if name == "admittance-step" and args.record:
        print(
            "refused: --record records the loop; admittance-step runs the law alone",
            file=sys.stderr,
        )
        return 2
    if name == "admittance-step":
        summary = admittance_step.run(
            axis=args.axis,
            wrench=args.wrench,
            order=args.order,
            damping=args.damping,
            duration=args.duration,
            out_dir=out,
            alpha_form=args.alpha_form,
        )
        for key in ("rise_time_s", "overshoot_pct", "settling_time_s", "final_value"):
            print(f"  {key:<20} {summary.get(key)}")
    elif name == "response":
        response.run(out, seed=args.seed, damping=args.damping)
    elif name == "tracking":
        tracking.run(out, controller=args.controller, seed=args.seed)
    elif name == "docking":
        docking.run(
            out,
            compliance=args.compliance,
            misalignment=args.misalignment,
            seed=args.seed,
            motion=args.controller,
        )
    elif name == "table2":
        tables.table2(
            out, seeds=tuple(range(args.seed, args.seed + args.repetitions)), damping=args.damping
        )
    elif name == "table3":
        tables.table3(out, seeds=tuple(range(args.seed, args.seed + args.repetitions)))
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
    from app.sessions.cli_options import add_session_options, with_session_options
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
    p.add_argument("--isolate", action="store_true", help="run the loop in its own process")
    p.add_argument("--speed", type=float, default=1.0, help="sim speed x real time")
    _add_run_options(p)
    add_session_options(p)
    p.add_argument("--preset-dir", default="presets", help="folder of the console's presets")
    p.add_argument("--record-dir", default="recordings", help="folder of Record in the console")
    p.add_argument("--replay", default=None, metavar="PATH.mcap", help="play a recording")
    p.add_argument(
        "--compare", default=None, metavar="PATH.mcap", help="with --replay: overlay this one"
    )
    handlers["console"] = _cmd_console

    p = sub.add_parser("experiment", help="run one of the paper's experiments headless")
    p.add_argument(
        "name", choices=("admittance-step", "response", "tracking", "docking", "table2", "table3")
    )
    p.add_argument("--out", required=True, help="output directory")
    _add_run_options(p, scenario=False)
    p.add_argument("--axis", default="z", choices=("x", "y", "z", "rx", "ry", "rz"))
    p.add_argument("--wrench", type=float, default=20.0, help="step value [N or N*m]")
    p.add_argument("--duration", type=float, default=10.0, help="[s]")
    p.add_argument("--alpha-form", default="paper", choices=("paper", "normalised"))
    p.add_argument("--compliance", default="on", choices=("on", "off"))
    p.add_argument("--repetitions", type=int, default=5)
    add_session_options(p)
    handlers["experiment"] = with_session_options(_cmd_experiment)  # --preset, --record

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
    return parser, handlers


def main(argv: Sequence[str] | None = None) -> int:
    parser, handlers = build_parser()
    args = parser.parse_args(argv)
    return handlers[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
