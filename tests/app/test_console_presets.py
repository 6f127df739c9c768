"""The console's preset controls on a real viser server and a real runtime (no browser)."""

from __future__ import annotations

import time

import pytest

from app.console.sessions_panel import PresetPanel, SessionRefusal
from app.console.specs import params_view
from app.sessions import presets as P
from app.upper.loop import LoopConfig
from app.upper.runtime import Runtime


@pytest.fixture(scope="module")
def server():
    import viser

    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def runtime():
    return Runtime(LoopConfig(sensor_noise=False), speed=0.0, run=True)


@pytest.fixture
def panel(server, runtime, tmp_path):
    server.gui.reset()
    runtime.step_once()
    sent = []

    def submit(command):
        sent.append(command)
        runtime.submit(command)

    p = PresetPanel(
        server,
        submit,
        runtime.latest,
        steer_refusal=lambda cid: None if cid == 1 else "viser-1 holds control",
        preset_dir=tmp_path / "presets",
    )
    p.sent = sent
    return p


def test_save_compare_apply_brings_the_loop_to_the_edited_preset(panel, runtime):
    path = panel.save_as("soft z", "found on the bench", client_id=1)
    assert path.name == "soft_z.toml" and "soft_z" in panel.choice.options
    saved = P.load(path)
    assert saved.saved_by == "viser-1" and saved.note == "found on the bench"
    assert P.diff(params_view(runtime.latest()), saved) == []
    path.write_text(path.read_text().replace("beta = 1.2", "beta = 1.45"))
    rows = panel.compare("soft_z", client_id=1)
    assert [(k, old, new) for k, old, new in rows] == [("admittance.beta", 1.2, 1.45)]
    assert "admittance.beta" in panel.diff_view.content
    assert panel.sent == []  # compare changes nothing
    sent = panel.apply(client_id=1)
    assert [c.kind for c in sent] == ["admittance"] and dict(sent[0].args)["beta"] == 1.45
    for _ in range(3):
        runtime.step_once()
    assert params_view(runtime.latest())["admittance.beta"] == pytest.approx(1.45)
    with pytest.raises(SessionRefusal):  # one compare, one apply
        panel.apply(client_id=1)


def test_a_watcher_can_neither_save_nor_load(panel):
    for action in (
        lambda: panel.save_as("x", "", client_id=2),
        lambda: panel.compare(P.PAPER_DEFAULTS_NAME, client_id=2),
        lambda: panel.apply(client_id=2),
    ):
        with pytest.raises(SessionRefusal, match="holds control"):
            action()
    assert panel.sent == [] and not panel.preset_dir.exists()


def test_a_bad_file_is_refused_at_compare_and_nothing_is_applied(panel):
    panel.preset_dir.mkdir()
    text = P.dumps(P.paper_defaults()).replace("eta = 5.0", "eta = -1.0")
    (panel.preset_dir / "broken.toml").write_text(text)
    panel._refresh()
    with pytest.raises(SessionRefusal, match=r"arsmc\.eta.*\(0, 1000\]"):
        panel.compare("broken", client_id=1)
    with pytest.raises(SessionRefusal):
        panel.apply(client_id=1)
    assert panel.sent == []


@pytest.mark.parametrize("name", ["../evil", "", "a/b", "x" * 65, ".hidden"])
def test_a_name_that_is_not_a_plain_file_name_is_refused(panel, name):
    with pytest.raises(SessionRefusal, match="preset name"):
        panel.save_as(name, "", client_id=1)
    assert not panel.preset_dir.exists()


def test_a_preset_outside_the_folder_cannot_be_named(panel):
    with pytest.raises(SessionRefusal, match="no preset"):
        panel.compare("../../etc/passwd", client_id=1)


@pytest.fixture
def record_panel(server, runtime, tmp_path):
    from app.console.sessions_panel import RecordPanel

    server.gui.reset()
    return RecordPanel(
        server,
        runtime.submit,
        steer_refusal=lambda cid: None if cid == 1 else "viser-1 holds control",
        record_dir=tmp_path / "rec",
    )


def test_record_and_stop_from_the_console_show_file_duration_and_size(record_panel, runtime):
    from app.sessions.reading import info

    record_panel.record("bench run", client_id=1)
    for _ in range(100):
        runtime.step_once()
    time.sleep(0.3)  # past the writer's flush
    for _ in range(20):
        runtime.step_once()
    record_panel.show(runtime.latest())
    path = record_panel.record_dir / "bench_run.mcap"
    assert "**REC**" in record_panel.view.content and str(path) in record_panel.view.content
    assert " MB" in record_panel.view.content and " s |" in record_panel.view.content
    record_panel.stop(client_id=1)
    runtime.step_once()
    record_panel.show(runtime.latest())
    assert record_panel.view.content.startswith("stopped")
    assert info(path)["finished"] and info(path)["duration_s"] == pytest.approx(119 * 0.005)
    with pytest.raises(SessionRefusal, match="exists"):
        record_panel.record("bench run", client_id=1)


@pytest.mark.parametrize("name", ["../x", "/etc/x", ""])
def test_a_recording_name_is_a_plain_file_name_and_a_watcher_cannot_record(record_panel, name):
    with pytest.raises(SessionRefusal):
        record_panel.record(name, client_id=1)
    with pytest.raises(SessionRefusal, match="holds control"):
        record_panel.record("ok", client_id=2)
    assert not record_panel.record_dir.exists()


def test_the_audit_trail_names_the_sender_and_the_lease_holder(server, runtime, tmp_path):
    from app.console.server import build_console
    from app.sessions import channels as C
    from app.sessions.loop_tap import RECORD_START, RECORD_STOP
    from app.sessions.reading import read_linear
    from app.upper.messages import Command

    server.gui.reset()
    console = build_console(
        server,
        runtime,
        environment_map=False,
        start=False,
        preset_dir=tmp_path,
        record_dir=tmp_path,
    )
    path = tmp_path / "audit.mcap"
    runtime.submit(Command.make(RECORD_START, path=str(path)))
    runtime.step_once()
    console.lease.take(5)
    console.submit(Command.make("admittance", client="viser-7", beta=1.4))
    runtime.step_once()
    runtime.submit(Command.make(RECORD_STOP))
    runtime.step_once()
    events = read_linear(path).payloads(C.EVENT_TOPIC)
    sent = next(e for e in events if e.get("command") == "admittance")
    assert (sent["client"], sent["lease_holder"], sent["accepted"]) == ("viser-7", "viser-5", True)
