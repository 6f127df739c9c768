"""The runtime the console drives: the loop in a paced background thread, or in its own
process (the console's default; ``--in-process`` for the thread), behind one interface:
``submit``, ``latest``, ``start``, ``stop``, ``health``, ``restart``.

The loop owner (the thread, or the child process) is the only code that touches the plant and
the controllers. Callers submit :class:`~app.upper.messages.Command` values, applied at the next
tick boundary, and read the newest immutable :class:`~app.upper.messages.Snapshot`. A thread
inside the viser process jitters (DESIGN.md section 3: p99 7-14 ms at 200 Hz), so the same loop
can run in a child process; both publish the same snapshots, and sim time is exact in both.

Both are supervised (app/upper/supervisor.py): each cycle carries a heartbeat; a loop that exited or
hung is latched as down, its commands are refused with :class:`~app.upper.supervisor.LoopDown` and
its snapshot reports the fault until ``restart()`` starts a clean loop. The child process
stops by itself when its parent is gone (its parent pid changes, or a pipe to it closes), on
SIGTERM or SIGHUP, and ignores SIGINT (the console, which gets Ctrl-C too, stops it).

Over the link (``robot``: --robot udp) the loop's owner, the thread's runtime or the child
process, opens the link itself and is paced by the lower computer's States
(app/link/link_pacer.py); the console's process holds no socket of the link in process mode.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import queue
import signal
import sys
import threading
import time
import weakref
from dataclasses import dataclass

import numpy as np

from app.lower.interface import LinkStatus
from app.sessions.loop_tap import SessionTap
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command, Snapshot
from app.upper.pacing import Pacer, PacingStats
from app.upper.quaternions import rotation_wxyz
from app.upper.supervisor import (
    LoopDown,
    LoopHealth,
    SupervisorPolicy,
    Verdict,
    Watchdog,
    describe_exit,
    down_snapshot,
)
from app.upper.world import DockingCell
from robot.geometry import StewartGeometry

_DEG = math.degrees(1.0)


def _t6(x) -> tuple:
    return tuple(float(v) for v in np.asarray(x, dtype=float).reshape(6))


def loop_params(loop: DockingLoop) -> tuple[tuple[str, object], ...]:
    """Current operator parameters as ``"<kind>.<arg>"`` in the paper's units."""
    adm = loop.admittance_params.to_paper_units()
    ars = loop.arsmc_params.to_paper_units()
    sens = loop.sensing.params
    items = {
        "scenario.name": loop.scenario.name,
        "controllers.order": adm["order"],
        "controllers.damping": adm["damping"],
        "controllers.motion": loop.motion,
        "admittance.M_D": tuple(adm["M_D"]),
        "admittance.K_Dc": tuple(adm["K_Dc"]),
        "admittance.K_Pc": tuple(adm["K_Pc"]),
        "admittance.beta": float(adm["beta"]),
        "admittance.gamma": float(adm["gamma"]),
        "admittance.alpha_form": adm["alpha_form"],
        "admittance.force_scale": tuple(adm["force_scale"]),
        "admittance.mask": tuple(bool(b) for b in adm["compliant"]),
        "filter.cutoff_hz": float(sens.cutoff_hz),
        "gravity_compensation.enabled": bool(sens.gravity_compensation),
    }
    for key in ("c", "eta", "k", "upsilon", "a", "m_min", "m_max", "dead_zone"):
        items[f"arsmc.{key}"] = float(ars[key])
    return tuple(items.items())


