"""The runtime the console drives: the loop in a paced background thread, or in its own
process (``--isolate``), behind one interface: ``submit``, ``latest``, ``start``, ``stop``.

The loop owner (the thread, or the child process) is the only code that touches the plant and
the controllers. Callers submit :class:`~app.messages.Command` values, applied at the next tick
boundary, and read the newest immutable :class:`~app.messages.Snapshot`. A thread inside the
viser process jitters (DESIGN.md section 3: p99 7-14 ms at 200 Hz), so the same loop can run in
a child process; both publish the same snapshots, and sim time is exact in both.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import queue
import threading
import time

import numpy as np

from app.loop import DockingLoop, LoopConfig
from app.messages import Command, Snapshot
from app.pacing import Pacer, PacingStats
from app.quaternions import rotation_wxyz
from app.sessions.loop_tap import SessionTap
from app.world import DockingCell
from robot.geometry import StewartGeometry

_DEG = math.degrees(1.0)


def _t6(x) -> tuple:
    return tuple(float(v) for v in np.asarray(x, dtype=float).reshape(6))


def loop_params(loop: DockingLoop) -> tuple[tuple[str, object], ...]:
    """Current operator parameters as ``"<kind>.<arg>"`` in the paper's units."""
    adm = loop.admittance_params.to_paper_units()
    ars = loop.arsmc.params.to_paper_units()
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
    for key in ("c", "eta", "k", "upsilon", "a", "m_min", "m_max"):
        items[f"arsmc.{key}"] = float(ars[key])
    return tuple(items.items())


def snapshot_of(
    loop: DockingLoop, stats: PacingStats | None = None, recording: tuple = ()
) -> Snapshot:
    """The immutable view of ``loop`` after its last tick (``recording``: the owner's
    recording status, app/sessions/loop_tap.py)."""
    p, R = loop.plant.platform_pose()
    w, x, y, z = rotation_wxyz(R)
    r = loop.record
    base = dict(
        tick=loop.tick_count,
        t=loop.t,
        run_state=loop.run_state,
        scenario=loop.scenario.name,
        faults=tuple(loop.faults),
        last_refusal=loop.last_refusal,
        platform_position=tuple(float(v) for v in p),
        platform_quat_wxyz=(float(w), float(x), float(y), float(z)),
        docking_phase=loop.phase.value,
        params=loop_params(loop),
        recording=recording,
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
            contact_force_max=float(r.contact_force_max),
            pin_depths=_t6(r.pin_depths),
        )
    else:
        base.update(leg_lengths=_t6(loop.plant.leg_lengths))
    return Snapshot(**base)


class Runtime:
    """The loop in a background thread paced at ``speed`` x real time (0: as fast as it can)."""

    def __init__(self, config: LoopConfig | None = None, speed: float = 1.0, run: bool = False):
        self.config = config or LoopConfig()
        self.loop = DockingLoop(self.config)
        self.speed = speed
        self._pacer = Pacer(self.config.control_dt, speed=speed)
        self.session = SessionTap()  # recording and the audit trail, beside the loop
        self.session.attach(self.loop)
        self._latest = snapshot_of(self.loop)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if run:
            self.submit(Command.make("run"))

    @property
    def geometry(self) -> StewartGeometry:
        return self.loop.geometry

    def fixed_face_pose(self) -> tuple[np.ndarray, np.ndarray]:
        p, R = self.loop.fixed_face
        return p.copy(), R.copy()

    def submit(self, command: Command) -> None:
        if not isinstance(command, Command):
            raise TypeError(f"expected a Command, got {type(command).__name__}")
        if self.session.takes(command):  # record start/stop: the owner's, not the loop's
            self.session.submit(command)
        else:
            self.loop.submit(command)

    def latest(self) -> Snapshot:
        return self._latest

    def step_once(self) -> Snapshot:
        """Run one tick in the caller's thread (tests, headless use without the thread)."""
        self.session.before_tick(self.loop)
        self.loop.tick()
        self.session.after_tick(self.loop)
        self._latest = snapshot_of(self.loop, self._pacer.stats(), self.session.status)
        return self._latest

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="stewart-dock-loop", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        self.session.close()  # a recording ends finished, also one never started as a thread

    def cycle(self) -> Snapshot:
        """One paced cycle of the loop thread: wait for the tick's deadline, tell the loop how
        many periods the pacer skipped (its overrun watchdog), tick, publish."""
        self._latest = paced_tick(self.loop, self._pacer, self.session)
        return self._latest

    def _run(self) -> None:
        # on Linux this applies to the loop thread only; a free-running loop (speed 0) never
        # sleeps, so it keeps the default priority rather than starve everything else
        self.priority = _raise_priority() if self.speed > 0 else "default"
        self._pacer.restart()
        while not self._stop.is_set():
            self.cycle()
        self.session.close()  # the recording is finished with the loop


