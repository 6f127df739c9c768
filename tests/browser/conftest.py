"""Real-browser harness: Debian's chromium driven by Playwright, one console per module.

Never skipped: without chromium or playwright the tests FAIL, telling how to install them
(scripts/setup.sh). Never ``playwright install``: the browser is the system's chromium.
WebGL renders through SwiftShader; the console is built with ``environment_map=False``
(the HDR environment map freezes SwiftShader for 10-12 s).
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
import time

import pytest

CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
PAGE_TIMEOUT_MS = 30_000


def pytest_collection_modifyitems(items) -> None:
    for item in items:
        if "tests/browser/" in str(item.fspath).replace("\\", "/"):
            item.add_marker(pytest.mark.browser)


def _chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        pytest.fail("chromium is not installed: run scripts/setup.sh (apt-get install chromium)")
    return path


@pytest.fixture(scope="session")
def browser():
    """One headless chromium for the whole session."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail(
            "the playwright package is missing: run scripts/setup.sh (pip install -e .[test])"
        )
    executable = _chromium()
    with tempfile.TemporaryDirectory(prefix="stewart-dock-chromium-") as profile:
        pw = sync_playwright().start()
        try:
            context = pw.chromium.launch_persistent_context(
                profile,
                executable_path=executable,
                headless=True,
                args=list(CHROMIUM_ARGS),
                viewport={"width": 1280, "height": 800},
            )
        except Exception as exc:  # a broken chromium install must fail, not skip
            pw.stop()
            pytest.fail(f"chromium did not start ({exc}); run scripts/setup.sh")
        try:
            yield context
        finally:
            context.close()
            pw.stop()


@contextlib.contextmanager
def bench_browser(width: int = 1600, height: int = 1000):
    """A headless Debian chromium context with the tests' flags and a ``width`` x ``height``
    viewport [px], for the benchmarks that drive real pages (closed on exit)."""
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("chromium is missing: run scripts/setup.sh")
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            profile,
            executable_path=chromium,
            headless=True,
            args=list(CHROMIUM_ARGS),
            viewport={"width": width, "height": height},
        )
        try:
            yield context
        finally:
            context.close()


def make_runtime():
    """The real runtime loop (app/upper/runtime.py), as ``stewart-dock console`` builds it."""
    from app.upper.runtime import Runtime

    return Runtime()


def wait_until(predicate, timeout: float = 20.0, interval: float = 0.05, message: str = ""):
    """Poll ``predicate`` until it returns a truthy value (returned) or fail after ``timeout``."""
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        last = predicate()
        if last:
            return last
        time.sleep(interval)
    pytest.fail(f"timed out after {timeout} s: {message or predicate} (last: {last!r})")


def open_console(context, url: str, timeout_ms: int = PAGE_TIMEOUT_MS):
    """A new page on the console, returned once the viser GUI and the 3D scene are up."""
    page = context.new_page()
    page.set_default_timeout(timeout_ms)
    page.goto(url)
    page.wait_for_selector("canvas", state="attached")
    page.get_by_text("sim time", exact=False).first.wait_for()
    page.wait_for_function(
        "() => window.__viserMutable && window.__viserMutable.nodeRefFromName"
        " && window.__viserMutable.nodeRefFromName['/robot/platform'] !== undefined"
    )
    return page


def control_id(page, label: str) -> str:
    """The UUID of the control labelled exactly ``label`` (viser: <label for=UUID>)."""
    loc = page.locator("label").filter(has_text=label)
    for i in range(loc.count()):
        if loc.nth(i).inner_text().strip() == label:
            return loc.nth(i).get_attribute("for")
    pytest.fail(f"no control labelled {label!r}")


def click_tab(page, name: str) -> None:
    page.get_by_role("tab", name=name, exact=True).first.click()


def click_button(page, text: str) -> None:
    page.get_by_role("button", name=text, exact=True).first.click()


def node_position(page, name: str) -> list[float]:
    """Position of scene node ``name`` in the browser's three.js scene (parent frame)."""
    return page.evaluate(
        "(n) => { const o = window.__viserMutable.nodeRefFromName[n];"
        " return o ? [o.position.x, o.position.y, o.position.z] : null; }",
        name,
    )
