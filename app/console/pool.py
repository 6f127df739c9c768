"""viser's callback pool, sized at start.

viser 1.1.1 runs plain ``def`` callbacks (ours: connect/disconnect hooks, every GUI control,
E-STOP) on one ``ThreadPoolExecutor(max_workers=32)`` (``ViserServer._thread_executor``).
Such a pool starts no thread until needed, reuses an idle one when there is one, and starts a
new one only when every started one is busy; it never stops them. So its size is the highest
number of callbacks that ever ran at the same time, reached at some random moment: under
client churn it went from 2 to 3-5 threads (each client's connect and disconnect hooks run
together, and sometimes overlap a steering callback or the previous client's), which read as
the +2 threads of the hour-long soak.

Decision: keep viser's bound of 32 (a lower cap would only matter if callbacks blocked, and
then it would queue E-STOP behind them), and start ``workers`` threads when the console
starts, so the count is fixed from the first moment and grows only if more than ``workers``
callbacks ever run at once. Ours only validate and enqueue (microseconds); 5 at once was the
most seen, so 8 leaves room, for the price of a few idle threads (a stack each).
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

POOL_WORKERS = 8  # threads started up front in viser's callback pool


def warm_pool(executor: ThreadPoolExecutor, workers: int = POOL_WORKERS, timeout: float = 5.0):
    """Make ``executor`` start at least ``workers`` threads now; returns its thread count.

    ``workers`` tasks are submitted at once and each waits until all have started, so no
    task can reuse a thread another one holds: the pool has to start that many.
    """
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    limit = getattr(executor, "_max_workers", workers)
    n = min(workers, limit)
    barrier = threading.Barrier(n)

    def hold() -> None:
        try:
            barrier.wait(timeout)
        except threading.BrokenBarrierError:  # the pool was busy or shut down: give up
            pass

    futures = [executor.submit(hold) for _ in range(n)]
    for future in futures:
        try:
            future.result(timeout + 1.0)
        except TimeoutError:  # saturated by blocked callbacks: nothing more to do here
            break
    return len(getattr(executor, "_threads", ()))
