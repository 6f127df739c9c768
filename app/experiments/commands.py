"""``stewart-dock experiment NAME``: one argparse subparser per experiment, with only its options.

Each experiment is an :class:`Experiment`: its name, a help line, a function that adds the
options it uses, and a function that runs it from the parsed arguments. The options every
experiment takes (``--out`` today) come from :func:`add_common_options`, the one place to add
more of them (a preset file, a recording path, a robot). An option that belongs to another
experiment, or to none, is refused by the experiment's parser with a message naming it and the
experiment's own options, exit code 2, before anything runs.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from app.link.robot_options import robot_options
from app.upper.loop_config import MOTION_CONTROLLERS

ALPHA_FORMS = ("paper", "normalised")
DAMPINGS = ("variable", "fixed")


class ExperimentParser(argparse.ArgumentParser):
    """An experiment's parser: a leftover option is an error naming it, not passed upward.

    argparse hands a subparser's unrecognised arguments back to the top-level parser, whose
    message ("unrecognized arguments") does not say which experiment refused what. Here the
    experiment's own parser refuses them (exit code 2) and lists what it accepts.
    """

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        if not extras and hasattr(namespace, "robot"):
            _check_robot(self, namespace)
        if extras:
            name = self.prog.rsplit(" ", 1)[-1]
            refused = [a.split("=", 1)[0] for a in extras if a.startswith("-")] or extras
            own = sorted(
                s for a in self._actions for s in a.option_strings if s not in ("-h", "--help")
            )
            self.error(
                f"{', '.join(refused)} does not apply to the {name} experiment "
                f"(its options: {', '.join(own)})"
            )
        return namespace, extras


def add_common_options(p: argparse.ArgumentParser, loop: bool = True) -> None:
    """The options every experiment takes. Add options common to all experiments here.
    ``loop``: the experiment runs the docking loop, so it can be recorded (``--record``) and
    drive a lower computer over the link (``--robot udp --lower --listen``)."""
    from app.link.robot_options import add_robot_options
    from app.sessions.cli_options import add_session_options

    p.add_argument("--out", required=True, help="output directory")
    add_session_options(p, record=loop)  # --preset FILE, --record PATH.mcap
    if loop:
        add_robot_options(p)  # --robot sim|udp, --lower HOST:PORT, --listen HOST:PORT


def _check_robot(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The robot options checked together; ``--robot udp`` refused (exit code 2) by an
    experiment that cannot run over the link, with its reason."""
    from app.link.robot_options import check_robot_options

    check_robot_options(parser, args)
    experiment = getattr(args, "experiment", None)
    if args.robot == "udp" and experiment is not None and experiment.not_over_link:
        parser.error(f"--robot udp: the {experiment.name} experiment {experiment.not_over_link}")


def _seed(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="noise seed (of the first run)")


