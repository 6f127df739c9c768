"""A real browser's E-STOP after a hostile client's crafted messages (issue 13 items 1, 2):
the messages that used to switch the E-STOP off for everyone (extra fields on its record) and
to knock every other connection off (a value viser cannot encode) change nothing; the
browser stays connected, its E-STOP latches the loop and its status line says so."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
from conftest import PAGE_TIMEOUT_MS, wait_until

from app.console import build_console, make_server
from app.console import whitelist as wl
from app.upper.loop import LoopConfig
from app.upper.messages import Command
from app.upper.runtime import Runtime

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "fault_suite.py"
_spec = importlib.util.spec_from_file_location("fault_suite", _PATH)
suite = sys.modules.get("fault_suite") or importlib.util.module_from_spec(_spec)
if "fault_suite" not in sys.modules:
    sys.modules["fault_suite"] = suite
    _spec.loader.exec_module(suite)


@pytest.fixture(scope="module")
def console():
    runtime = Runtime(LoopConfig(scenario="hold"), speed=1.0)
    server = make_server("127.0.0.1", 0)
    console = build_console(server, runtime, token=suite.TOKEN, environment_map=False)
    runtime.start()
    yield console
    console.stop()
    runtime.stop()
    server.stop()


def test_estop_latches_from_a_browser_after_crafted_messages(console, browser):
    from viser import _messages

    from app.console.access import token_url

    server, runtime = console.server, console.runtime
    port = server.get_port()
    page = browser.new_page()
    page.set_default_timeout(PAGE_TIMEOUT_MS)
    attacker = suite.RawClient(f"ws://127.0.0.1:{port}", suite.TOKEN)
    try:
        page.goto(token_url("127.0.0.1", port, suite.TOKEN))
        page.get_by_text("sim time", exact=False).first.wait_for(timeout=2 * PAGE_TIMEOUT_MS)
        runtime.submit(Command.make("run"))
        wait_until(lambda: "RUNNING" in console.status.handle.content, 10, message="running")
        estop = console.panel.buttons["estop"]._impl.uuid
        ticks = console.panel.widgets["step.ticks"]._impl.uuid
        n0 = console.guard.refused[wl.REFUSED_FIELDS]
        for fields in ({"removed": True}, {"update_cb": []}, {"is_button": False}):
            attacker.send(_messages.GuiUpdateMessage(estop, fields))
        attacker.value(ticks, 1e308)  # the lease holder's value viser could not encode
        wait_until(
            lambda: console.guard.refused[wl.REFUSED_FIELDS] == n0 + 3,
            10,
            message="the crafted messages are refused",
        )
        page.wait_for_timeout(500)  # a broadcast of 1e308 would have closed the page by now
        page.get_by_role("button", name="E-STOP", exact=True).first.click(
            timeout=3 * PAGE_TIMEOUT_MS
        )
        wait_until(lambda: runtime.latest().run_state == "estop", 10, message="E-STOP latched")
        page.get_by_text("E-STOP LATCHED", exact=False).first.wait_for(timeout=3 * PAGE_TIMEOUT_MS)
        assert console.panel.widgets["step.ticks"]._impl.value == 1
    finally:
        attacker.close()
        page.close()
