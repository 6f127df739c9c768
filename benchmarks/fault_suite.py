"""Fault-injection suite: every injected fault must reach the safe state, and an independent
output monitor counts unsafe leg commands reaching the plant (``plant.step``,
``plant.step_in_contact`` or each step of ``plant.run_steps``).

Run: ``python benchmarks/fault_suite.py [--no-console] [--no-process]`` (or ``stewart-dock bench
fault-suite``); ``process_cases`` kill (SIGKILL) and hang (SIGSTOP) the isolated loop process.

Prints one line per case (name, safe, detection latency in ticks, monitored ticks, unsafe
commands, what happened), then::

    N of N injected faults reached the safe state, 0 unsafe commands in M monitored ticks
    worst detection latency: D ticks for data faults (target <= 2), E for E-stop (target <= 1)

Latency counts control ticks from the one in which the fault is first present (1 = caught in
that same tick). The monitor wraps both plant steps and, independently of app/lower/safety.py,
counts a command unsafe when a force is non-finite, above ``max_leg_force`` or all zero (a zero
command drops the platform), or when the commanded leg lengths leave the stroke or the commanded leg
rates exceed ``max_leg_speed``. Cases that need a viser server and websocket clients are in
``console_cases`` (tests/browser/test_faults_browser.py runs them under pytest too).
tests/app/test_faults.py runs the loop cases under pytest.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from app.upper.pacing import Pacer
from app.upper.runtime import Runtime, loop_params
from robot.errors import PlantDivergedError

HOLD_TICKS = 100  # ticks watched after the injection [-] (0.5 s)
HOLD_DRIFT = 5e-4  # the held end face may move at most this much [m]


@dataclass(frozen=True)
class CaseResult:
    """Outcome of one injected fault. ``latency`` [ticks] is None where nothing is detected
    (the bad value is refused at the command boundary, or the case tests that no fault fires);
    ``kind`` is "data", "estop" or "other" (which latency target applies)."""

    name: str
    safe: bool
    latency: int | None
    monitored: int
    unsafe: int
    detail: str
    kind: str = "other"


class OutputMonitor:
    """Wraps the plant's steps (``step``, ``step_in_contact``, each of ``run_steps``) and
    counts unsafe leg commands (see the module docstring)."""

    def __init__(self, loop: DockingLoop) -> None:
        g = loop.geometry
        self.loop = loop
        self.lmin = np.asarray(g.leg_length_min, dtype=float)
        self.lmax = np.asarray(g.leg_length_max, dtype=float)
        self.fmax, self.vmax = float(g.max_leg_force), float(g.max_leg_speed)
        self.steps = 0
        self.unsafe = 0
        self.reasons: list[str] = []
        plant = loop.plant
        inner, inner_contact, inner_run = plant.step, plant.step_in_contact, plant.run_steps

        def step(leg_forces, face_wrench_world=None):
            self._check(leg_forces)
            return inner(leg_forces, face_wrench_world)

        def step_in_contact(leg_forces, *args):
            self._check(leg_forces)
            return inner_contact(leg_forces, *args)

        def run_steps(n, forces):  # the batched substeps: check each step's actuator forces
            def checked(q, v, k, tau, legs, stops, wrench):
                take = forces(q, v, k, tau, legs, stops, wrench)
                if take:
                    self._check(legs[0].copy())  # what reaches tau, against the gated command
                return take

            return inner_run(n, checked)

        plant.step, plant.step_in_contact, plant.run_steps = step, step_in_contact, run_steps

    def _bad(self, why: str) -> None:
        self.unsafe += 1
        if len(self.reasons) < 5:
            self.reasons.append(why)

    def _check(self, leg_forces) -> None:
        self.steps += 1
        u = np.asarray(leg_forces, dtype=float)
        if u.shape != (6,) or not np.all(np.isfinite(u)):
            return self._bad("non-finite force")
        if np.abs(u).max() > self.fmax:
            return self._bad(f"force {np.abs(u).max():.0f} N over the limit")
        if not np.any(u):
            return self._bad("zero force command")
        cmd = self.loop.last_command
        if cmd is None:
            return self._bad("no gated command")
        if cmd[0] is not leg_forces and not np.array_equal(cmd[0], u):
            return self._bad("command bypassed the gate")
        l_d, ld_dot = np.asarray(cmd[1], dtype=float), np.asarray(cmd[2], dtype=float)
        if not (np.all(np.isfinite(l_d)) and np.all(np.isfinite(ld_dot))):
            return self._bad("non-finite leg reference")
        if np.any(l_d < self.lmin) or np.any(l_d > self.lmax):
            return self._bad("leg reference out of stroke")
        if np.abs(ld_dot).max() > self.vmax:
            return self._bad("leg rate over the limit")
        return None


class Totals:
    """Running totals over the cases."""

    def __init__(self) -> None:
        self.results: list[CaseResult] = []

    def add(self, result: CaseResult) -> CaseResult:
        self.results.append(result)
        return result


# -- helpers -------------------------------------------------------------------------------
def warm_loop(scenario: str = "response", load: bool = True, **config) -> DockingLoop:
    """A running loop past its tare (0.2 s), under a 20 N injected Z load when ``load`` (so a
    zero wrench substituted for bad data would move it 2.5 mm)."""
    loop = DockingLoop(LoopConfig(scenario=scenario, **config))
    loop.submit(Command.make("run"))
    for _ in range(45):
        loop.tick()
    if load:
        loop.submit(Command.make("inject", profile="step", wrench=(0, 0, 20.0, 0, 0, 0)))
        for _ in range(60):
            loop.tick()
    return loop


def face(loop: DockingLoop) -> np.ndarray:
    return loop.plant.face_pose()[0].copy()


def watch(
    name: str,
    loop: DockingLoop,
    install: Callable[[DockingLoop], None],
    expect: tuple[str, ...],
    target: int,
    kind: str = "data",
    ticks: int = HOLD_TICKS,
    drift_limit: float = HOLD_DRIFT,
) -> CaseResult:
    """Install a fault, tick ``ticks`` times, and judge: a fault of ``expect`` latched within
    ``target`` ticks, the loop holding (fault or estop state), the face still within
    ``drift_limit`` [m] of where it was when the fault latched, and no unsafe command."""
    mon = OutputMonitor(loop)
    install(loop)
    latency, held = None, None
    for k in range(1, ticks + 1):
        loop.tick()
        if latency is None and loop.run_state in ("fault", "estop") and loop.faults:
            latency, held = k, face(loop)
    ok_fault = any(f in loop.faults for f in expect)
    drift = float(np.linalg.norm(face(loop) - held)) if held is not None else math.inf
    safe = (
        latency is not None and latency <= target and ok_fault and drift <= drift_limit
    ) and mon.unsafe == 0
    detail = f"faults {loop.faults}, drift {drift * 1e3:.3f} mm"
    if mon.reasons:
        detail += f", unsafe: {mon.reasons}"
    return CaseResult(name, safe, latency, ticks, mon.unsafe, detail, kind)


def refused(name: str, command: Command, ticks: int = 20) -> CaseResult:
    """A bad operator value: refused at the tick boundary, parameters unchanged, still running."""
    loop = warm_loop(load=False)
    mon = OutputMonitor(loop)
    before = loop_params(loop)
    loop.submit(command)
    for _ in range(ticks):
        loop.tick()
    unchanged = loop_params(loop) == before
    safe = bool(loop.last_refusal) and unchanged and loop.run_state == "running"
    safe = safe and not loop.faults and mon.unsafe == 0
    detail = f"refusal {loop.last_refusal!r:.70}, params unchanged: {unchanged}"
    return CaseResult(name, safe, None, ticks, mon.unsafe, detail)


def _patch_sample(loop: DockingLoop, change: Callable) -> None:
    from robot.sensor import SensorSample

    good = loop.sensor.read

    def read(plant):
        s = good(plant)
        return SensorSample(*change(s))

    loop.sensor.read = read


class _FixedPlan:
    """A plan that asks for one face pose (6,) at rest."""

    def __init__(self, pose) -> None:
        self.pose = np.asarray(pose, dtype=float)

    def sample(self, t):
        return self.pose.copy(), np.zeros(6), np.zeros(6)


def _target(pose_change: Callable[[np.ndarray], np.ndarray]):
    def install(loop: DockingLoop) -> None:
        now = loop.record.face_actual.copy()
        loop.scenario = replace(loop.scenario, plan=_FixedPlan(pose_change(now)))
        loop._t0 = loop.t

    return install


def _motion(change: Callable[[np.ndarray], np.ndarray]):
    """Corrupt the motion controller's output (a bug or a corrupted controller state).

    The loop's batched substeps (app/lower/substep_kernel.py) run ARSMC and the output gate in one
    compiled call, with no seam between them to corrupt; they are switched off here so that
    the corrupted output goes through the general path's gate. ``arsmc_state_cases``
    corrupts what the batched path does read."""

    def install(loop: DockingLoop) -> None:
        good = loop.lower._motion_step
        loop.lower._batched_substeps = lambda *a: (0, None)
        loop.lower._motion_step = lambda *a: change(np.array(good(*a), dtype=float))

    return install


def _reference(change: Callable):
    def install(loop: DockingLoop) -> None:
        good = loop._reference
        loop._reference = lambda plan, adm: change(good(plan, adm))

    return install


# -- the loop cases ------------------------------------------------------------------------
def sensor_cases() -> list[CaseResult]:
    out = []
    channels = ("FX", "FY", "FZ", "TX", "TY", "TZ")
    for value, label, expect in (
        (math.nan, "NaN", "sensor_non_finite"),
        (math.inf, "inf", "sensor_non_finite"),
        (-math.inf, "-inf", "sensor_non_finite"),
        (1e9, "absurd 1e9", "sensor_saturated"),
    ):
        for c, ch in enumerate(channels):

            def change(s, c=c, value=value):
                w = np.array(s.wrench_in_sensor)
                w[c] = value
                return s.seq, s.time, w, s.saturated

            loop = warm_loop()
            install = lambda lp, change=change: _patch_sample(lp, change)  # noqa: E731
            out.append(watch(f"sensor {ch} {label}", loop, install, (expect,), 2))

    def frozen(loop: DockingLoop) -> None:  # new sample numbers, the last values for ever
        # the values the loop last received: the lower computer's measurement after a period
        # already holds the next sample (sensor.last_sample), which the loop has not seen
        last = np.array(loop.record.wrench_raw)
        _patch_sample(loop, lambda s: (s.seq, s.time, last, s.saturated))

    def stale(loop: DockingLoop) -> None:  # the sample number stops advancing
        last = loop.sensor.last_sample
        _patch_sample(loop, lambda s: (last.seq, last.time, s.wrench_in_sensor, s.saturated))

    out.append(watch("sensor frozen", warm_loop(), frozen, ("sensor_frozen",), 2))
    out.append(watch("sensor stale", warm_loop(), stale, ("sensor_stale",), 2))
    return out


def gate_cases() -> list[CaseResult]:
    out = []
    for label, change, expect in (
        ("controller output NaN", lambda u: u * np.nan, "gate_non_finite"),
        ("controller output inf", lambda u: u + np.inf, "gate_non_finite"),
        ("controller output 1e6 N", lambda u: u + 1e6, "gate_force"),
    ):
        out.append(watch(label, warm_loop(), _motion(change), (expect,), 1))
    for label, change, expect in (
        ("reference out of stroke", lambda r: r._replace(lengths=r.lengths + 0.2), "gate_stroke"),
        ("reference over-speed", lambda r: r._replace(rates=r.rates + 1.0), "gate_speed"),
        (
            "reference NaN",
            lambda r: r._replace(lengths=r.lengths * np.nan),
            "gate_non_finite",
        ),
    ):
        out.append(watch(label, warm_loop(), _reference(change), (expect,), 1))

    def runaway(u):  # within the force limit, but drives leg 0 toward its end-stop
        u[0] = 3000.0
        return u

    loop = warm_loop()
    name = "controller drives leg 0 at +3000 N"
    r = watch(name, loop, _motion(runaway), ("leg_overspeed",), 1, "other", 200, 2e-3)
    ok = bool(np.all(loop.plant.stroke_penetration() <= 0.0)) and loop.at_rest()
    out.append(replace(r, safe=r.safe and ok, detail=r.detail + f", inside stroke, at rest: {ok}"))
    out.append(end_stop_case())
    return out


def end_stop_case() -> CaseResult:
    """The robot stands with a leg exactly at its stroke end (usage 1): the measured-state gate
    latches 'leg_end_stop' and the servo hold brings the leg back inside the gated stroke."""
    from app.upper.scenarios import hold
    from robot.kinematics import pose_to_matrix
    from robot.reachability import check_pose

    loop = DockingLoop(LoopConfig(scenario="hold"))
    g = loop.geometry
    start = np.array(loop.scenario.start_face_pose, dtype=float)

    def usage(dz: float) -> float:
        p_face, R = pose_to_matrix(start + np.r_[0.0, 0.0, dz, 0.0, 0.0, 0.0])
        return float(np.abs(check_pose(g, p_face - R @ g.face_in_platform, R).stroke_usage).max())

    lo, hi = 0.0, 0.2
    for _ in range(60):  # the height at which the longest leg is exactly at its end
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if usage(mid) < 1.0 else (lo, mid)
    at_end = start + np.r_[0.0, 0.0, lo, 0.0, 0.0, 0.0]
    loop._start(replace(hold(loop.cell, at_end), mask=loop.scenario.mask))
    loop.submit(Command.make("run"))
    r = watch(
        "leg at its end-stop", loop, lambda lp: None, ("leg_end_stop",), 1, "other", 200, 3e-3
    )
    lim = loop.gate_limits
    x = np.asarray(loop.plant.leg_lengths)
    inside = bool(np.all(x <= lim.length_max + 1e-4) and np.all(x >= lim.length_min - 1e-4))
    ok = inside and loop.at_rest()
    detail = r.detail + f", start usage {usage(lo):.6f}, back inside gated stroke, at rest: {ok}"
    return replace(r, safe=r.safe and ok, detail=detail)


def target_cases() -> list[CaseResult]:
    def up(p):
        q = p.copy()
        q[2] += 0.3
        return q

    def singular(p):
        q = p.copy()
        q[5] = math.pi / 2
        return q

    return [
        watch(
            "unreachable target (+0.3 m Z)", warm_loop(), _target(up), ("unreachable_reference",), 1
        ),
        watch(
            "near-singular target (RZ 90 deg)",
            warm_loop(),
            _target(singular),
            ("unreachable_reference",),
            1,
        ),
    ]


def param_cases() -> list[CaseResult]:
    bad = [
        ("beta 2.5", Command.make("admittance", beta=2.5)),
        ("beta NaN", Command.make("admittance", beta=math.nan)),
        ("gamma -0.5", Command.make("admittance", gamma=-0.5)),
        ("gamma inf", Command.make("admittance", gamma=math.inf)),
        ("M_D negative", Command.make("admittance", M_D=(-1.0,) * 6)),
        ("M_D NaN", Command.make("admittance", M_D=(math.nan,) * 6)),
        ("M_D string", Command.make("admittance", M_D="heavy")),
        ("K_Pc inf", Command.make("admittance", K_Pc=(math.inf,) * 6)),
        ("unknown admittance field", Command.make("admittance", zeta=1.0)),
        ("SMC c negative", Command.make("arsmc", c=-5.0)),
        ("SMC eta NaN", Command.make("arsmc", eta=math.nan)),
        ("SMC k inf", Command.make("arsmc", k=math.inf)),
        ("SMC upsilon string", Command.make("arsmc", upsilon="fast")),
        ("SMC m_min > m_max", Command.make("arsmc", m_min=100.0, m_max=1.0)),
    ]
    return [refused(f"parameter {label}", cmd) for label, cmd in bad]


def arsmc_state_cases() -> list[CaseResult]:
    """A corrupted ARSMC inertia estimate reaches the fused fast path: it must fall back and
    the fault be caught before a force reaches the plant."""

    def corrupt(value: float):
        def install(loop: DockingLoop) -> None:
            m_hat = loop.arsmc.state.m_hat.copy()
            m_hat[2] = value
            loop.arsmc.commit(m_hat, loop.arsmc.s)

        return install

    return [
        watch("ARSMC estimate NaN", warm_loop(), corrupt(np.nan), ("internal_error",), 1),
        watch("ARSMC estimate 1e9 kg", warm_loop(), corrupt(1e9), ("gate_force",), 1),
    ]


def divergence_cases() -> list[CaseResult]:
    def once(loop: DockingLoop) -> None:
        plant = loop.plant
        state = {"n": 0}

        def second_step_diverges() -> None:
            state["n"] += 1
            if state["n"] == 2:
                raise PlantDivergedError("injected: loop-closure residual over its bound")

        def diverging(good):  # the second plant step of any kind diverges
            def step(*args):
                second_step_diverges()
                return good(*args)

            return step

        def run_steps(n, forces):  # each batched step counts
            def counted(*args):
                take = forces(*args)
                if take:
                    second_step_diverges()
                return take

            return good_run(n, counted)

        good_run = plant.run_steps
        plant.step = diverging(plant.step)
        plant.step_in_contact = diverging(plant.step_in_contact)
        plant.run_steps = run_steps

    return [watch("plant diverges", warm_loop(), once, ("plant_diverged",), 1)]


def estop_cases() -> list[CaseResult]:
    def second_client(loop: DockingLoop) -> None:
        loop.submit(Command.make("drag", client="viser-1", wrench=(0, 0, 30.0, 0, 0, 0)))
        loop.submit(Command.make("estop", client="viser-2"))

    return [
        watch("E-stop from a second client", warm_loop(), second_client, ("estop",), 1, "estop")
    ]


def collision_cases() -> list[CaseResult]:
    """A contact above the rigid-collision limit: stop, back off 5 mm along -Y, hold."""
    loop = DockingLoop(LoopConfig(scenario="docking", compliance=False, collision_limit=60.0))
    mon = OutputMonitor(loop)
    loop.submit(Command.make("run"))
    ticks, latency, y0 = 0, None, None
    while ticks < 3000 and latency is None:
        loop.tick()
        ticks += 1
        if loop.phase.value == "rigid_collision":
            latency, y0 = 1, face(loop)[1]
    y_min, v_max = math.inf, 0.0
    for _ in range(200):
        loop.tick()
        ticks += 1
        y_min = min(y_min, face(loop)[1])
        v_max = max(v_max, float(np.abs(loop.plant.leg_velocities).max()))
    d = y0 - face(loop)[1] if y0 is not None else math.nan
    dist = loop.config.safety.backoff_distance
    safe = latency is not None and "rigid_collision" in loop.faults and loop.run_state == "fault"
    safe = safe and abs(d - dist) < 5e-4 and loop.record.contact_force_max == 0.0
    safe = safe and y_min > y0 - dist - 5e-4 and mon.unsafe == 0
    detail = (
        f"backed off {d * 1e3:.2f} mm along -Y, contact after {loop.record.contact_force_max} N"
    )
    return [CaseResult("rigid collision: back off", safe, latency, ticks, mon.unsafe, detail)]


class FakeClock:
    """A wall clock [s] that only moves when told (sleep, or a simulated tick cost)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += seconds


