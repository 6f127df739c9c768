"""The link's figures with the real ends: ``lower-sim`` and the upper computer's loop over UDP.

Run: ``stewart-dock bench link_figures [--duration 600] [--rt-priority N]`` (the issue's
figure is ``--duration 600``, 10 minutes; ``--duration 30`` for a quick look).

The lower computer is ``stewart-dock lower-sim`` in a subprocess (the Pinocchio plant, contact,
sensor, output gate and leg servo at 1 kHz behind the protocol, paced at real time by its own
clock). The upper computer is this process: the headless docking loop (app/upper/loop.py,
DockingLoop, the same one the console and the experiments drive) over
:class:`~app.link.remote_lower.RemoteLower`, running the ``--scenario`` (default ``hold``;
the link's figures do not depend on the motion), paced by the lower computer's States as
``--robot udp`` is. After ``--warmup`` seconds, one window of ``--duration`` seconds is
measured. Printed:

- RTT [ms]: State sent -> the command answering it received, on the lower computer's clock
  (the ``rtt_us`` of each State, one sample per applied command), p50 / p99 / max over the
  window;
- late periods: at the upper side, States that came more than 1.5 periods after the one
  before (``LinkStatus.late``); at the lower side, periods without an applicable command
  (``missed`` of its States: late, lost or refused commands); States lost; holds (upper
  watchdog trips, lower holds and restarts, ``LinkStatus.holds``); datagrams dropped by reason;
- the upper loop's own ticks: how many, and the wall time of a tick p50 / p99 [ms] (a tick
  includes the wait for the next State, so it reads ~5 ms when the link keeps time); the
  faults the loop latched and when (a link fault holds the loop for the rest of the window,
  as it would hold the robot until the operator's clear: the link keeps exchanging HOLD, so
  the RTT and late figures still cover the whole window);
- CPU of each side over the window: process CPU seconds / wall seconds [% of a core], the
  lower from /proc/PID/stat (utime + stime), the upper from ``time.process_time`` (this
  process: the loop, its link keeper thread);
- the lower-sim's own one-line summary at its SIGTERM (its counts since its start).

``--rt-priority N`` runs both sides under SCHED_FIFO priority N (as a drive's lower computer
runs; app/link/realtime.py): on this shared 2-core machine a normal-priority thread can wait
tens of ms for a core, past the 15 ms watchdog. Default 0: normal scheduling.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CONNECT_TIMEOUT_S = 300.0  # a cold lower-sim compiles its kernels first (~1 min)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` (all its threads) [s], from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    utime, stime = int(fields[11]), int(fields[12])  # fields 14 and 15 of stat(5)
    return (utime + stime) / os.sysconf("SC_CLK_TCK")


def start_lower_sim(listen: int, peer: int, scenario: str, rt: int) -> subprocess.Popen:
    argv = [sys.executable, "-m", "app.cli", "lower-sim"]
    argv += ["--listen", f"127.0.0.1:{listen}", "--peer", f"127.0.0.1:{peer}"]
    argv += ["--scenario", scenario, "--rt-priority", str(rt)]
    return subprocess.Popen(
        argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def connect_upper(lower_port: int, listen_port: int, proc: subprocess.Popen):
    """The upper end: RemoteLower on ``listen_port`` talking to ``lower_port`` (the rules'
    default RTT window: the loop asks ``status()`` every period, and its cost grows with the
    window); waits for lower-sim's first State (it may be compiling)."""
    from app.link.protocol import new_session_id
    from app.link.remote_lower import RemoteLower, RemoteLowerError
    from app.link.udp import UdpTransport
    from app.link.udp_lower import UdpLowerComputer
    from app.link.upper_rules import UpperConfig, UpperRules
    from robot.geometry import StewartGeometry

    lower, listen = ("127.0.0.1", lower_port), ("127.0.0.1", listen_port)
    deadline = time.monotonic() + CONNECT_TIMEOUT_S
    while True:
        transport = UdpTransport(listen, peer=lower)
        rules = UpperRules(UpperConfig(lower=lower), new_session_id(), time.monotonic_ns())
        try:
            return RemoteLower(UdpLowerComputer(transport, rules), StewartGeometry())
        except RemoteLowerError:
            transport.close()
            if proc.poll() is not None:
                why = proc.stderr.read().strip()[-400:]
                raise SystemExit(f"lower-sim exited ({proc.returncode}): {why}") from None
            if time.monotonic() > deadline:
                raise
        except BaseException:
            transport.close()
            raise


class RttLog:
    """Every RTT sample of the run [us], taken as the rules take theirs (a State of the same
    lower session whose ``applied_echo`` advanced): a wrapper of ``rules.receive``."""

    def __init__(self, rules) -> None:
        self.samples: list[int] = []
        receive = rules.receive

        def logged(data, source, now_ns):
            before = rules.newest
            reason = receive(data, source, now_ns)
            new = rules.newest
            if reason is None and before is not None and new.session == before.session:
                if new.applied_echo > before.applied_echo:
                    self.samples.append(new.rtt_us)
            return reason

        rules.receive = logged


