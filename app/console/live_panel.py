"""The "Live" panel: a viser panel of its own, docked at the left edge, that never scrolls
away: E-STOP and the run state at its top (in view whatever tab of the control panel is open,
and however far that panel is scrolled), then the live strip and the step readout.

The main control panel (status, tabs Run / Tune / Inject / Plots) scrolls as a whole in viser
1.1.1, so anything above its tabs leaves the view once the operator scrolls down a long tab;
a separate docked panel does not.
"""

from __future__ import annotations

import math

from app.console.status import _STATE_BADGE

PANEL_WIDTH_PX = 400


def run_state_line(snap) -> str:
    """One line: the run state, sim time, phase and the faults of ``snap``."""
    state = _STATE_BADGE.get(snap.run_state, snap.run_state)
    t = f"{snap.t:.2f}" if isinstance(snap.t, int | float) and math.isfinite(snap.t) else "-"
    faults = ", ".join(snap.faults) if snap.faults else "none"
    return f"{state} | t {t} s | phase **{snap.docking_phase}** | faults: {faults}"


class LivePanel:
    """The docked panel; build its content inside ``with live.tab:`` (E-STOP first)."""

    def __init__(self, gui, width_px: float = PANEL_WIDTH_PX) -> None:
        self.panel = gui.add_panel()
        self.tab = self.panel.add_tab("Live")
        self.panel.dock_left()
        self.panel.set_width(width_px)
        self._gui = gui
        self.state = None

    def add_state_line(self) -> None:
        """The run-state line (call inside ``with live.tab:``, after the E-STOP)."""
        self.state = self._gui.add_markdown("starting ...")

    def update(self, snap) -> None:
        if self.state is None:
            return
        text = run_state_line(snap)
        if self.state.content != text:
            self.state.content = text