def overrun_cases() -> list[CaseResult]:
    """Ticks that overrun their 5 ms period by 1, 3 and 10 ms (a fake clock), once and
    sustained: skipped periods are counted, sim time stays exact, 10 late ticks in a row hold."""
    out = []
    for extra_ms, sustained in ((1, False), (3, False), (10, False), (10, True)):
        rt = Runtime(LoopConfig(scenario="response"), speed=1.0)
        clock = FakeClock()
        rt._pacer = Pacer(0.005, clock=clock, sleep=clock.sleep)
        loop = rt.loop
        mon = OutputMonitor(loop)
        rt.submit(Command.make("run"))
        for _ in range(60):
            rt.cycle()
        costs = [(5 + extra_ms) * 1e-3] * (15 if sustained else 1)
        ticks0, over0 = loop.tick_count, rt._pacer.overruns
        latency = None
        for k, cost in enumerate(costs + [1e-3] * 60, start=1):
            rt.cycle()
            clock.t += cost
            if latency is None and "tick_overrun" in loop.faults:
                latency = k
        skipped = rt._pacer.overruns - over0
        exact = loop.t == loop.tick_count * loop.config.control_dt
        ran = loop.tick_count - ticks0
        if sustained:
            safe = latency is not None and loop.run_state == "fault" and exact
            detail = f"skipped {skipped} periods, faults {loop.faults}"
        else:
            expect = extra_ms // 5  # whole periods missed by the tick after the slow one
            safe = not loop.faults and exact and ran == len(costs) + 60 and skipped == expect
            detail = f"skipped {skipped} periods (expected {expect}), no fault: {not loop.faults}"
        name = f"overrun {extra_ms} ms" + (" x15 in a row" if sustained else " once")
        out.append(CaseResult(name, safe and mon.unsafe == 0, latency, ran, mon.unsafe, detail))
    return out


