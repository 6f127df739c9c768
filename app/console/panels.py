"""The console's GUI controls: each one checks its value on the server and submits a Command.

Rules (DESIGN.md sections 3 and 6):

- Callbacks only validate and submit; the runtime applies commands at a tick boundary.
- Every callback, and every write of the runtime's values into the widgets (:meth:`sync_soon`),
  runs on viser's event loop, where viser stores a client's value and then awaits the callback
  with no other task in between. Plain ``def`` callbacks would run later on viser's thread
  pool, in any order, reading ``handle.value`` when they get to it: a sync writing the widget
  meanwhile made viser drop the client's next value as unchanged, and the older value won
  (a checkbox sent False then True ended False). On the loop the client's last value wins.
- Setting ``handle.value`` from Python fires ``on_update`` with ``client_id`` None: such
  events are ignored, so reverting a widget or showing the runtime's value never loops.
- A refused value (see :mod:`app.console.specs`) is reported to the client that sent it,
  shown in the status line, and the widget reverts for every browser ``revert_delay`` [s]
  later (at a sync) unless a valid value follows: typing "1.45" into a box sends "1" first,
  which must not snap the box back under the operator's fingers.
- What the widgets show comes from ``Snapshot.params`` (:meth:`ControlPanel.sync`), so all
  browsers see the runtime's state, not one client's widget. An accepted value is *pending*
  until the snapshot reports it; if the runtime does not within ``pending_timeout`` [s]
  (it refused it), the widget reverts to the runtime's value.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from app.console.access import TOKEN_REFUSAL
from app.console.estop_key import ESTOP_KEY, ESTOP_KEY_HELP
from app.console.specs import (
    AXES,
    PARAMS,
    ConsoleInputError,
    Interval,
    ParamSpec,
    check_relations,
    params_view,
    parse_choice,
    same_value,
)
from app.upper.injection import InjectionLimits
from app.upper.messages import WRENCH_PROFILES, Command

BUTTONS = ("run", "pause", "step", "reset", "estop", "clear_estop", "tare", "inject", "release")


def client_name(client_id: int | None) -> str | None:
    """The ``Command.client`` string of a viser client id."""
    return None if client_id is None else f"viser-{client_id}"


class ControlPanel:
    """Builds the GUI tabs' controls and turns browser input into Commands.

    Args:
        server: the viser server.
        submit: ``runtime.submit``.
        authorised: ``authorised(client_id)`` (the access token): may press E-STOP.
        steer_refusal: ``steer_refusal(client_id)``: None when the client may steer (holds the
            control lease), else why not. Default: ``authorised`` alone decides.
        limits: injection limits (component bounds of the injected wrench).
        tabs: a viser tab group to build into (tabs "Run", "Tune", "Inject" are added).
        estop_place: the GUI container (a context manager, e.g. a tab of the docked Live
            panel, app/console/live_panel.py) where E-STOP and its key help are built,
            outside the tabs so they stay in view whatever tab is open (default: here,
            above the tabs).
        clock: monotonic clock [s] for the pending timeout.
    """

    def __init__(
        self,
        server,
        submit: Callable[[Command], None],
        *,
        authorised: Callable[[int], bool] = lambda client_id: True,
        steer_refusal: Callable[[int], str | None] | None = None,
        limits: InjectionLimits | None = None,
        tabs=None,
        estop_place=None,
        pending_timeout: float = 1.0,
        revert_delay: float = 0.6,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.server, self._submit, self._authorised = server, submit, authorised
        self._steer_refusal = steer_refusal
        self.limits = limits or InjectionLimits()
        self.pending_timeout, self._clock = pending_timeout, clock
        self.revert_delay = revert_delay
        self._refused: dict[str, float] = {}  # widget name -> time of its last refusal
        self._lock = threading.RLock()
        self.values: dict[str, object] = {p.key: p.default for p in PARAMS}  # runtime's
        self.pending: dict[str, tuple[object, float]] = {}
        self.widgets: dict[str, object] = {}  # widget name -> handle
        self._widget_param: dict[str, tuple[ParamSpec, int | None]] = {}
        self.local: dict[str, object] = {}  # console-side shared values (inject, step ticks)
        self._local_check: dict[str, Callable[[object], object]] = {}
        # a slider of one component of a local tuple: name -> (local key, index, interval)
        self._local_part: dict[str, tuple[str, int, Interval]] = {}
        self.tuned_axis = 0  # the axis of the "tuned axis" gain sliders (the strip's axis)
        self._tuned: dict[str, tuple[ParamSpec, str]] = {}  # tuned-axis slider -> (spec, label)
        self.buttons: dict[str, object] = {}
        self.last_refusal = ""
        self.refusals = 0
        gui = server.gui
        if estop_place is None:
            self._build_estop()
        else:
            with estop_place:
                self._build_estop()
        tabs = tabs if tabs is not None else gui.add_tab_group()
        with tabs.add_tab("Run"):
            self._build_run()
        with tabs.add_tab("Tune"):
            self._build_tune()
        with tabs.add_tab("Inject"):
            self._build_inject()

    # -- building ----------------------------------------------------------------------
    def _button(self, name: str, label: str, command: Callable[[int], Command], **kw) -> None:
        handle = self.server.gui.add_button(label, **kw)
        self.buttons[name] = handle

        async def on_click(event) -> None:  # on viser's event loop, in arrival order
            self.press(name, event.client_id, command)

        handle.on_click(on_click)

    def _bind(self, name: str, handle) -> None:
        self.widgets[name] = handle

        async def on_update(event) -> None:  # right after viser stored this client's value
            self.receive(name, event.target.value, event.client_id)

        handle.on_update(on_update)

    def _param_widget(self, spec: ParamSpec) -> None:
        gui = self.server.gui
        v = spec.default
        hint = spec.hint or None
        if spec.shape == "choice":
            self._bind(
                spec.key, gui.add_dropdown(spec.label, spec.choices, initial_value=v, hint=hint)
            )
            self._widget_param[spec.key] = (spec, None)
        elif spec.shape == "bool":
            self._bind(spec.key, gui.add_checkbox(spec.label, v, hint=hint))
            self._widget_param[spec.key] = (spec, None)
        elif spec.shape == "scalar" and spec.widget == "slider":
            iv = spec.interval
            lo = iv.lo + spec.step if iv.lo_open else iv.lo
            hi = iv.hi - spec.step if iv.hi_open else iv.hi
            label = f"{spec.label} [{spec.unit}]" if spec.unit else spec.label
            handle = gui.add_slider(label, lo, hi, spec.step, v, hint=hint)
            self._bind(spec.key, handle)
            self._widget_param[spec.key] = (spec, None)
        elif spec.shape == "scalar":
            label = f"{spec.label} [{spec.unit}]" if spec.unit else spec.label
            handle = gui.add_number(label, v, step=spec.step, hint=hint)
            self._bind(spec.key, handle)
            self._widget_param[spec.key] = (spec, None)
        elif spec.shape == "axes":
            for part, (unit, sl) in enumerate(
                ((spec.unit, slice(0, 3)), (spec.unit_rot, slice(3, 6)))
            ):
                name = f"{spec.key}/{part}"
                label = f"{spec.label} {'XYZ' if part == 0 else 'rot'} [{unit}]"
                self._bind(name, gui.add_vector3(label, tuple(v[sl]), step=spec.step, hint=hint))
                self._widget_param[name] = (spec, part)
        elif spec.shape == "mask":
            gui.add_markdown(f"**{spec.label}**")
            for i, axis in enumerate(AXES):
                name = f"{spec.key}/{i}"
                self._bind(name, gui.add_checkbox(f"compliant {axis}", bool(v[i]), hint=hint))
                self._widget_param[name] = (spec, i)

    def _local_widget(self, name: str, handle, check: Callable[[object], object]) -> None:
        self.local[name] = handle.value
        self._local_check[name] = check
        self._bind(name, handle)

    def _build_estop(self) -> None:
        """E-STOP outside the tabs, and the help of its key (app/console/estop_key.py)."""
        self._button(
            "estop",
            "E-STOP",
            lambda c: Command.make("estop", client=c),
            color="red",
            hint=f"latching stop; key: {ESTOP_KEY}",
        )
        self.server.gui.add_markdown(ESTOP_KEY_HELP)

    def _build_run(self) -> None:
        gui = self.server.gui
        self._button("run", "Run", lambda c: Command.make("run", client=c), color="green")
        self._button("pause", "Pause", lambda c: Command.make("pause", client=c))
        ticks = Interval(1, 10000, integer=True)
        self._local_widget(
            "step.ticks",
            gui.add_number("step ticks", 1, min=1, max=10000, step=1),
            lambda v: ticks.parse("step ticks", v),
        )
        self._button(
            "step",
            "Single step",
            lambda c: Command.make("step", client=c, ticks=int(self.local["step.ticks"])),
        )
        self._button("reset", "Reset", lambda c: Command.make("reset", client=c))
        self._button(
            "clear_estop",
            "Clear E-stop",
            lambda c: Command.make("clear_estop", client=c),
            color="orange",
        )
        for key in (
            "scenario.name",
            "controllers.order",
            "controllers.damping",
            "controllers.motion",
        ):
            self._param_widget(self._spec(key))

    def _tuned_label(self, spec: ParamSpec) -> str:
        unit = spec.unit if self.tuned_axis < 3 else spec.unit_rot
        return f"{spec.label} {AXES[self.tuned_axis]} [{unit}]"

    def _build_tuned_axis(self) -> None:
        """Sliders (with their exact number boxes) of M_D, K_Dc, K_Pc of the tuned axis."""
        gui = self.server.gui
        with gui.add_folder("Tuned axis (the strip's axis)"):
            for key in ("admittance.M_D", "admittance.K_Dc", "admittance.K_Pc"):
                spec = self._spec(key)
                iv = spec.interval if self.tuned_axis < 3 else spec.interval_rot
                lo = iv.lo + spec.step if iv.lo_open else iv.lo
                v = float(spec.default[self.tuned_axis])
                name = f"{key}/tuned"
                label = self._tuned_label(spec)
                self._bind(name, gui.add_slider(label, lo, iv.hi, spec.step, v, hint=spec.hint))
                self._widget_param[name] = (spec, "tuned")
                self._tuned[name] = (spec, label)

    def set_tuned_axis(self, axis: int) -> None:
        """Tune ``axis`` (0..5) with the tuned-axis sliders: relabelled, showing its values."""
        if not isinstance(axis, int) or isinstance(axis, bool) or not 0 <= axis < 6:
            raise ValueError(f"axis must be an integer in 0..5, got {axis!r}")
        with self._lock:
            self.tuned_axis = axis
            for name, (spec, _) in self._tuned.items():
                label = self._tuned_label(spec)
                self._tuned[name] = (spec, label)
                self.widgets[name].label = label
                self._show(name)

    def _build_tune(self) -> None:
        gui = self.server.gui
        self._build_tuned_axis()
        groups = (("Admittance (FVDAC)", "admittance"), ("ARSMC", "arsmc"))
        for title, kind in groups:
            with gui.add_folder(title):
                for spec in PARAMS:
                    if spec.kind == kind:
                        self._param_widget(spec)
        with gui.add_folder("Sensing"):
            self._param_widget(self._spec("filter.cutoff_hz"))
            self._param_widget(self._spec("gravity_compensation.enabled"))
            self._button("tare", "Tare", lambda c: Command.make("tare", client=c))

    def _build_inject(self) -> None:
        gui, lim = self.server.gui, self.limits
        f_iv = Interval(-lim.max_force, lim.max_force)
        t_iv = Interval(-lim.max_torque, lim.max_torque)
        self._local_widget(
            "inject.profile",
            gui.add_dropdown(
                "profile",
                WRENCH_PROFILES,
                initial_value="step",
                hint="hold: every slider change is applied at once; the others on Apply",
            ),
            lambda v: parse_choice("profile", v, WRENCH_PROFILES),
        )
        for key, names, unit, iv, step in (
            ("inject.force", ("F_x", "F_y", "F_z"), "N", f_iv, 0.5),
            ("inject.torque", ("T_x", "T_y", "T_z"), "N*m", t_iv, 0.05),
        ):
            self.local[key] = (0.0, 0.0, 0.0)
            for k, label in enumerate(names):
                name = f"{key}/{k}"
                handle = gui.add_slider(f"{label} [{unit}]", iv.lo, iv.hi, step, 0.0)
                self._local_part[name] = (key, k, iv)
                self._bind(name, handle)
        dur = Interval(0.0, 60.0, lo_open=True)
        self._local_widget(
            "inject.duration",
            gui.add_number("duration [s]", 0.5, step=0.1),
            lambda v: dur.parse("duration", v),
        )
        self._button("inject", "Apply wrench", self._inject_command, color="violet")
        self._button("release", "Release", lambda c: Command.make("release", client=c))
        gui.add_markdown(
            "Drag the handle on the end face: the offset pulls the segment like a spring."
        )

    @staticmethod
    def _spec(key: str) -> ParamSpec:
        return next(p for p in PARAMS if p.key == key)

    # -- input ---------------------------------------------------------------------------
    def _inject_command(self, client: str | None) -> Command:
        wrench = tuple(self.local["inject.force"]) + tuple(self.local["inject.torque"])
        return Command.make(
            "inject",
            client=client,
            profile=self.local["inject.profile"],
            wrench=tuple(float(w) for w in wrench),
            duration=float(self.local["inject.duration"]),
        )

    def current(self) -> dict[str, object]:
        """Each parameter's latest value: pending (accepted, not yet applied) else runtime's."""
        with self._lock:
            out = dict(self.values)
            out.update({k: v for k, (v, _) in self.pending.items()})
            return out

    def refuse(self, message: str, client_id: int | None) -> None:
        self.last_refusal = message
        self.refusals += 1
        client = self.server.get_clients().get(client_id) if client_id is not None else None
        if client is not None:
            client.add_notification("Refused", message, color="red", auto_close_seconds=5.0)

    def receive(self, name: str, value, client_id: int | None) -> Command | None:
        """Handle a widget's new ``value`` from ``client_id``; returns the command submitted."""
        if client_id is None:  # set from Python (a revert or a sync): never echo
            return None
        with self._lock:
            try:
                why = self.refusal(client_id)
                if why is not None:
                    raise ConsoleInputError(why)
                if name in self._local_check:
                    self.local[name] = self.check(name, value)
                    self._refused.pop(name, None)
                    return None
                if name in self._local_part:
                    return self._receive_part(name, value, client_id)
                spec, _ = self._widget_param[name]
                current = self.current()
                parsed = self.check(name, value, current)
            except (ConsoleInputError, TypeError, ValueError) as exc:
                self._refused[name] = self._clock()
                if self.revert_delay <= 0.0:
                    self._revert(name)
                self.refuse(str(exc), client_id)
                return None
            self._refused.pop(name, None)
            command = spec.command(parsed, current, client_name(client_id))
            self.pending[spec.key] = (parsed, self._clock())
            self._submit(command)
            return command

    def check(self, name: str, value, current: dict | None = None):
        """The parsed value widget ``name`` would submit for ``value`` (type, range and the
        cross-parameter rules against ``current``, default :meth:`current`); raises
        ConsoleInputError. The guard calls it before viser stores anything."""
        if name in self._local_check:
            return self._local_check[name](value)
        if name in self._local_part:
            _, _, iv = self._local_part[name]
            return iv.parse(self.widgets[name].label, value)
        spec, part = self._widget_param[name]
        current = self.current() if current is None else current
        full = current[spec.key]
        if spec.shape == "axes" and part == "tuned":
            full = list(full)
            full[self.tuned_axis] = value
            value = tuple(full)
        elif spec.shape == "axes":
            if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != 3:
                raise ConsoleInputError(f"{spec.label} must be 3 numbers, got {value!r}")
            full = list(full)
            full[3 * part : 3 * part + 3] = list(value)
            value = tuple(full)
        elif spec.shape == "mask":
            full = list(full)
            full[part] = value
            value = tuple(full)
        parsed = spec.parse(value)
        check_relations(spec.key, parsed, current)
        return parsed

    def _receive_part(self, name: str, value, client_id: int) -> Command | None:
        """One component of a local tuple (an injected force or torque); with the profile
        "hold", the changed wrench is applied at once (a live push), else on Apply."""
        key, k, _ = self._local_part[name]
        parts = list(self.local[key])
        parts[k] = self.check(name, value)
        self.local[key] = tuple(parts)
        self._refused.pop(name, None)
        if self.local["inject.profile"] != "hold":
            return None
        # the loop's "hold" freezes what is applied: a live push applies the new wrench at
        # once and keeps it, which is the loop's "step"
        wrench = tuple(self.local["inject.force"]) + tuple(self.local["inject.torque"])
        command = Command.make(
            "inject", client=client_name(client_id), profile="step", wrench=wrench, duration=0.5
        )
        self._submit(command)
        return command

    def refusal(self, client_id: int, button: str | None = None) -> str | None:
        """Why ``client_id`` may not use a control now; E-STOP needs only the token."""
        if button == "estop" or self._steer_refusal is None:
            return None if self._authorised(client_id) else TOKEN_REFUSAL
        return self._steer_refusal(client_id)

    def press(self, name: str, client_id: int | None, command: Callable) -> Command | None:
        """A button press from ``client_id``; returns the command submitted."""
        if client_id is None:
            return None
        with self._lock:
            why = self.refusal(client_id, name)
            if why is not None:
                self.refuse(why, client_id)
                return None
            cmd = command(client_name(client_id))
            self._submit(cmd)
            return cmd

    # -- output --------------------------------------------------------------------------
    def _show(self, name: str) -> None:
        """Set widget ``name`` to the value it should show (fires on_update with None)."""
        handle = self.widgets[name]
        if name in self.local:
            handle.value = self.local[name]
            return
        if name in self._local_part:
            key, k, _ = self._local_part[name]
            if not same_value(handle.value, self.local[key][k]):
                handle.value = self.local[key][k]
            return
        spec, part = self._widget_param[name]
        v = self.current()[spec.key]
        if spec.shape == "axes" and part == "tuned":
            v = float(v[self.tuned_axis])
        elif spec.shape == "axes":
            v = tuple(float(x) for x in v[3 * part : 3 * part + 3])
        elif spec.shape == "mask":
            v = bool(v[part])
        elif spec.shape == "scalar":
            v = float(v)
        if not same_value(handle.value, v):
            handle.value = v

    def _revert(self, name: str) -> None:
        self._refused.pop(name, None)
        self._show(name)

    def sync_soon(self, snapshot) -> None:
        """:meth:`sync` on viser's event loop (thread-safe; what the console's frame thread
        calls): there it never runs between viser storing a client's value and the callback
        that reads it. Nothing once the server's loop is closed."""
        loop = self.server.get_event_loop()
        if not loop.is_closed():
            loop.call_soon_threadsafe(self.sync, snapshot)

    def sync(self, snapshot) -> None:
        """Show the runtime's parameter values from ``snapshot`` in every widget (call it on
        viser's event loop, see :meth:`sync_soon`, or where no client is connected)."""
        runtime = params_view(snapshot)
        now = self._clock()
        with self._lock:
            for key, value in runtime.items():
                if key not in self.values:
                    continue
                try:
                    self.values[key] = self._spec(key).parse(value)
                except ConsoleInputError:
                    self.values[key] = value  # shown as reported, even if outside our ranges
            for key, (value, t0) in list(self.pending.items()):
                if (key in runtime and same_value(runtime[key], value)) or (
                    now - t0 > self.pending_timeout
                ):
                    del self.pending[key]
            for name, t_refused in list(self._refused.items()):
                if now - t_refused >= self.revert_delay:
                    self._revert(name)
            for name, (spec, _) in self._widget_param.items():
                if spec.key not in self.pending and name not in self._refused:
                    try:
                        self._show(name)
                    except (TypeError, ValueError, IndexError):
                        pass  # a malformed runtime value: keep the widget as it is
