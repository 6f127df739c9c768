"""What a command line asked of a session (``--preset``, ``--record``), and the tap through
which a headless run's loop owner honours it.

The CLI sets the options once (:func:`activate`); :func:`run_tap` is what an experiment's loop
owner (``app.experiments.recording.run_loop``) calls before its first tick: it applies the
preset (the experiment keeps the choices it is about: controllers and compliance mask) and,
with ``--record``, records every tick. The tap only reads the loop; it never edits its
internals.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from app.sessions.presets import Preset, commands

# what an experiment decides itself (table 2 compares damping laws, table 3 controllers, the
# docking run compliance on and off): a preset never overrides these in a headless run
EXPERIMENT_KEEPS = (
    "controllers.order",
    "controllers.damping",
    "controllers.motion",
    "admittance.mask",
)


@dataclass(frozen=True)
class SessionOptions:
    """``preset``: applied at the start of every run; ``record``: MCAP path (or None)."""

    preset: Preset | None = None
    preset_source: str = ""
    record: Path | None = None


_active = SessionOptions()


def activate(options: SessionOptions) -> None:
    """Make ``options`` the ones every following headless run honours."""
    global _active
    if not isinstance(options, SessionOptions):
        raise TypeError(f"expected SessionOptions, got {type(options).__name__}")
    _active = options


def active() -> SessionOptions:
    return _active


def apply_preset_at_start(loop, preset: Preset, skip: tuple[str, ...] = EXPERIMENT_KEEPS) -> None:
    """Apply ``preset`` to a loop that has not ticked yet, through the loop's own command
    validation, and start on its values (no ramp: nothing has moved)."""
    from app.console.specs import params_view
    from app.runtime import snapshot_of

    running = params_view(snapshot_of(loop))
    for command in commands(preset, running, client="cli --preset", skip=skip):
        loop.apply(command)  # raises ValueError: refused, as in the console
    loop.settle_tuning()


class RunTap:
    """Per-run hook of a headless loop owner: ``after_tick(loop)`` each tick, ``close()``."""

    def __init__(self, loop, label: str, options: SessionOptions) -> None:
        self.recorder = None
        if options.preset is not None:
            apply_preset_at_start(loop, options.preset)
        if options.record is not None:
            from app.sessions.recorder import open_run_recording

            self.recorder = open_run_recording(loop, options.record, label, options)

    def after_tick(self, loop) -> None:
        if self.recorder is not None:
            self.recorder.after_tick(loop)

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None


def run_tap(loop, label: str = "run") -> RunTap:
    """The tap of one headless run under the active options."""
    return RunTap(loop, label, _active)
