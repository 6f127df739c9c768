"""The console's link line in a real chromium (app/console/link_view.py).

With the embedded lower computer the page says so.
"""

from __future__ import annotations

import pytest
from conftest import make_runtime, open_console, wait_until

from app.console import build_console, make_server
from app.console.link_view import EMBEDDED_TEXT


@pytest.fixture(scope="module")
def embedded():
    runtime = make_runtime()
    server = make_server("127.0.0.1", 0)
    runtime.start()
    console = build_console(server, runtime, environment_map=False)
    try:
        yield f"http://127.0.0.1:{server.get_port()}/"
    finally:
        console.stop()
        runtime.stop()
        server.stop()


def _body(page) -> str:
    return page.inner_text("body")


def test_the_embedded_lower_computer_is_named_on_the_page(embedded, browser):
    page = open_console(browser, embedded)
    try:
        shown = EMBEDDED_TEXT.replace("**", "")  # the markdown's bold, as rendered
        wait_until(lambda: shown in _body(page), 20, message="the embedded link line")
        assert "link: udp" not in _body(page)
    finally:
        page.close()
