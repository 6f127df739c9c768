"""Hostile clients over a raw websocket speaking viser's protocol (issue 13): what they send is
judged before viser stores, broadcasts or dispatches it, and the console keeps serving."""

from __future__ import annotations

import importlib.util
import math
import sys
import time
from pathlib import Path

import pytest

from app.console import build_console, make_server
from app.console import whitelist as wl
from app.upper.loop import LoopConfig
from app.upper.messages import Command
from app.upper.runtime import Runtime

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "fault_suite.py"
if "fault_suite" not in sys.modules:  # as tests/app/test_faults.py loads it
    _spec = importlib.util.spec_from_file_location("fault_suite", _PATH)
    sys.modules["fault_suite"] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(sys.modules["fault_suite"])
suite = sys.modules["fault_suite"]
SLACK = 3.0  # the machine is shared: waits stretched, latencies are measured in benchmarks


def _until(predicate, timeout: float = 10.0) -> bool:
    return suite._until(predicate, SLACK * timeout)


class Rig:
    """The real loop thread, a viser server on a free port, the console with a token."""

    def __init__(self) -> None:
        self.runtime = Runtime(LoopConfig(scenario="hold"), speed=1.0)
        self.server = make_server("127.0.0.1", 0)
        self.console = build_console(
            self.server, self.runtime, token=suite.TOKEN, environment_map=False
        )
        self.runtime.start()
        self.url = f"ws://127.0.0.1:{self.server.get_port()}"
        self.clients: list = []

    def client(self, unlock: bool = True):
        before = set(self.server.get_clients())
        c = suite.RawClient(self.url, None, True)
        assert _until(lambda: set(self.server.get_clients()) - before)
        c.id = max(set(self.server.get_clients()) - before)
        if unlock:
            c.unlock(suite.TOKEN)
            assert _until(lambda: self.console.gate.authorised(c.id))
        self.clients.append(c)
        return c

    def handle(self, name: str):
        panel = self.console.panel
        return panel.buttons[name] if name in panel.buttons else panel.widgets[name]

    def uuid(self, name: str) -> str:
        return self.handle(name)._impl.uuid

    @property
    def take_uuid(self) -> str:
        return self.console.take_button._impl.uuid

    def state(self) -> str:
        return self.runtime.latest().run_state

    def reset_state(self) -> None:
        self.runtime.submit(Command.make("clear_estop"))
        self.runtime.submit(Command.make("pause"))
        assert _until(lambda: self.state() == "paused")
        for c in self.clients:
            c.close()
        self.clients.clear()
        assert _until(lambda: not self.server.get_clients())

    def close(self) -> None:
        self.console.stop()
        self.runtime.stop()
        self.server.stop()


@pytest.fixture(scope="module")
def rig():
    r = Rig()
    yield r
    r.close()


@pytest.fixture
def fresh(rig):
    rig.reset_state()
    yield rig
    rig.reset_state()


def _refused(rig, kind: str) -> int:
    return rig.console.guard.refused[kind]


def _gui(uuid, updates):
    from viser import _messages

    return _messages.GuiUpdateMessage(uuid, updates)


def _alive(rig, c) -> bool:
    """``c``'s connection still open and served: a new broadcast reaches it."""
    n = len(c.received())
    rig.console.status.handle.content = f"probe {time.monotonic()}"
    return _until(lambda: len(c.received()) > n, 5.0)


def test_a_watcher_cannot_switch_the_estop_off_for_everyone(fresh):
    rig = fresh
    holder, watcher = rig.client(), rig.client()
    holder.value(rig.uuid("pause"), True)  # takes the lease
    assert _until(lambda: rig.console.lease.holder == holder.id)
    estop = rig.handle("estop")
    take = rig.server.gui._gui_input_handle_from_uuid[rig.take_uuid]
    kept = {id(h): (h._impl.update_cb[:], h._impl.sync_cb) for h in (estop, take)}
    n0 = _refused(rig, wl.REFUSED_FIELDS)
    attacks = (
        {"removed": True},
        {"update_cb": []},
        {"is_button": False},
        {"value": True, "removed": True},
        {"sync_cb": None},
        {"props": {}},
    )
    for target in (estop, take):
        for updates in attacks:
            watcher.send(_gui(target._impl.uuid, dict(updates)))
    beta = rig.handle("admittance.beta")
    props = beta._impl.props
    kept[id(beta)] = (beta._impl.update_cb[:], beta._impl.sync_cb)
    holder.send(_gui(beta._impl.uuid, {"props": {}}))
    holder.send(_gui(beta._impl.uuid, {"update_cb": []}))
    assert _until(lambda: _refused(rig, wl.REFUSED_FIELDS) == n0 + 2 * len(attacks) + 2)
    for h in (estop, take, beta):
        assert not h._impl.removed and (h._impl.update_cb, h._impl.sync_cb) == kept[id(h)]
    assert estop._impl.is_button and take._impl.is_button and beta._impl.props is props
    assert rig.console.guard.by_client[watcher.id][wl.REFUSED_FIELDS] == 2 * len(attacks)
    # E-STOP still latches, from the watcher that attacked it; "Take control" still moves
    watcher.value(estop._impl.uuid, True)
    assert _until(lambda: rig.state() == "estop")
    watcher.value(take._impl.uuid, True)
    assert _until(lambda: rig.console.lease.holder == watcher.id)


