"""Throttle on access-token guesses: a few free attempts, then a lockout that doubles.

Keyed by the remote address (a guesser opening new connections keeps its key). While a key is
locked out its attempts are refused without comparing them, a correct token included: else
the lockout would not bound the guessing rate. A success clears the key.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class GuessPolicy:
    """Attributes:
    free: wrong attempts allowed before the first lockout [-].
    base_s: the first lockout [s]; each further wrong attempt doubles it.
    cap_s: the longest lockout [s].
    """

    free: int = 3
    base_s: float = 1.0
    cap_s: float = 60.0

    def __post_init__(self) -> None:
        if type(self.free) is not int or self.free < 1:
            raise ValueError(f"free must be a positive int, got {self.free!r}")
        if not 0.0 < self.base_s <= self.cap_s:
            raise ValueError(f"need 0 < base_s <= cap_s, got {self.base_s}, {self.cap_s}")


class GuessThrottle:
    """Wrong-token counts and lockouts per key (thread-safe)."""

    def __init__(
        self, policy: GuessPolicy | None = None, clock: Callable[[], float] | None = None
    ) -> None:
        import time

        self.policy = policy or GuessPolicy()
        self._clock = clock or time.monotonic
        self._lock = threading.Lock()
        self._failures: dict[object, int] = {}
        self._locked_until: dict[object, float] = {}
        self.refused = 0  # attempts refused uncompared (locked out)

    def wait(self, key) -> float:
        """Seconds until ``key`` may try again (0: now)."""
        with self._lock:
            return max(0.0, self._locked_until.get(key, 0.0) - self._clock())

    def attempt(self, key, compare: Callable[[], bool]) -> bool | None:
        """``compare()`` if ``key`` is not locked out (and account for it); None when locked."""
        with self._lock:
            now = self._clock()
            if self._locked_until.get(key, 0.0) > now:
                self.refused += 1
                return None
            ok = bool(compare())
            if ok:
                self._failures.pop(key, None)
                self._locked_until.pop(key, None)
                return True
            n = self._failures.get(key, 0) + 1
            self._failures[key] = n
            if n >= self.policy.free:
                lock = min(self.policy.cap_s, self.policy.base_s * 2.0 ** (n - self.policy.free))
                self._locked_until[key] = now + lock
            if len(self._failures) > 4096:  # backstop: forget keys whose lockout ended
                for k in [k for k, t in self._locked_until.items() if t < now]:
                    self._locked_until.pop(k, None)
                    self._failures.pop(k, None)
            return False
