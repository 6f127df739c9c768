"""Fault injection through the console: raw websocket clients (viser's msgpack protocol) and a
real browser against the real runtime thread, with an access token. The cases live in
benchmarks/fault_suite.py (``console_cases``); each must reach its safe state with no unsafe
leg command reaching the plant."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
from conftest import PAGE_TIMEOUT_MS, wait_until

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "fault_suite.py"
_spec = importlib.util.spec_from_file_location("fault_suite", _PATH)
suite = sys.modules.get("fault_suite") or importlib.util.module_from_spec(_spec)
if "fault_suite" not in sys.modules:
    sys.modules["fault_suite"] = suite
    _spec.loader.exec_module(suite)


@pytest.fixture(scope="module")
def rig():
    rig = suite.open_rig()
    yield rig
    rig.close()


@pytest.mark.parametrize("case", suite.CONSOLE_CASES, ids=lambda c: c.__name__)
def test_console_fault_reaches_the_safe_state(rig, case):
    result = case(rig)
    assert result.unsafe == 0 and rig.monitor.unsafe == 0, result.detail
    assert result.safe, (result.name, result.detail)
    if result.kind == "estop":
        assert result.latency is not None and result.latency <= 1


def test_a_browser_without_the_token_sees_only_the_access_box(rig, browser):
    """No scene, no status, no plots until the token is entered; then the console appears."""
    page = browser.new_page()
    page.set_default_timeout(PAGE_TIMEOUT_MS)
    try:
        page.goto(rig.url.replace("ws://", "http://") + "/")
        page.get_by_text("Enter the access token", exact=False).first.wait_for()
        page.wait_for_timeout(1500)  # anything shared would have arrived by now
        assert page.get_by_text("sim time", exact=False).count() == 0
        names = page.evaluate(
            "() => window.__viserMutable ? Object.keys(window.__viserMutable.nodeRefFromName"
            " || {}) : []"
        )
        assert not [n for n in names if n.startswith("/robot")]
        box = page.locator("input:visible").first  # the only input of the locked page
        box.fill(suite.TOKEN)
        box.press("Enter")
        page.get_by_role("button", name="Unlock", exact=True).first.click()
        page.get_by_text("sim time", exact=False).first.wait_for()
        wait_until(
            lambda: page.evaluate(
                "() => window.__viserMutable.nodeRefFromName['/robot/platform'] !== undefined"
            ),
            20,
            message="the scene arrives once unlocked",
        )
    finally:
        page.close()


def test_the_printed_url_carries_the_token_and_a_wrong_one_does_not_unlock(rig, browser):
    """The URL ``stewart-dock console`` prints opens the console directly; a forged token in
    the same place leaves the page locked."""
    from app.console.access import token_url

    host, port = rig.url.removeprefix("ws://").split(":")
    page = browser.new_page()
    page.set_default_timeout(PAGE_TIMEOUT_MS)
    try:
        page.goto(token_url(host, int(port), "not-the-token-at-all"))
        page.get_by_text("Enter the access token", exact=False).first.wait_for()
        page.goto(token_url(host, int(port), suite.TOKEN))
        page.get_by_text("sim time", exact=False).first.wait_for()
        assert page.get_by_text("Enter the access token", exact=False).count() == 0
    finally:
        page.close()
