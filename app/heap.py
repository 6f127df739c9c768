"""Returning freed heap to the operating system in a long-running server.

Measured here: a console at full sim speed with websocket clients coming and going grew its
resident memory by ~20 KB per client although Python-level allocations stayed flat
(tracemalloc): glibc kept the freed chunks of many short-lived buffers in its arenas. A
periodic ``malloc_trim(0)`` hands them back (resident memory then stays flat to ~1 MB).
Elsewhere than glibc this is a no-op.
"""

from __future__ import annotations

import ctypes
import ctypes.util

_libc = None
_name = ctypes.util.find_library("c")
if _name is not None:
    try:
        _libc = ctypes.CDLL(_name)
        _libc.malloc_trim.argtypes = [ctypes.c_size_t]
    except (OSError, AttributeError):
        _libc = None

TRIM_PERIOD_S = 30.0  # how often a long-running owner should call trim_heap()


def trim_heap() -> bool:
    """Release free heap memory to the OS; True if the C library did so."""
    if _libc is None:
        return False
    return bool(_libc.malloc_trim(0))
