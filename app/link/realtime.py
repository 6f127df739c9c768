"""Real-time scheduling for either end of the link (a drive's servo task runs so).

On this shared 2-core machine a normal-priority thread can wait tens of milliseconds for a
core (docs/results.md: RTT p99 25 ms and a watchdog trip every 0.4 s at normal priority,
p99 0.9 ms under SCHED_FIFO): a link with a 15 ms watchdog needs both ends at real-time
priority to run without spurious holds. Linux applies the policy to the calling thread and
to the threads it starts afterwards.
"""

from __future__ import annotations

import contextlib
import gc
import os


def set_realtime(priority: int) -> str:
    """SCHED_FIFO ``priority`` (1..99) for the calling thread; 0 leaves it as it is. Returns
    what it got, in words (the OS may refuse: then the thread stays at normal priority)."""
    if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= 99:
        raise ValueError(f"real-time priority must be an integer in 0..99, got {priority!r}")
    if priority == 0:
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"normal (SCHED_FIFO refused: {exc})"
    return f"SCHED_FIFO {priority}"


@contextlib.contextmanager
def realtime(priority: int):
    """The calling thread at SCHED_FIFO ``priority`` inside the block, as before after it."""
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
    except (OSError, AttributeError):
        before = None
    got = set_realtime(priority)
    try:
        yield got
    finally:
        if before is not None:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, before[0], before[1])


def freeze_heap() -> None:
    """Collect once, then move every object alive now out of the garbage collector's reach
    (``gc.freeze``): a full collection of a large heap (Pinocchio, numba, a console) stalls
    the thread for tens of milliseconds, past the link's 15 ms watchdog; what a running loop
    allocates afterwards is still collected. Call it once its long-lived objects exist."""
    gc.collect()
    gc.freeze()