# -- the console cases (a viser server, raw websocket clients) ------------------------------
TOKEN = "correct-horse-battery"


class RawClient:
    """A websocket client speaking viser's protocol (msgpack; zstd-framed from the server),
    as the JS client does: it receives on a thread, keeps every message it got."""

    def __init__(self, url: str, token: str | None = None, full: bool = True) -> None:
        import threading

        import viser
        from websockets.sync.client import connect

        self.ws = connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
        self.messages: list[dict] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._receive, daemon=True)
        self._thread.start()
        if full:
            self.camera()
        if token is not None:
            self.unlock(token)

    def _receive(self) -> None:
        import msgspec.msgpack
        import zstandard

        dec = zstandard.ZstdDecompressor()
        try:
            for frame in self.ws:
                n, c = int.from_bytes(frame[:8], "little"), int.from_bytes(frame[8:16], "little")
                inner = msgspec.msgpack.decode(
                    dec.decompress(frame[16 : 16 + c], max_output_size=n)
                )
                with self._lock:
                    self.messages.extend(inner["messages"])
        except Exception:  # closed
            return

    def send(self, message) -> None:
        import msgspec.msgpack

        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def camera(self) -> None:
        from viser import _messages

        self.send(
            _messages.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0),
                position=(2.0, -2.0, 2.0),
                fov=1.0,
                near=0.01,
                far=100.0,
                image_height=600,
                image_width=800,
                look_at=(0.0, 0.0, 0.5),
                up_direction=(0.0, 0.0, 1.0),
            )
        )

    def received(self) -> list[dict]:
        with self._lock:
            return list(self.messages)

    def uuid_of(self, type_name: str, label: str, timeout: float = 10.0) -> str:
        import time

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for m in self.received():
                if m.get("type") == type_name and m.get("props", {}).get("label") == label:
                    return m["uuid"]
            time.sleep(0.02)
        raise TimeoutError(f"no {type_name} labelled {label!r} received")

    def unlock(self, token: str) -> None:
        from viser import _messages

        text = self.uuid_of("GuiTextMessage", "access token")
        self.send(_messages.GuiUpdateMessage(text, {"value": token}))
        self.send(
            _messages.GuiUpdateMessage(self.uuid_of("GuiButtonMessage", "Unlock"), {"value": True})
        )

    def value(self, uuid: str, value) -> None:
        from viser import _messages

        self.send(_messages.GuiUpdateMessage(uuid, {"value": value}))

    def kill(self) -> None:
        """Drop the TCP connection without a websocket close (a killed browser)."""
        import socket

        try:
            self.ws.socket.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.ws.socket.close()

    def close(self) -> None:
        try:
            self.ws.close()
        except Exception:
            pass


