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


# the admittance-step experiment decides these itself (its --order, --damping, --alpha-form)
STEP_KEEPS = ("order", "damping", "alpha_form", "mask")


def session_admittance(params):
    """``params`` (AdmittanceParams) with the active preset's admittance gains, for a run of
    the admittance law alone (no loop to tap): M_D, K_Dc, K_Pc, beta, gamma, force scale."""
    from app.upper.tuning import merged_admittance

    preset = _active.preset
    if preset is None:
        return params
    gains = {
        key.split(".", 1)[1]: value
        for key, value in preset.values
        if key.startswith("admittance.") and key.split(".", 1)[1] not in STEP_KEEPS
    }
    return merged_admittance(params, gains)


def apply_preset_at_start(loop, preset: Preset, skip: tuple[str, ...] = EXPERIMENT_KEEPS) -> None:
    """Apply ``preset`` to a loop that has not ticked yet, through the loop's own command
    validation, and start on its values (no ramp: nothing has moved)."""
    from app.console.specs import params_view
    from app.upper.runtime import snapshot_of

    running = params_view(snapshot_of(loop))
    for command in commands(preset, running, client="cli --preset", skip=skip):
        if loop.command_tap is None:  # raises ValueError: refused, as in the console
            loop.apply(command)
        else:  # through the audit trail of a recording
            loop.command_tap(loop, command, loop.apply)
    loop.settle_tuning()


_runs_recorded = [0]  # runs recorded in this process (an experiment may run several)


def run_record_path(base: Path, index: int) -> Path:
    """The file of the ``index``-th run (0: ``base`` itself, then ``<stem>-2.mcap``, ...)."""
    return base if index == 0 else base.with_name(f"{base.stem}-{index + 1}{base.suffix}")


class RunTap:
    """Per-run hook of a headless loop owner: ``after_tick(loop)`` each tick, ``close()``."""

    def __init__(self, loop, label: str, options: SessionOptions) -> None:
        from app.sessions.loop_tap import SessionTap

        self.session = None
        if options.record is not None:  # first, so the preset's commands are in the trail
            self.session = SessionTap(label=label)
            path = run_record_path(options.record, _runs_recorded[0])
            _runs_recorded[0] += 1
            self.session.start(loop, path, "cli --record", {"preset": options.preset_source})
        if options.preset is not None:
            apply_preset_at_start(loop, options.preset)

    def after_tick(self, loop) -> None:
        if self.session is not None:
            self.session.after_tick(loop)

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None


def run_tap(loop, label: str = "run") -> RunTap:
    """The tap of one headless run under the active options."""
    return RunTap(loop, label, _active)