def _repetitions(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repetitions", type=int, default=5, help="seeds seed .. seed + n - 1")


def _damping(p: argparse.ArgumentParser) -> None:
    p.add_argument("--damping", default="variable", choices=DAMPINGS)


def _alpha_form(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--alpha-form",
        default="paper",
        choices=ALPHA_FORMS,
        help="alpha of Eq. 9 as written, or per axis with a force scale",
    )


def _controller(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", default="arsmc", choices=MOTION_CONTROLLERS)


def _seeds(args: argparse.Namespace) -> tuple[int, ...]:
    return tuple(range(args.seed, args.seed + args.repetitions))


def _opts_admittance_step(p: argparse.ArgumentParser) -> None:
    p.add_argument("--axis", default="z", choices=("x", "y", "z", "rx", "ry", "rz"))
    p.add_argument("--wrench", type=float, default=20.0, help="step value [N or N*m]")
    p.add_argument("--order", default="fractional", choices=("fractional", "integer"))
    _damping(p)
    p.add_argument("--duration", type=float, default=10.0, help="[s]")
    _alpha_form(p)


def _run_admittance_step(args: argparse.Namespace) -> None:
    from app.experiments import admittance_step

    summary = admittance_step.run(
        axis=args.axis,
        wrench=args.wrench,
        order=args.order,
        damping=args.damping,
        duration=args.duration,
        out_dir=Path(args.out),
        alpha_form=args.alpha_form,
    )
    for key in ("rise_time_s", "overshoot_pct", "settling_time_s", "final_value"):
        print(f"  {key:<20} {summary.get(key)}")


def _opts_response(p: argparse.ArgumentParser) -> None:
    _seed(p)
    _damping(p)
    _alpha_form(p)


def _run_response(args: argparse.Namespace) -> None:
    from app.experiments import response

    response.run(Path(args.out), seed=args.seed, damping=args.damping, alpha_form=args.alpha_form)


def _opts_tracking(p: argparse.ArgumentParser) -> None:
    _controller(p)
    _seed(p)


def _run_tracking(args: argparse.Namespace) -> None:
    from app.experiments import tracking

    tracking.run(Path(args.out), controller=args.controller, seed=args.seed)


def _opts_docking(p: argparse.ArgumentParser) -> None:
    p.add_argument("--compliance", default="on", choices=("on", "off"))
    p.add_argument(
        "--misalignment",
        default=None,
        help="X,Z,RX,RY,RZ of the fixed segment [mm, mm, deg, deg, deg]; with a leading minus "
        "write --misalignment=-3,3,0.5,-0.5,0.5",
    )
    _controller(p)
    _seed(p)


def _run_docking(args: argparse.Namespace) -> None:
    from app.experiments import docking

    docking.run(
        Path(args.out),
        compliance=args.compliance,
        misalignment=args.misalignment,
        seed=args.seed,
        motion=args.controller,
        robot=robot_options(args),
    )


def _opts_table2(p: argparse.ArgumentParser) -> None:
    _seed(p)
    _repetitions(p)
    _damping(p)
    _alpha_form(p)


def _run_table2(args: argparse.Namespace) -> None:
    from app.experiments import tables

    tables.table2(
        Path(args.out), seeds=_seeds(args), damping=args.damping, alpha_form=args.alpha_form
    )


def _opts_adaptation(p: argparse.ArgumentParser) -> None:
    _seed(p)


def _run_adaptation(args: argparse.Namespace) -> None:
    from app.experiments import adaptation

    adaptation.run(Path(args.out), seed=args.seed)


def _opts_table3(p: argparse.ArgumentParser) -> None:
    _seed(p)
    _repetitions(p)


def _run_table3(args: argparse.Namespace) -> None:
    from app.experiments import tables

    tables.table3(Path(args.out), seeds=_seeds(args))


_INJECTS = (
    "injects test wrenches into the simulated plant, and no lower computer across the link "
    "can be pushed by software: run it with --robot sim"
)


@dataclass(frozen=True)
class Experiment:
    """One ``stewart-dock experiment`` subcommand."""

    name: str
    help: str
    add_options: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], None]
    loop: bool = True  # runs the docking loop (so it takes --record and --robot)
    not_over_link: str = ""  # why it cannot run with --robot udp ("": it can)


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment(
        "admittance-step",
        "the admittance law alone under an ideal step wrench",
        _opts_admittance_step,
        _run_admittance_step,
        loop=False,  # the law alone: nothing for --record to record
    ),
    Experiment(
        "response",
        "step response of the whole robot (Fig. 8)",
        _opts_response,
        _run_response,
        not_over_link=_INJECTS,
    ),
    Experiment(
        "tracking",
        "tracking under an unknown force (Fig. 9)",
        _opts_tracking,
        _run_tracking,
        not_over_link=_INJECTS,
    ),
    Experiment("docking", "segment docking end to end (Figs. 10-12)", _opts_docking, _run_docking),
    Experiment(
        "table2",
        "Table 2 over seeds, beside the paper",
        _opts_table2,
        _run_table2,
        not_over_link=_INJECTS,
    ),
    Experiment(
        "table3",
        "Table 3 over seeds, beside the paper",
        _opts_table3,
        _run_table3,
        not_over_link=_INJECTS,
    ),
    Experiment(
        "adaptation",
        "ARSMC's inertia adaptation ablated, on tracking and an exciting trajectory",
        _opts_adaptation,
        _run_adaptation,
        not_over_link="changes the simulated plant's payload and the servo's law between runs, "
        "which belong to the lower computer: run it with --robot sim",
    ),
)


def add_experiment_parser(sub) -> Callable[[argparse.Namespace], int]:
    """Add ``experiment`` and one subparser per experiment to the top-level ``sub`` (the
    result of ``add_subparsers``); returns the handler of the ``experiment`` command."""
    p = sub.add_parser("experiment", help="run one of the paper's experiments headless")
    names = p.add_subparsers(
        dest="name", required=True, metavar="NAME", parser_class=ExperimentParser
    )
    for exp in EXPERIMENTS:
        q = names.add_parser(exp.name, help=exp.help, description=exp.help)
        add_common_options(q, loop=exp.loop)
        exp.add_options(q)
        q.set_defaults(experiment=exp)
    from app.sessions.cli_options import with_session_options

    return with_session_options(run_experiment)  # a bad preset or path: exit 2, nothing runs


def run_experiment(args: argparse.Namespace) -> int:
    """Run the experiment the parsed arguments name; 0 when it ran, 2 when its lower
    computer across the link cannot be reached (nothing ran)."""
    from app.link.errors import LinkError

    try:
        args.experiment.run(args)
    except LinkError as exc:
        print(f"refused: {exc}", file=sys.stderr)
        return 2
    sys.stdout.flush()
    return 0


__all__ = ["EXPERIMENTS", "Experiment", "ExperimentParser", "add_common_options"]
