"""``stewart-dock console --replay PATH [--compare PATH]``: the runtime factory that plays."""

from __future__ import annotations

import sys
from collections.abc import Callable

from app.sessions.reading import RecordingReadError
from app.sessions.replay import ReplayRuntime


def replay_factory(replay: str | None, compare: str | None) -> Callable | None:
    """A factory of the ReplayRuntime, or None (message printed) when the files are refused."""
    if not replay:
        print("refused: --compare needs --replay PATH.mcap", file=sys.stderr)
        return None
    try:
        runtime = ReplayRuntime(replay, compare)
    except RecordingReadError as exc:
        print(f"refused: {exc}", file=sys.stderr)
        return None
    return lambda: runtime
