"""Console figures with one real browser connected and plots at 20 Hz.

For the loop in a thread of the console process and in its own process (``--isolate``):
tick lateness p50/p99 at 200 Hz, console server CPU, and the latency from an injected wrench
(+20 N on X) to alpha rising above 0.5 in the plot data the console ships to the page.

    python benchmarks/console_latency.py [--seconds 20]

Needs Debian's chromium (scripts/setup.sh). The machine is shared: quote the medians.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import tempfile
import time

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _cpu_seconds(children: bool) -> float:
    who = resource.RUSAGE_CHILDREN if children else resource.RUSAGE_SELF
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime


def measure(mode: str, seconds: float, page) -> dict:
    from app.console import build_console, make_server
    from app.messages import Command
    from app.runtime import ProcessRuntime, Runtime

    runtime = (ProcessRuntime if mode == "process" else Runtime)(speed=1.0)
    server = make_server("127.0.0.1", 0)
    console = build_console(server, runtime, environment_map=False, plot_hz=20.0)
    runtime.start()
    runtime.submit(Command.make("run"))
    try:
        page.goto(f"http://127.0.0.1:{server.get_port()}/")
        page.wait_for_selector("canvas", timeout=30_000)
        time.sleep(3.0)  # warm-up: tare, first frames
        cpu0, wall0 = _cpu_seconds(False), time.perf_counter()
        p50, p99 = [], []
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end:
            time.sleep(0.5)
            snap = runtime.latest()
            p50.append(snap.lateness_p50_ms)
            p99.append(snap.lateness_p99_ms)
        cpu = (_cpu_seconds(False) - cpu0) / (time.perf_counter() - wall0)
        snap = runtime.latest()
        alpha_x = console.plots.handles[0].data[1]
        t_inject = time.perf_counter()
        runtime.submit(Command.make("inject", profile="step", wrench=(20.0, 0, 0, 0, 0, 0)))
        while console.plots.handles[0].data[1][-1] <= 0.5:
            if time.perf_counter() - t_inject > 10.0:
                break
            time.sleep(0.001)
        latency = time.perf_counter() - t_inject
        del alpha_x
        return {
            "mode": mode,
            "lateness_p50_ms": statistics.median(p50),
            "lateness_p99_ms": statistics.median(p99),
            "overruns": snap.overruns,
            "real_time_factor": snap.real_time_factor,
            "console_cpu_pct": 100.0 * cpu,
            "inject_to_plot_ms": 1e3 * latency,
        }
    finally:
        console.stop()
        runtime.stop()
        server.stop()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("chromium is missing: run scripts/setup.sh")
    rows = []
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            profile, executable_path=chromium, headless=True, args=CHROMIUM_ARGS
        )
        page = context.new_page()
        for mode in ("thread", "process"):
            rows.append(measure(mode, args.seconds, page))
        context.close()
    print(
        f"one browser connected, plots at 20 Hz, {args.seconds:.0f} s per mode, pid {os.getpid()}"
    )
    print(
        f"{'mode':<8} {'lateness p50':>13} {'p99':>8} {'overruns':>9} {'RTF':>6} "
        f"{'server CPU':>11} {'inject->plot':>13}"
    )
    for r in rows:
        print(
            f"{r['mode']:<8} {r['lateness_p50_ms']:>10.2f} ms {r['lateness_p99_ms']:>5.2f} ms "
            f"{r['overruns']:>9d} {r['real_time_factor']:>6.2f} {r['console_cpu_pct']:>9.0f} % "
            f"{r['inject_to_plot_ms']:>10.0f} ms"
        )


if __name__ == "__main__":
    main()