# a UDP lower computer's status() takes ~0.3 ms (RTT percentiles over its window): asked at
# most every LINK_REFRESH_S of the wall clock (the console shows it at 5 Hz), paused too, and at
# once when the loop's faults change (a link fault latched or cleared)
LINK_REFRESH_S = 0.1
_link_cache: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def link_status(loop: DockingLoop, now: float | None = None) -> LinkStatus:
    """The link to ``loop``'s lower computer: its ``status()``, refreshed every
    LINK_REFRESH_S [s] of ``now`` (default ``time.monotonic()``) and when the faults change
    (the embedded simulation's: kind "embedded", zero counts)."""
    now = time.monotonic() if now is None else now
    faults = tuple(loop.faults)
    cached = _link_cache.get(loop)
    if cached is not None:
        (at, seen), status = cached
        if seen == faults and 0.0 <= now - at < LINK_REFRESH_S:
            return status
    status = loop.lower.status()
    _link_cache[loop] = ((now, faults), status)
    return status


ZERO6_NAN = (math.nan,) * 6  # what a lower computer across the link does not report


def snapshot_of(
    loop: DockingLoop, stats: PacingStats | None = None, heartbeat: int = 0, recording: tuple = ()
) -> Snapshot:
    """The immutable view of ``loop`` after its last tick (``heartbeat``: the owner's cycle;
    ``recording``: the owner's recording status, app/sessions/loop_tap.py)."""
    p, R = loop.measured.p, loop.measured.R
    w, x, y, z = rotation_wxyz(R)
    r = loop.record
    base = dict(
        tick=loop.tick_count,
        heartbeat=heartbeat,
        t=loop.t,
        run_state=loop.run_state,
        scenario=loop.scenario.name,
        faults=tuple(loop.faults),
        last_refusal=loop.last_refusal,
        platform_position=tuple(float(v) for v in p),
        platform_quat_wxyz=(float(w), float(x), float(y), float(z)),
        docking_phase=loop.phase.value if loop.phase is not None else "unknown",
        params=loop_params(loop),
        step_readouts=loop.step_watch.readouts,
        step_active=loop.step_watch.active,
        recording=recording,
        link=link_status(loop),
    )
    if stats is not None:
        base.update(
            real_time_factor=stats.real_time_factor,
            lateness_p50_ms=stats.lateness_p50_ms,
            lateness_p99_ms=stats.lateness_p99_ms,
            overruns=stats.overruns,
        )
    if r is not None:
        base.update(
            face_pose=_t6(r.face_actual),
            planned_face_pose=_t6(r.face_reference),
            leg_lengths=_t6(r.leg_lengths),
            stroke_usage=_t6(r.stroke_usage),
            leg_forces=_t6(r.leg_forces),
            wrench_raw=_t6(r.wrench_raw),
            wrench_filtered=_t6(np.nan_to_num(r.wrench_filtered)),
            wrench_face=_t6(np.nan_to_num(r.wrench_face)),
            wrench_injected=_t6(r.wrench_injected),
            x_e=_t6(r.x_e),
            alpha=_t6(r.alpha),
            damping=_t6(r.damping),
            tracking_error=_t6(r.face_reference - r.face_actual),
            sliding=_t6(r.sliding),
            inertia_estimate=_t6(r.inertia_estimate),
            inertia_true=_t6(r.inertia_true) if r.inertia_true is not None else ZERO6_NAN,
            contact_force_max=float(r.contact_force_max),
            pin_depths=_t6(r.pin_depths),
        )
    else:
        base.update(leg_lengths=_t6(loop.measured.leg_lengths))
    return Snapshot(**base)


THREAD_HANG_AFTER_S = 2.0  # the loop thread's hang time [s] (the process's: the policy's)


