"""Clients that come, steer and leave (closed or killed) leave nothing behind in the console:
no per-client state, no client handle once the heap upkeep ran, no extra pool thread."""

from __future__ import annotations

import gc
import importlib.util
import sys
import threading
import time
import weakref
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from app.console import build_console, make_server
from app.console.pool import POOL_WORKERS, warm_pool
from app.upper.loop import LoopConfig
from app.upper.runtime import Runtime

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "fault_suite.py"
if "fault_suite" not in sys.modules:  # as tests/app/test_faults.py loads it
    _spec = importlib.util.spec_from_file_location("fault_suite", _PATH)
    sys.modules["fault_suite"] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(sys.modules["fault_suite"])
suite = sys.modules["fault_suite"]

N_CLIENTS = 6


_until = suite._until  # poll a condition until true or timeout (benchmarks/fault_suite.py)


@pytest.fixture(scope="module")
def rig():
    runtime = Runtime(LoopConfig(scenario="hold"), speed=1.0)  # not started: params only
    server = make_server("127.0.0.1", 0)
    handles = []
    server.on_client_connect(lambda client: handles.append(weakref.ref(client)))
    console = build_console(server, runtime, token=suite.TOKEN, environment_map=False)
    yield server, console, handles
    console.stop()
    server.stop()


def _churn(server, console, n: int) -> list[int]:
    """``n`` clients: each unlocks, steers (taking the free lease), then closes or is killed."""
    url = f"ws://127.0.0.1:{server.get_port()}"
    uuid = console.panel.widgets["admittance.gamma"]._impl.uuid
    ids = []
    for k in range(n):
        before = set(server.get_clients())
        c = suite.RawClient(url, suite.TOKEN)
        assert _until(lambda b=before: set(server.get_clients()) - b)
        cid = max(set(server.get_clients()) - before)
        assert _until(lambda i=cid: console.gate.authorised(i))
        c.value(uuid, 0.80 + 0.05 * (k % 2))  # always a change: viser drops a same value
        assert _until(lambda i=cid: console.lease.holder == i)
        ids.append(cid)
        c.kill() if k % 2 else c.close()
        assert _until(lambda: console.lease.holder is None)  # released on disconnect
    ws = server._websock_server
    assert _until(lambda: not ws._live_connections and not server.get_clients())
    return ids


def test_connects_and_disconnects_leave_no_per_client_state(rig):
    server, console, _ = rig
    ids = _churn(server, console, N_CLIENTS)
    ws = server._websock_server
    assert _until(lambda: console.guard.tracked_clients == 0)  # rate windows dropped
    assert not any(console.gate.authorised(cid) for cid in ids)
    assert console.lease.holder is None
    assert not ws._client_state_from_id and not ws._live_connections
    assert not ws._broadcast_buffer.generator_cursors


def test_the_heap_upkeep_frees_the_handles_of_departed_clients(rig):
    server, console, handles = rig
    was = gc.isenabled()
    gc.disable()  # only the console's upkeep may collect here
    try:
        handles.clear()
        collections = console.heap.collections
        _churn(server, console, N_CLIENTS)
        assert len(handles) == N_CLIENTS
        now = time.perf_counter()  # the frame loop's clock
        console.heap.maintain(now)
        console.heap.maintain(now + console.heap.period_s)
        assert console.heap.collections > collections  # the departures were noted
        assert [h for h in handles if h() is not None] == []
    finally:
        if was:
            gc.enable()


def test_the_callback_pool_is_sized_at_start_and_churn_adds_no_thread(rig):
    server, console, _ = rig
    pool = server._thread_executor
    size = len(pool._threads)
    assert size >= POOL_WORKERS
    _churn(server, console, N_CLIENTS)
    assert len(pool._threads) == size


def test_warm_pool_starts_the_threads_up_front_and_they_are_reused():
    pool = ThreadPoolExecutor(max_workers=32)
    try:
        assert warm_pool(pool, 8) == 8
        for _ in range(50):  # one at a time
            pool.submit(lambda: None).result()
        barrier = threading.Barrier(5)  # five at once
        for f in [pool.submit(barrier.wait, 5.0) for _ in range(5)]:
            f.result()
        assert len(pool._threads) == 8
        assert warm_pool(pool, 8) == 8  # warming again starts nothing
    finally:
        pool.shutdown()
    small = ThreadPoolExecutor(max_workers=3)
    try:
        assert warm_pool(small, 8) == 3  # never past the pool's own bound
    finally:
        small.shutdown()


@pytest.mark.parametrize("workers", [0, -2, 2.5, True])
def test_warm_pool_refuses_a_bad_size(workers):
    with pytest.raises(ValueError):
        warm_pool(ThreadPoolExecutor(max_workers=2), workers)
