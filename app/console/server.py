"""The console process: a viser server on a loopback port, the Console frame loop, the token.

``run_console`` is what ``stewart-dock console`` calls (blocking); ``build_console`` wires a
Console onto an existing server and runtime (non-blocking, for tests). The console only talks
to the runtime through :class:`RuntimeLike` (commands in, immutable snapshots out), so the
runtime may live in this process or behind a proxy to another one.

Security (app/console/access.py): viser has no authentication and would bind 0.0.0.0. We bind
127.0.0.1 by default; with an access token (given, or generated when binding a non-loopback
host) a browser that has not entered it in its own "Access" box receives no state and changes
nothing. One authorised browser holds the control lease and steers, the others watch (E-STOP
works from any of them); "Take control" moves the lease, shown to all. Share URLs are refused.
"""

from __future__ import annotations

import functools
import ipaddress
import secrets
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from app.console.access import (
    TOKEN_REFUSAL,
    ControlLease,
    TokenGate,
    check_token,
    guard_server,
    token_url,
)
from app.console.docking_view import DockingView
from app.console.estop_key import install_estop_key
from app.console.link_view import LinkLine
from app.console.live_panel import LivePanel
from app.console.loop_view import LoopView
from app.console.panels import ControlPanel, client_name
from app.console.plots import LivePlots
from app.console.pool import POOL_WORKERS, warm_pool
from app.console.readout import ReadoutView
from app.console.scene import ConsoleScene, wxyz_to_matrix
from app.console.sessions_panel import PresetPanel, RecordPanel
from app.console.specs import DragSpring
from app.console.status import StatusLine
from app.console.strip import LiveStrip, followed_axis
from app.sessions.replay import ReplayRuntime
from app.upper.heap import HeapKeeper
from app.upper.messages import Command, Snapshot
from app.upper.supervisor import LoopDown
from robot.geometry import StewartGeometry
from robot.kinematics import pose_to_matrix

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080