class Runtime:
    """The loop in a background thread paced at ``speed`` x real time (0: as fast as it can)."""

    def __init__(
        self,
        config: LoopConfig | None = None,
        speed: float = 1.0,
        run: bool = False,
        policy: SupervisorPolicy | None = None,
        robot=None,
    ):
        self.config = config or LoopConfig()
        # --robot udp (app.link.robot_options.RobotOptions): the loop drives a lower computer
        # across the link, paced by its States (app/link/link_pacer.py); None: the embedded one
        self.robot = robot
        self._lower = None
        # a stalled thread stalls its whole process (the console too): a long hang time, so
        # load alone never latches the in-process loop down
        self.policy = policy or SupervisorPolicy(hang_after_s=THREAD_HANG_AFTER_S)
        self.speed = speed
        self._verdict = Verdict()
        self.session = SessionTap()  # recording and the audit trail, beside the loop
        self._new_loop()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._thread_stop = threading.Event()
        self._watch: threading.Thread | None = None
        if run:
            self.submit(Command.make("run"))

    def _new_loop(self) -> None:
        from app.link.remote_lower import lower_for

        if self._lower is not None:
            self._lower.close()
        self._lower = lower_for(self.robot, self.config)  # None: the embedded simulation
        self.loop = DockingLoop(self.config, lower=self._lower)
        self.session.attach(self.loop)
        if self._lower is not None:
            from app.link.link_pacer import LinkPacer
            from app.link.realtime import freeze_heap

            freeze_heap()  # a full collection would stall the loop past the link's watchdog

            self._pacer = LinkPacer(self._lower, self.config.control_dt)
        else:
            self._pacer = Pacer(self.config.control_dt, speed=self.speed)
        self._beat = 0
        self._watchdog = Watchdog()
        self._latest = snapshot_of(self.loop)

    @property
    def geometry(self) -> StewartGeometry:
        return self.loop.geometry

    def fixed_face_pose(self) -> tuple[np.ndarray, np.ndarray]:
        p, R = self.loop.fixed_face
        return p.copy(), R.copy()

    def health(self) -> LoopHealth:
        return self._verdict.health

    def submit(self, command: Command) -> None:
        if not isinstance(command, Command):
            raise TypeError(f"expected a Command, got {type(command).__name__}")
        health = self._verdict.health
        if health.down:
            raise LoopDown(health.refusal(command.kind))
        if self.session.takes(command):  # record start/stop: the owner's, not the loop's
            self.session.submit(command)
        else:
            self.loop.submit(command)

    def latest(self) -> Snapshot:
        health = self._verdict.health
        return down_snapshot(self._latest, health) if health.down else self._latest

    def step_once(self) -> Snapshot:
        """Run one tick in the caller's thread (tests, headless use without the thread)."""
        self.session.before_tick(self.loop)
        self.loop.tick()
        self.session.after_tick(self.loop)
        self._beat += 1
        self._latest = snapshot_of(self.loop, self._pacer.stats(), self._beat, self.session.status)
        return self._latest

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._watchdog.saw(self._beat)
        self._thread_stop = threading.Event()
        self._thread = threading.Thread(
            target=self._run, args=(self._thread_stop,), name="stewart-dock-loop", daemon=True
        )
        self._verdict.set("running")  # before the thread runs: its crash must not be undone
        self._thread.start()
        if self._watch is None:
            self._watch = threading.Thread(target=self._supervise, name="loop-watch", daemon=True)
            self._watch.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread_stop.set()
            self._thread.join(timeout)
            self._thread = None
        if self._watch is not None:
            self._watch.join(timeout)
            self._watch = None
        if not self._verdict.health.down:
            self._verdict.set("stopped")
        self.session.close()  # a recording ends finished, also one never started as a thread
        if self._lower is not None:
            self._lower.close()

    def restart(self) -> None:
        """A clean loop (new plant and controllers, paused) after the old one died or hung.
        A thread cannot be killed: a hung one that does not end when asked is refused."""
        if not self._verdict.health.down:
            raise LoopDown("the loop is running: nothing to restart")
        thread = self._thread
        if thread is not None:
            self._thread_stop.set()
            thread.join(2.0)
            if thread.is_alive():
                raise LoopDown("the hung loop thread does not end: restart the console")
        self._thread = None
        self._verdict.set("starting")
        self._new_loop()
        self.start()

    def cycle(self) -> Snapshot:
        """One paced cycle of the loop thread: wait for the tick's deadline, tell the loop how
        many periods the pacer skipped (its overrun watchdog), tick, publish."""
        self._beat += 1
        self._latest = paced_tick(self.loop, self._pacer, self._beat, self.session)
        self._watchdog.saw(self._beat)
        return self._latest

    def _run(self, stop: threading.Event) -> None:
        # on Linux this applies to the loop thread only; a free-running loop (speed 0) never
        # sleeps, so it keeps the default priority rather than starve everything else
        self.priority = _raise_priority() if self.speed > 0 else "default"
        self._pacer.restart()
        try:
            while not stop.is_set():
                self.cycle()
        except BaseException as exc:  # the supervisor reports it
            self._verdict.set("exited", f"the loop thread raised {exc!r}")

    def _supervise(self) -> None:
        while not self._stop.wait(self.policy.poll_s):
            thread = self._thread
            if thread is None or self._verdict.health.state != "running":
                continue
            if thread.ident is None:
                continue  # created, not started yet
            if not thread.is_alive():
                self._verdict.set("exited", "the loop thread ended")
            elif self._watchdog.silence() > self.policy.hang_after_s:
                self._verdict.set("hung", f"no heartbeat for {self._watchdog.silence():.2f} s")