def test_a_value_viser_cannot_encode_is_refused_before_it_is_stored(fresh):
    rig = fresh
    holder, other = rig.client(), rig.client()
    ticks = rig.handle("step.ticks")
    n0 = _refused(rig, wl.REFUSED_VALUE)
    for bad in (1e308, 2.5, -1, 10**12, math.nan, "3", True, [2]):
        holder.value(ticks._impl.uuid, bad)
    assert _until(lambda: _refused(rig, wl.REFUSED_VALUE) == n0 + 8)
    assert ticks._impl.value == 1 and type(ticks._impl.value) is int
    assert rig.console.panel.local["step.ticks"] == 1
    # nothing was broadcast: the others (and a newcomer) stay connected and served
    assert _alive(rig, other) and _alive(rig, holder)
    late = rig.client()
    assert _alive(rig, late)
    holder.value(ticks._impl.uuid, 3)  # a whole number in range goes through
    assert _until(lambda: rig.console.panel.local["step.ticks"] == 3)
    assert _until(lambda: ticks._impl.value == 3)
    holder.value(ticks._impl.uuid, 1)
    assert _until(lambda: rig.console.panel.local["step.ticks"] == 1)


def test_an_out_of_range_value_never_reaches_the_shared_widget(fresh):
    rig = fresh
    holder = rig.client()
    cutoff = rig.handle("filter.cutoff_hz")
    before = cutoff._impl.value
    refusals = rig.console.panel.refusals
    for bad in (1e-300, 0.0, 150.0, -3.0):
        holder.value(cutoff._impl.uuid, bad)
    assert _until(lambda: rig.console.panel.refusals == refusals + 4)
    assert cutoff._impl.value == before
    assert "filter cutoff" in rig.console.panel.last_refusal
    # the sender's box is shown the shared value again after the revert delay
    got = holder.received()
    assert _until(
        lambda: any(
            m.get("type") == "GuiUpdateMessage"
            and m.get("uuid") == cutoff._impl.uuid
            and m["updates"].get("value") == before
            for m in holder.received()[len(got) :]
        ),
        5.0,
    )


def test_a_bad_drag_pose_is_refused_and_frames_go_on(fresh):
    from viser import _messages

    rig = fresh
    dragger, watcher = rig.client(), rig.client()
    handle = rig.console.scene.drag_handle
    owner = rig.server.scene._owner_id
    wxyz0 = tuple(handle.wxyz)
    dragger.send(_messages.TransformControlsDragStartMessage(handle.name, owner=owner))
    n0 = _refused(rig, wl.REFUSED_DRAG)
    p = tuple(float(v) for v in handle.position)
    for q in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (math.inf, 0, 0, 0)):
        dragger.send(_messages.TransformControlsUpdateMessage(handle.name, q, p, owner=owner))
    dragger.send(
        _messages.TransformControlsUpdateMessage(handle.name, (1.0, 0, 0, 0), (0, 0, 1e9), owner)
    )
    assert _until(lambda: _refused(rig, wl.REFUSED_DRAG) == n0 + 4)
    assert tuple(handle.wxyz) == wxyz0
    # a non-unit quaternion is normalised before viser stores it
    dragger.send(
        _messages.TransformControlsUpdateMessage(handle.name, (2.0, 0, 0, 0), p, owner=owner)
    )
    assert _until(lambda: tuple(handle.wxyz) == (1.0, 0.0, 0.0, 0.0))
    frames, errors = rig.console._frame, dict(rig.console.part_errors)
    watcher.value(rig.uuid("estop"), True)
    assert _until(lambda: "E-STOP LATCHED" in rig.console.status.handle.content, 2.0)
    assert rig.console._frame > frames and dict(rig.console.part_errors) == errors
    dragger.send(_messages.TransformControlsDragEndMessage(handle.name, owner=owner))


def test_a_frame_part_that_raises_does_not_stop_the_others(fresh):
    rig = fresh
    console = rig.console
    inner = console.scene.update

    def broken(snap):
        raise ValueError("a scene part that raises")

    console.scene.update = broken
    try:
        rig.runtime.submit(Command.make("estop"))
        assert _until(lambda: "E-STOP LATCHED" in console.status.handle.content, 2.0)
        assert _until(lambda: console.part_errors["scene"] >= 2)
        assert console.part_errors["status"] == 0 and console.part_errors["plots"] == 0
    finally:
        console.scene.update = inner


def test_the_lease_holders_wrench_ramps_out_when_its_lease_ends(fresh):
    rig = fresh
    for end in ("disconnect", "takeover"):
        holder = rig.client()
        holder.value(rig.uuid("run"), True)
        assert _until(lambda: rig.state() == "running")
        holder.value(rig.uuid("inject.profile"), "step")  # stays until released
        holder.value(rig.uuid("inject.force/2"), 50.0)  # the F_z slider
        assert _until(lambda: rig.console.panel.local["inject.force"] == (0.0, 0.0, 50.0))
        assert _until(lambda: rig.console.panel.local["inject.profile"] == "step")
        holder.value(rig.uuid("inject"), True)
        assert _until(lambda: rig.runtime.latest().wrench_injected[2] > 45.0, 5.0)
        if end == "disconnect":
            holder.kill()
        else:
            rig.client().value(rig.take_uuid, True)
        assert _until(lambda: abs(rig.runtime.latest().wrench_injected[2]) < 1e-9, 10.0), end
        rig.reset_state()