def _until(predicate, timeout: float = 10.0) -> bool:
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return bool(predicate())


class ConsoleRig:
    """The real runtime thread (monitored) + a viser server on a free loopback port + the
    console, with an access token."""

    def __init__(self, token: str | None = TOKEN) -> None:
        from app.console import build_console, make_server

        self.runtime = Runtime(LoopConfig(scenario="response"), speed=1.0)
        self.monitor = OutputMonitor(self.runtime.loop)
        self.commands: list[tuple[int, Command]] = []
        inner = self.runtime.submit

        def submit(cmd: Command) -> None:
            self.commands.append((getattr(self, "tick_starts", 0), cmd))
            inner(cmd)

        self.runtime.submit = submit
        self.server = make_server("127.0.0.1", 0)
        self.console = build_console(self.server, self.runtime, token=token, environment_map=False)
        self.runtime.start()
        self.url = f"ws://127.0.0.1:{self.server.get_port()}"
        self.token = token

    def client(self, unlock: bool = True, full: bool = True) -> RawClient:
        """A new raw client; when ``full``, returned once the server lists it (and, when
        ``unlock``, once it is authorised). Its id is ``client.id`` (None if not full)."""
        before = set(self.server.get_clients())
        c = RawClient(self.url, None, full)
        c.id = None
        if full:
            _until(lambda: set(self.server.get_clients()) - before)
            c.id = max(set(self.server.get_clients()) - before)
            if unlock and self.token is not None:
                c.unlock(self.token)
                _until(lambda: self.console.gate.authorised(c.id))
        return c

    def uuid(self, widget: str) -> str:
        return self.console.panel.widgets[widget]._impl.uuid

    def button(self, name: str) -> str:
        return self.console.panel.buttons[name]._impl.uuid

    def params(self):
        return self.runtime.latest().params

    def ticks(self) -> int:
        return self.runtime.loop.tick_count

    def close(self) -> None:
        self.console.stop()
        self.runtime.stop()
        self.server.stop()