@runtime_checkable
class RuntimeLike(Protocol):
    """What the console needs of the runtime loop (app/upper/runtime.py)."""

    geometry: StewartGeometry

    def submit(self, cmd: Command) -> None:
        """Queue a command (thread-safe); refusals come back in a later Snapshot."""

    def latest(self) -> Snapshot:
        """The newest immutable snapshot."""

    def fixed_face_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(p [m], R) of the fixed segment's mating face in the world."""

    def start(self) -> None: ...

    def stop(self) -> None: ...


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Console:
    """The operator console on ``server`` for ``runtime``; ``start()`` runs its frame loop.

    Each frame (``frame_hz``) reads ``runtime.latest()`` and updates the 3D scene inside
    ``server.atomic()``; the charts refresh at ``plot_hz``, the status line and the widgets'
    runtime values at ``sync_hz``.
    """

    def __init__(
        self,
        server,
        runtime: RuntimeLike,
        *,
        token: str | None = None,
        environment_map: bool = True,
        frame_hz: float = 25.0,
        plot_hz: float = 10.0,
        sync_hz: float = 5.0,
        drag: DragSpring | None = None,
        preset_dir: str | Path = "presets",
        record_dir: str | Path = "recordings",
    ) -> None:
        self.server, self.runtime = server, runtime
        self.drag_spring = drag or DragSpring()
        self.frame_period = 1.0 / frame_hz
        self._every_plot = max(1, round(frame_hz / plot_hz))
        self._every_sync = max(1, round(frame_hz / sync_hz))
        self.gate = TokenGate(server, token)
        self.guard = guard_server(server, self.gate)
        self.lease = ControlLease(self._lease_changed)
        if not environment_map:  # the HDR map freezes software WebGL (SwiftShader) 10-12 s
            server.scene.configure_environment_map(None)
        server.initial_camera.position = (1.9, -1.5, 1.6)
        server.initial_camera.look_at = (0.0, 0.35, 0.75)
        gui = server.gui
        gui.configure_theme(control_width="large")
        self.status = StatusLine(gui)
        self.link_line = LinkLine(gui)  # app/console/link_view.py: the lower computer's link
        install_estop_key(server)  # Esc presses E-STOP (app/console/estop_key.py)
        take = gui.add_button("Take control", hint="steer from this browser; the others watch")
        self.take_button = take

        async def on_take(event) -> None:  # on viser's event loop: before the next message
            self.take_control(event.client_id)

        take.on_click(on_take)
        tabs = gui.add_tab_group()
        self.live = LivePanel(gui)
        self.readout: ReadoutView | None = None
        self.panel = ControlPanel(
            server,
            self._submit,  # self.submit, the strip following the axis worked on
            authorised=self.gate.authorised,
            steer_refusal=self.steer_refusal,
            tabs=tabs,
            estop_place=self.live.tab,  # E-STOP in the docked Live panel: always in view
        )
        # the guard only checks (a free lease is taken by the first control actually used)
        self.guard.may_steer = lambda cid: self.lease.holder in (None, cid)
        estop_uuid = self.panel.buttons["estop"]._impl.uuid
        self.guard.open_uuids = frozenset((take._impl.uuid, estop_uuid))
        self.guard.estop_uuids = frozenset((estop_uuid,))
        self.guard.value_checks = {
            h._impl.uuid: functools.partial(self.panel.check, name)
            for name, h in self.panel.widgets.items()
        }
        self.guard.on_value_refused = lambda cid, why: self.panel.refuse(why, cid)
        self.guard.on_estop = lambda cid: self.panel.press(
            "estop", cid, lambda c: Command.make("estop", client=c)
        )
        self.guard.revert_delay = self.panel.revert_delay
        self.loop_view = LoopView(
            gui, runtime, self.steer_refusal, self._notify, self._notify_authorised
        )
        with tabs.add_tab("Plots"):
            self.plots = LivePlots(gui)
        with self.live.tab:
            self.live.add_state_line()
            self.strip = LiveStrip(gui)
            self.readout = ReadoutView(
                gui,
                self.strip,
                self.panel.refusal,
                self.panel.refuse,
                on_axis=self.panel.set_tuned_axis,  # the Tune tab's axis sliders follow it
            )
            self.docking = DockingView(gui, runtime.fixed_face_pose())
        # a camera preset moves only the pressing browser's own camera: watchers may use it
        self.guard.open_uuids |= {self.docking.buttons._impl.uuid}
        with tabs.add_tab("Session"):  # presets and recording (app/console/sessions_panel.py)
            self.presets = PresetPanel(
                server,
                self.submit,
                runtime.latest,
                steer_refusal=self.steer_refusal,
                preset_dir=Path(preset_dir),
            )
            self.recording = RecordPanel(
                server, self.submit, steer_refusal=self.steer_refusal, record_dir=record_dir
            )
        self.scene = ConsoleScene(server, runtime.geometry, runtime.fixed_face_pose())
        self._drag_client: int | None = None
        self._drag_lock = threading.Lock()
        self.scene.drag_handle.on_update(self._on_drag)
        self.guard.drag_names = frozenset((self.scene.drag_handle.name,))
        self._injected_by: set[str] = set()  # clients whose injected wrench may still act
        server.on_client_disconnect(self._on_disconnect)
        server.on_client_connect(self._on_connect)
        # app/upper/heap.py: what a closed connection leaves in reference cycles is collected at the
        # next upkeep; counted for every connection, also one that never became a full client
        self.heap = HeapKeeper()
        server._websock_server.on_client_disconnect(self.heap.note_disconnect)
        self.replay = None  # the replay controls when the runtime plays a recording
        if isinstance(runtime, ReplayRuntime):
            from app.console.replay_panel import ReplayPanel

            self.replay = ReplayPanel(self, runtime)
        self._frame = 0
        self._last_snapshot: Snapshot | None = None
        self._fixed_key = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frame_errors = 0
        self.part_errors: Counter[str] = Counter()  # frame parts that raised, by part
        self._shown_state = None  # (run_state, faults, health) the status line shows

    # -- commands to the runtime -----------------------------------------------------------
    def submit(self, command: Command) -> bool:
        """``runtime.submit`` for the console's controls; False when the loop is down: the
        sender is told why, and an E-STOP that no loop receives is announced to everyone.
        The command carries who held the control lease when it was sent (the audit trail of a
        recording, app/sessions/loop_tap.py)."""
        try:
            self.runtime.submit(self._stamped(command))
        except LoopDown as exc:
            if command.kind == "estop":
                self.loop_view.estop_undelivered(str(exc))
            cid = self._client_id(command.client)
            if cid is not None:
                self.panel.refuse(str(exc), cid)
            else:
                self.panel.last_refusal = str(exc)
            return False
        if command.kind == "inject" and command.client is not None:
            self._injected_by.add(command.client)
        return True

    def _stamped(self, command: Command) -> Command:
        holder = client_name(self.lease.holder)
        return replace(command, holder=holder) if holder else command

    def _client_id(self, name: str | None) -> int | None:
        for cid in self.server.get_clients():
            if client_name(cid) == name:
                return cid
        return None

    def _notify(self, client_id: int, title: str, body: str, color: str = "red") -> None:
        client = self.server.get_clients().get(client_id)
        if client is not None:
            client.add_notification(title, body, color=color, auto_close_seconds=5.0)

    def _notify_authorised(self, title: str, body: str) -> None:
        """A red notice that stays until closed, to every authorised browser."""
        for client in list(self.server.get_clients().values()):
            try:
                if self.gate.authorised(client.client_id):
                    client.add_notification(title, body, color="red", auto_close_seconds=None)
            except Exception:  # one closing connection must not stop the others' notice
                self.part_errors["notify"] += 1

    # -- access and the control lease ---------------------------------------------------
    def steer_refusal(self, client_id: int | None) -> str | None:
        """Why ``client_id`` may not steer now (None: it may; a free lease is taken)."""
        if client_id is None or not self.gate.authorised(client_id):
            return TOKEN_REFUSAL
        if not self.lease.claim(client_id):
            holder = client_name(self.lease.holder)
            return f"{holder} holds control: press 'Take control' to take it over"
        return None

    def take_control(self, client_id: int | None) -> bool:
        """The explicit takeover by ``client_id`` (an authorised client)."""
        if client_id is None or not self.gate.authorised(client_id):
            return False
        self.lease.take(client_id)
        return True

    def _lease_changed(self, old: int | None, new: int | None) -> None:
        """Every wrench the old holder applied ends with its lease (disconnect or takeover):
        its drag, and an injected wrench it started, ramp to zero."""
        with self._drag_lock:  # the old holder's drag ends with its lease
            if self._drag_client is not None and self._drag_client != new:
                self._end_drag()
        name = client_name(old)
        if old is not None and old != new and name in self._injected_by:
            self._injected_by.discard(name)
            try:
                self.runtime.submit(Command.make("release", client=name))
            except LoopDown:
                pass  # no loop: nothing acts
        text = f"{client_name(new)} has control" if new is not None else "nobody has control"
        for client in list(self.server.get_clients().values()):
            try:
                if self.gate.authorised(client.client_id):
                    client.add_notification("Control", text, auto_close_seconds=3.0)
            except Exception:  # one closing connection must not stop the others' notice
                self.part_errors["notify"] += 1

    def _on_connect(self, client) -> None:
        client.gui.add_markdown(f"this browser: **{client_name(client.client_id)}**", order=-50)

    def _submit(self, cmd: Command) -> None:
        """A panel's command to the runtime; the strip follows the axis it works on."""
        if self.readout is not None:
            self.readout.follow(followed_axis(cmd, self.panel.values))
        self.submit(cmd)

    # -- the hand-drag spring ------------------------------------------------------------
    async def _on_drag(self, event) -> None:
        """Transform-controls lifecycle (async: runs in order on viser's event loop)."""
        cid = event.client_id
        if cid is None or self.steer_refusal(cid) is not None:
            return
        with self._drag_lock:
            if event.phase == "end":
                if self._drag_client == cid:
                    self._end_drag()
                return
            if self._drag_client not in (None, cid):
                return  # someone else holds the handle
            self._drag_client = cid
            self.scene.dragging = True

    def _end_drag(self) -> None:
        cid = self._drag_client
        self._drag_client = None
        self.scene.dragging = False
        try:
            self.runtime.submit(
                self._stamped(
                    Command.make("drag", client=client_name(cid), wrench=(0.0,) * 6, active=False)
                )
            )
        except LoopDown:
            pass  # no loop: nothing acts

    def _on_disconnect(self, client) -> None:
        with self._drag_lock:
            if self._drag_client == client.client_id:
                self._end_drag()  # its injected wrench ramps to zero
        self.lease.release(client.client_id)
        self.docking.forget(client.client_id)

    def _drag_pull(self, snap: Snapshot) -> None:
        with self._drag_lock:
            cid = self._drag_client
            if cid is None:
                return
            face = np.asarray(snap.face_pose, dtype=float)
            if not np.all(np.isfinite(face)):
                return
            p_face, R_face = pose_to_matrix(face)
            handle = self.scene.drag_handle
            try:
                wrench = self.drag_spring.pull(
                    handle.position, wxyz_to_matrix(handle.wxyz), p_face, R_face
                )
                if not np.all(np.isfinite(wrench)):
                    raise ValueError(f"the drag pull is not finite: {wrench}")
            except (ValueError, ArithmeticError, np.linalg.LinAlgError):
                self.part_errors["drag"] += 1
                self._end_drag()  # one client's bad handle ends its drag, never the frame
                return
        try:
            self.runtime.submit(
                self._stamped(
                    Command.make("drag", client=client_name(cid), wrench=wrench, active=True)
                )
            )
        except LoopDown:
            pass  # the status line and the banner say so

    # -- frames --------------------------------------------------------------------------
    def update(self, snap: Snapshot | None = None) -> None:
        """One console frame from ``snap`` (default: ``runtime.latest()``).

        Its parts run in this order, each on its own: the status line (and the loop's health)
        first, then the widgets' sync, the scene, the plots, the drag pull. One that raises
        is counted in ``part_errors`` and the others still run."""
        snap = self.runtime.latest() if snap is None else snap
        self._frame += 1
        new = snap is not self._last_snapshot
        self._last_snapshot = snap
        self._part("status", self._status_part, snap)
        self._part("sync", self._sync_part, snap)
        self._part("scene", self._scene_part, snap, new)
        self._part("plots", self._plots_part, snap, new)
        self._part("docking", self._docking_part, snap)
        self._part("readout", self._readout_part, snap)
        self._part("session", self._session_part, snap)
        self._part("drag", self._drag_pull, snap)  # every frame while dragging, even paused

    def _part(self, name: str, part: Callable, *args) -> None:
        try:
            part(*args)
        except Exception:  # a console frame must never take the runtime down
            self.part_errors[name] += 1
            self.frame_errors += 1
            if self.frame_errors <= 3:
                traceback.print_exc()

    def _status_part(self, snap: Snapshot) -> None:
        """At ``sync_hz``, and at once in the frame where the run state, the faults or the
        loop's health change (an E-STOP shows in the next frame, not at the next sync)."""
        health = self.loop_view.health()
        shown = (snap.run_state, snap.faults, None if health is None else health.state)
        if self._frame % self._every_sync != 0 and shown == self._shown_state:
            return
        self._shown_state = shown
        self.status.update(
            snap,
            self.panel.last_refusal,
            len(self.server.get_clients()),
            holder=client_name(self.lease.holder) or "",
        )
        self.live.update(snap)
        self.link_line.update(None if self.replay is not None else snap.link)
        self.loop_view.update(self.guard.summary())

    def _sync_part(self, snap: Snapshot) -> None:
        if self._frame % self._every_sync == 0:
            self.panel.sync_soon(snap)  # on viser's event loop (app/console/panels.py)

    def _scene_part(self, snap: Snapshot, new: bool) -> None:
        fixed_key = (snap.scenario, snap.tick == 0)
        if fixed_key != self._fixed_key:  # the fixed face can move with a scenario or reset
            self._fixed_key = fixed_key
            self.scene.set_fixed_face(*self.runtime.fixed_face_pose())
            self.docking.set_fixed_face(*self.runtime.fixed_face_pose())
        if new:
            with self.server.atomic():
                self.scene.update(snap)
        if self._frame % self._every_plot == 0:
            self.scene.flush_paths()

    def _plots_part(self, snap: Snapshot, new: bool) -> None:
        if new:
            self.plots.sample(snap)
            self.strip.sample(snap)
        if self._frame % self._every_plot == 0:
            self.plots.refresh()
            self.strip.refresh()

    def _docking_part(self, snap: Snapshot) -> None:
        if self._frame % self._every_plot == 0:
            self.docking.update(snap, self.server.get_clients())  # and the following cameras

    def _readout_part(self, snap: Snapshot) -> None:
        if self._frame % self._every_sync == 0:
            self.readout.update(snap)

    def _session_part(self, snap: Snapshot) -> None:
        if self._frame % self._every_sync == 0:
            self.recording.show(snap)
            if self.replay is not None:
                self.replay.sync()

    def _loop(self) -> None:
        next_t = time.perf_counter()
        while not self._stop.is_set():
            self._part("heap", self.heap.maintain, time.perf_counter())  # every period_s
            self._part("frame", self.update)  # latest() itself may raise
            next_t += self.frame_period
            delay = next_t - time.perf_counter()
            if delay < 0.0:
                next_t = time.perf_counter()  # late: skip, never burst
            self._stop.wait(max(delay, 0.0))

    def start(self) -> Console:
        """Start the frame loop; first size viser's callback pool (app/console/pool.py) and
        freeze the objects alive now out of the garbage collector's way (app/upper/heap.py)."""
        if self._thread is None:
            warm_pool(self.server._thread_executor, POOL_WORKERS)
            self.heap.start()
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="console-frames", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.heap.stop()


