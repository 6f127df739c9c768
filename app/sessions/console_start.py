"""``stewart-dock console --preset FILE``: the runtime starts with the preset's parameters,
sent as the same Commands the console's panel sends (validated by the loop, ramped in)."""

from __future__ import annotations

from collections.abc import Callable

from app.sessions.loop_tap import RECORD_START
from app.sessions.presets import commands
from app.sessions.session import SessionOptions
from app.upper.messages import Command


def session_runtime_factory(factory: Callable, options: SessionOptions) -> Callable:
    """``factory`` whose runtime gets the preset's commands queued before it starts."""

    def make():
        runtime = factory()
        if options.record is not None:  # first: the preset's commands go in the audit trail
            runtime.submit(
                Command.make(RECORD_START, client="cli --record", path=str(options.record))
            )
        if options.preset is not None:
            for command in commands(options.preset, client="cli --preset"):
                runtime.submit(command)
        return runtime

    return make