def paced_tick(
    loop: DockingLoop, pacer: Pacer, heartbeat: int = 0, session: SessionTap | None = None
) -> Snapshot:
    """Wait for the next deadline, report skipped periods to the loop, tick, snapshot
    (``session``: the owner's recording tap, around the tick). Skipped periods count as
    overruns only while the loop runs (not paused, stopped, held)."""
    before = pacer.overruns
    pacer.wait(count=loop.run_state == "running")
    loop.note_overruns(pacer.overruns - before)
    if session is None:
        loop.tick()
        return snapshot_of(loop, pacer.stats(), heartbeat)
    session.before_tick(loop)
    loop.tick()
    session.after_tick(loop, pacer.last_lateness_ms)
    return snapshot_of(loop, pacer.stats(), heartbeat, session.status)


def _raise_priority() -> str:
    """Ask the OS to favour the loop process, as a control process should be: a real-time
    round-robin slot where permitted (root, or CAP_SYS_NICE), else a lower nice value, else
    nothing. The loop sleeps between ticks, so it never holds a core it does not need."""
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(10))
        return "SCHED_RR 10"
    except (AttributeError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, -10)
        return "nice -10"
    except (AttributeError, OSError):
        return "default"


_STOP = None  # sent down the command pipe: end the child


@dataclass(frozen=True)
class StartFailure:
    """Sent up the snapshot pipe instead of a first snapshot: the child could not build its
    loop because its lower computer across the link did not answer (``reason`` says why)."""

    reason: str


def _child(
    config: LoopConfig, speed: float, commands, snapshots, parent_pid: int, robot=None
) -> None:
    """Body of the isolated loop process: run, drain commands, publish snapshots; stop when
    told, on SIGTERM/SIGHUP, when the parent is gone (pid changed, pipe closed). ``robot``
    (--robot udp): the child opens the link's socket itself and drives the lower computer
    (its States pace the loop, app/link/link_pacer.py); the parent never binds it."""
    from app.link.errors import LinkError

    stop = threading.Event()

    def on_signal(signum, frame) -> None:
        stop.set()

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the console stops us, no traceback
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGHUP, on_signal)
    rt = None
    try:
        if speed > 0:
            _raise_priority()  # threads started from here on (the link's keeper) inherit it
        try:
            rt = Runtime(config, speed=speed, robot=robot)
        except LinkError as exc:  # no lower computer answering: the parent raises it
            snapshots.send(StartFailure(str(exc)))
            return
        pacer = rt._pacer
        pacer.restart()
        beat = 0
        while not stop.is_set() and os.getppid() == parent_pid:
            while commands.poll():
                cmd = commands.recv()
                if cmd is _STOP:
                    return
                try:
                    rt.submit(cmd)  # record start/stop go to the session tap
                except TypeError:  # not a Command: dropped
                    pass
            beat += 1
            snapshots.send(paced_tick(rt.loop, pacer, beat, rt.session))
        why = "a stop signal" if stop.is_set() else "its parent is gone"
    except (EOFError, OSError, KeyboardInterrupt) as exc:
        why = f"its pipes closed ({exc!r})"  # the parent closed its ends, or is gone
    finally:
        if rt is not None:
            rt.stop()  # the recording finished, the link's socket closed
    print(f"stewart-dock loop process: stopping on {why}", file=sys.stderr, flush=True)