class Mark:
    """What the window's figures are differences of, at one instant."""

    def __init__(self, loop, remote, lower_pid: int, rtt: RttLog) -> None:
        self.wall = time.perf_counter()
        self.cpu_upper = time.process_time()
        self.cpu_lower = cpu_seconds(lower_pid)
        self.status = remote.status()
        self.counts = remote.counts()
        newest = remote.rules.newest
        self.missed = newest.missed if newest is not None else 0
        self.rtt_n = len(rtt.samples)
        self.ticks = loop.tick_count


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=600.0, help="[s] measured window")
    p.add_argument("--warmup", type=float, default=5.0, help="[s] run before the window")
    p.add_argument("--scenario", default="hold", help="the loop's and lower-sim's scenario")
    p.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority; 0: none")
    args = p.parse_args()
    if not args.duration > 0 or args.warmup < 0:
        p.error("--duration must be positive and --warmup not negative")

    from app.link.realtime import set_realtime
    from app.upper.loop import DockingLoop, LoopConfig
    from app.upper.messages import Command

    scheduling = set_realtime(args.rt_priority)  # the keeper thread started later inherits it
    lower_port, upper_port = _free_port(), _free_port()
    proc = start_lower_sim(lower_port, upper_port, args.scenario, args.rt_priority)
    remote = None
    try:
        remote = connect_upper(lower_port, upper_port, proc)
        rtt = RttLog(remote.rules)
        loop = DockingLoop(LoopConfig(scenario=args.scenario), lower=remote)
        loop.submit(Command.make("run"))
        t_end = time.perf_counter() + args.warmup
        while time.perf_counter() < t_end:
            loop.tick()
        start = Mark(loop, remote, proc.pid, rtt)
        tick_ms = []
        # (s into the window, fault) as each latched (None: in the warm-up); the loop holds
        # from then on
        faults = [(None, f) for f in loop.faults]
        t_end = start.wall + args.duration
        while (now := time.perf_counter()) < t_end:
            loop.tick()
            tick_ms.append((time.perf_counter() - now) * 1e3)
            if len(loop.faults) > len(faults):
                faults += [(now - start.wall, f) for f in loop.faults[len(faults) :]]
        end = Mark(loop, remote, proc.pid, rtt)
    finally:
        if remote is not None:
            remote.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            out, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
    samples = np.asarray(rtt.samples[start.rtt_n : end.rtt_n], dtype=float) / 1e3
    report(args, scheduling, start, end, samples, np.asarray(tick_ms), faults, out, err)


def _when(name: str, t: float | None) -> str:
    return f"{name} in the warm-up" if t is None else f"{name} at {t:.1f} s"


def report(args, scheduling, start: Mark, end: Mark, rtt, tick_ms, faults, out, err) -> None:
    wall = end.wall - start.wall
    s, e = start.status, end.status
    dropped = {r: n - dict(s.dropped).get(r, 0) for r, n in e.dropped}
    dropped = {r: n for r, n in dropped.items() if n} or "none"
    print(
        f"link figures: lower-sim <-> upper loop over loopback UDP, {wall:.0f} s window after "
        f"{args.warmup:.0f} s warm-up, scenario {args.scenario}, scheduling {scheduling}"
    )
    if rtt.size:
        print(
            f"  RTT (lower's clock, State out -> answer in) [ms]: p50 {np.median(rtt):.3f}  "
            f"p99 {np.percentile(rtt, 99):.3f}  max {rtt.max():.3f}  ({rtt.size} samples)"
        )
    else:
        print("  RTT: no sample in the window (no command was applied)")
    print(
        f"  late periods: upper {e.late - s.late} States late (> 1.5 periods), lower "
        f"{end.missed - start.missed} periods without an applicable command; "
        f"{e.lost - s.lost} States lost; holds {e.holds - s.holds}; dropped {dropped}"
    )
    print(
        f"  upper loop: {end.ticks - start.ticks} ticks ({(end.ticks - start.ticks) / wall:.1f}"
        f"/s), tick wall time p50 {np.median(tick_ms):.2f} ms  p99 "
        f"{np.percentile(tick_ms, 99):.2f} ms; faults "
        f"{', '.join(_when(name, t) for t, name in faults) or 'none'}"
    )
    cpu_up = 100.0 * (end.cpu_upper - start.cpu_upper) / wall
    cpu_low = 100.0 * (end.cpu_lower - start.cpu_lower) / wall
    print(f"  CPU: lower-sim {cpu_low:.1f} %, upper {cpu_up:.1f} % of a core")
    lines = [ln for ln in out.splitlines() if ln.startswith("lower-sim:")]
    line = lines[-1] if lines else None  # its summary at SIGTERM, after its start line
    print(f"  {line or 'lower-sim printed no summary; stderr: ' + err.strip()[-400:]}")


if __name__ == "__main__":
    main()
