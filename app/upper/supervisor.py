"""Whether the loop is alive: the heartbeat watchdog and the latched verdict both runtimes
(app/upper/runtime.py, a thread or a child process) give the console.

The loop owner numbers every cycle in ``Snapshot.heartbeat`` (paused cycles too). The
supervisor declares the loop

- ``exited`` when its thread or process ended (a process: its exit code or signal),
- ``hung`` when no new heartbeat arrived for ``hang_after_s``,

and latches that verdict until a restart: every command is then refused with
:class:`LoopDown`, whose message says why, and the newest snapshot reports the fault
(:func:`down_snapshot`), so the operator sees it. A hung process is killed when it is found
hung: a loop that wakes up later must not act on commands nobody saw it take.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from app.upper.messages import Snapshot

LOOP_DOWN_FAULT = "loop_down"
RESTART_HINT = "press 'Restart loop' to start a clean one"


class LoopDown(RuntimeError):
    """The loop cannot take commands: it exited, hung, or is restarting."""


@dataclass(frozen=True)
class SupervisorPolicy:
    """Attributes:
    hang_after_s: no new heartbeat for this long means hung [s] (the loop beats every
        control period, 5 ms; the default leaves room for a shared 2-core machine).
    poll_s: how often the supervisor looks [s].
    start_timeout_s: longest wait for a new loop's first heartbeat [s]. A loop compiles (or
        loads from numba's cache) every kernel before its first tick: from a cache, a few
        seconds; a cold start with no cache (a fresh clone before ``scripts/setup.sh`` warmed
        it) measured 65 s on an idle 2-core machine, and more under load.
    """

    hang_after_s: float = 0.5
    poll_s: float = 0.02
    start_timeout_s: float = 300.0

    def __post_init__(self) -> None:
        for name in ("hang_after_s", "poll_s", "start_timeout_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
                raise ValueError(f"{name} must be a positive number [s], got {v!r}")
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v!r}")


@dataclass(frozen=True)
class LoopHealth:
    """``state``: "stopped" (not started), "starting", "running", "exited" or "hung";
    ``reason`` says what was seen; ``since`` is when [s, time.monotonic]."""

    state: str = "stopped"
    reason: str = ""
    since: float = 0.0

    @property
    def down(self) -> bool:
        """Commands are refused (a started loop died, hung, or is being restarted)."""
        return self.state in ("exited", "hung", "starting")

    def refusal(self, kind: str) -> str:
        if self.state == "starting":
            return f"{kind} refused: the loop is restarting"
        return f"{kind} refused: the loop {self.state} ({self.reason}); {RESTART_HINT}"


def down_snapshot(last: Snapshot, health: LoopHealth) -> Snapshot:
    """``last`` as the operator must see it while the loop is down: state "fault", the
    ``loop_down`` fault, and why."""
    faults = last.faults if LOOP_DOWN_FAULT in last.faults else (*last.faults, LOOP_DOWN_FAULT)
    why = "restarting" if health.state == "starting" else f"{health.state}: {health.reason}"
    return dataclasses.replace(
        last, run_state="fault", faults=faults, last_refusal=f"loop {why}; {RESTART_HINT}"
    )


class Watchdog:
    """The newest heartbeat and when it arrived (thread-safe)."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self.beat = -1
        self.at = clock()

    def saw(self, heartbeat: int) -> None:
        with self._lock:
            if heartbeat != self.beat:
                self.beat, self.at = heartbeat, self._clock()

    def silence(self) -> float:
        """Seconds since the heartbeat last changed."""
        with self._lock:
            return self._clock() - self.at


class Verdict:
    """The latched health of one runtime (thread-safe); ``on_down(health)`` is called once
    per loss."""

    def __init__(self, on_down: Callable[[LoopHealth], None] | None = None) -> None:
        self._lock = threading.Lock()
        self.health = LoopHealth()
        self._on_down = on_down
        self.losses = 0

    def set(self, state: str, reason: str = "") -> LoopHealth:
        with self._lock:
            if self.health.state in ("exited", "hung") and state in ("exited", "hung"):
                return self.health  # latched: the first verdict stands until a restart
            self.health = LoopHealth(state, reason, time.monotonic())
            lost = state in ("exited", "hung")
            if lost:
                self.losses += 1
        if lost and self._on_down is not None:
            self._on_down(self.health)
        return self.health


def describe_exit(exitcode: int | None) -> str:
    """A process exit code as words (negative: the signal that ended it)."""
    import signal

    if exitcode is None:
        return "still running"
    if exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit code {exitcode}"
