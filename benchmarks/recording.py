"""Cost and safety of MCAP recording (app/sessions): control-thread cost per tick, file size
per simulated minute, writer CPU, time to open a long recording and scrub to an instant, and
what a kill -9 loses.

Run: ``stewart-dock bench recording [--minutes 10] [--kills 20] [--no-kill]`` (``--minutes 0``:
the kills only)

1. A ``hold`` loop with a +-20 N step every 2 s, recorded for ``--minutes`` of sim time by the
   session tap exactly as the runtime does (before_tick / tick / after_tick in one thread).
   Control-thread cost: the tap's share of each tick (its two calls), median and p99, beside
   the same calls with no recording in the same run. The loop's own tick is quoted for scale.
2. File size per simulated minute and the writer thread's CPU time (thread_time) per sim s.
3. Opening the finished file and scrubbing to an instant (make_reader, the summary, the chunk
   index to one tick, decoded): median and max over 20 random instants, each a fresh open;
   also a linear read of the whole file (what an unfinished one needs) and a repair.
4. ``--kills`` times: the loop with its recorder in the isolated child (ProcessRuntime, paced at
   real time) killed with SIGKILL 1.5-3 s into a recording. Loss by the wall clock = kill time
   minus the publish time of the last tick in the file (an upper bound); by ticks = the newest
   tick the parent saw minus the last in the file (a lower bound). A gap anywhere fails.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from app.sessions import channels as C
from app.sessions.loop_tap import RECORD_START, SessionTap
from app.sessions.reading import read_linear, repair
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from app.upper.runtime import ProcessRuntime

DT = 0.005


def record_run(path: Path, minutes: float) -> dict:
    loop = DockingLoop(LoopConfig(scenario="hold"))
    loop.submit(Command.make("run"))
    idle, tap = SessionTap(), SessionTap()
    n = round(minutes * 60.0 / DT)
    cost_on = np.empty(n)
    cost_off = np.empty(n)
    tick_cost = np.empty(n)
    tap.start(loop, path)
    rec = tap.recorder
    wall0 = time.perf_counter()
    for i in range(n):
        if i % 400 == 200:  # a +-20 N step on Z every 2 s of sim
            sign = 1.0 if (i // 400) % 2 == 0 else -1.0
            loop.submit(Command.make("inject", profile="hold", wrench=(0, 0, 20.0 * sign, 0, 0, 0)))
        t0 = time.perf_counter_ns()
        tap.before_tick(loop)
        t1 = time.perf_counter_ns()
        loop.tick()
        t2 = time.perf_counter_ns()
        tap.after_tick(loop)
        t3 = time.perf_counter_ns()
        idle.after_tick(loop)  # the same calls with nothing recording
        t4 = time.perf_counter_ns()
        cost_on[i] = (t1 - t0) + (t3 - t2)
        cost_off[i] = t4 - t3
        tick_cost[i] = t2 - t1
    wall = time.perf_counter() - wall0
    tap.close()
    return {
        "ticks": n,
        "sim_s": n * DT,
        "wall_s": wall,
        "cost_on_us": (np.median(cost_on) * 1e-3, np.percentile(cost_on, 99) * 1e-3),
        "cost_off_us": (np.median(cost_off) * 1e-3, np.percentile(cost_off, 99) * 1e-3),
        "tick_us": np.median(tick_cost) * 1e-3,
        "bytes": path.stat().st_size,
        "writer_cpu_s": rec.writer_cpu_s,
        "dropped": rec.dropped,
    }


def scrub(path: Path, instants: int = 20) -> tuple[float, float]:
    """(median, max) [ms] of open + summary + seek to one tick + decode, fresh each time."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary().statistics
    t_lo, t_hi = summary.message_start_time, summary.message_end_time
    rng = random.Random(0)
    times = []
    for _ in range(instants):
        target = rng.randrange(t_lo, t_hi)
        t0 = time.perf_counter()
        with open(path, "rb") as f:
            reader = make_reader(f)
            reader.get_summary()
            msgs = reader.iter_messages(topics=[C.TICK_TOPIC], starting_at=target)
            _, _, message = next(msgs)
            tick = json.loads(message.data)
        times.append((time.perf_counter() - t0) * 1e3)
        if abs(message.log_time - target) > 5_000_000 or "face_actual" not in tick:
            raise RuntimeError("scrub landed on the wrong tick")
    return float(np.median(times)), float(max(times))


def _started(path: Path) -> ProcessRuntime | None:
    """A recording ProcessRuntime child, or None when the loaded machine did not start one
    within the runtime's 30 s (counted apart, not as a kill)."""
    rt = ProcessRuntime(LoopConfig(scenario="hold"), speed=1.0, run=True)
    try:
        rt.start()
    except RuntimeError:
        rt.stop()
        return None
    rt.submit(Command.make(RECORD_START, path=str(path)))
    return rt