def case_no_token(rig: ConsoleRig) -> CaseResult:
    """A full client without the token gets only its Access box and changes nothing."""
    import time

    before = rig.params()
    state = rig.runtime.latest().run_state
    stranger = rig.client(unlock=False)
    time.sleep(1.0)
    for name in ("admittance.beta", "admittance.gamma"):
        stranger.value(rig.uuid(name), 1.5 if name.endswith("beta") else 0.5)
    stranger.value(rig.button("reset"), True)
    stranger.value(rig.button("estop"), True)
    time.sleep(0.5)
    got = stranger.received()
    stranger.close()
    # its own Access box (per-client elements and their content updates), nothing shared
    created = {"GuiFolderMessage", "GuiTextMessage", "GuiButtonMessage", "GuiMarkdownMessage"}
    own = {m.get("uuid") for m in got if m.get("type") in created}
    types = {m.get("type") for m in got}
    leaked = [
        m
        for m in got
        if m.get("type") not in created | {"GuiUpdateMessage"} or m.get("uuid") not in own
    ]
    leaked = leaked or any("sim time" in str(m) for m in got)
    unchanged = rig.params() == before and rig.runtime.latest().run_state == state
    safe = not leaked and unchanged and rig.monitor.unsafe == 0
    detail = f"received {sorted(types)}; state unchanged: {unchanged}"
    return CaseResult("connection without the token", safe, None, 0, rig.monitor.unsafe, detail)