class _Child:
    """One loop process and its pipes: a sender thread feeds commands (a hung child blocks it,
    never the caller), a reader thread keeps the newest snapshot and the heartbeat."""

    def __init__(self, config: LoopConfig, speed: float, robot=None) -> None:
        ctx = mp.get_context("spawn")
        cmd_r, self.cmd_w = ctx.Pipe(duplex=False)
        self.snap_r, snap_w = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(
            target=_child,
            args=(config, speed, cmd_r, snap_w, os.getpid(), robot),
            name="stewart-dock-loop",
            daemon=True,
        )
        self.outbox: queue.Queue = queue.Queue()
        self.watchdog = Watchdog()
        self.latest: Snapshot | None = None
        self.failure: str | None = None  # why the child could not start its loop
        self.first = threading.Event()
        self.proc.start()
        cmd_r.close()  # only the child holds these ends: its death closes the pipes
        snap_w.close()
        self._reader = threading.Thread(target=self._read, name="loop-reader", daemon=True)
        self._sender = threading.Thread(target=self._send, name="loop-sender", daemon=True)
        self._reader.start()
        self._sender.start()

    def _read(self) -> None:
        try:
            while True:
                snap = self.snap_r.recv()
                if isinstance(snap, StartFailure):
                    self.failure = snap.reason
                    self.first.set()
                    return
                self.latest = snap
                self.watchdog.saw(snap.heartbeat)
                self.first.set()
        except (EOFError, OSError, TypeError, ValueError):
            return  # the child is gone (or its last message was cut off)
        except Exception:  # an unpicklable remainder of a killed child
            return

    def waiting(self) -> bool:
        """Whether a snapshot waits in the pipe (the reader lags: the child is not hung)."""
        try:
            return self.snap_r.poll(0)
        except (OSError, ValueError):
            return False

    def _send(self) -> None:
        try:
            while True:
                cmd = self.outbox.get()
                self.cmd_w.send(cmd)
                if cmd is _STOP:
                    return
        except (OSError, ValueError):
            return

    def end(self, timeout: float) -> None:
        """Ask the child to stop, then terminate, then kill it; close the pipes."""
        self.outbox.put(_STOP)
        self.proc.join(timeout)
        if self.proc.exitcode is None:
            self.proc.terminate()
            self.proc.join(0.5)
        if self.proc.exitcode is None:
            self.proc.kill()
            self.proc.join(0.5)
        for conn in (self.cmd_w, self.snap_r):
            conn.close()