def kills(count: int) -> tuple[list[float], list[float], int]:
    """Per SIGKILL of a recording ProcessRuntime child: loss by the wall clock [s] (kill time
    minus the publish time of the last tick in the file: an upper bound, it also counts a stall
    of the loaded child) and by ticks [s] (the newest tick the parent saw minus the last in the
    file: a lower bound); and how many children did not start."""
    wall_losses, tick_losses, failed = [], [], 0
    rng = random.Random(1)
    with tempfile.TemporaryDirectory() as tmp:
        while len(wall_losses) < count:
            path = Path(tmp) / f"kill{len(wall_losses)}-{failed}.mcap"
            rt = _started(path)
            if rt is None:
                failed += 1
                if failed > count:
                    raise RuntimeError("the loop process keeps failing to start")
                continue
            try:
                deadline = time.monotonic() + 60.0
                while not rt.latest().recording and time.monotonic() < deadline:
                    time.sleep(0.01)
                time.sleep(rng.uniform(1.5, 3.0))
                seen = rt.latest().tick
                kill_ns = time.time_ns()
                os.kill(rt._child.proc.pid, signal.SIGKILL)
                rt._child.proc.join(10.0)
            finally:
                rt.stop()
            read = read_linear(path)
            ticks = [m["tick"] for m in read.payloads(C.TICK_TOPIC)]
            if ticks != list(range(ticks[0], ticks[-1] + 1)):
                raise RuntimeError(f"kill {len(wall_losses)}: a gap in the recorded ticks")
            last_publish = max(p for topic, _, p, _ in read.messages if topic == C.TICK_TOPIC)
            wall_losses.append((kill_ns - last_publish) * 1e-9)
            tick_losses.append((seen - ticks[-1]) * DT)
            print(
                f"    kill {len(wall_losses):2d}: {len(ticks)} ticks kept, lost "
                f"{wall_losses[-1]:.3f} s by the wall clock, {tick_losses[-1]:+.3f} s by the "
                "ticks seen",
                flush=True,
            )
    return wall_losses, tick_losses, failed


def figures(minutes: float) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "long.mcap"
        print(f"recording {minutes:g} min of sim time (hold, +-20 N steps) ...", flush=True)
        r = record_run(path, minutes)
        on, off = r["cost_on_us"], r["cost_off_us"]
        print(
            f"  control-thread cost of recording: median {on[0]:.2f} us, "
            f"p99 {on[1]:.2f} us per tick"
        )
        print(f"    (same calls, not recording: median {off[0]:.2f} us, p99 {off[1]:.2f} us;")
        print(f"     the loop's tick itself: median {r['tick_us']:.0f} us) target: median <= 10 us")
        per_min = r["bytes"] / (r["sim_s"] / 60.0) / 1e6
        print(
            f"  file: {r['bytes'] / 1e6:.1f} MB for {r['sim_s']:.0f} sim s = "
            f"{per_min:.2f} MB per sim minute"
        )
        print(
            f"  writer CPU: {r['writer_cpu_s']:.2f} s for {r['sim_s']:.0f} sim s "
            f"({r['writer_cpu_s'] / r['sim_s'] * 1e3:.2f} ms per sim s, "
            f"{r['writer_cpu_s'] / r['wall_s'] * 100:.1f} % of the run's wall time); "
            f"dropped {r['dropped']}"
        )
        med, worst = scrub(path)
        print(
            f"  open + scrub to an instant: median {med:.1f} ms, max {worst:.1f} ms "
            "(target <= 200 ms)"
        )
        t0 = time.perf_counter()
        n = len(read_linear(path).messages)
        t_lin = time.perf_counter() - t0
        t0 = time.perf_counter()
        repair(path, Path(tmp) / "repaired.mcap")
        t_rep = time.perf_counter() - t0
        print(
            f"  linear read of all {n} messages (an unfinished file): {t_lin:.2f} s; "
            f"repair {t_rep:.2f} s"
        )


def main(minutes: float, n_kills: int) -> None:
    if minutes > 0:
        figures(minutes)
    if n_kills:
        print(f"kill -9 of a recording loop process, {n_kills} times:", flush=True)
        wall, by_tick, failed = kills(n_kills)
        print(
            f"  loss by the wall clock: median {np.median(wall):.3f} s, max {max(wall):.3f} s; "
            f"by the ticks seen: median {np.median(by_tick):.3f} s, max {max(by_tick):.3f} s"
        )
        print(f"  over {n_kills} kills, no gap (target <= 1 s); {failed} child(ren) did not start")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--kills", type=int, default=20)
    parser.add_argument("--no-kill", action="store_true")
    a = parser.parse_args()
    main(a.minutes, 0 if a.no_kill else a.kills)