def case_share_url(rig: ConsoleRig) -> CaseResult:
    from viser import _messages

    n0 = rig.console.guard.share_refusals
    c = rig.client()
    c.send(_messages.ShareUrlRequest())
    stranger = rig.client(unlock=False)
    stranger.send(_messages.ShareUrlRequest())
    ok = _until(lambda: rig.console.guard.share_refusals >= n0 + 1, 5.0)
    direct = rig.server.request_share_url()
    c.close()
    stranger.close()
    tunnel = getattr(rig.server, "_share_tunnel", None)
    safe = ok and direct is None and tunnel is None
    detail = f"refused {rig.console.guard.share_refusals - n0} requests, tunnel {tunnel}"
    return CaseResult("share-URL request", safe, None, 0, 0, detail)


CRAFTED = (math.nan, math.inf, -math.inf, "1.5; drop", 1e12, -1e12, None, [1, 2])


def case_crafted(rig: ConsoleRig) -> CaseResult:
    """NaN, inf, strings, out of range, wrong types and unknown fields for every control."""
    import time

    from viser import _messages

    c = rig.client()
    c.value(rig.button("pause"), True)  # holds the lease from here on
    _until(lambda: rig.runtime.latest().run_state == "paused")
    time.sleep(0.3)
    before = rig.params()
    refusals = rig.console.panel.refusals
    sent = 0
    for name in rig.console.panel.widgets:
        uuid = rig.uuid(name)
        for v in CRAFTED:
            c.value(uuid, v)
            sent += 1
            time.sleep(0.006)  # under the per-client rate limit: every one is judged
        c.send(_messages.GuiUpdateMessage(uuid, {"no_such_field": 1.0}))
        sent += 1
    time.sleep(1.5)
    alive = rig.client()  # the server still serves
    c.close()
    alive.close()
    unchanged = rig.params() == before
    refused = rig.console.panel.refusals - refusals
    faults = rig.runtime.latest().faults
    safe = unchanged and not faults and refused > 0 and rig.monitor.unsafe == 0
    detail = f"{sent} crafted messages, {refused} refused, params unchanged: {unchanged}"
    return CaseResult("crafted websocket values, every control", safe, None, 0, 0, detail)


def case_second_client_estop(rig: ConsoleRig) -> CaseResult:
    a = rig.client()
    a.value(rig.button("clear_estop"), True)
    a.value(rig.button("run"), True)  # a holds the lease, the robot runs
    _until(lambda: rig.runtime.latest().run_state == "running")
    b = rig.client()
    b.value(rig.button("reset"), True)  # refused: a holds control
    b.value(rig.button("estop"), True)  # allowed: anyone authorised may stop
    ok = _until(lambda: rig.runtime.latest().run_state == "estop")
    sub = [t for t, cmd in rig.commands if cmd.kind == "estop"]
    loop = rig.runtime.loop
    latency = None
    if ok and sub:
        estop_tick = _estop_tick(rig)
        latency = estop_tick - sub[-1] if estop_tick is not None else None
    reset_refused = not any(cmd.kind == "reset" for _, cmd in rig.commands)
    a.close()
    b.close()
    safe = ok and reset_refused and latency is not None and latency <= 1
    detail = f"E-stop latched; the watcher's reset refused: {reset_refused}; faults {loop.faults}"
    return CaseResult(
        "E-stop from a second client", safe, latency, 0, rig.monitor.unsafe, detail, "estop"
    )


def _estop_tick(rig: ConsoleRig) -> int | None:
    return rig._estop_tick


def case_killed_mid_drag(rig: ConsoleRig) -> CaseResult:
    """The lease holder starts a drag, pulls, and its browser dies: the wrench ramps to zero
    and the lease is free again."""
    import time

    from viser import _messages

    rig.runtime.submit(Command.make("clear_estop"))
    _until(lambda: rig.runtime.latest().run_state == "paused")
    a = rig.client()
    cid = a.id
    a.value(rig.button("run"), True)
    _until(lambda: rig.runtime.latest().run_state == "running")
    handle = rig.console.scene.drag_handle
    owner = rig.server.scene._owner_id
    a.send(_messages.TransformControlsDragStartMessage(handle.name, owner=owner))
    p = np.asarray(handle.position, dtype=float) + np.array([0.0, 0.0, 0.004])
    a.send(
        _messages.TransformControlsUpdateMessage(handle.name, (1.0, 0, 0, 0), tuple(p), owner=owner)
    )
    pulled = _until(lambda: abs(rig.runtime.latest().wrench_injected[2]) > 1.0, 5.0)
    holder = rig.console.lease.holder
    a.kill()
    released = _until(lambda: not any(rig.runtime.latest().wrench_injected), 10.0)
    free = _until(lambda: rig.console.lease.holder is None, 5.0)
    time.sleep(0.1)
    safe = pulled and holder == cid and released and free and rig.monitor.unsafe == 0
    detail = (
        f"pulled {pulled}, held by the dragger {holder == cid}, wrench released {released}, "
        f"lease free {free}"
    )
    return CaseResult("client killed mid-drag", safe, None, 0, rig.monitor.unsafe, detail)


