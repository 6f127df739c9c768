"""The step-response readout beside the strip: the newest result in full, a small table of the
last ones with the gain set each ran under, and the strip's controls (axis, "Pin as
reference", "Clear pin").

The numbers come from the loop (app/upper/step_watch.py, on every tick's record); this module only
formats them in the paper's units and keeps the strip's axis and pin in step with the
operator. The axis chooser and the pin buttons are shared by all browsers, like every other
control, and only the browser holding the control lease may use them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from app.console.specs import AXES, STRIP_AXIS, ConsoleInputError
from app.console.strip import LiveStrip, units

PIN_LABELS = ("Pin as reference", "Clear pin")
TABLE_ROWS = 3  # the last three steps: the Live panel must fit 1000 px without scrolling
_SHOWN = (1000.0,) * 3 + (180.0 / math.pi,) * 3  # m, rad -> mm, deg


def _f(x, fmt: str) -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, fmt)


def readout_markdown(readouts, active=None) -> str:
    """Markdown of the readouts (StepReadout, oldest first) and the open response."""
    lines = []
    if active is not None:
        lines.append(f"recording the step on **{AXES[active[1]]}** from t = {active[0]:.2f} s ...")
    if not readouts:
        lines.append("step readout: inject a step (or release one) to measure the response")
        return "  \n".join(lines)
    r = readouts[-1]
    off, f, _ = units(r.axis)
    s = _SHOWN[r.axis]
    g = dict(r.gains)
    lines += [
        f"**step {r.dq:+.3g} {f} on {AXES[r.axis]}** at t = {r.t_step:.2f} s; "
        f"static dQ/K_P = {_f(r.static * s, '.3g')} {off}",
        f"x_e: rise {_f(r.rise_s, '.3f')} s, overshoot {_f(r.overshoot_pct, '.1f')} %, "
        f"settling {_f(r.settling_s, '.2f')} s, offset {_f(r.offset * s, '+.3f')} {off}",
        f"face: rise {_f(r.face_rise_s, '.3f')} s, overshoot {_f(r.face_overshoot_pct, '.1f')} "
        f"%, settling {_f(r.face_settling_s, '.2f')} s, offset {_f(r.face_offset * s, '+.3f')} "
        f"{off}",
        f"law: {g['order']}, {g['damping']} damping; gains of each step below",
    ]
    table = [
        "| axis | M_D | K_Dc | K_Pc | beta | gamma | rise s | OS % | settle s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in reversed(readouts[-TABLE_ROWS:]):  # newest first
        g = dict(r.gains)
        table.append(
            f"| {AXES[r.axis]} | {g['M_D']:g} | {g['K_Dc']:g} | {g['K_Pc']:g} | {g['beta']:g} | "
            f"{g['gamma']:g} | {_f(r.rise_s, '.3f')} | {_f(r.overshoot_pct, '.1f')} | "
            f"{_f(r.settling_s, '.2f')} |"
        )
    return "  \n".join(lines) + "\n\n" + "\n".join(table)


def newest_step(snap) -> tuple[float, float | None] | None:
    """(t_step, t_end or None while open) of the newest step in ``snap``, or None."""
    if snap.step_active is not None:
        return float(snap.step_active[0]), None
    if snap.step_readouts:
        r = snap.step_readouts[-1]
        return r.t_step, r.t_end
    return None


class ReadoutView:
    """The strip's controls and the readout markdown (build inside the Live panel's tab).

    Args:
        gui: the server's GUI API.
        strip: the LiveStrip it steers.
        refusal: ``refusal(client_id)`` -> None if the client may steer, else why not.
        refuse: ``refuse(message, client_id)`` shows a refusal.
        on_axis: called with the new axis when the strip's axis changes (the Tune tab's
            tuned-axis sliders follow it).
    """

    def __init__(
        self,
        gui,
        strip: LiveStrip,
        refusal: Callable[[int], str | None],
        refuse: Callable[[str, int | None], None],
        on_axis: Callable[[int], None] | None = None,
    ) -> None:
        self.strip, self._refusal, self._refuse = strip, refusal, refuse
        self._on_axis_change = on_axis
        self.axis = gui.add_dropdown(
            STRIP_AXIS.label, AXES, initial_value=AXES[strip.axis], hint=STRIP_AXIS.hint
        )
        self.pin_buttons = gui.add_button_group("reference", PIN_LABELS)
        self.text = gui.add_markdown(readout_markdown(()))
        self._newest = None
        self.axis.on_update(self._on_axis)
        self.pin_buttons.on_click(self._on_pin)

    def _allowed(self, client_id) -> bool:
        if client_id is None:
            return False  # set from Python: the strip already follows
        why = self._refusal(client_id)
        if why is not None:
            self._refuse(why, client_id)
        return why is None

    async def _on_axis(self, event) -> None:  # on viser's event loop, in arrival order
        if event.client_id is None:
            return
        try:
            if not self._allowed(event.client_id):
                raise ConsoleInputError("")
            axis = AXES.index(STRIP_AXIS.parse(event.target.value))
        except ConsoleInputError as exc:
            if str(exc):
                self._refuse(str(exc), event.client_id)
            self.axis.value = AXES[self.strip.axis]  # show the strip's axis again
            return
        self._set_axis(axis)

    def _set_axis(self, axis: int) -> None:
        self.strip.set_axis(axis)
        if self._on_axis_change is not None:
            self._on_axis_change(axis)

    def follow(self, axis: int | None) -> None:
        """Show ``axis`` (what the operator tunes or pushes now); None keeps the axis."""
        if axis is None or axis == self.strip.axis:
            return
        self._set_axis(axis)
        self.axis.value = AXES[axis]

    async def _on_pin(self, event) -> None:
        if not self._allowed(event.client_id):
            return
        if event.target.value == PIN_LABELS[0]:
            self.pin()
        elif event.target.value == PIN_LABELS[1]:
            self.strip.unpin()

    def pin(self) -> bool:
        """Pin the newest step response of the strip's axis; False if there is none yet."""
        if self._newest is None:
            return False
        t_step, _ = self._newest
        return self.strip.pin(t_step, f"pinned {AXES[self.strip.axis]} @ {t_step:.2f} s")

    def update(self, snap) -> None:
        """The newest step for the strip's alignment, and the readout text."""
        self._newest = newest_step(snap)
        self.strip.step_t = None if self._newest is None else self._newest[0]
        text = readout_markdown(snap.step_readouts, snap.step_active)
        if self.text.content != text:
            self.text.content = text