def make_server(host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *, verbose: bool = False):
    """A viser server bound to ``host``:``port`` (port 0: any free port; see ``get_port()``)."""
    import viser

    if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
        raise ValueError(f"port must be an integer in [0, 65535], got {port!r}")
    return viser.ViserServer(host=host, port=port, label="stewart-dock", verbose=verbose)


def build_console(
    server,
    runtime: RuntimeLike,
    *,
    token: str | None = None,
    environment_map: bool = True,
    start: bool = True,
    **kwargs,
) -> Console:
    """A Console for ``runtime`` on ``server``; its frame loop is started unless ``start=False``."""
    console = Console(server, runtime, token=token, environment_map=environment_map, **kwargs)
    return console.start() if start else console


def run_console(
    host: str,
    port: int,
    token: str | None,
    runtime_factory: Callable[[], RuntimeLike],
    *,
    environment_map: bool = True,
    stop_event: threading.Event | None = None,
    **console_kwargs,
) -> None:
    """Serve the console on ``host``:``port`` until Ctrl-C (or ``stop_event``); blocking.

    A non-loopback ``host`` without a token gets a generated one, printed with the URL.
    """
    if token is None and not is_loopback(host):
        token = secrets.token_urlsafe(12)
    check_token(token)  # before anything binds: a bad token ends with this message only
    wait = stop_event or threading.Event()
    restore = _stop_on_signals(wait)
    server = make_server(host, port)
    runtime = None
    console = None
    try:
        runtime = runtime_factory()
        runtime.start()
        console = build_console(
            server, runtime, token=token, environment_map=environment_map, **console_kwargs
        )
        bound = server.get_port()
        shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
        print(f"stewart-dock console: {token_url(shown, bound, token)}", flush=True)
        if bound != port and port != 0:
            print(f"(port {port} was busy; viser took {bound})", flush=True)
        if token is not None:
            print(
                f"(or open http://{shown}:{bound}/ and enter the access token {token})", flush=True
            )
        while not wait.wait(0.2):
            pass
    except KeyboardInterrupt:
        pass
    finally:  # SIGTERM, SIGHUP, Ctrl-C or a crash above: the loop (and its process) end too
        try:
            if console is not None:
                console.stop()
        finally:
            if runtime is not None:
                runtime.stop()
            server.stop()
            restore()


def _stop_on_signals(event: threading.Event) -> Callable[[], None]:
    """SIGTERM and SIGHUP set ``event`` (run_console then shuts down as after Ctrl-C) instead
    of ending the process at once, which left the loop process orphaned. Returns the undo.
    Only the main thread may set handlers: elsewhere (tests) nothing changes."""
    import signal

    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        previous[sig] = signal.signal(sig, lambda signum, frame: event.set())

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    return restore
