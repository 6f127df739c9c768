"""Link round trip over loopback UDP: RTT p50/p99, late periods, CPU of each side.

Run: ``python benchmarks/link_rtt.py [--duration 10] [--loss P --jitter-ms J]`` (or
``stewart-dock bench link_rtt ...``; the issue's figure is ``--duration 600``, 10 minutes).

The lower and the upper side each run in their own process (so each side's CPU time is its
own): the scripted sides of the link's end-to-end tests (tests/app/link/linkbench.py: the
lower side paced at 200 Hz with stand-in legs that follow the applied set-point, the upper
side answering every State at once), talking directly, or through ``LinkProxy`` in a third
process when an impairment is given. Printed:

- RTT [us]: measured by the lower side on its own clock, State sent -> the command answering
  it received, as the lower computer reports it (``rtt_us``) and the upper side reads it
  (one sample per applied command), p50 / p99 / max;
- the upper side's answer time [us] (State received -> command sent) p50 / p99;
- late periods: periods without an applicable command at the lower side (``missed``), and
  the lower side's own pacing lateness p50 / p99 [ms] and skipped periods;
- upper side: States lost, late (> 1.5 periods after the previous), link timeouts;
- CPU of each side: CPU time / wall time [%] of its process.

``--rt-priority N`` runs both sides (and the proxy) under SCHED_FIFO priority N, as a drive's
lower computer would run, so the figures show the link rather than the other jobs on a loaded
machine; each side uses well under a tenth of a core. Default 0: normal scheduling.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "app" / "link"))


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _realtime(priority: int) -> str:
    if priority <= 0:
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"normal (SCHED_FIFO refused: {exc})"
    return f"SCHED_FIFO {priority}"


def _role_lower(args) -> dict:
    from linkbench import ScriptedLower

    from app.link.protocol import DriveState
    from app.link.udp import UdpTransport

    scheduling = _realtime(args.rt_priority)
    lower = ScriptedLower(UdpTransport(("127.0.0.1", args.listen)), ("127.0.0.1", args.peer))
    wall0, cpu0 = time.perf_counter(), time.process_time()
    threading.Timer(args.duration, lower.stop.set).start()
    lower.run()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    counts = lower.rules.counts()
    # the upper side stops first: count over [first applied, last applied] only
    log = lower.log
    applied = [i for i, (_, _, _, seq) in enumerate(log) if seq]
    window = log[applied[0] : applied[-1] + 1] if applied else []
    periods = len(window)
    span = (window[-1][0] - window[0][0]) / 5e6 + 1 if window else 0
    holds = sum(
        1
        for (_, a, _, _), (_, b, _, _) in itertools.pairwise(window)
        if a is DriveState.RUN and b is DriveState.HOLD
    )
    late = np.asarray(lower.lateness_ns, dtype=float) / 1e6
    return {
        "scheduling": scheduling,
        "periods": periods,
        "skipped_periods": int(span - periods),
        "applied": len(applied),
        "missed": sum(1 for *_, seq in window if not seq),
        "holds": holds,
        "dropped": dict(counts.dropped),
        "pacing_late_ms_p50": float(np.median(late)),
        "pacing_late_ms_p99": float(np.percentile(late, 99)),
        "cpu_pct": 100.0 * cpu / wall,
    }


def _role_upper(args) -> dict:
    from linkbench import ScriptedUpper

    from app.link.udp import UdpTransport

    _realtime(args.rt_priority)
    window = int(args.duration * 200) + 100  # every RTT sample of the run
    upper = ScriptedUpper(
        UdpTransport(("127.0.0.1", args.listen)), ("127.0.0.1", args.peer), {}, rtt_window=window
    )
    answers = []
    rules = upper.rules
    command = rules.command

    def timed_command(now_ns, *a, **k):
        data = command(now_ns, *a, **k)
        if data is not None and rules.last_state_ns is not None:
            answers.append((time.monotonic_ns() - rules.last_state_ns) / 1e3)
        return data

    rules.command = timed_command
    wall0, cpu0 = time.perf_counter(), time.process_time()
    threading.Timer(args.duration, upper.stop.set).start()
    upper.run()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    counts = rules.counts()
    ans = np.asarray(answers, dtype=float)
    rtt = np.asarray(counts.rtt_us, dtype=float)
    return {
        "rtt_us_p50": float(np.median(rtt)) if rtt.size else float("nan"),
        "rtt_us_p99": float(np.percentile(rtt, 99)) if rtt.size else float("nan"),
        "rtt_us_max": float(rtt.max()) if rtt.size else float("nan"),
        "states": counts.accepted,
        "lost": counts.lost,
        "late": counts.late,
        "timeouts": counts.timeouts,
        "arms": len(upper.arms),
        "answer_us_p50": float(np.median(ans)) if ans.size else float("nan"),
        "answer_us_p99": float(np.percentile(ans, 99)) if ans.size else float("nan"),
        "cpu_pct": 100.0 * cpu / wall,
    }


def _child(role: str, listen: int, peer: int, duration: float, rt: int) -> subprocess.Popen:
    argv = [sys.executable, __file__, "--role", role, "--listen", str(listen)]
    argv += ["--peer", str(peer), "--duration", str(duration), "--rt-priority", str(rt)]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=10.0, help="[s] of exchange")
    p.add_argument("--loss", type=float, default=0.0)
    p.add_argument("--jitter-ms", type=float, default=0.0)
    p.add_argument("--delay-ms", type=float, default=0.0)
    p.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority; 0: none")
    p.add_argument("--role", choices=("lower", "upper"), default=None, help=argparse.SUPPRESS)
    p.add_argument("--listen", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--peer", type=int, default=0, help=argparse.SUPPRESS)
    args = p.parse_args()
    if not args.duration > 0:
        p.error("--duration must be positive")
    if args.role == "lower":
        print(json.dumps(_role_lower(args)))
        return
    if args.role == "upper":
        print(json.dumps(_role_upper(args)))
        return

    lower_port, upper_port = _free_port(), _free_port()
    proxy = None
    impaired = args.loss or args.jitter_ms or args.delay_ms
    if impaired:
        up_side, low_side = _free_port(), _free_port()
        argv = [sys.executable, "-m", "app.link.proxy"]
        argv += ["--upper-side", f"127.0.0.1:{up_side}", "--lower-side", f"127.0.0.1:{low_side}"]
        argv += ["--lower", f"127.0.0.1:{lower_port}", "--upper", f"127.0.0.1:{upper_port}"]
        argv += ["--loss", str(args.loss), "--jitter-ms", str(args.jitter_ms)]
        argv += ["--delay-ms", str(args.delay_ms), "--duration", str(args.duration + 3.0)]
        proxy = subprocess.Popen(
            argv,
            preexec_fn=lambda: _realtime(args.rt_priority),
            stdout=subprocess.DEVNULL,
            cwd=ROOT,
        )
        time.sleep(1.0)
        lower = _child("lower", lower_port, low_side, args.duration + 1.0, args.rt_priority)
        upper = _child("upper", upper_port, up_side, args.duration, args.rt_priority)
    else:
        lower = _child("lower", lower_port, upper_port, args.duration + 1.0, args.rt_priority)
        upper = _child("upper", upper_port, lower_port, args.duration, args.rt_priority)
    lo = json.loads(lower.communicate()[0])
    up = json.loads(upper.communicate()[0])
    if proxy is not None:
        proxy.terminate()
        proxy.wait()
    what = f"loss {args.loss}, delay {args.delay_ms} ms, jitter {args.jitter_ms} ms"
    print(
        f"link over loopback, {args.duration:.0f} s at 200 Hz "
        f"({what if impaired else 'direct'}; scheduling {lo['scheduling']})"
    )
    print(
        f"  RTT (lower's clock, State out -> answer in; read by the upper) [us]: "
        f"p50 {up['rtt_us_p50']:.0f}  p99 {up['rtt_us_p99']:.0f}  max {up['rtt_us_max']:.0f}"
    )
    print(f"  upper answer time [us]: p50 {up['answer_us_p50']:.0f}  p99 {up['answer_us_p99']:.0f}")
    print(
        f"  lower: {lo['periods']} periods ({lo['skipped_periods']} skipped), "
        f"{lo['applied']} commands applied, {lo['missed']} late/missing, "
        f"{lo['holds']} holds, dropped {lo['dropped']}; "
        f"pacing late p50 {lo['pacing_late_ms_p50']:.2f} ms p99 {lo['pacing_late_ms_p99']:.2f} ms"
    )
    print(
        f"  upper: {up['states']} States, {up['lost']} lost, {up['late']} late, "
        f"{up['timeouts']} timeouts, {up['arms']} arms"
    )
    print(f"  CPU: lower side {lo['cpu_pct']:.1f} %, upper side {up['cpu_pct']:.1f} % of a core")


if __name__ == "__main__":
    main()
