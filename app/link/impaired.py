"""Seeded network impairments: loss, delay, jitter, duplication, reordering, corruption.

:class:`Impairer` decides, per datagram, what the network does to it: it returns the copies
to deliver (none if lost, two if duplicated), each with its delivery time and possibly one bit
flipped. The same model drives :class:`ImpairedChannel` (in process, for unit tests, on a
caller's clock) and the UDP proxy (app/link/proxy.py). Randomness is one ``random.Random``
seeded by the caller, so a run is repeatable.
"""

from __future__ import annotations

import heapq
import math
import random
from dataclasses import dataclass, field

from app.link.errors import LinkConfigError


@dataclass(frozen=True)
class Impairment:
    """Probabilities per datagram in [0, 1] (``loss``, ``duplicate``, ``reorder``: held back
    by ``reorder_ms`` more so later datagrams overtake it, ``corrupt``: one bit flipped);
    ``delay_ms`` [ms] plus a uniform jitter in [0, ``jitter_ms``] [ms]."""

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    reorder_ms: float = 7.5

    def __post_init__(self):
        for name in ("loss", "duplicate", "reorder", "corrupt"):
            p = getattr(self, name)
            if isinstance(p, bool) or not isinstance(p, int | float) or not 0.0 <= p <= 1.0:
                raise LinkConfigError(f"{name} must be a probability in [0, 1], got {p!r}")
        for name in ("delay_ms", "jitter_ms", "reorder_ms"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise LinkConfigError(f"{name} must be a finite number, got {v!r}")
            if not 0.0 <= v <= 10_000.0:
                raise LinkConfigError(f"{name} must be in [0, 10000] ms, got {v}")


@dataclass
class Impairer:
    """Applies an :class:`Impairment` with its own seeded generator; counts what it did."""

    impairment: Impairment
    rng: random.Random
    counts: dict = field(default_factory=dict)

    def __post_init__(self):
        for key in ("in", "lost", "duplicated", "reordered", "corrupted", "out"):
            self.counts[key] = 0

    def schedule(self, data: bytes, now: float) -> list[tuple[float, bytes]]:
        """The copies of ``data`` sent at ``now`` [s] to deliver, with their times [s]."""
        imp, rng, c = self.impairment, self.rng, self.counts
        c["in"] += 1
        if rng.random() < imp.loss:
            c["lost"] += 1
            return []
        copies = 2 if rng.random() < imp.duplicate else 1
        c["duplicated"] += copies - 1
        out = []
        for _ in range(copies):
            delay = imp.delay_ms + imp.jitter_ms * rng.random()
            if rng.random() < imp.reorder:
                delay += imp.reorder_ms
                c["reordered"] += 1
            copy = data
            if data and rng.random() < imp.corrupt:
                bit = rng.randrange(len(data) * 8)
                flipped = bytearray(data)
                flipped[bit // 8] ^= 1 << (bit % 8)
                copy = bytes(flipped)
                c["corrupted"] += 1
            out.append((now + delay * 1e-3, copy))
        c["out"] += len(out)
        return out


@dataclass
class ImpairedChannel:
    """One direction of an in-process impaired network on the caller's clock [s].

    ``send(data, source, now)`` queues the copies the impairer lets through;
    ``deliver(now)`` returns those due by ``now``, in delivery order, with their source.
    """

    impairer: Impairer
    _queue: list = field(default_factory=list)
    _order: int = 0

    def send(self, data: bytes, source: tuple[str, int], now: float) -> None:
        for due, copy in self.impairer.schedule(data, now):
            self._order += 1
            heapq.heappush(self._queue, (due, self._order, copy, source))

    def deliver(self, now: float) -> list[tuple[bytes, tuple[str, int]]]:
        out = []
        while self._queue and self._queue[0][0] <= now:
            _, _, data, source = heapq.heappop(self._queue)
            out.append((data, source))
        return out

    def next_due(self) -> float | None:
        return self._queue[0][0] if self._queue else None
