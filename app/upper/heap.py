"""Keeping a long-running server's heap flat: collect what departed connections leave behind,
then hand freed memory back to the operating system.

Measured here (issue 6, console at full sim speed, 300-400 websocket clients coming and going
every 0.4 s, the clients in another process):

- Every closed or killed connection leaves ~100 objects in reference cycles inside viser,
  websockets and asyncio (a cancelled Task -> its CancelledError / ConnectionClosed ->
  traceback -> frames -> the Task; those frames still hold the last window's send buffers):
  ~40 KB of heap per connection that reference counting never frees.
- Only a full (generation-2) collection frees them, and CPython runs one only when the objects
  waiting there exceed 25 % of the long-lived ones. The console process holds ~200 000
  long-lived objects (numpy, scipy, pinocchio, viser), so that takes 500-1200 connections:
  in a one-hour soak (~450) it never happened, and the in-use heap grew by ~40 KB per client
  (62 -> 78 MB in-use, RSS +17 MB over 400 clients; ``gc.collect()`` gave it all back).
  ``MALLOC_ARENA_MAX=2`` changed nothing (same +12 MB over 300 clients): not glibc arenas.
- A full collection of those 200 000 objects costs 70-300 ms here, holding the GIL, so the
  runtime thread in the same process would stall. :func:`gc.freeze` moves the objects alive
  at start (modules, the runtime, the scene) to the permanent generation, which collections
  skip: a full collection then costs 1.5-4 ms, and the heap stays flat (344 -> 342 MB over
  300 clients).

:class:`HeapKeeper` does that: ``start()`` freezes, ``note_disconnect()`` marks that a
connection went away, ``maintain(now)`` (called often, acts every ``period_s``) runs a full
collection when a connection went away since the last one, then ``malloc_trim(0)``
(glibc: return free heap pages; elsewhere a no-op). ``stop()`` unfreezes when the last keeper
stops, so frozen objects that became garbage since (rare: resets and scenario switches
left none) are collectable again.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import math
import threading

_libc = None
_name = ctypes.util.find_library("c")
if _name is not None:
    try:
        _libc = ctypes.CDLL(_name)
        _libc.malloc_trim.argtypes = [ctypes.c_size_t]
    except (OSError, AttributeError):
        _libc = None

TRIM_PERIOD_S = 30.0  # how often a long-running owner should call trim_heap() [s]

_freeze_lock = threading.Lock()
_freeze_users = 0


def trim_heap() -> bool:
    """Release free heap memory to the OS; True if the C library did so."""
    if _libc is None:
        return False
    return bool(_libc.malloc_trim(0))


def freeze_startup_objects() -> None:
    """Collect, then move every live object to the permanent GC generation (counted: the
    first call freezes, later calls only count; see :func:`thaw_startup_objects`)."""
    global _freeze_users
    with _freeze_lock:
        if _freeze_users == 0:
            gc.collect()
            gc.freeze()
        _freeze_users += 1


def thaw_startup_objects() -> None:
    """Undo one :func:`freeze_startup_objects`; the last one unfreezes."""
    global _freeze_users
    with _freeze_lock:
        if _freeze_users == 0:
            return
        _freeze_users -= 1
        if _freeze_users == 0:
            gc.unfreeze()


class HeapKeeper:
    """Periodic heap upkeep for a server whose clients come and go (see the module doc).

    Args:
        period_s: time between two upkeeps [s] (> 0).
    """

    def __init__(self, period_s: float = TRIM_PERIOD_S) -> None:
        if not isinstance(period_s, int | float) or not math.isfinite(period_s) or period_s <= 0:
            raise ValueError(f"period_s must be a positive number of seconds, got {period_s!r}")
        self.period_s = float(period_s)
        self.collections = 0  # full collections run
        self.collected = 0  # objects they freed
        self.trims = 0  # malloc_trim calls
        self._departed = threading.Event()
        self._next: float | None = None
        self._frozen = False

    def start(self) -> None:
        """Freeze the objects alive now (once per keeper)."""
        if not self._frozen:
            freeze_startup_objects()
            self._frozen = True

    def stop(self) -> None:
        if self._frozen:
            thaw_startup_objects()
            self._frozen = False

    def note_disconnect(self, *_args) -> None:
        """A connection went away (thread-safe; usable directly as a disconnect callback)."""
        self._departed.set()

    def maintain(self, now: float) -> bool:
        """Upkeep if ``now`` [s, monotonic] reached the next period; True if it ran."""
        if self._next is None:
            self._next = now + self.period_s
            return False
        if now < self._next:
            return False
        self._next += self.period_s
        if self._next <= now:  # late: skip, never burst
            self._next = now + self.period_s
        if self._departed.is_set():
            self._departed.clear()
            self.collected += gc.collect()
            self.collections += 1
        trim_heap()
        self.trims += 1
        return True
