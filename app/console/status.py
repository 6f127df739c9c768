"""The status line: sim time, real-time factor, tick lateness, overruns, phase and faults."""

from __future__ import annotations

import math

_STATE_BADGE = {
    "running": "RUNNING",
    "paused": "paused",
    "estop": "**E-STOP LATCHED** (clear it, then run)",
    "fault": "**FAULT**",
}


def _num(x: float, fmt: str) -> str:
    return format(x, fmt) if isinstance(x, int | float) and math.isfinite(x) else "-"


def recording_text(status) -> str:
    """One line for a snapshot's ``recording`` status (app/sessions/loop_tap.py)."""
    rec = dict(status)
    if not rec:
        return "recording: off"
    state = "stopped" if rec.get("closed") else "**REC**"
    size = rec.get("bytes", 0) / 1e6
    text = f"{state} {rec.get('path', '?')} | {rec.get('duration_s', 0.0):.1f} s | {size:.2f} MB"
    if rec.get("dropped"):
        text += f" | **{rec['dropped']} dropped**"
    return text


def status_markdown(
    snap, console_refusal: str = "", clients: int | None = None, holder: str | None = None
) -> str:
    """Markdown of the operator's status line for Snapshot ``snap``.

    Lateness [ms] is how late each tick started against its deadline: on the embedded
    simulation the runtime's own clock (app/upper/pacing.py); over the link (--robot udp), in
    the loop's process and in the console's thread alike, the arrival of the lower computer's
    State the tick answers (app/link/link_pacer.py), and no overrun is counted there (the link
    line's ``late`` says how many periods went unanswered in time)."""
    state = _STATE_BADGE.get(snap.run_state, snap.run_state)
    lines = [
        f"{state} | scenario **{snap.scenario}** | phase **{snap.docking_phase}**",
        f"sim time {_num(snap.t, '.2f')} s | RTF {_num(snap.real_time_factor, '.2f')} | "
        f"lateness p50 {_num(snap.lateness_p50_ms, '.1f')} / p99 "
        f"{_num(snap.lateness_p99_ms, '.1f')} ms | overruns while running {snap.overruns}",
        "faults: " + (", ".join(snap.faults) if snap.faults else "none"),
    ]
    if snap.recording:
        lines.append(recording_text(snap.recording))
    if snap.last_refusal:
        lines.append(f"runtime refused: {snap.last_refusal}")
    if console_refusal:
        lines.append(f"console refused: {console_refusal}")
    if clients is not None:
        lines.append(f"browsers connected: {clients}")
    if holder is not None:
        lines.append(f"control: **{holder}**" if holder else "control: free")
    return "  \n".join(lines)


class StatusLine:
    """A markdown element kept in step with the newest snapshot (sent only when it changes)."""

    def __init__(self, gui) -> None:
        self.handle = gui.add_markdown("starting ...")

    def update(
        self, snap, console_refusal: str = "", clients: int | None = None, holder=None
    ) -> None:
        text = status_markdown(snap, console_refusal, clients, holder)
        if self.handle.content != text:
            self.handle.content = text