def test_token_guesses_are_throttled_and_locked_out(fresh):
    from app.console.guesses import GuessPolicy

    rig = fresh
    gate = rig.console.gate
    gate.throttle.policy = GuessPolicy(free=3, base_s=30.0, cap_s=60.0)
    stranger = rig.client(unlock=False)
    text = stranger.uuid_of("GuiTextMessage", "access token")
    button = stranger.uuid_of("GuiButtonMessage", "Unlock")
    locked0 = gate.throttle.refused
    try:
        for k in range(40):  # a guesser as fast as it can send (under the flood cut-off)
            stranger.send(_gui(text, {"value": f"guess-{k:05d}"}))
            stranger.send(_gui(button, {"value": True}))
        # over 20/s its socket is not read until the window ends (or it is closed): at most
        # ~20 messages a second are judged, of which only the first 3 guesses are compared
        assert _until(lambda: gate.throttle.refused > locked0)
        assert _until(lambda: gate.throttle.wait("127.0.0.1") > 20.0)
        assert gate.throttle._failures["127.0.0.1"] == 3  # only 3 guesses were compared
        other = rig.client(unlock=False)  # the right token, during the lockout, is refused
        n = gate.throttle.refused
        other.unlock(suite.TOKEN)
        assert _until(lambda: gate.throttle.refused > n)
        assert not gate.authorised(other.id)
    finally:
        gate.throttle = type(gate.throttle)()  # the lockout over (tests do not wait)


def test_a_token_guess_flood_is_disconnected(fresh):
    rig = fresh
    stranger = rig.client(unlock=False)
    text = stranger.uuid_of("GuiTextMessage", "access token")
    closed0 = rig.console.guard.disconnected
    try:
        for k in range(int(1.5 * rig.console.guard.disconnect_factor * 100)):  # 100/s untokened
            stranger.send(_gui(text, {"value": f"guess-{k:05d}"}))
    except Exception:  # the server closed it mid-flood
        pass
    assert _until(lambda: rig.console.guard.disconnected == closed0 + 1)
    assert _until(lambda: stranger.id not in rig.server.get_clients(), 5.0)


def test_a_flooding_client_is_disconnected_and_estop_still_works(fresh):
    rig = fresh
    flooder, operator = rig.client(), rig.client()
    uuid = rig.uuid("admittance.gamma")
    closed0 = rig.console.guard.disconnected
    try:
        for k in range(3000):
            flooder.value(uuid, 0.5 + 1e-4 * (k % 100))
    except Exception:  # the server closed it mid-flood
        pass
    assert _until(lambda: rig.console.guard.disconnected == closed0 + 1, 10.0)
    assert _until(lambda: flooder.id not in rig.server.get_clients(), 5.0)
    operator.value(rig.uuid("estop"), True)
    assert _until(lambda: rig.state() == "estop", 2.0)


def test_every_other_message_type_is_refused_and_counted(fresh):
    from viser import _messages

    rig = fresh
    c = rig.client()
    uuid = rig.uuid("admittance.beta")
    crafted = [
        _messages.GuiButtonHoldMessage(rig.uuid("run"), 10.0),
        _messages.GuiFormDirtyMessage(uuid),
        _messages.GuiFormSubmitMessage(uuid),
        _messages.CommandTriggerMessage(uuid),
        _messages.ShareUrlDisconnect(),
        _messages.FileTransferStartUpload(uuid, "t", "f.txt", "text/plain", 1, 3),
        _messages.SceneNodeClickMessage("/drag", None, (0, 0, 0), (0, 0, 1), (0.5, 0.5), None),
        _messages.ScenePointerMessage("click", (0, 0, 0), (0, 0, 1), ((0.5, 0.5),), None),
    ]
    n0 = _refused(rig, wl.REFUSED_TYPE)
    for m in crafted:
        c.send(m)
    c.send(_messages.ShareUrlRequest())
    cam = _messages.ViewerCameraMessage(
        (0.0, 0.0, 0.0, 0.0), (1.0, 0, 0), 1.0, 0.01, 100.0, 600, 800, (0, 0, 0), (0, 0, 1)
    )
    c.send(cam)
    assert _until(lambda: _refused(rig, wl.REFUSED_TYPE) == n0 + len(crafted))
    assert _until(lambda: _refused(rig, wl.REFUSED_SHARE) >= 1)
    assert _until(lambda: _refused(rig, wl.REFUSED_CAMERA) >= 1)
    assert rig.server._share_tunnel is None
    assert "guard refused" in rig.console.guard.summary()
    assert _until(lambda: "guard refused" in rig.console.loop_view.guard_line.content, 3.0)
