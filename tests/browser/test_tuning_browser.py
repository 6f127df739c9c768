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
from app.upper.messages import Command

VIEWPORT = {"width": 1600, "height": 1000}
# two software-rendered pages (SwiftShader) at 1600x1000 on a shared 2-core machine: a click
# took 10-30 s under a load average of 20, so these pages wait longer than the default
SLOW_MS = 120_000
WAIT_S = 60.0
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
    page = open_console(browser, app[2], timeout_ms=SLOW_MS)
    page.set_viewport_size(VIEWPORT)
    yield page
    page.close()


@pytest.fixture(scope="module")
def other(app, browser):
    """A second browser page on the same console."""
    other = open_console(browser, app[2], timeout_ms=SLOW_MS)
    yield other
    other.close()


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
    wait_until(lambda: runtime.latest().run_state == "paused", WAIT_S, message="E-stop left")


@pytest.mark.parametrize("tab", TABS)
def test_estop_is_in_view_and_latches_with_each_tab_open(app, page, tab):
    runtime = app[0]
    click_tab(page, tab)
    scroll_control_panel_down(page)
    time.sleep(0.2)
    assert in_viewport(page, estop_button(page)), f"E-STOP out of view with {tab} open"
    estop_button(page).click()
    wait_until(lambda: runtime.latest().run_state == "estop", WAIT_S, message="E-stop engaged")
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
    wait_until(lambda: runtime.latest().run_state == "estop", WAIT_S, message="Esc engaged E-stop")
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
    wait_until(lambda: runtime.latest().t > 0.5, WAIT_S, message="running past the tare")
    for tab in ("Tune", "Inject"):
        click_tab(page, tab)
        scroll_control_panel_down(page)
        box = chart(page, "X: alpha")
        assert in_viewport(page, box), f"alpha chart out of view with {tab} open"
        wait_until(lambda: max(console.strip.alpha_chart.data[1][-20:]) < 0.5, WAIT_S)
        time.sleep(0.5)
        clip = box.bounding_box()  # (the chart redraws all the time: never "stable")
        before = Image.open(io.BytesIO(page.screenshot(clip=clip))).convert("L")
        runtime.submit(Command.make("inject", profile="step", wrench=(20.0, 0, 0, 0, 0, 0)))
        wait_until(
            lambda: console.strip.alpha_chart.data[1][-1] > 0.9,
            WAIT_S,
            message="alpha in the strip",
        )

        def pixels_moved(clip=clip, before=before):
            after = Image.open(io.BytesIO(page.screenshot(clip=clip))).convert("L")
            diff = np.asarray(ImageChops.difference(before, after), dtype=float)
            return np.mean(diff > 40) > 0.002

        wait_until(pixels_moved, WAIT_S, interval=0.5, message=f"alpha chart redrawn ({tab})")
        runtime.submit(Command.make("release"))
        wait_until(lambda: abs(runtime.latest().wrench_injected[0]) < 1e-9, WAIT_S)
    runtime.submit(Command.make("pause"))


def slider_parts(page, label):
    """(slider root, its exact number box) of the slider labelled ``label``."""
    slider = page.locator(f'[id="{control_id(page, label)}"]')
    return slider, slider.locator("xpath=..").locator("input:not([type=hidden])").first


def drag_slider(page, slider, fraction: float) -> None:
    """Press the thumb and drag it to ``fraction`` of the track, in small mouse moves."""
    thumb = slider.locator(".mantine-Slider-thumb").first
    t, track = thumb.bounding_box(), slider.bounding_box()
    y = t["y"] + t["height"] / 2
    page.mouse.move(t["x"] + t["width"] / 2, y)
    page.mouse.down()
    page.mouse.move(track["x"] + fraction * track["width"], y, steps=12)
    page.mouse.up()


