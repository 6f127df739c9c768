"""Soak: the runtime thread at full speed (``speed=0``) under the console, with websocket
clients connecting, steering a little and leaving (some killed), for a simulated duration.

Run: ``python benchmarks/soak.py [--sim-hours 1.0] [--client-every 2.0]``
(or ``stewart-dock bench soak``). One simulated hour takes ~15-25 min of wall time here.

Prints resident memory (VmRSS), thread count and the median tick cost over a window of
``--window`` ticks at the start (after a warm-up with three clients) and at the end, with the
change in % (target: flat within 5 %), and the counts of clients and faults. The clients run
in this process (one receiving thread each while connected).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fault_suite import TOKEN, RawClient

from app.console import build_console, make_server
from app.loop import LoopConfig
from app.messages import Command
from app.runtime import Runtime


def _proc_status(key: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return float(line.split()[1])
    return float("nan")


def measure(costs: deque) -> dict:
    return {
        "rss_mb": _proc_status("VmRSS") / 1024.0,
        "threads": int(_proc_status("Threads")),
        "tick_us": float(np.median(np.asarray(costs))) * 1e6 if costs else float("nan"),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-hours", type=float, default=1.0)
    ap.add_argument("--client-every", type=float, default=2.0, help="wall s between clients")
    ap.add_argument("--window", type=int, default=5000, help="ticks per tick-cost median")
    args = ap.parse_args(argv)

    runtime = Runtime(LoopConfig(scenario="hold"), speed=0.0)
    loop = runtime.loop
    costs: deque = deque(maxlen=args.window)
    inner = loop.tick

    def timed_tick() -> bool:
        t0 = time.perf_counter()
        ran = inner()
        costs.append(time.perf_counter() - t0)
        return ran

    loop.tick = timed_tick
    server = make_server("127.0.0.1", 0)
    console = build_console(server, runtime, token=TOKEN, environment_map=False)
    url = f"ws://127.0.0.1:{server.get_port()}"
    runtime.start()
    runtime.submit(Command.make("run"))
    t_end = args.sim_hours * 3600.0
    dt = loop.config.control_dt
    warm = min(60.0, 0.05 * t_end)
    for _ in range(3):  # warm-up: viser's thread pool and buffers grow on first use
        c = RawClient(url, TOKEN)
        time.sleep(0.3)
        c.close()
    while loop.t < warm:
        time.sleep(0.2)
    time.sleep(0.5)
    start = measure(costs)
    wall0, sim0 = time.monotonic(), loop.t
    clients, killed, k = 0, 0, 0
    next_client = time.monotonic()
    while loop.t < t_end and loop.run_state == "running":
        now = time.monotonic()
        if now >= next_client:
            next_client = now + args.client_every
            try:
                c = RawClient(url, TOKEN)
                k += 1
                clients += 1
                time.sleep(0.3)
                if k % 3 == 0:
                    c.kill()
                    killed += 1
                else:
                    c.close()
            except Exception as exc:  # a refused connection is a finding, not a crash
                print(f"client {k} failed: {exc}", file=sys.stderr)
        time.sleep(0.05)
    time.sleep(1.0)
    end = measure(costs)
    wall = time.monotonic() - wall0
    sim = loop.t - sim0
    console.stop()
    runtime.stop()
    server.stop()

    def pct(key: str) -> str:
        a, b = start[key], end[key]
        return f"{(b - a) / a * 100.0:+.1f} %" if a else "-"

    print(f"simulated {sim:.0f} s ({sim / dt:.0f} ticks) in {wall:.0f} s of wall time")
    print(f"resident memory: {start['rss_mb']:.1f} MB -> {end['rss_mb']:.1f} MB ({pct('rss_mb')})")
    print(f"threads: {start['threads']} -> {end['threads']} ({pct('threads')})")
    print(
        f"tick cost (median of {args.window}): {start['tick_us']:.0f} us -> "
        f"{end['tick_us']:.0f} us ({pct('tick_us')})"
    )
    print(
        f"clients: {clients} connected ({killed} killed), faults {loop.faults}, "
        f"run state {loop.run_state}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
