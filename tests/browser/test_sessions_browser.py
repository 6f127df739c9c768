"""Sessions in a real headless chromium: a replayed recording drives the 3D scene from the
timeline with the robot's controls disabled, and a preset is saved and compared from the
Session tab."""

from __future__ import annotations

import pytest
from conftest import click_button, click_tab, control_id, node_position, open_console, wait_until

from app.console import build_console, make_server
from app.sessions.loop_tap import RECORD_START, RECORD_STOP
from app.sessions.replay import ReplayRuntime
from app.upper.loop import LoopConfig
from app.upper.messages import Command
from app.upper.runtime import Runtime


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("browser-replay") / "tracking.mcap"
    rt = Runtime(LoopConfig(scenario="tracking", sensor_noise=False), speed=0.0, run=True)
    rt.submit(Command.make(RECORD_START, path=str(path)))
    for _ in range(640):  # 3.2 s: +20 N on Z from 1 s lifts the face ~3 mm
        rt.step_once()
    rt.submit(Command.make(RECORD_STOP))
    rt.step_once()
    return path


@pytest.fixture(scope="module")
def replay_app(recording, tmp_path_factory):
    runtime = ReplayRuntime(recording)
    server = make_server("127.0.0.1", 0)
    folder = tmp_path_factory.mktemp("replay-dirs")
    console = build_console(
        server, runtime, environment_map=False, preset_dir=folder, record_dir=folder
    )
    try:
        yield runtime, console, f"http://127.0.0.1:{server.get_port()}/"
    finally:
        console.stop()
        runtime.stop()
        server.stop()


def test_the_timeline_moves_the_replayed_robot_and_its_controls_are_disabled(replay_app, browser):
    runtime, _console, url = replay_app
    page = open_console(browser, url)
    try:
        page.get_by_text("this console replays a recording", exact=False).first.wait_for()
        assert page.get_by_role("button", name="Run", exact=True).first.is_disabled()
        click_tab(page, "Session")
        assert page.get_by_role("button", name="Record", exact=True).first.is_disabled()
        box = (
            page.locator(f'[id="{control_id(page, "time [s]")}"]')
            .locator("xpath=..")
            .locator("input:not([type=hidden])")
            .first
        )
        box.fill("0.5")
        wait_until(lambda: abs(runtime.position() - 0.5) < 1e-9, 10, message="scrubbed to 0.5 s")
        z_early = runtime.latest().platform_position[2]
        wait_until(
            lambda: abs(node_position(page, "/robot/platform")[2] - z_early) < 1e-6,
            10,
            message="the browser shows the platform at 0.5 s",
        )
        box.fill("3.1")
        wait_until(lambda: abs(runtime.position() - 3.1) < 1e-9, 10, message="scrubbed to 3.1 s")
        z_late = runtime.latest().platform_position[2]
        assert z_late - z_early > 2e-3  # the recorded +20 N lifted it
        wait_until(
            lambda: abs(node_position(page, "/robot/platform")[2] - z_late) < 1e-6,
            10,
            message="the browser's platform follows the timeline",
        )
        box.fill("1.0")
        wait_until(lambda: abs(runtime.position() - 1.0) < 1e-9, 10, message="back to 1 s")
        click_button(page, "Play")
        wait_until(lambda: runtime.position() > 1.0, 10, message="play pressed")
        wait_until(lambda: not runtime.playing, 10, message="plays to the end and stops")
        assert runtime.position() == runtime.source.t_last
    finally:
        page.close()


@pytest.fixture(scope="module")
def live_app(tmp_path_factory):
    runtime = Runtime(LoopConfig(sensor_noise=False))
    server = make_server("127.0.0.1", 0)
    folder = tmp_path_factory.mktemp("presets")
    runtime.start()
    console = build_console(
        server, runtime, environment_map=False, preset_dir=folder, record_dir=folder
    )
    try:
        yield runtime, console, f"http://127.0.0.1:{server.get_port()}/", folder
    finally:
        console.stop()
        runtime.stop()
        server.stop()


def test_save_a_preset_and_compare_it_from_the_browser(live_app, browser):
    from app.sessions.presets import load

    runtime, console, url, folder = live_app
    page = open_console(browser, url)
    try:
        click_tab(page, "Session")
        # a text input carries mantine's own id: find it in the row of its label
        label = page.locator(f'label[for="{control_id(page, "save as name")}"]')
        name = label.locator("xpath=../../..").locator("input").first
        name.fill("from browser")
        name.press("Enter")
        wait_until(lambda: console.presets.name_box.value == "from browser", 10)
        click_button(page, "Save running set as")
        path = folder / "from_browser.toml"
        wait_until(path.exists, 10, message="the preset file is written")
        assert load(path).saved_by.startswith("viser-")
        path.write_text(path.read_text().replace("cutoff_hz = 10.0", "cutoff_hz = 12.5"))
        wait_until(lambda: "from_browser" in console.presets.choice.options, 10)
        console.presets.choice.value = "from_browser"
        click_button(page, "Compare with running")
        page.get_by_text("filter.cutoff_hz", exact=False).first.wait_for()
        click_button(page, "Apply compared preset")
        wait_until(
            lambda: dict(runtime.latest().params)["filter.cutoff_hz"] == 12.5,
            10,
            message="the loop runs the preset's cutoff",
        )
    finally:
        page.close()
