"""Figures of issue 13 (hostile clients and a dying loop), each measured in this one run:

1. crafted messages tried and refused, by kind (raw websocket clients speaking viser's
   protocol: extra fields, values of the wrong type or range, bad drags and cameras, every
   message type the console does not take, token guesses);
2. E-STOP click-to-latch (the loop applies it) and click-to-display (the pressing browser
   receives the status line saying so), quiet and under a flood of 10 clients (5 without
   the token sending camera and access-box messages, 5 watchers sending slider values, each
   just under the rate at which the guard closes it);
3. time to detect a killed (SIGKILL) and a hung (SIGSTOP) loop process;
4. shutdown time of ``stewart-dock console`` (thread, and ``--isolate``) with three real
   browsers connected, from SIGTERM to the exit of the console and its loop process.

    python benchmarks/hostile_clients.py [--trials 7] [--no-browser]
    (or: stewart-dock bench hostile_clients)

The machine is shared: medians (and the range) of ``--trials`` repetitions.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fault_suite as suite

from app.console import build_console, make_server
from app.console import whitelist as wl
from app.upper.loop import LoopConfig
from app.upper.messages import Command
from app.upper.runtime import ProcessRuntime, Runtime

_until = suite._until


def _ms(xs) -> str:
    xs = sorted(1000.0 * x for x in xs)
    return f"median {statistics.median(xs):.0f} ms (range {xs[0]:.0f}-{xs[-1]:.0f}, n={len(xs)})"


class TimedClient(suite.RawClient):
    """A raw client that stamps every message it receives (time.perf_counter)."""

    def __init__(self, *a, **k) -> None:
        self.stamps: list[tuple[float, dict]] = []
        super().__init__(*a, **k)

    def _receive(self) -> None:
        import msgspec.msgpack
        import zstandard

        dec = zstandard.ZstdDecompressor()
        try:
            for frame in self.ws:
                now = time.perf_counter()
                n, c = int.from_bytes(frame[:8], "little"), int.from_bytes(frame[8:16], "little")
                inner = msgspec.msgpack.decode(
                    dec.decompress(frame[16 : 16 + c], max_output_size=n)
                )
                with self._lock:
                    self.messages.extend(inner["messages"])
                    self.stamps.extend((now, m) for m in inner["messages"])
        except Exception:
            return

    def first_after(self, t0: float, text: str) -> float | None:
        with self._lock:
            for t, m in self.stamps:
                if t >= t0 and text in str(m):
                    return t
        return None


class Rig:
    def __init__(self) -> None:
        self.runtime = Runtime(LoopConfig(scenario="hold"), speed=1.0)
        self.server = make_server("127.0.0.1", 0)
        self.console = build_console(
            self.server, self.runtime, token=suite.TOKEN, environment_map=False
        )
        self.runtime.start()
        self.url = f"ws://127.0.0.1:{self.server.get_port()}"
        self.latched_at: float | None = None
        loop = self.runtime.loop
        inner = loop.estop

        def estop() -> None:
            if self.latched_at is None:
                self.latched_at = time.perf_counter()
            inner()

        loop.estop = estop

    def client(self, unlock: bool = True, cls=suite.RawClient):
        before = set(self.server.get_clients())
        c = cls(self.url, None, True)
        _until(lambda: set(self.server.get_clients()) - before)
        c.id = max(set(self.server.get_clients()) - before)
        if unlock:
            c.unlock(suite.TOKEN)
            _until(lambda: self.console.gate.authorised(c.id))
        return c

    def uuid(self, name: str) -> str:
        panel = self.console.panel
        return (panel.buttons.get(name) or panel.widgets[name])._impl.uuid

    def close(self) -> None:
        self.console.stop()
        self.runtime.stop()
        self.server.stop()


def crafted(rig: Rig) -> tuple[int, dict]:
    """Send every crafted message once; returns (tried, refused by kind)."""
    from viser import _messages

    guard = rig.console.guard
    before = dict(guard.refused)
    holder, watcher, stranger = rig.client(), rig.client(), rig.client(unlock=False)
    holder.value(rig.uuid("pause"), True)
    _until(lambda: rig.console.lease.holder == holder.id)
    tried = 0

    def send(c, m) -> None:
        nonlocal tried
        c.send(m)
        tried += 1
        time.sleep(0.012)  # under every rate: each one is judged on its own

    extra = ({"removed": True}, {"update_cb": []}, {"is_button": False}, {"props": {}})
    for name in ("estop", "run", "admittance.beta", "step.ticks"):
        for fields in extra:
            send(watcher, _messages.GuiUpdateMessage(rig.uuid(name), dict(fields)))
    bad = (math.nan, math.inf, 1e308, 2.5, "1.5", None, [1, 2], True, -1e12)
    for name in rig.console.panel.widgets:
        for v in bad:
            send(holder, _messages.GuiUpdateMessage(rig.uuid(name), {"value": v}))
    send(holder, _messages.GuiUpdateMessage("no-such-uuid", {"value": 1.0}))
    h = rig.console.scene.drag_handle
    for q in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0, 0, 1), (1, 0, 0, 0)):
        p = (0.0, 0.0, 1e9) if q == (1, 0, 0, 0) else (0.0, 0.0, 1.0)
        send(holder, _messages.TransformControlsUpdateMessage(h.name, q, p, owner=""))
    send(holder, _messages.TransformControlsDragStartMessage("/elsewhere", owner=""))
    cam = dict(position=(2, -2, 2), fov=1.0, near=0.01, far=100.0, image_height=600)
    cam.update(image_width=800, look_at=(0, 0, 0.5), up_direction=(0, 0, 1))
    send(holder, _messages.ViewerCameraMessage(wxyz=(0.0, 0, 0, 0), **cam))
    others = (
        _messages.ShareUrlRequest(),
        _messages.ShareUrlDisconnect(),
        _messages.GuiButtonHoldMessage(rig.uuid("run"), 10.0),
        _messages.GuiFormSubmitMessage(rig.uuid("run")),
        _messages.GuiFormDirtyMessage(rig.uuid("run")),
        _messages.CommandTriggerMessage(rig.uuid("run")),
        _messages.FileTransferStartUpload(rig.uuid("run"), "t", "f", "text/plain", 1, 3),
        _messages.SceneNodeClickMessage(h.name, None, (0, 0, 0), (0, 0, 1), (0.5, 0.5), None),
        _messages.ScenePointerMessage("click", (0, 0, 0), (0, 0, 1), ((0.5, 0.5),), None),
    )
    for m in others:
        send(holder, m)
        send(stranger, m)
    for name in ("estop", "reset", "admittance.beta"):  # without the token
        send(stranger, _messages.GuiUpdateMessage(rig.uuid(name), {"value": True}))
    time.sleep(1.0)
    for c in (holder, watcher, stranger):
        c.close()
    after = guard.refused
    return tried, {k: after[k] - before.get(k, 0) for k in after if after[k] - before.get(k, 0)}


def _flood_worker(url: str, token: str, gamma: str, rates: tuple, stop, started) -> None:
    """The flood, in its own process (its clients must not share the console's GIL): 5
    clients without the token send camera and access-box messages at ``rates[0]`` [1/s]
    each, 5 authorised watchers send slider values at ``rates[1]`` each."""
    from viser import _messages

    cam = dict(wxyz=(1.0, 0, 0, 0), position=(2, -2, 2), fov=1.0, near=0.01, far=100.0)
    cam.update(image_height=600, image_width=800, look_at=(0, 0, 0.5), up_direction=(0, 0, 1))
    jobs = []
    for _ in range(5):
        c = suite.RawClient(url, None, True)
        text = c.uuid_of("GuiTextMessage", "access token")

        def make(k, text=text):
            if k % 2:
                return _messages.GuiUpdateMessage(text, {"value": f"guess-{k}"})
            return _messages.ViewerCameraMessage(**cam)

        jobs.append((c, make, rates[0]))
    for _ in range(5):
        c = suite.RawClient(url, token, True)

        def make(k):
            return _messages.GuiUpdateMessage(gamma, {"value": 0.5 + 1e-3 * (k % 100)})

        jobs.append((c, make, rates[1]))
    time.sleep(1.0)  # all unlocked

    def run(c, make, rate) -> None:
        period, nxt, k = 1.0 / rate, time.perf_counter(), 0
        while not stop.is_set():
            try:
                c.send(make(k))
            except Exception:
                return
            k += 1
            nxt += period
            delay = nxt - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                nxt = time.perf_counter()
        started.value += 0  # keep the shared value alive until the end

    threads = [threading.Thread(target=run, args=job, daemon=True) for job in jobs]
    for t in threads:
        t.start()
    started.value = 1
    for t in threads:
        t.join()


def estop_trials(rig: Rig, trials: int, flood: bool) -> tuple[list[float], list[float], str]:
    """(click-to-latch, click-to-display) times over ``trials`` E-STOP presses."""
    import multiprocessing as mp

    operator = rig.client(cls=TimedClient)
    g = rig.console.guard
    proc = None
    if flood:
        ctx = mp.get_context("spawn")
        stop, started = ctx.Event(), ctx.Value("i", 0)
        rates = (
            0.9 * g.disconnect_factor * g.unauthorised_rate,
            0.5 * g.disconnect_factor * g.max_rate,
        )
        args = (rig.url, suite.TOKEN, rig.uuid("admittance.gamma"), rates, stop, started)
        proc = ctx.Process(target=_flood_worker, args=args, daemon=True)
        proc.start()
        _until(lambda: started.value == 1, 60.0)
        time.sleep(2.0)
    passed0, refused0 = g.passed, sum(g.refused.values())
    latch, display = [], []
    t_start = time.perf_counter()
    estop = rig.uuid("estop")
    for _ in range(trials):
        rig.runtime.submit(Command.make("clear_estop"))
        _until(lambda: rig.runtime.latest().run_state == "paused", 5.0)
        time.sleep(0.4)
        rig.latched_at = None
        t0 = time.perf_counter()
        operator.value(estop, True)
        shown = functools.partial(operator.first_after, t0, "E-STOP LATCHED")
        if not _until(lambda s=shown: s() is not None, 10.0):
            continue
        display.append(shown() - t0)
        if rig.latched_at is not None:
            latch.append(rig.latched_at - t0)
    wall = time.perf_counter() - t_start
    judged = (g.passed - passed0) + (sum(g.refused.values()) - refused0)
    if proc is not None:
        stop.set()
        proc.join(10.0)
        if proc.exitcode is None:
            proc.kill()
    operator.close()
    rig.runtime.submit(Command.make("clear_estop"))
    what = f"flood: the guard judged {judged / wall:.0f} msg/s, {g.disconnected} clients cut"
    return latch, display, what


def detection(trials: int) -> tuple[list[float], list[float]]:
    rt = ProcessRuntime(LoopConfig(scenario="hold"), speed=1.0)
    rt.start()
    killed, hung = [], []
    try:
        for k in range(2 * trials):
            sig, out, state = (
                (signal.SIGKILL, killed, "exited") if k % 2 == 0 else (signal.SIGSTOP, hung, "hung")
            )
            time.sleep(0.5)
            pid = rt.pid
            t0 = time.perf_counter()
            os.kill(pid, sig)
            if _until(lambda s=state: rt.health().state == s, 10.0):
                out.append(time.perf_counter() - t0)
            if sig == signal.SIGSTOP:
                try:
                    os.kill(pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
            try:
                rt.restart()
            except RuntimeError:  # LoopDown: one more try (the message says why it failed)
                rt.restart()
    finally:
        rt.stop()
    return killed, hung


def shutdown(isolate: bool, trials: int) -> list[float]:
    """SIGTERM to ``stewart-dock console`` with three browsers: seconds until it and its
    loop process have exited."""
    from playwright.sync_api import sync_playwright

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "browser"))
    import shutil
    import tempfile

    from conftest import CHROMIUM_ARGS  # the same flags as the browser tests

    out = []
    with sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
        ctx = pw.chromium.launch_persistent_context(
            profile,
            executable_path=shutil.which("chromium"),
            headless=True,
            args=list(CHROMIUM_ARGS),
        )
        try:
            for _ in range(trials):
                args = [sys.executable, "-m", "app.cli", "console", "--port", "0"]
                proc = subprocess.Popen(
                    args + (["--isolate"] if isolate else []),
                    stdout=subprocess.PIPE,
                    stderr=subprocess.DEVNULL,
                    text=True,
                    env=dict(os.environ, PYTHONUNBUFFERED="1"),
                )
                pages = []
                try:
                    line = ""
                    while "stewart-dock console:" not in line:
                        line = proc.stdout.readline()
                        if not line and proc.poll() is not None:
                            raise RuntimeError("the console did not start")
                    url = line.split("stewart-dock console:")[1].strip()
                    pages = [ctx.new_page() for _ in range(3)]
                    for page in pages:
                        page.goto(url)
                    for page in pages:  # a loaded machine: the first page can take a minute
                        page.get_by_text("sim time", exact=False).first.wait_for(timeout=180_000)
                    children = _children(proc.pid)
                    time.sleep(1.0)
                    t0 = time.perf_counter()
                    proc.send_signal(signal.SIGTERM)
                    proc.wait(30)
                    _until(lambda c=children: all(_gone(p) for p in c), 10.0)
                    out.append(time.perf_counter() - t0)
                finally:
                    if proc.poll() is None:
                        proc.kill()
                    for page in pages:
                        page.close()
        finally:
            ctx.close()
    return out


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except FileNotFoundError:
        return []


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] == "Z"
    except (ProcessLookupError, FileNotFoundError):
        return True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=7)
    ap.add_argument("--no-browser", action="store_true", help="skip the shutdown figures")
    args = ap.parse_args(argv)
    rig = Rig()
    try:
        tried, refused = crafted(rig)
        n = sum(refused.values())
        print(
            f"crafted messages: {tried} tried, {n} refused, {tried - n} accepted (valid after "
            "all: true for a checkbox, 2.5 inside a float range)"
        )
        for kind, n in sorted(refused.items(), key=lambda kv: -kv[1]):
            print(f"  {kind:28s} {n}")
        for flood in (False, True):
            latch, display, what = estop_trials(rig, args.trials, flood)
            label = what if flood else "quiet"
            print(f"E-STOP ({label}): click-to-latch {_ms(latch)}")
            print(f"E-STOP ({label}): click-to-display {_ms(display)}")
            print(f"  loop overruns so far {rig.runtime.latest().overruns}")
    finally:
        rig.close()
    killed, hung = detection(max(3, args.trials // 2))
    print(f"killed loop process detected: {_ms(killed)}")
    print(f"hung loop process detected: {_ms(hung)} (hang_after 0.5 s)")
    if not args.no_browser:
        for isolate in (False, True):
            times = shutdown(isolate, 3)
            mode = "--isolate" if isolate else "thread"
            print(f"shutdown with 3 browsers ({mode}): {_ms(times)}")
    refused_ok = wl.REFUSED_FIELDS in refused and wl.REFUSED_VALUE in refused
    return 0 if refused_ok else 1


if __name__ == "__main__":
    sys.exit(main())