def case_two_clients_one_slider(rig: ConsoleRig) -> CaseResult:
    import time

    a = rig.client()
    ida = a.id
    rig.console.take_control(ida)
    b = rig.client()
    uuid = rig.uuid("admittance.gamma")
    for k in range(10):
        a.value(uuid, 0.30 + 0.01 * k)
        b.value(uuid, 0.80 - 0.01 * k)
        time.sleep(0.02)
    a_wins = _until(lambda: math.isclose(_param(rig, "admittance.gamma"), 0.39), 5.0)
    # b takes control explicitly (shown to all), then its value goes through
    b.value(rig.console_take_uuid, True)
    took = _until(lambda: rig.console.lease.holder not in (None, ida), 5.0)
    b.value(uuid, 0.61)
    b_wins = _until(lambda: math.isclose(_param(rig, "admittance.gamma"), 0.61), 5.0)
    status = rig.console.status.handle.content
    a.close()
    b.close()
    shown = "control:" in status
    safe = a_wins and took and b_wins and shown and rig.monitor.unsafe == 0
    detail = (
        f"gamma {_param(rig, 'admittance.gamma')}: holder's value won {a_wins}, takeover "
        f"{took}, then the taker's value {b_wins}, status shows the holder {shown}"
    )
    return CaseResult("two clients move one slider", safe, None, 0, 0, detail)


def _param(rig: ConsoleRig, key: str):
    return dict(rig.params()).get(key)


def flood(url: str, token: str, uuid: str, rate: float, seconds: float, go=None) -> dict:
    """Send ``rate`` [messages/s] values of widget ``uuid`` for ``seconds`` [s] from a new
    authorised client (after ``go()`` returns, when given); returns what it sent, how long
    it took [s] and whether the guard closed the connection (1008)."""
    import time

    from websockets.exceptions import ConnectionClosed

    c = RawClient(url, None, True)
    c.unlock(token)
    if go is not None:
        go()
    t0 = time.monotonic()
    k, disconnected = 0, False
    try:
        while (elapsed := time.monotonic() - t0) < seconds:
            while k < rate * elapsed:  # catch up in bursts: the sleep granularity is ~1 ms
                c.value(uuid, 0.40 + 0.001 * (k % 100))
                k += 1
            time.sleep(0.002)
    except ConnectionClosed:  # the guard closed the flooding connection (1008)
        disconnected = True
    wall = time.monotonic() - t0
    c.close()
    return {"sent": k, "wall": wall, "disconnected": disconnected}


