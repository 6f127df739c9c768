"""The console over an isolated loop that dies (issue 13 item 3): the operator sees it within a
few frames, an E-STOP that no loop receives is announced loudly to every browser, commands
are refused with the reason, and "Restart loop" brings a clean loop back."""

from __future__ import annotations

import importlib.util
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from app.console import build_console, make_server
from app.upper.loop import LoopConfig
from app.upper.runtime import ProcessRuntime

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "fault_suite.py"
if "fault_suite" not in sys.modules:  # as tests/app/test_faults.py loads it
    _spec = importlib.util.spec_from_file_location("fault_suite", _PATH)
    sys.modules["fault_suite"] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(sys.modules["fault_suite"])
suite = sys.modules["fault_suite"]
_until = suite._until


@pytest.fixture(scope="module")
def rig():
    runtime = ProcessRuntime(LoopConfig(scenario="hold"), speed=1.0)
    runtime.start()
    server = make_server("127.0.0.1", 0)
    console = build_console(server, runtime, token=suite.TOKEN, environment_map=False)
    yield server, console, runtime
    console.stop()
    runtime.stop()
    server.stop()


def _client(server, console):
    before = set(server.get_clients())
    c = suite.RawClient(f"ws://127.0.0.1:{server.get_port()}", None, True)
    assert _until(lambda: set(server.get_clients()) - before)
    c.id = max(set(server.get_clients()) - before)
    c.unlock(suite.TOKEN)
    assert _until(lambda: console.gate.authorised(c.id))
    return c


def _notified(client, title: str) -> bool:
    return any(
        m.get("type") == "NotificationShowMessage" and m["props"]["title"] == title
        for m in client.received()
    )


def test_a_dead_loop_is_shown_refused_announced_and_restarted(rig):
    server, console, runtime = rig
    holder, watcher = _client(server, console), _client(server, console)
    holder.value(console.panel.buttons["pause"]._impl.uuid, True)
    assert _until(lambda: console.lease.holder == holder.id)
    status, view = console.status.handle, console.loop_view
    assert view.banner.content == "" and not view.button.visible
    pid = runtime.pid
    os.kill(pid, signal.SIGKILL)
    t0 = time.monotonic()
    assert _until(lambda: "LOOP DOWN" in view.banner.content, 5.0)
    shown = time.monotonic() - t0
    assert "FAULT" in status.content and "loop_down" in status.content
    assert view.button.visible and "SIGKILL" in view.banner.content
    assert shown < 5.0  # the supervisor's poll plus a frame (figures: benchmarks/hostile_clients)
    # E-STOP with no loop to receive it: every authorised browser is told, loudly
    watcher.value(console.panel.buttons["estop"]._impl.uuid, True)
    assert _until(lambda: _notified(holder, "E-STOP NOT DELIVERED"), 5.0)
    assert _until(lambda: _notified(watcher, "E-STOP NOT DELIVERED"), 5.0)
    holder.value(console.panel.buttons["run"]._impl.uuid, True)
    assert _until(lambda: "run refused: the loop exited" in console.panel.last_refusal)
    # only the lease holder may restart; then a clean loop runs, paused
    watcher.value(view.button._impl.uuid, True)
    time.sleep(0.3)
    assert view.restarts == 0 and runtime.pid == pid
    holder.value(view.button._impl.uuid, True)
    assert _until(lambda: runtime.health().state == "running", 60.0)
    assert _until(lambda: view.restarts == 1 and not view.button.visible, 5.0)
    assert runtime.pid != pid
    assert _until(lambda: "LOOP" not in view.banner.content and "paused" in status.content, 5.0)
    holder.value(console.panel.buttons["run"]._impl.uuid, True)
    assert _until(lambda: runtime.latest().run_state == "running", 10.0)
    holder.close()
    watcher.close()