class Watch:
    """Polls a value of the runtime in a thread: (tick, value) pairs as the loop runs."""

    def __init__(self, read):
        import threading

        self.samples, self._read, self._stop = [], read, threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            self.samples.append(self._read())
            time.sleep(0.0005)

    def stop(self):
        self._stop.set()
        self._thread.join()
        return self.samples


def test_k_dc_slider_drag_reaches_the_loop_bumpless_and_every_browser_shows_it(app, page, other):
    from app.console.specs import params_view
    from app.upper.tuning import GAIN_RAMP_TICKS

    runtime, _console, _ = app
    try:
        runtime.submit(Command.make("run"))
        click_tab(page, "Tune")
        click_tab(other, "Tune")
        label = "K_Dc X [N*s^g/mm]"
        slider, box = slider_parts(page, label)
        loop = runtime.loop  # the law's coefficient in use, read where the loop runs
        watch = Watch(lambda: (loop.tick_count, float(loop.admittance.params.K_Dc[0]) / 1e3))
        drag_slider(page, slider, 0.3)
        value = lambda: params_view(runtime.latest())["admittance.K_Dc"][0]  # noqa: E731
        wait_until(lambda: value() > 100.0, WAIT_S, message="K_Dc dragged to ~300 in the loop")
        time.sleep(0.5)  # the drag's last value sent and ramped in
        wait_until(lambda: float(box.input_value()) == value(), WAIT_S, message="box = loop")
        other_box = slider_parts(other, label)[1]
        wait_until(lambda: float(other_box.input_value()) == value(), WAIT_S, message="2nd browser")
        final = value()
        in_use = lambda: float(loop.admittance.params.K_Dc[0]) / 1e3  # noqa: E731
        # the ramp to the last value takes GAIN_RAMP_TICKS ticks of the loop, which a loaded
        # machine runs slower than real time: wait for the law to reach it, then judge it
        wait_until(lambda: in_use() == pytest.approx(final), WAIT_S, message="ramped to final")
        samples = watch.stop()
        ticks = np.array([s[0] for s in samples], dtype=float)
        k = np.array([s[1] for s in samples])
        moved = np.diff(ticks) > 0
        rate = np.abs(np.diff(k))[moved] / np.diff(ticks)[moved]
        assert rate.max() <= (final - 5.0) / GAIN_RAMP_TICKS * 1.001  # ramped, never a jump
        # the range is the enforced one: past the end the slider stops at 1000
        drag_slider(page, slider, 1.5)
        wait_until(lambda: value() == 1000.0, WAIT_S, message="K_Dc at the slider's end, 1000")
        box.fill("1200")  # typed beyond it: refused by the server, the loop keeps 1000
        wait_until(lambda: "console refused" in page.inner_text("body"), WAIT_S)
        assert value() == 1000.0
    finally:
        runtime.submit(Command.make("admittance", K_Dc=(5.0, 5.0, 5.0, 10.0, 10.0, 10.0)))
        runtime.submit(Command.make("pause"))


def test_injected_fx_slider_drag_pushes_live_and_every_browser_shows_it(app, page, other):
    runtime, console, _ = app
    try:
        runtime.submit(Command.make("run"))
        click_tab(page, "Inject")
        click_tab(other, "Inject")
        page.locator(f'[id="{control_id(page, "profile")}"]').click()
        page.get_by_role("option", name="hold", exact=True).click()
        wait_until(lambda: console.panel.local["inject.profile"] == "hold", WAIT_S)
        page.get_by_role("listbox").first.wait_for(state="hidden")  # not over the sliders
        slider, box = slider_parts(page, "F_x [N]")
        drag_slider(page, slider, 0.6)  # -200 .. 200 N: about +40 N
        fx = lambda: runtime.latest().wrench_injected[0]  # noqa: E731
        wait_until(lambda: fx() > 20.0, WAIT_S, message="F_x pushed live into the loop")
        time.sleep(0.5)
        wait_until(lambda: float(box.input_value()) == fx(), WAIT_S, message="box = loop")
        other_box = slider_parts(other, "F_x [N]")[1]
        wait_until(lambda: float(other_box.input_value()) == fx(), WAIT_S, message="2nd browser")
        assert console.strip.axis == 0  # the strip follows the pushed axis
        drag_slider(page, slider, -0.5)
        wait_until(lambda: fx() == -200.0, WAIT_S, message="F_x at the slider's end, -200 N")
    finally:
        runtime.submit(Command.make("release"))
        runtime.submit(Command.make("pause"))