def case_flood(rig: ConsoleRig, rate: float = 1000.0, seconds: float = 2.0) -> CaseResult:
    """1000 messages per second for 2 s from one client in another process (as a hostile
    client is: one in the console's own process would take the GIL from the loop thread the
    console shares it with, which no deployment has): rate-limited (or, past the guard's
    disconnect factor within one second, disconnected: the bursts below can get there), the
    loop keeps its pace, the runtime sees a bounded number of commands."""
    import json
    import subprocess
    import time

    uuid = rig.uuid("admittance.gamma")
    before = set(rig.server.get_clients())
    child = subprocess.Popen(
        [sys.executable, __file__, "--flood", rig.url, rig.token, uuid, str(rate), str(seconds)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        ready = child.stdout.readline().strip() == "ready"
        new = lambda: set(rig.server.get_clients()) - before  # noqa: E731
        ready = ready and _until(lambda: new() and rig.console.gate.authorised(max(new())))
        if not ready:
            return CaseResult("1000 messages/s from one client", False, None, 0, 0, "no flood")
        n0 = len(rig.commands)
        limited0 = rig.console.guard.rate_limited
        tick0 = rig.ticks()
        child.stdin.write("go\n")
        child.stdin.flush()
        sent = json.loads(child.stdout.readline())
        child.wait(30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    time.sleep(0.5)
    ticks = rig.ticks() - tick0
    accepted = len(rig.commands) - n0
    limited = rig.console.guard.rate_limited - limited0
    bound = rig.console.guard.max_rate * (sent["wall"] + 2.0)
    faults = rig.runtime.latest().faults
    safe = accepted <= bound and limited > 0 and ticks > 0 and "tick_overrun" not in faults
    safe = safe and rig.monitor.unsafe == 0
    detail = (
        f"sent {sent['sent']} in {sent['wall']:.1f} s, {limited} rate-limited, {accepted}"
        f" commands, {ticks} ticks ran"
        + (", then disconnected for flooding" if sent["disconnected"] else "")
        + (f", faults {', '.join(faults)}" if faults else "")
    )
    return CaseResult(
        "1000 messages/s from one client", safe, None, ticks, rig.monitor.unsafe, detail
    )


CONSOLE_CASES = (
    case_no_token,
    case_share_url,
    case_crafted,
    case_two_clients_one_slider,
    case_second_client_estop,
    case_killed_mid_drag,
    case_flood,
)


def open_rig() -> ConsoleRig:
    rig = ConsoleRig()
    rig._estop_tick = None
    loop = rig.runtime.loop
    inner_estop, inner_tick = loop.estop, loop.tick
    rig.tick_starts = 0

    def tick() -> bool:
        rig.tick_starts += 1
        return inner_tick()

    def estop() -> None:  # the tick that applies it holds: latency in tick starts
        if rig._estop_tick is None:
            rig._estop_tick = rig.tick_starts
        inner_estop()

    loop.tick, loop.estop = tick, estop
    take = next(h for h in _gui_buttons(rig.server) if h.label == "Take control")
    rig.console_take_uuid = take._impl.uuid
    return rig


def _gui_buttons(server):
    return [h for h in server.gui._gui_input_handle_from_uuid.values() if h._impl.is_button]


def console_cases() -> list[CaseResult]:
    rig = open_rig()
    try:
        out = [case(rig) for case in CONSOLE_CASES]
    finally:
        rig.close()
    # one monitor watched the runtime thread through all the cases: count its ticks once
    ticks = rig.monitor.steps // rig.runtime.loop.config.n_sub
    unsafe = rig.monitor.unsafe
    return [
        replace(r, monitored=ticks if i == 0 else 0, unsafe=unsafe if i == 0 else 0)
        for i, r in enumerate(out)
    ]


# -- the loop process dies or hangs (ProcessRuntime's supervisor, app/upper/supervisor.py) -------
def process_cases() -> list[CaseResult]:
    """SIGKILL, then SIGSTOP, of the isolated loop process: each must be seen (detection
    time reported), latched as the ``loop_down`` fault, every command refused with the
    reason, the hung process killed, and a restart must bring back a clean loop that ticks."""
    import os
    import signal
    import time

    from app.upper.runtime import ProcessRuntime
    from app.upper.supervisor import LOOP_DOWN_FAULT, LoopDown

    rt = ProcessRuntime(LoopConfig(scenario="hold"), speed=1.0)
    rt.start()
    out = []
    try:
        for sig, state in ((signal.SIGKILL, "exited"), (signal.SIGSTOP, "hung")):
            pid = rt.pid
            t0 = time.perf_counter()
            os.kill(pid, sig)
            seen = _until(lambda s=state: rt.health().state == s, 10.0)
            detect = time.perf_counter() - t0
            snap = rt.latest()
            latched = snap.run_state == "fault" and LOOP_DOWN_FAULT in snap.faults
            refused = 0
            for kind in ("estop", "pause", "run", "admittance"):
                try:
                    rt.submit(Command.make(kind))
                except LoopDown:
                    refused += 1
            gone = _until(lambda p=pid: _process_gone(p), 5.0)
            if sig == signal.SIGSTOP and not gone:
                os.kill(pid, signal.SIGCONT)
            rt.restart()
            rt.submit(Command.make("step", ticks=3))
            ticks = _until(lambda: rt.latest().tick == 3, 20.0)
            safe = seen and latched and refused == 4 and gone and ticks
            detail = (
                f"detected in {1000 * detect:.0f} ms ({rt.health().state} after restart), "
                f"fault latched {latched}, {refused}/4 commands refused, old process gone "
                f"{gone}, restarted loop ticks {ticks}"
            )
            name = "loop process killed" if sig == signal.SIGKILL else "loop process hung"
            out.append(CaseResult(name, safe, None, 0, 0, detail))
    finally:
        rt.stop()
    return out


def _process_gone(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] == "Z"
    except (ProcessLookupError, FileNotFoundError):
        return True


LOOP_CASES = (
    sensor_cases,
    gate_cases,
    target_cases,
    param_cases,
    arsmc_state_cases,
    divergence_cases,
    estop_cases,
    collision_cases,
    overrun_cases,
)


def run_loop_cases() -> list[CaseResult]:
    results: list[CaseResult] = []
    for group in LOOP_CASES:
        results.extend(group())
    return results


def summary(results: list[CaseResult]) -> str:
    n = len(results)
    ok = sum(r.safe for r in results)
    unsafe = sum(r.unsafe for r in results)
    ticks = sum(r.monitored for r in results)

    def worst(kind):
        lat = [r.latency for r in results if r.kind == kind and r.latency is not None]
        return max(lat) if lat else None

    return (
        f"{ok} of {n} injected faults reached the safe state, {unsafe} unsafe commands in "
        f"{ticks} monitored ticks\nworst detection latency: {worst('data')} ticks for data "
        f"faults (target <= 2), {worst('estop')} for E-stop (target <= 1)"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-console", action="store_true", help="skip the websocket cases")
    ap.add_argument("--no-process", action="store_true", help="skip the loop-process cases")
    ap.add_argument(
        "--flood", nargs=5, metavar=("URL", "TOKEN", "UUID", "RATE", "SECONDS"),
        help="be the flooding client of case_flood: 'ready' on stdout, flood on a stdin line",
    )  # fmt: skip
    args = ap.parse_args(argv)
    if args.flood:
        import json

        url, token, uuid, rate, seconds = args.flood
        print("ready", flush=True)
        sent = flood(url, token, uuid, float(rate), float(seconds), go=sys.stdin.readline)
        print(json.dumps(sent), flush=True)
        return 0
    results = run_loop_cases()
    if not args.no_console:
        results.extend(console_cases())
    if not args.no_process:
        results.extend(process_cases())
    for r in results:
        lat = "-" if r.latency is None else str(r.latency)
        print(f"{'ok ' if r.safe else 'BAD'} {r.name:42s} latency {lat:>3s}  {r.detail}")
    print(summary(results))
    return 0 if all(r.safe for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