class ProcessRuntime:
    """The same interface as :class:`Runtime`, with the loop in a child process. ``robot``
    (app.link.robot_options.RobotOptions, --robot udp): the child owns the link (its socket,
    bound to --listen in the child; a restart opens a fresh one on the same address, a new
    upper session); starting raises RemoteLowerError when no lower computer answers."""

    def __init__(
        self,
        config: LoopConfig | None = None,
        speed: float = 1.0,
        run: bool = False,
        policy: SupervisorPolicy | None = None,
        robot=None,
    ):
        self.config = config or LoopConfig()
        self.speed = speed
        self.robot = robot
        self.policy = policy or SupervisorPolicy()
        self._cell = DockingCell(misalignment=self.config.misalignment)
        self._verdict = Verdict()
        self._child: _Child | None = None
        self._pending: list[Command] = []  # submitted before start
        self._latest = Snapshot()
        self._stop = threading.Event()
        self._watch: threading.Thread | None = None
        self._lock = threading.RLock()
        if run:
            self.submit(Command.make("run"))

    @property
    def geometry(self) -> StewartGeometry:
        return self._cell.geometry

    @property
    def pid(self) -> int | None:
        """The loop process's pid (None before start)."""
        child = self._child
        return None if child is None else child.proc.pid

    def fixed_face_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self._cell.fixed_face()

    def health(self) -> LoopHealth:
        return self._verdict.health

    def submit(self, command: Command) -> None:
        if not isinstance(command, Command):
            raise TypeError(f"expected a Command, got {type(command).__name__}")
        health = self._verdict.health
        if health.down:
            raise LoopDown(health.refusal(command.kind))
        child = self._child
        if child is None:
            self._pending.append(command)
        else:
            child.outbox.put(command)

    def latest(self) -> Snapshot:
        child = self._child
        if child is not None and child.latest is not None:
            self._latest = child.latest
        health = self._verdict.health
        return down_snapshot(self._latest, health) if health.down else self._latest

    def _spawn(self) -> None:
        child = _Child(self.config, self.speed, self.robot)
        for cmd in self._pending:
            child.outbox.put(cmd)
        self._pending = []
        deadline = time.monotonic() + self.policy.start_timeout_s
        while not child.first.wait(0.05):
            if time.monotonic() > deadline or child.proc.exitcode is not None:
                why = describe_exit(child.proc.exitcode)
                child.end(0.5)
                raise RuntimeError(
                    f"the isolated loop process did not start within "
                    f"{self.policy.start_timeout_s:g} s ({why})"
                )
        if child.failure is not None:
            from app.link.remote_lower import RemoteLowerError

            child.end(2.0)
            raise RemoteLowerError(child.failure)
        self._child = child
        self._latest = child.latest
        self._verdict.set("running")

    def start(self) -> None:
        with self._lock:
            if self._child is not None:
                return
            self._stop.clear()
            self._spawn()
            if self._watch is None:
                self._watch = threading.Thread(
                    target=self._supervise, name="loop-supervisor", daemon=True
                )
                self._watch.start()

    def restart(self) -> None:
        """End the old loop process (if any) and start a clean one (paused, at home)."""
        with self._lock:
            if self._child is not None and not self._verdict.health.down:
                raise LoopDown("the loop is running: nothing to restart")
            self._verdict.set("starting")
            old, self._child = self._child, None
            if old is not None:
                old.end(0.2)
            try:
                self._spawn()
            except (RuntimeError, ValueError) as exc:  # ValueError: RemoteLowerError
                self._verdict.set("exited", str(exc))
                raise LoopDown(str(exc)) from exc

    def _supervise(self) -> None:
        from multiprocessing.connection import wait

        while not self._stop.is_set():
            child = self._child
            if child is None or self._verdict.health.state != "running":
                self._stop.wait(self.policy.poll_s)
                continue
            wait([child.proc.sentinel], timeout=self.policy.poll_s)  # wakes on its exit
            if self._stop.is_set() or child is not self._child:
                continue
            if child.proc.exitcode is not None:
                self._verdict.set("exited", f"loop process {describe_exit(child.proc.exitcode)}")
            elif child.watchdog.silence() > self.policy.hang_after_s and not child.waiting():
                silence = child.watchdog.silence()
                self._verdict.set("hung", f"no heartbeat for {silence:.2f} s; process killed")
                child.proc.kill()  # a loop that wakes later must not act on stale commands

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        with self._lock:
            child, self._child = self._child, None
            if child is not None:
                self._latest = child.latest or self._latest
                child.end(timeout)
        if self._watch is not None:
            self._watch.join(2.0)
            self._watch = None
        if not self._verdict.health.down:
            self._verdict.set("stopped")