def test_readout_of_a_20_n_x_step_matches_step_metrics_on_the_tick_records(app, page):
    """Apply a 20 N X step from the Inject tab with the paper's gains; the readout the page
    shows has the rise time and overshoot that control/step_metrics.py gives on every tick's
    record of the loop (kept by wrapping the loop's tick, in the loop's thread)."""
    import re

    from control.step_metrics import step_metrics

    runtime, console, _ = app
    loop = runtime.loop
    runtime.submit(Command.make("reset"))
    wait_until(lambda: runtime.latest().tick == 0, WAIT_S)
    records, tick = [], loop.tick

    def recording_tick():
        advanced = tick()
        if advanced:
            records.append(loop.record)
        return advanced

    loop.tick = recording_tick
    try:
        runtime.submit(Command.make("run"))
        wait_until(lambda: runtime.latest().t > 0.5, WAIT_S, message="past the tare")
        click_tab(page, "Inject")
        page.locator(f'[id="{control_id(page, "profile")}"]').click()
        page.get_by_role("option", name="step", exact=True).click()
        box = slider_parts(page, "F_x [N]")[1]
        for label in ("F_x [N]", "F_y [N]", "F_z [N]", "T_x [N*m]", "T_y [N*m]", "T_z [N*m]"):
            slider_parts(page, label)[1].fill("0")
        box.fill("20")
        # every component in before the step: a late torque box (an earlier test's value
        # going to 0 after Apply) would start a second step and close this one unmeasured
        wait_until(
            lambda: (
                console.panel.local["inject.force"] == (20.0, 0.0, 0.0)
                and console.panel.local["inject.torque"] == (0.0, 0.0, 0.0)
                and console.panel.local["inject.profile"] == "step"
            ),
            WAIT_S,
        )
        # the loop keeps its last few readouts: wait for a new last one, not for a longer list
        before = runtime.latest().step_readouts[-1:]
        page.get_by_role("button", name="Apply wrench", exact=True).first.click()
        wait_until(
            lambda: runtime.latest().step_readouts[-1:] not in ((), before),
            WAIT_S,
            message="a readout",
        )
        shown = wait_until(
            lambda: re.search(
                r"step \+20 N on X.*?x_e: rise ([0-9.]+) s, overshoot ([0-9.]+) %",
                page.inner_text("body"),
                re.S,
            ),
            WAIT_S,
            message="the readout on the page; the loop's newest readouts: "
            f"{runtime.latest().step_readouts[-2:]!r}",
        )
    finally:
        loop.tick = tick
        runtime.submit(Command.make("release"))
        runtime.submit(Command.make("pause"))
    r = runtime.latest().step_readouts[-1]
    w = np.array([rec.wrench_injected[0] for rec in records])
    i = int(np.flatnonzero(np.diff(w) != 0.0)[0])  # records[i]: the last tick before the step
    window = [rec for rec in records[i:] if rec.t <= r.t_end + 1e-12]
    t = np.array([rec.t for rec in window]) - window[0].t
    y = np.array([rec.x_e[0] for rec in window]) - window[0].x_e[0]
    k_p = float(loop.admittance_params.K_Pc[0])
    assert k_p == pytest.approx(8000.0)  # the paper's 8 N/mm
    ref = step_metrics(t, y, 20.0 / k_p)
    assert float(shown.group(1)) == pytest.approx(ref.rise_time_s, abs=0.005)  # one tick
    assert float(shown.group(2)) == pytest.approx(ref.overshoot_pct, abs=0.05)