def paced_tick(loop: DockingLoop, pacer: Pacer, session: SessionTap | None = None) -> Snapshot:
    """Wait for the next deadline, report skipped periods to the loop, tick, snapshot
    (``session``: the owner's recording tap, around the tick)."""
    before = pacer.overruns
    pacer.wait()
    loop.note_overruns(pacer.overruns - before)
    if session is None:
        loop.tick()
        return snapshot_of(loop, pacer.stats())
    session.before_tick(loop)
    loop.tick()
    session.after_tick(loop, pacer.last_lateness_ms)
    return snapshot_of(loop, pacer.stats(), session.status)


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


def _child(config: LoopConfig, speed: float, commands, snapshots, stop) -> None:
    """Body of the isolated loop process: run, drain commands, publish snapshots."""
    if speed > 0:
        _raise_priority()
    rt = Runtime(config, speed=speed)
    pacer = rt._pacer
    pacer.restart()
    while not stop.is_set():
        while True:
            try:
                rt.submit(commands.get_nowait())
            except (queue.Empty, TypeError):  # TypeError: not a Command, dropped
                break
        snap = paced_tick(rt.loop, pacer, rt.session)
        try:
            snapshots.put_nowait(snap)
        except queue.Full:  # the reader is slow: drop the oldest, keep the newest
            try:
                snapshots.get_nowait()
                snapshots.put_nowait(snap)
            except (queue.Empty, queue.Full):
                pass
    rt.session.close()  # the recording is finished with the loop


class ProcessRuntime:
    """The same interface as :class:`Runtime`, with the loop in a child process."""

    def __init__(self, config: LoopConfig | None = None, speed: float = 1.0, run: bool = False):
        self.config = config or LoopConfig()
        self.speed = speed
        self._cell = DockingCell(misalignment=self.config.misalignment)
        ctx = mp.get_context("spawn")
        self._commands = ctx.Queue()
        self._snapshots = ctx.Queue(maxsize=64)
        self._stop = ctx.Event()
        self._proc = ctx.Process(
            target=_child,
            args=(self.config, speed, self._commands, self._snapshots, self._stop),
            name="stewart-dock-loop",
            daemon=True,
        )
        self._latest = Snapshot()
        if run:
            self.submit(Command.make("run"))

    @property
    def geometry(self) -> StewartGeometry:
        return self._cell.geometry

    def fixed_face_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self._cell.fixed_face()

    def submit(self, command: Command) -> None:
        if not isinstance(command, Command):
            raise TypeError(f"expected a Command, got {type(command).__name__}")
        self._commands.put(command)

    def latest(self) -> Snapshot:
        while True:
            try:
                self._latest = self._snapshots.get_nowait()
            except queue.Empty:
                return self._latest

    def start(self) -> None:
        if not self._proc.is_alive() and self._proc.exitcode is None:
            self._proc.start()
            deadline = time.monotonic() + 30.0
            while self.latest().tick == 0 and self._latest.params == ():
                if time.monotonic() > deadline or not self._proc.is_alive():
                    raise RuntimeError("the isolated loop process did not start")
                time.sleep(0.02)

    def stop(self, timeout: float = 3.0) -> None:
        self._stop.set()
        if self._proc.is_alive():
            self._proc.join(timeout)
            if self._proc.is_alive():
                self._proc.terminate()
