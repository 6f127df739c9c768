"""A loopback UDP impairment proxy between the upper and the lower computer.

``stewart-dock link-proxy --upper-side HOST:PORT --lower-side HOST:PORT --lower HOST:PORT``:
the upper computer sends its commands to ``--upper-side``; the proxy forwards them to the
lower computer at ``--lower`` from ``--lower-side`` (which is therefore the lower computer's
configured ``--peer``), and the States coming back to ``--lower-side`` from ``--lower`` go to
``--upper`` (the upper computer's listening address). Without ``--upper`` they go to the
address the last command came from, and are dropped until one came: since the upper computer
only answers States, a link through the proxy needs ``--upper`` to start. Each direction goes
through its own :class:`~app.link.impaired.Impairer` (loss, delay, jitter, duplication, reordering,
corruption), seeded from ``--seed`` so a run can be repeated. The proxy is a commissioning
and test tool, not a security boundary: it forwards whatever reaches its upper side.
"""

from __future__ import annotations

import argparse
import heapq
import random
import select
import signal
import sys
import threading
import time
from collections.abc import Sequence

from app.link.cli_args import endpoint_arg, seconds_arg
from app.link.errors import LinkConfigError
from app.link.impaired import Impairer, Impairment
from app.link.lower_rules import Address
from app.link.udp import UdpTransport, is_loopback

DOWN, UP = 0, 1  # upper -> lower (commands), lower -> upper (States)


class LinkProxy:
    """The proxy's two sockets and its schedule; :meth:`run` until ``stop`` is set."""

    def __init__(
        self,
        upper_side: Address,
        lower_side: Address,
        lower: Address,
        impairment: Impairment,
        seed: int = 0,
        allow_remote: bool = False,
        upper: Address | None = None,
    ):
        if not allow_remote and not is_loopback(lower):
            raise LinkConfigError(f"--lower {lower[0]} is not loopback")
        self.upper_sock = UdpTransport(upper_side, allow_remote=allow_remote)
        try:
            self.lower_sock = UdpTransport(lower_side, peer=lower, allow_remote=allow_remote)
        except LinkConfigError:
            self.upper_sock.close()
            raise
        root = random.Random(seed)
        self.impairers = (
            Impairer(impairment, random.Random(root.getrandbits(64))),
            Impairer(impairment, random.Random(root.getrandbits(64))),
        )
        self.upper: Address | None = upper
        self._learn_upper = upper is None
        self.stop = threading.Event()
        self._queue: list = []
        self._order = 0
        self._thread: threading.Thread | None = None

    def set_impairment(self, impairment: Impairment) -> None:
        """Change both directions' impairment from now on (a test's outage, for one)."""
        if not isinstance(impairment, Impairment):
            raise LinkConfigError("impairment must be an Impairment")
        for impairer in self.impairers:
            impairer.impairment = impairment

    def _schedule(self, direction: int, data: bytes, now: float) -> None:
        for due, copy in self.impairers[direction].schedule(data, now):
            self._order += 1
            heapq.heappush(self._queue, (due, self._order, direction, copy))

    def _flush(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, direction, data = heapq.heappop(self._queue)
            if direction == DOWN:
                self.lower_sock.send(data)
            elif self.upper is not None:
                self.upper_sock.send(data, to=self.upper)

    def run(self) -> None:
        """Forward until :attr:`stop` is set (checked at least every 50 ms)."""
        socks = [self.upper_sock, self.lower_sock]
        while not self.stop.is_set():
            now = time.perf_counter()
            timeout = 0.05 if not self._queue else max(0.0, self._queue[0][0] - now)
            readable, _, _ = select.select(socks, [], [], min(timeout, 0.05))
            now = time.perf_counter()
            if self.upper_sock in readable:
                for data, source in self.upper_sock.receive_any():
                    if self._learn_upper:
                        self.upper = source
                    self._schedule(DOWN, data, now)
            if self.lower_sock in readable:
                for data, _ in self.lower_sock.receive():
                    self._schedule(UP, data, now)
            self._flush(time.perf_counter())

    def start(self) -> LinkProxy:
        """Run in a daemon thread (for tests and benchmarks)."""
        self._thread = threading.Thread(target=self.run, name="link-proxy", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self.stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.upper_sock.close()
        self.lower_sock.close()

    def counts(self) -> dict:
        return {
            "down": dict(self.impairers[DOWN].counts),
            "up": dict(self.impairers[UP].counts),
            "foreign_at_lower_side": self.lower_sock.foreign,
        }

    def __enter__(self) -> LinkProxy:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _probability(text: str) -> float:
    try:
        p = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= p <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1], got {text}")
    return p


def _milliseconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= v <= 10_000.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 10000] ms, got {text}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``link-proxy`` subcommand's options (argparse exits with code 2 on a bad one)."""
    p.add_argument(
        "--upper-side", type=endpoint_arg, required=True, help="HOST:PORT the upper sends to"
    )
    p.add_argument(
        "--lower-side",
        type=endpoint_arg,
        required=True,
        help="HOST:PORT the proxy sends to the lower from (the lower computer's --peer)",
    )
    p.add_argument(
        "--lower", type=endpoint_arg, required=True, help="HOST:PORT of the lower computer"
    )
    p.add_argument(
        "--upper",
        type=endpoint_arg,
        default=None,
        help="HOST:PORT the upper computer listens on (States go there; default: the source "
        "of the last command, so nothing flows until the upper speaks)",
    )
    p.add_argument("--loss", type=_probability, default=0.0, help="probability per datagram")
    p.add_argument("--delay-ms", type=_milliseconds, default=0.0, help="one-way delay [ms]")
    p.add_argument("--jitter-ms", type=_milliseconds, default=0.0, help="uniform extra [ms]")
    p.add_argument("--duplicate", type=_probability, default=0.0, help="probability")
    p.add_argument("--reorder", type=_probability, default=0.0, help="probability")
    p.add_argument("--corrupt", type=_probability, default=0.0, help="probability (one bit)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=seconds_arg, default=0.0, help="stop after [s]; 0: run on")
    p.add_argument("--allow-remote", action="store_true", help="allow non-loopback addresses")


def run_from_args(args: argparse.Namespace) -> int:
    """Run the proxy as the CLI asked; 2 on a configuration it cannot start with."""
    try:
        impairment = Impairment(
            loss=args.loss,
            delay_ms=args.delay_ms,
            jitter_ms=args.jitter_ms,
            duplicate=args.duplicate,
            reorder=args.reorder,
            corrupt=args.corrupt,
        )
        proxy = LinkProxy(
            args.upper_side,
            args.lower_side,
            args.lower,
            impairment,
            seed=args.seed,
            allow_remote=args.allow_remote,
            upper=args.upper,
        )
    except LinkConfigError as exc:
        print(f"link-proxy: {exc}", file=sys.stderr)
        return 2
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: proxy.stop.set())
    up, low = proxy.upper_sock.address, proxy.lower_sock.address
    print(f"link-proxy: upper side {up[0]}:{up[1]}, lower side {low[0]}:{low[1]}", flush=True)
    if args.duration > 0:
        timer = threading.Timer(args.duration, proxy.stop.set)
        timer.daemon = True
        timer.start()
    try:
        proxy.run()
    except KeyboardInterrupt:
        pass
    finally:
        counts = proxy.counts()
        proxy.close()
    print(f"link-proxy: {counts}", flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="stewart-dock link-proxy", description=__doc__)
    add_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
