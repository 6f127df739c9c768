"""Soak: the runtime thread at full speed (``speed=0``) under the console, with websocket
clients connecting, steering a little and leaving (some killed), for a simulated duration.

Run: ``python benchmarks/soak.py [--sim-hours 1.0] [--client-every 2.0]``
(or ``stewart-dock bench soak``). One simulated hour takes ~11 min of wall time here (pinned).

Prints resident memory (VmRSS), thread count and the median tick cost over a window of
``--window`` ticks at the start (after a warm-up) and at the end, with the change in %
(target: flat within 5 %), and the counts of clients and faults.

Fair start and end: the clients run in a child process (this script with ``--churn``), so
the memory and threads measured are the console process's alone; the churn runs during the
warm-up and both tick windows; the warm-up lasts until the console's plot history is full
(its frame cost grows until then: 1000 frames, ~40 s of wall time) and the start window holds
only ticks after that; memory and threads are read at a quiet moment (churn paused, no
connection open, 1 s for the disconnect callbacks), just after the console's own heap upkeep
(app/upper/heap.py, every 30 s), the same state at start and end.
The tick cost is the wall time of ``loop.tick()``, and the loop thread's CPU time per tick.
The console process is pinned to one core (``--cpu``, -1: not pinned; the clients get the
others): on two cores its per-tick cost flips between ~600 and ~1000 us from one minute to
the next with the OS's thread placement (the GIL crosses cores ~1100 times a second between
the loop thread and the console's), whatever the clients do, which hides any 5 % trend;
pinned, it held 550 us within a few %.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from collections import Counter, deque
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fault_suite import TOKEN, RawClient

STEER = "admittance.gamma"  # the widget each client moves (0.90 <-> 0.89, paper units)


def _proc_status(key: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return float(line.split()[1])
    return float("nan")


def _role(name: str) -> str:
    return "viser pool" if name.startswith("ThreadPoolExecutor") else name.split(" ")[0]


def _median_us(samples: deque) -> float:
    return float(np.median(np.asarray(samples))) * 1e6 if samples else float("nan")


def measure(server) -> dict:
    names = Counter(_role(t.name) for t in threading.enumerate())
    return {
        "rss_mb": _proc_status("VmRSS") / 1024.0,
        "threads": int(_proc_status("Threads")),
        "pool": len(server._thread_executor._threads),
        "names": dict(sorted(names.items())),
    }


class Churn:
    """The client process: ``pause()`` returns once its current client has left."""

    def __init__(self, url: str, every: float, uuid: str, cpus: set[int] | None = None) -> None:
        cmd = [sys.executable, __file__, "--churn", url, "--client-every", str(every)]
        cmd += ["--steer-uuid", uuid]
        if cpus:
            cmd += ["--churn-cpus", ",".join(str(c) for c in sorted(cpus))]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def _say(self, word: str) -> list[int]:
        self.proc.stdin.write(word + "\n")
        self.proc.stdin.flush()
        return [int(v) for v in self.proc.stdout.readline().split()[1:]]

    def pause(self) -> list[int]:
        return self._say("pause")

    def resume(self) -> None:
        self.proc.stdin.write("resume\n")
        self.proc.stdin.flush()

    def stop(self) -> list[int]:
        counts = self._say("stop") or [-1, -1, -1]  # -1: the client process had died
        self.proc.wait(10.0)
        return counts


def churn_main(url: str, every: float, uuid: str) -> int:
    """Child: one client every ``every`` s, steers once, leaves after 0.3 s (every 3rd killed).
    Obeys ``pause`` / ``resume`` / ``stop`` lines on stdin; answers with its counts."""
    words: list[str] = []
    lock = threading.Lock()

    def read() -> None:
        for line in sys.stdin:
            with lock:
                words.append(line.strip())

    threading.Thread(target=read, daemon=True).start()
    clients = killed = failed = 0
    paused = False
    next_client = time.monotonic()
    while True:
        with lock:
            word = words.pop(0) if words else ""
        if word in ("pause", "stop"):
            done = "paused" if word == "pause" else "stopped"
            print(f"{done} {clients} {killed} {failed}", flush=True)
            if word == "stop":
                return 0
            paused = True
        elif word == "resume":
            paused, next_client = False, time.monotonic()
        if paused or time.monotonic() < next_client:
            time.sleep(0.02)
            continue
        next_client = time.monotonic() + every
        try:
            c = RawClient(url, TOKEN)
            clients += 1
            time.sleep(0.15)  # the unlock lands
            c.value(uuid, 0.90 - 0.01 * (clients % 2))  # a free lease is taken by steering
            time.sleep(0.15)
            if clients % 3 == 0:
                c.kill()
                killed += 1
            else:
                c.close()
        except Exception as exc:  # a refused connection is a finding, not a crash
            failed += 1
            print(f"client {clients} failed: {exc}", file=sys.stderr)


def _quiet(server, timeout: float = 10.0) -> bool:
    """Wait until no connection is open, then 1 s for the disconnect callbacks."""
    ws = server._websock_server
    deadline = time.monotonic() + timeout
    while (ws._live_connections or server.get_clients()) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    return not ws._live_connections


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-hours", type=float, default=1.0)
    ap.add_argument("--client-every", type=float, default=2.0, help="wall s between clients")
    ap.add_argument("--window", type=int, default=20000, help="ticks per tick-cost median")
    ap.add_argument("--cpu", type=int, default=0, help="core for the console process (-1: any)")
    ap.add_argument("--churn", metavar="URL", help=argparse.SUPPRESS)  # the client process
    ap.add_argument("--steer-uuid", default="", help=argparse.SUPPRESS)
    ap.add_argument("--churn-cpus", default="", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.churn:
        if args.churn_cpus:
            os.sched_setaffinity(0, {int(c) for c in args.churn_cpus.split(",")})
        return churn_main(args.churn, args.client_every, args.steer_uuid)

    others: set[int] | None = None
    pinned = "not pinned"
    if args.cpu >= 0 and hasattr(os, "sched_setaffinity"):
        allowed = os.sched_getaffinity(0)
        if args.cpu not in allowed:
            ap.error(f"--cpu {args.cpu} is not one of the usable cores {sorted(allowed)}")
        os.sched_setaffinity(0, {args.cpu})  # this thread; the threads started later inherit
        others = (allowed - {args.cpu}) or None
        pinned = f"console pinned to core {args.cpu}"

    from app.console import build_console, make_server
    from app.upper.loop import LoopConfig
    from app.upper.messages import Command
    from app.upper.runtime import Runtime

    runtime = Runtime(LoopConfig(scenario="hold"), speed=0.0)
    loop = runtime.loop
    costs: deque = deque(maxlen=args.window)
    cpu: deque = deque(maxlen=args.window)
    inner = loop.tick

    def timed_tick() -> bool:
        t0, c0 = time.perf_counter(), time.thread_time()
        ran = inner()
        cpu.append(time.thread_time() - c0)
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
    churn = Churn(url, args.client_every, console.panel.widgets[STEER]._impl.uuid, others)

    def quiet_measure() -> dict:
        ticks = {"tick_us": _median_us(costs), "cpu_us": _median_us(cpu)}  # under churn
        churn.pause()
        quiet = _quiet(server)
        upkeeps = console.heap.trims  # read right after the console's next heap upkeep
        deadline = time.monotonic() + console.heap.period_s + 5.0
        while console.heap.trims == upkeeps and time.monotonic() < deadline:
            time.sleep(0.1)
        m = {**measure(server), **ticks, "quiet": quiet}
        churn.resume()
        return m

    history = console.plots.history
    while loop.t < warm or history.count < history.capacity:  # warm-up, under churn
        time.sleep(0.2)
    steady = loop.tick_count + args.window  # a start window of steady-state ticks only
    while loop.tick_count < steady:
        time.sleep(0.2)
    start = quiet_measure()
    wall0, sim0 = time.monotonic(), loop.t
    while loop.t < t_end and loop.run_state == "running":
        time.sleep(0.2)
    end = quiet_measure()
    wall = time.monotonic() - wall0
    sim = loop.t - sim0
    clients, killed, failed = churn.stop()
    tracked = console.guard.tracked_clients
    heap = console.heap
    console.stop()
    runtime.stop()
    server.stop()

    def pct(key: str) -> str:
        a, b = start[key], end[key]
        return f"{(b - a) / a * 100.0:+.1f} %" if a else "-"

    print(f"simulated {sim:.0f} s ({sim / dt:.0f} ticks) in {wall:.0f} s of wall time ({pinned})")
    print(f"resident memory: {start['rss_mb']:.1f} MB -> {end['rss_mb']:.1f} MB ({pct('rss_mb')})")
    print(
        f"threads: {start['threads']} -> {end['threads']} ({pct('threads')}); "
        f"viser pool {start['pool']} -> {end['pool']}; start {start['names']}, end {end['names']}"
    )
    print(
        f"tick cost (median of {args.window}): {start['tick_us']:.0f} us -> "
        f"{end['tick_us']:.0f} us ({pct('tick_us')}); loop-thread CPU per tick "
        f"{start['cpu_us']:.0f} us -> {end['cpu_us']:.0f} us ({pct('cpu_us')})"
    )
    print(
        f"clients: {clients} connected ({killed} killed, {failed} failed), faults {loop.faults}, "
        f"run state {loop.run_state}; quiet at both reads {start['quiet'] and end['quiet']}; "
        f"heap upkeep {heap.collections} collections ({heap.collected} objects), "
        f"rate windows left {tracked}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
