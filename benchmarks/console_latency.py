"""Console figures with real browsers connected, for the default start (the loop in its own
process) and for ``--in-process`` (the loop in a thread of the console process).

Per mode and number of browsers (1 and 3): tick lateness p50/p99 at 200 Hz (medians of the
loop's own rolling figures over the window), overruns counted while running during the
window, console-process CPU (the loop's child process not included), then on the first page:
the time from a slider's last value (what a release sends: the tuned-axis K_Dc box set at
once) to that value in the loop's parameters, and the time from "Apply wrench" (a 20 N X
step) to alpha > 0.5 in the strip's data and to the step's readout on the page (the readout
closes once x_e has stayed in the 2 % band for 1 s: most of that time is the response).

    python benchmarks/console_latency.py [--seconds 20] [--browsers 1 3] [--modes process thread]

Needs Debian's chromium (scripts/setup.sh). The machine is shared: quote the medians.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "browser"))
from conftest import bench_browser, click_tab, control_id, open_console


def _cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _wait(predicate, timeout: float) -> float | None:
    """Seconds until ``predicate()`` holds (polled every ms), None after ``timeout``."""
    t0 = time.perf_counter()
    while not predicate():
        if time.perf_counter() - t0 > timeout:
            return None
        time.sleep(0.001)
    return time.perf_counter() - t0


def _slider_box(page, label):
    slider = page.locator(f'[id="{control_id(page, label)}"]')
    return slider.locator("xpath=..").locator("input:not([type=hidden])").first


def measure(mode: str, browsers: int, seconds: float, context) -> dict:
    from app.console import build_console, make_server
    from app.console.specs import params_view
    from app.upper.messages import Command
    from app.upper.runtime import ProcessRuntime, Runtime

    runtime = (ProcessRuntime if mode == "process" else Runtime)(speed=1.0)
    server = make_server("127.0.0.1", 0)
    runtime.start()
    console = build_console(server, runtime, environment_map=False)
    pages = []
    try:
        url = f"http://127.0.0.1:{server.get_port()}/"
        pages = [open_console(context, url, timeout_ms=180_000) for _ in range(browsers)]
        runtime.submit(Command.make("run"))
        time.sleep(3.0)  # warm-up: tare, first frames
        over0 = runtime.latest().overruns
        cpu0, wall0 = _cpu_seconds(), time.perf_counter()
        p50, p99 = [], []
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end:
            time.sleep(0.5)
            snap = runtime.latest()
            p50.append(snap.lateness_p50_ms)
            p99.append(snap.lateness_p99_ms)
        cpu = (_cpu_seconds() - cpu0) / (time.perf_counter() - wall0)
        snap = runtime.latest()
        page = pages[0]
        click_tab(page, "Tune")
        box = _slider_box(page, "K_Dc X [N*s^g/mm]")
        slider_s = []
        for value in (6.0, 7.5, 9.0, 6.5, 5.0):
            box.fill(f"{value:g}")
            t = _wait(lambda v=value: params_view(runtime.latest())["admittance.K_Dc"][0] == v, 20)
            if t is not None:
                slider_s.append(t)
        click_tab(page, "Inject")
        _slider_box(page, "F_x [N]").fill("20")
        _wait(lambda: console.panel.local["inject.force"][0] == 20.0, 20)
        n = len(runtime.latest().step_readouts)
        page.get_by_role("button", name="Apply wrench", exact=True).first.click()
        t0 = time.perf_counter()
        to_plot = _wait(lambda: console.strip.alpha_chart.data[1][-1] > 0.5, 20)
        t_plot = time.perf_counter() - t0  # what the readout's wait adds to
        pattern = re.compile(r"step \+20 N on X at t = ([0-9.]+)")

        def readout_shown():
            snaps = runtime.latest().step_readouts
            if len(snaps) <= n:
                return False
            m = pattern.search(page.inner_text("body"))
            return m is not None and float(m.group(1)) == round(snaps[-1].t_step, 2)

        to_readout = _wait(readout_shown, 30)
        readouts = runtime.latest().step_readouts
        settled = readouts[-1] if len(readouts) > n else None
        return {
            "mode": mode,
            "browsers": browsers,
            "lateness_p50_ms": statistics.median(p50),
            "lateness_p99_ms": statistics.median(p99),
            "overruns": snap.overruns - over0,
            "real_time_factor": snap.real_time_factor,
            "console_cpu_pct": 100.0 * cpu,
            "slider_to_loop_ms": 1e3 * statistics.median(slider_s) if slider_s else float("nan"),
            "inject_to_plot_ms": 1e3 * to_plot if to_plot is not None else float("nan"),
            "inject_to_readout_s": float("nan") if to_readout is None else to_readout + t_plot,
            "readout_window_s": (settled.t_end - settled.t_step) if settled else float("nan"),
        }
    finally:
        for p in pages:
            p.close()
        console.stop()
        runtime.stop()
        server.stop()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--browsers", type=int, nargs="+", default=[1, 3])
    parser.add_argument("--modes", nargs="+", default=["process", "thread"])
    args = parser.parse_args()
    rows = []
    with bench_browser(1600, 1000) as context:
        for mode in args.modes:
            for n in args.browsers:
                rows.append(measure(mode, n, args.seconds, context))
    print(f"{args.seconds:.0f} s window per row, 1600x1000 pages, pid {os.getpid()}, "
          f"load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    print(
        f"{'mode':<8} {'pages':>5} {'p50 ms':>7} {'p99 ms':>7} {'overruns':>9} {'RTF':>5} "
        f"{'console CPU':>12} {'slider->loop':>13} {'step->plot':>11} {'step->readout':>14}"
    )
    for r in rows:
        print(
            f"{r['mode']:<8} {r['browsers']:>5} {r['lateness_p50_ms']:>7.2f} "
            f"{r['lateness_p99_ms']:>7.2f} {r['overruns']:>9d} {r['real_time_factor']:>5.2f} "
            f"{r['console_cpu_pct']:>10.0f} % {r['slider_to_loop_ms']:>10.0f} ms "
            f"{r['inject_to_plot_ms']:>8.0f} ms {r['inject_to_readout_s']:>11.2f} s "
            f"(response window {r['readout_window_s']:.2f} s)"
        )


if __name__ == "__main__":
    main()
