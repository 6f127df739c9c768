"""The operator console in a real headless chromium, against the real runtime loop.

One runtime + viser server for the module (free port, loopback); one page shared by most
tests. Values are checked where they matter: in the runtime's snapshot (what the controller
uses) and in the browser's DOM / three.js scene (what the operator sees).
"""

from __future__ import annotations

import io
import math
import time

import numpy as np
import pytest
from conftest import (
    click_button,
    click_tab,
    control_id,
    make_runtime,
    node_position,
    open_console,
    wait_until,
)

from app.console import build_console, make_server
from app.console.specs import params_view

BETA = "beta (inertia order)"
GAMMA = "gamma (damping order)"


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
    yield page
    page.close()


def param(runtime, key):
    return params_view(runtime.latest()).get(key)


def slider_box(page, label):
    """The number box beside the slider labelled ``label``."""
    slider = page.locator(f'[id="{control_id(page, label)}"]')
    return slider.locator("xpath=..").locator("input:not([type=hidden])").first


def set_box(box, text: str) -> None:
    """Replace a number box's text at once (one change event, as a paste would)."""
    box.fill(text)


def run_state(runtime):
    return runtime.latest().run_state


def test_console_loads_with_status_and_controls(page):
    assert "sim time" in page.inner_text("body")
    for label in ("scenario", "admittance order", "damping law", "motion control"):
        control_id(page, label)
    for text in ("Run", "Pause", "Single step", "Reset", "E-STOP", "Clear E-stop"):
        assert page.get_by_role("button", name=text, exact=True).count() >= 1


def test_3d_canvas_is_not_blank(page):
    from PIL import Image

    time.sleep(1.0)  # let SwiftShader paint a few frames
    canvas = page.locator("canvas").first
    image = np.asarray(Image.open(io.BytesIO(canvas.screenshot())).convert("L"), dtype=float)
    assert image.shape[0] > 100 and image.shape[1] > 100
    assert image.std() > 10.0, f"canvas looks blank (std {image.std():.1f})"
    # the robot is drawn: a good share of the pixels differ from the background
    background = np.median(image)
    assert np.mean(np.abs(image - background) > 30) > 0.01


def test_beta_slider_reaches_the_controller(app, page):
    runtime = app[0]
    click_tab(page, "Tune")
    box = slider_box(page, BETA)
    set_box(box, "1.45")
    wait_until(
        lambda: math.isclose(param(runtime, "admittance.beta") or 0, 1.45),
        10,
        message="beta = 1.45 in the runtime's params",
    )


def test_out_of_range_beta_from_the_browser_is_refused(app, page):
    runtime = app[0]
    click_tab(page, "Tune")
    before = param(runtime, "admittance.beta")
    box = slider_box(page, BETA)
    set_box(box, "5")  # the slider's box sends what is typed; viser does not clamp it
    wait_until(
        lambda: "console refused" in page.inner_text("body"),
        10,
        message="the refusal shown in the status line",
    )
    # (no blur: Mantine would clamp the box to its max on blur and send that valid value)
    assert param(runtime, "admittance.beta") == before
    wait_until(
        lambda: math.isclose(float(slider_box(page, BETA).input_value()), before),
        10,
        message="the widget reverted to the runtime's value",
    )


def test_crafted_websocket_values_are_refused(app, page):
    """A client that bypasses the widget and sends NaN, inf and out-of-range values.

    viser applies a client's value to the shared widget before any callback, and a client
    that never reported its camera gets no callback at all: the periodic sync must repair
    the widget; a full client gets each value refused. The runtime never sees them.
    """
    import msgspec.msgpack
    import viser
    from viser import _messages
    from websockets.sync.client import connect

    runtime, console, url = app
    click_tab(page, "Tune")
    uuid = control_id(page, GAMMA)
    widget = console.panel.widgets["admittance.gamma"]
    before = param(runtime, "admittance.gamma")
    refusals = console.panel.refusals

    def send(ws, message) -> None:
        ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))  # as the JS client

    ws_url = url.replace("http://", "ws://").rstrip("/")
    with connect(ws_url, subprotocols=[f"viser-v{viser.__version__}"]) as ws:
        send(ws, _messages.GuiUpdateMessage(uuid, {"value": math.nan}))
        time.sleep(1.0)  # viser stores the NaN (no callback); the next sync repairs it
        assert widget.value == pytest.approx(before)
        camera = _messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0),
            position=(2.0, -2.0, 2.0),
            fov=1.0,
            near=0.01,
            far=100.0,
            image_height=600,
            image_width=800,
            look_at=(0.0, 0.0, 0.5),
            up_direction=(0.0, 0.0, 1.0),
        )
        send(ws, camera)  # now a full client: its updates reach the callbacks
        wait_until(lambda: len(console.server.get_clients()) >= 2, 5)
        take = next(
            h
            for h in console.server.gui._gui_input_handle_from_uuid.values()
            if h._impl.is_button and h.label == "Take control"
        )
        send(ws, _messages.GuiUpdateMessage(take._impl.uuid, {"value": True}))  # the lease
        wait_until(lambda: console.lease.holder not in (None, *_page_ids(console)), 5)
        for v in (math.nan, math.inf, 7.5, -1.0):
            send(ws, _messages.GuiUpdateMessage(uuid, {"value": v}))
            time.sleep(0.2)
        wait_until(lambda: console.panel.refusals >= refusals + 4, 10, message="four refusals")
        # a checkbox: viser would cast None, 0, [] to False and "yes", [1, 2], 1 to True;
        # values that would flip it are refused before viser stores them
        box = console.panel.widgets["admittance.mask/0"]
        mask = param(runtime, "admittance.mask")
        for v in (None, 0, [], "") if mask[0] else ("yes", [1, 2], 1):
            send(ws, _messages.GuiUpdateMessage(box._impl.uuid, {"value": v}))
            time.sleep(0.1)
    time.sleep(0.5)
    assert param(runtime, "admittance.mask") == mask
    assert box.value == mask[0]
    assert param(runtime, "admittance.gamma") == before
    assert widget.value == pytest.approx(before)
    wait_until(
        lambda: math.isclose(float(slider_box(page, GAMMA).input_value()), before),
        10,
        message="the browser shows the runtime's gamma again",
    )


