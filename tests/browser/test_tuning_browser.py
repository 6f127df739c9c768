"""The console as a tuning instrument (issue 14), in a real chromium at 1600x1000 against the
real runtime loop: E-STOP always in view and its key, the live strip beside the Tune and
Inject tabs, the gain and wrench sliders, the step readout."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
from conftest import click_tab, control_id, make_runtime, open_console, wait_until

from app.console import build_console, make_server
from app.messages import Command

VIEWPORT = {"width": 1600, "height": 1000}
TABS = ("Run", "Tune", "Inject", "Plots")


@pytest.fixture(scope="module")
def app():
    runtime = make_runtime()
    server = make_server("127.0.0.1", 0)
    runtime.start()
    console = build_console(server, runtime, environment_map=False)
    try:
        yield runtime, console, f"http://127.0.0.1:{server.get_port()}/"
    finally:
        console.stop()
        runtime.stop()
        server.stop()


@pytest.fixture(scope="module")
def page(app, browser):
    page = open_console(browser, app[2])
    page.set_viewport_size(VIEWPORT)
    yield page
    page.close()


def in_viewport(page, locator) -> bool:
    box = locator.bounding_box()
    if box is None:
        return False
    w, h = page.viewport_size["width"], page.viewport_size["height"]
    return (
        box["x"] >= 0
        and box["y"] >= 0
        and box["x"] + box["width"] <= w
        and (box["y"] + box["height"] <= h)
    )


def estop_button(page):
    return page.get_by_role("button", name="E-STOP", exact=True).first


def scroll_control_panel_down(page) -> None:
    """Scroll every scrollable box of the page to its end (the control panel's long tabs)."""
    page.evaluate(
        "() => { for (const e of document.querySelectorAll('*')) {"
        " if (e.scrollHeight > e.clientHeight + 4) e.scrollTop = e.scrollHeight; } }"
    )


def leave_estop(runtime) -> None:
    """Reset (leaves the E-stop at once; the explicit clear waits for rest)."""
    runtime.submit(Command.make("reset"))
    wait_until(lambda: runtime.latest().run_state == "paused", 10, message="E-stop left")


@pytest.mark.parametrize("tab", TABS)
def test_estop_is_in_view_and_latches_with_each_tab_open(app, page, tab):
    runtime = app[0]
    click_tab(page, tab)
    scroll_control_panel_down(page)
    time.sleep(0.2)
    assert in_viewport(page, estop_button(page)), f"E-STOP out of view with {tab} open"
    estop_button(page).click()
    wait_until(lambda: runtime.latest().run_state == "estop", 10, message="E-stop engaged")
    runtime.submit(Command.make("run"))  # latched: run does not leave it
    time.sleep(0.3)
    assert runtime.latest().run_state == "estop"
    leave_estop(runtime)


def test_escape_key_is_estop_even_while_typing_in_a_number_box(app, page):
    runtime = app[0]
    click_tab(page, "Tune")
    # the slider's number box of beta, focused; typing a value never stops the robot
    slider = page.locator(f'[id="{control_id(page, "beta (inertia order)")}"]')
    box = slider.locator("xpath=..").locator("input:not([type=hidden])").first
    box.click()
    box.press_sequentially("1.25-e.")
    time.sleep(0.5)
    assert runtime.latest().run_state == "paused"
    assert page.evaluate("() => window.__stewartEstopKeyPresses") == 0
    box.press("Escape")
    wait_until(lambda: runtime.latest().run_state == "estop", 10, message="Esc engaged E-stop")
    assert page.evaluate("() => window.__stewartEstopKeyPresses") == 1
    assert "Esc" in page.inner_text("body")  # the key is documented on the page
    leave_estop(runtime)


def chart(page, title_start: str):
    """The uPlot chart whose title starts with ``title_start`` (its whole box)."""
    return page.locator(".uplot").filter(has=page.locator(".u-title", has_text=title_start)).first


def test_strip_is_in_view_and_moves_after_a_step_with_tune_and_inject_open(app, page):
    """With the Tune tab open, then the Inject tab: the strip's alpha chart is inside the
    viewport, and a 20 N X step moves its data (server side) and its pixels (browser side)."""
    from PIL import Image, ImageChops

    runtime, console, _ = app
    runtime.submit(Command.make("reset"))
    runtime.submit(Command.make("run"))
    wait_until(lambda: runtime.latest().t > 0.5, 15, message="running past the tare")
    for tab in ("Tune", "Inject"):
        click_tab(page, tab)
        scroll_control_panel_down(page)
        box = chart(page, "X: alpha")
        assert in_viewport(page, box), f"alpha chart out of view with {tab} open"
        wait_until(lambda: max(console.strip.alpha_chart.data[1][-20:]) < 0.5, 15)
        time.sleep(0.5)
        clip = box.bounding_box()  # (the chart redraws all the time: never "stable")
        before = Image.open(io.BytesIO(page.screenshot(clip=clip))).convert("L")
        runtime.submit(Command.make("inject", profile="step", wrench=(20.0, 0, 0, 0, 0, 0)))
        wait_until(
            lambda: console.strip.alpha_chart.data[1][-1] > 0.9, 10, message="alpha in the strip"
        )
        time.sleep(0.5)
        after = Image.open(io.BytesIO(page.screenshot(clip=clip))).convert("L")
        diff = np.asarray(ImageChops.difference(before, after), dtype=float)
        assert np.mean(diff > 40) > 0.002, f"the alpha chart's pixels did not move ({tab})"
        runtime.submit(Command.make("release"))
        wait_until(lambda: abs(runtime.latest().wrench_injected[0]) < 1e-9, 10)
    runtime.submit(Command.make("pause"))
