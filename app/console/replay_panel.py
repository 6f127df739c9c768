"""The console's replay controls (``stewart-dock console --replay PATH.mcap``): a timeline
slider to scrub, play/pause at 0.25x, 1x or 4x, a compare chart overlaying a second recording
(``--compare``), and every control that would move the robot disabled with the reason.

After a scrub the live plots are refilled with the window before the new instant (through
their own ``sample``), so they show the recording, not a gap.
"""

from __future__ import annotations

import numpy as np

from app.sessions.replay import RATES, REPLAY_REFUSAL, ReplayRuntime

# what the compare chart can overlay: label -> (tick field, component, scale, unit)
COMPARE_SIGNALS = {
    "x_e Z [mm]": ("x_e", 2, 1e3),
    "x_e X [mm]": ("x_e", 0, 1e3),
    "alpha X [-]": ("alpha", 0, 1.0),
    "alpha Z [-]": ("alpha", 2, 1.0),
    "end-face force Z [N]": ("wrench_face", 2, 1.0),
    "end-face force X [N]": ("wrench_face", 0, 1.0),
    "face Z [mm]": ("face_actual", 2, 1e3),
    "leg 1 force [N]": ("leg_forces", 0, 1.0),
}
_RATE_LABELS = {f"{r:g}x": r for r in RATES}


def _series(ticks: list[dict], field: str, k: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([m["t"] for m in ticks], dtype=float)
    y = np.array([np.nan if m[field][k] is None else m[field][k] for m in ticks], float) * scale
    return t, y


class ReplayPanel:
    """Timeline, play/pause, rate and compare for a console on a :class:`ReplayRuntime`."""

    def __init__(self, console, runtime: ReplayRuntime, window: float = 10.0) -> None:
        from viser import uplot

        self.console, self.runtime, self.window = console, runtime, window
        gui = console.server.gui
        src = runtime.source
        self._ago = np.linspace(-window, 0.0, 201)
        with gui.add_folder("Replay", order=-10):
            gui.add_markdown(
                f"**Replay** of `{src.path.name}` ({src.t_last - src.t_first:.1f} s of sim time"
                f"{'' if src.finished else ', unfinished file'}): {REPLAY_REFUSAL}."
            )
            self.timeline = gui.add_slider("time [s]", src.t_first, src.t_last, 0.005, src.t_first)
            self.play_button = gui.add_button("Play")
            self.rate = gui.add_dropdown("speed", tuple(_RATE_LABELS), initial_value="1x")
            self.compare_plot = None
            if runtime.compare is not None:
                self.signal = gui.add_dropdown(
                    "compare signal", tuple(COMPARE_SIGNALS), initial_value="x_e Z [mm]"
                )
                self.compare_plot = gui.add_uplot(
                    (self._ago, np.zeros_like(self._ago), np.zeros_like(self._ago)),
                    (
                        uplot.Series(label="s ago"),
                        uplot.Series(label=src.path.stem, stroke="#4363d8", width=1.5),
                        uplot.Series(label=runtime.compare.path.stem, stroke="#e6194b", width=1.5),
                    ),
                    title="compare (same sim time)",
                    scales={"x": uplot.Scale(time=False, auto=False, range=(-window, 0.0))},
                    aspect=2.0,
                    legend=uplot.Legend(show=True),
                )
        self.disabled = self._disable_controls()

        async def on_time(event) -> None:
            if event.client_id is not None:  # our own writes come with None
                self.scrub(float(event.target.value))

        async def on_play(event) -> None:
            self.toggle()

        async def on_rate(event) -> None:
            if event.client_id is not None and event.target.value in _RATE_LABELS:
                runtime.set_rate(_RATE_LABELS[event.target.value])

        self.timeline.on_update(on_time)
        self.play_button.on_click(on_play)
        self.rate.on_update(on_rate)

    def _disable_controls(self) -> list:
        """Every control that would move the robot or change the loop, disabled."""
        c = self.console
        handles = list(c.panel.widgets.values()) + list(c.panel.buttons.values())
        handles += [c.presets.compare_button, c.presets.apply_button]
        handles += [c.recording.record_button, c.recording.stop_button]
        for h in handles:
            h.disabled = True
        c.scene.drag_handle.visible = False
        return handles

    def toggle(self) -> None:
        if self.runtime.playing:
            self.runtime.pause()
            self.play_button.label = "Play"
        else:
            self.runtime.play()
            self.play_button.label = "Pause"

    def scrub(self, t: float) -> float:
        """Jump to sim time ``t`` and refill the plots with the window before it."""
        t = self.runtime.seek(t)
        plots = self.console.plots
        plots.history.clear()
        every = max(1, round(self.window / 0.005 / plots.history.capacity * 2))
        for m in self.runtime.source.window(t - self.window, t, every):
            plots.sample(self.runtime.snapshot(m))
        plots.sample(self.runtime.latest())  # and the instant itself
        return t

    def sync(self) -> None:
        """Each console sync: the timeline follows play; the compare chart follows it."""
        t = self.runtime.position()
        if self.runtime.playing:
            if abs(self.timeline.value - t) > 1e-9:
                self.timeline.value = round(t / 0.005) * 0.005
        elif self.play_button.label != "Play":
            self.play_button.label = "Play"
        if self.compare_plot is not None:
            self.compare_plot.data = self.compare_data(t)

    def compare_data(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Both recordings' chosen signal over the last ``window`` s, on the same sim time."""
        field, k, scale = COMPARE_SIGNALS.get(self.signal.value, COMPARE_SIGNALS["x_e Z [mm]"])
        grid = t + self._ago
        out = [self._ago]
        for src in (self.runtime.source, self.runtime.compare):
            ticks = src.window(t - self.window, t, 10)
            if ticks and ticks[-1]["t"] < t:
                ticks.append(src.at(t))  # up to the instant itself
            if len(ticks) < 2:
                out.append(np.full_like(grid, np.nan))
                continue
            ts, y = _series(ticks, field, k, scale)
            y_grid = np.interp(grid, ts, y, left=np.nan, right=np.nan)
            out.append(y_grid)
        return tuple(out)