def _page_ids(console) -> tuple:
    """Client ids other than the newest (the browser pages opened before the raw client)."""
    ids = sorted(console.server.get_clients())
    return tuple(ids[:-1])


def test_two_pages_show_the_same_value(app, browser, page):
    runtime = app[0]
    other = open_console(browser, app[2])
    try:
        click_tab(page, "Tune")
        click_tab(other, "Tune")
        set_box(slider_box(page, GAMMA), "0.75")
        wait_until(
            lambda: math.isclose(param(runtime, "admittance.gamma") or 0, 0.75),
            10,
            message="gamma = 0.75 in the runtime",
        )
        wait_until(
            lambda: slider_box(other, GAMMA).input_value() == "0.75",
            10,
            message="the other page shows gamma = 0.75",
        )
    finally:
        other.close()


def test_injected_force_raises_alpha_and_moves_the_segment(app, page):
    runtime, console, _ = app
    click_tab(page, "Run")
    click_button(page, "Reset")
    wait_until(lambda: run_state(runtime) == "paused" and runtime.latest().tick == 0, 10)
    click_button(page, "Run")
    wait_until(lambda: runtime.latest().t > 0.5, 15, message="sim time runs")
    x0 = node_position(page, "/robot/platform")[0]
    face_x0 = runtime.latest().face_pose[0]
    click_tab(page, "Inject")
    set_box(slider_box(page, "F_x [N]"), "20")
    wait_until(lambda: console.panel.local["inject.force"][0] == 20.0, 10)
    click_button(page, "Apply wrench")
    wait_until(lambda: runtime.latest().wrench_injected[0] > 19.0, 10, message="20 N injected")
    alpha_series = lambda: console.plots.handles[0].data[1]  # noqa: E731  (alpha X)
    wait_until(lambda: alpha_series()[-1] > 0.5, 15, message="alpha rises in the plot data")
    wait_until(
        lambda: runtime.latest().face_pose[0] - face_x0 > 0.5e-3,
        20,
        message="the segment moves along +X",
    )
    wait_until(
        lambda: node_position(page, "/robot/platform")[0] - x0 > 0.5e-3,
        10,
        message="the browser's platform node moves along +X",
    )
    click_button(page, "Release")
    wait_until(lambda: abs(runtime.latest().wrench_injected[0]) < 1e-6, 10)


def test_estop_latches_and_reset_resumes(app, page):
    runtime = app[0]
    click_tab(page, "Run")
    click_button(page, "Run")
    wait_until(lambda: run_state(runtime) == "running", 10)
    click_button(page, "E-STOP")
    wait_until(lambda: run_state(runtime) == "estop", 10, message="E-stop engaged")
    click_button(page, "Run")  # latched: Run does not leave the E-stop
    time.sleep(0.5)
    assert run_state(runtime) == "estop"
    wait_until(lambda: "E-STOP LATCHED" in page.inner_text("body"), 10)
    click_button(page, "Reset")
    wait_until(lambda: run_state(runtime) == "paused", 10, message="reset leaves the E-stop")
    click_button(page, "Run")
    t0 = runtime.latest().t
    wait_until(
        lambda: run_state(runtime) == "running" and runtime.latest().t > t0 + 0.2,
        15,
        message="running again after the reset",
    )
