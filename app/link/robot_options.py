"""``--robot sim|udp --lower HOST:PORT --listen HOST:PORT``: which lower computer a run drives.

``sim`` (the default) is the embedded lower computer: the plant and the leg servo in process.
``udp`` is a lower computer across the link (docs/protocol.md): a real robot's motion
controller, or ``stewart-dock lower-sim``. ``--lower`` is its address, ``--listen`` the
address this upper computer binds (which the lower computer must have as its ``--peer``).
Both are loopback unless ``--allow-remote`` says otherwise (a cell network is a deliberate
choice, never a default). Checked here, before anything starts: a bad address or a foreign
combination is an argparse error (exit code 2) naming the option.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from app.link.cli_args import address, address_arg
from app.link.errors import LinkConfigError
from app.link.lower_rules import Address
from app.link.udp import is_loopback

ROBOTS = ("sim", "udp")


@dataclass(frozen=True)
class RobotOptions:
    """Which lower computer: ``robot`` "sim" (embedded) or "udp" with the ``lower`` computer's
    address and the ``listen`` address of this side; ``allow_remote`` permits non-loopback."""

    robot: str = "sim"
    lower: Address | None = None
    listen: Address | None = None
    allow_remote: bool = False

    def __post_init__(self):
        if self.robot not in ROBOTS:
            raise LinkConfigError(f"--robot must be one of {ROBOTS}, got {self.robot!r}")
        if self.robot == "sim":
            if self.lower is not None or self.listen is not None:
                raise LinkConfigError("--lower and --listen apply only with --robot udp")
            return
        if self.lower is None or self.listen is None:
            raise LinkConfigError("--robot udp needs --lower HOST:PORT and --listen HOST:PORT")
        for name in ("lower", "listen"):
            addr = address(f"{getattr(self, name)[0]}:{getattr(self, name)[1]}")
            if not self.allow_remote and not is_loopback(addr):
                raise LinkConfigError(
                    f"--{name} {addr[0]} is not loopback (--allow-remote to use a cell network)"
                )
        if self.lower == self.listen:
            raise LinkConfigError("--lower and --listen must be different addresses")

    @property
    def over_link(self) -> bool:
        return self.robot == "udp"


def add_robot_options(p: argparse.ArgumentParser) -> None:
    """The ``--robot``, ``--lower``, ``--listen`` and ``--allow-remote`` options."""
    p.add_argument(
        "--robot",
        default="sim",
        choices=ROBOTS,
        help="sim: the embedded simulated robot (default); udp: a lower computer over the link",
    )
    p.add_argument(
        "--lower",
        type=address_arg,
        default=None,
        metavar="HOST:PORT",
        help="with --robot udp: the lower computer's address (e.g. stewart-dock lower-sim)",
    )
    p.add_argument(
        "--listen",
        type=address_arg,
        default=None,
        metavar="HOST:PORT",
        help="with --robot udp: the address this side binds (the lower computer's peer address)",
    )
    p.add_argument(
        "--allow-remote",
        action="store_true",
        help="with --robot udp: allow addresses beyond loopback (a dedicated cell network)",
    )


def robot_options(args: argparse.Namespace) -> RobotOptions:
    """The parsed options, checked together (LinkConfigError naming the option)."""
    return RobotOptions(
        robot=getattr(args, "robot", "sim"),
        lower=getattr(args, "lower", None),
        listen=getattr(args, "listen", None),
        allow_remote=bool(getattr(args, "allow_remote", False)),
    )


def check_robot_options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` (exit code 2) on a combination :class:`RobotOptions` refuses."""
    try:
        robot_options(args)
    except LinkConfigError as exc:
        parser.error(str(exc))
