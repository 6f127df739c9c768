"""The console over the link (``stewart-dock console --robot udp``) with one real browser
connected, the loop in the console's thread (``--in-process``) against the loop in its own
process (the default), in one run.

Per mode: a fresh ``stewart-dock lower-sim`` (a subprocess at SCHED_FIFO where allowed, as the
link's tests run it), the runtime driving it, the viser console and one chromium page; the loop
runs the hold scenario for a warm-up, then ``--seconds`` of window. Figures over the window:

- upper-side tick lateness p50/p99 [ms]: how late each tick started after the arrival of the
  State it answers (app/link/link_pacer.py), the medians of the runtime's rolling figures (last
  2000 ticks) sampled every 0.5 s;
- RTT p50/p99 [ms]: the link's round-trip time, medians of the link status's rolling figures
  (last 4000 States) sampled the same way;
- late periods, States lost, link faults latched (each cleared the operator's way and the run
  resumed, counted), console-process CPU (the loop's child process not included), the
  real-time factor.

    stewart-dock bench link_console [--seconds 60] [--modes thread process]

Needs Debian's chromium (scripts/setup.sh). The machine is shared: quote the medians, and
compare the modes of one run.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "browser"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "app" / "link"))
from conftest import bench_browser, open_console
from lowersim_harness import LowerSimChild, free_port


def _cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _keep_running(runtime, faults: list, t_window: float) -> None:
    """A latched fault (a link fault on this loaded machine) is noted, cleared and run again."""
    from app.upper.messages import Command

    snap = runtime.latest()
    if snap.run_state in ("fault", "estop"):
        faults.append((round(time.perf_counter() - t_window, 2), snap.faults))
        runtime.submit(Command.make("clear_estop"))
        time.sleep(0.2)
        runtime.submit(Command.make("run"))
    elif snap.run_state == "paused":
        runtime.submit(Command.make("run"))


def measure(mode: str, seconds: float, context) -> dict:
    from app.console import build_console, make_server
    from app.link.robot_options import RobotOptions
    from app.upper.loop import LoopConfig
    from app.upper.messages import Command
    from app.upper.runtime import ProcessRuntime, Runtime

    upper, lower_port = free_port(), free_port()
    lower = LowerSimChild(lower_port, upper, scenario="hold")
    robot = RobotOptions("udp", ("127.0.0.1", lower_port), ("127.0.0.1", upper))
    cls = ProcessRuntime if mode == "process" else Runtime
    runtime = server = console = page = None
    try:
        runtime = cls(LoopConfig(scenario="hold"), robot=robot)
        runtime.start()
        server = make_server("127.0.0.1", 0)
        console = build_console(server, runtime, environment_map=False)
        page = open_console(context, f"http://127.0.0.1:{server.get_port()}/", timeout_ms=180_000)
        runtime.submit(Command.make("run"))
        warm_faults: list = []
        t_warm = time.perf_counter()
        while time.perf_counter() - t_warm < 12.0:  # tare, first frames, the rolling windows
            time.sleep(0.5)
            _keep_running(runtime, warm_faults, t_warm)
        snap0 = runtime.latest()
        cpu0, wall0 = _cpu_seconds(), time.perf_counter()
        lat50, lat99, rtt50, rtt99, faults = [], [], [], [], []
        while time.perf_counter() - wall0 < seconds:
            time.sleep(0.5)
            snap = runtime.latest()
            if snap.run_state == "running":
                lat50.append(snap.lateness_p50_ms)
                lat99.append(snap.lateness_p99_ms)
            rtt50.append(snap.link.rtt_p50_ms)
            rtt99.append(snap.link.rtt_p99_ms)
            _keep_running(runtime, faults, wall0)
        wall = time.perf_counter() - wall0
        cpu = (_cpu_seconds() - cpu0) / wall
        snap = runtime.latest()
        return {
            "mode": mode,
            "lateness_p50_ms": statistics.median(lat50) if lat50 else float("nan"),
            "lateness_p99_ms": statistics.median(lat99) if lat99 else float("nan"),
            "rtt_p50_ms": statistics.median(rtt50),
            "rtt_p99_ms": statistics.median(rtt99),
            "late": snap.link.late - snap0.link.late,
            "lost": snap.link.lost - snap0.link.lost,
            "sim_s": snap.t - snap0.t,
            "wall_s": wall,
            "console_cpu_pct": 100.0 * cpu,
            "faults": faults,
            "warm_faults": len(warm_faults),
        }
    finally:
        if page is not None:
            page.close()
        for part in (console, runtime, server):
            if part is not None:
                part.stop()
        lower.stop()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--modes", nargs="+", default=["thread", "process"])
    args = parser.parse_args()
    rows = []
    with bench_browser(1600, 1000) as context:
        for mode in args.modes:
            rows.append(measure(mode, args.seconds, context))
    print(f"console --robot udp to lower-sim, one chromium page, {args.seconds:.0f} s window per "
          f"mode, load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    print(
        f"{'mode':<8} {'late p50':>8} {'late p99':>8} {'RTT p50':>8} {'RTT p99':>8} "
        f"{'late':>5} {'lost':>5} {'RTF':>5} {'console CPU':>12} link faults (s into window)"
    )
    for r in rows:
        faults = ", ".join(f"{t} s {'/'.join(f)}" for t, f in r["faults"]) or "none"
        print(
            f"{r['mode']:<8} {r['lateness_p50_ms']:>5.2f} ms {r['lateness_p99_ms']:>5.2f} ms "
            f"{r['rtt_p50_ms']:>5.2f} ms {r['rtt_p99_ms']:>5.2f} ms {r['late']:>5d} "
            f"{r['lost']:>5d} {r['sim_s'] / r['wall_s']:>5.2f} {r['console_cpu_pct']:>10.0f} % "
            f"{faults} (warm-up: {r['warm_faults']})"
        )


if __name__ == "__main__":
    main()
