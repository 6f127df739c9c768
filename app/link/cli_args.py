"""argparse types shared by the link's commands (lower-sim, link-proxy, --robot udp): each
refuses a bad value with argparse's exit code 2 and the project's own message."""

from __future__ import annotations

import argparse
import math

from app.link.errors import LinkConfigError
from app.link.lower_rules import Address
from app.link.udp import parse_address

MAX_DURATION_S = 1e7  # [s] (~116 days): a run bound, not a number to overflow a deadline


def address(text: str) -> Address:
    """``HOST:PORT`` with an IPv4 host (or ``localhost``) and a port in 1..65535."""
    host, port = parse_address(text)
    if port == 0:
        raise LinkConfigError(f"port must be in 1..65535, got 0 in {text!r}")
    return host, port


def address_arg(text: str) -> Address:
    """:func:`address` for argparse."""
    return _argument(address, text)


def endpoint_arg(text: str) -> Address:
    """``HOST:PORT`` for argparse, port 0 allowed (the OS picks one)."""
    return _argument(parse_address, text)


def seconds_arg(text: str) -> float:
    """A duration [s] in [0, MAX_DURATION_S] for argparse."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and 0.0 <= value <= MAX_DURATION_S):
        raise argparse.ArgumentTypeError(f"must be in [0, {MAX_DURATION_S:g}] s, got {text}")
    return value


def _argument(parse, text: str):
    try:
        return parse(text)
    except LinkConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc
