"""The token gate, the guess throttle, the control lease and the whitelist, tested directly
(issue 13 item 8): no prefix, truncation, extension, case change, whitespace or empty string
passes for the token; the lease and the whitelist do exactly what they say."""

from __future__ import annotations

import math

import pytest

from app.console import whitelist as wl
from app.console.access import ControlLease, ServerGuard, TokenGate, check_token
from app.console.guesses import GuessPolicy, GuessThrottle

TOKEN = "Correct-Horse-Battery-42"


@pytest.fixture(scope="module")
def server():
    import viser

    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


WRONG = (
    "",  # what a URL without a token yields
    TOKEN[:8],  # the first 8 characters
    TOKEN[:-1],  # truncated by one
    TOKEN[1:],
    TOKEN + "x",  # extended
    TOKEN + "\0",
    TOKEN.lower(),
    TOKEN.upper(),
    TOKEN.swapcase(),
    " " + TOKEN,
    TOKEN + " ",
    TOKEN + "\n",
    TOKEN[:-1] + chr(ord(TOKEN[-1]) + 1),  # the last character changed
    chr(ord(TOKEN[0]) + 1) + TOKEN[1:],  # the first character changed
    TOKEN[:8] + "x" * (len(TOKEN) - 8),  # a long shared prefix, same length
)


@pytest.mark.parametrize("attempt", WRONG)
def test_only_the_whole_token_matches(server, attempt):
    gate = TokenGate(server, TOKEN, throttle=GuessThrottle(GuessPolicy(free=1000)))
    assert not gate.matches(attempt)
    assert not gate.unlock(5, attempt, key="k") and not gate.authorised(5)
    assert gate.matches(TOKEN) and gate.unlock(5, TOKEN, key="k") and gate.authorised(5)


@pytest.mark.parametrize("attempt", [None, 42, b"Correct-Horse-Battery-42", [TOKEN], 4.2])
def test_an_attempt_that_is_not_a_string_never_matches(server, attempt):
    gate = TokenGate(server, TOKEN, throttle=GuessThrottle(GuessPolicy(free=1000)))
    assert not gate.matches(attempt) and not gate.unlock(3, attempt)


def test_without_a_token_everyone_is_authorised_and_nothing_matches(server):
    gate = TokenGate(server, None)
    assert gate.authorised(99) and not gate.matches("") and not gate.matches("anything")


@pytest.mark.parametrize("token", ["short", "", "1234567", 12345678, " padded-token", "tok en \n"])
def test_a_bad_token_is_refused_before_anything_binds(token):
    with pytest.raises(ValueError, match="at least 8 characters"):
        check_token(token)


def test_the_cli_refuses_a_short_token_before_binding(capsys):
    from app.cli import main

    assert main(["console", "--token", "short", "--port", "1"]) == 2  # port 1 would fail
    err = capsys.readouterr().err
    assert "at least 8 characters" in err and "Traceback" not in err


def test_guess_throttle_locks_out_with_a_doubling_backoff():
    now = [0.0]
    t = GuessThrottle(GuessPolicy(free=3, base_s=1.0, cap_s=4.0), clock=lambda: now[0])
    compared = []

    def wrong():
        compared.append(1)
        return False

    assert [t.attempt("a", wrong) for _ in range(3)] == [False] * 3
    assert t.wait("a") == pytest.approx(1.0)
    assert t.attempt("a", lambda: True) is None and len(compared) == 3  # locked: not compared
    assert t.attempt("b", lambda: True) is True  # another key is not locked
    now[0] = 1.01
    assert t.attempt("a", wrong) is False and t.wait("a") == pytest.approx(2.0)
    now[0] = 3.02
    assert t.attempt("a", wrong) is False and t.wait("a") == pytest.approx(4.0)
    now[0] = 7.03
    assert t.attempt("a", wrong) is False and t.wait("a") == pytest.approx(4.0)  # capped
    now[0] = 11.04
    assert t.attempt("a", lambda: True) is True and t.wait("a") == 0.0  # a success clears
    assert t.attempt("a", wrong) is False and t.wait("a") == 0.0
    assert t.refused == 1
    with pytest.raises(ValueError):
        GuessPolicy(free=0)


def test_control_lease_claim_take_release():
    changes = []
    lease = ControlLease(lambda old, new: changes.append((old, new)))
    assert lease.holder is None
    assert lease.claim(1) and lease.holder == 1  # a free lease is taken by the first
    assert lease.claim(1)  # the holder keeps it, no change reported
    assert not lease.claim(2) and lease.holder == 1  # a watcher does not get it
    assert not lease.release(2) and lease.holder == 1  # only the holder releases
    assert lease.take(2) == 1 and lease.holder == 2  # the explicit takeover
    assert lease.release(2) and lease.holder is None
    assert not lease.release(2)
    assert lease.claim(3)
    assert changes == [(None, 1), (1, 2), (2, None), (None, 3)]


def test_server_guard_rates_counts_and_forgets():
    g = ServerGuard(max_rate=5, unauthorised_rate=2, estop_rate=3, disconnect_factor=2)
    assert [g.allow_rate(1, 0.0) for _ in range(6)] == [True] * 5 + [False]
    assert [g.allow_rate(2, 0.0, 2) for _ in range(3)] == [True, True, False]
    assert not g.allow_rate(2, 0.5, 2) and not g.flooding(2, 2)  # 4 = 2 x the rate
    assert not g.allow_rate(2, 0.6, 2) and g.flooding(2, 2)  # over 2 x: the flood cut-off
    assert g.allow_rate(1, 1.0)  # a new window
    assert [g.allow_estop(1, 0.0) for _ in range(4)] == [True] * 3 + [False]
    g.refuse(1, wl.REFUSED_VALUE, "beta: outside")
    g.refuse(1, wl.REFUSED_VALUE)
    g.refuse(2, wl.REFUSED_TYPE)
    assert g.refused[wl.REFUSED_VALUE] == 2 and g.by_client[1][wl.REFUSED_VALUE] == 2
    assert g.summary().startswith("guard refused 3: bad value 2, message type 1")
    assert "viser-1: 2" in g.summary() and "beta" in g.last_refusal
    g.forget(1)
    g.forget(2)
    assert g.tracked_clients == 0 and g.refused[wl.REFUSED_VALUE] == 2  # totals stay
    for bad in (0, -1.0, "5", None):
        with pytest.raises(ValueError):
            ServerGuard(max_rate=bad)


def test_whitelist_judges_each_widget_kind(server):
    gui = server.gui
    cases = [
        (gui.add_button("b"), [True], [False, 1, "true", None, {}]),
        (gui.add_checkbox("c", False), [True, False], [0, 1, None, "true", [], [1, 2]]),
        (gui.add_text("t", ""), ["", "x" * wl.MAX_TEXT], ["x" * (wl.MAX_TEXT + 1), 3, None]),
        (gui.add_dropdown("d", ("a", "b")), ["a", "b"], ["c", "", None, 0, ["a"]]),
        (
            gui.add_number("n", 1, min=1, max=10, step=1),
            [1, 10, 5],
            [2.5, 1e308, 0, 11, True, math.nan, "3", 10**30],
        ),
        (
            gui.add_number("f", 0.5, step=0.1),
            [0, 1.5, -1e6],
            [math.nan, math.inf, -math.inf, "1.5", None, True, [1.0]],
        ),
        (gui.add_slider("s", 0.5, 9.5, 0.5, 1.0), [0.5, 9.5, 3], [0.0, 10.0, math.nan, "1"]),
        (
            gui.add_vector3("v", (0.0, 0.0, 0.0)),
            [(1, 2, 3), [0.5, 0.0, -1.0]],
            [(1, 2), (1, 2, 3, 4), (math.nan, 0, 0), (True, 0, 0), "abc", None],
        ),
        (gui.add_rgb("rgb", (0, 0, 0)), [], [(0, 0, 0), (255, 0, 0)]),
    ]
    for handle, good, bad in cases:
        for v in good:
            assert wl.widget_value_refusal(handle, v) is None, (handle.label, v)
        for v in bad:
            assert wl.widget_value_refusal(handle, v) is not None, (handle.label, v)


def test_whitelist_accepts_only_a_single_value_key(server):
    from viser import _messages

    handle = server.gui.add_checkbox("only value", False)
    uuid = handle._impl.uuid
    ok = _messages.GuiUpdateMessage(uuid, {"value": True})
    assert wl.gui_update_refusal(ok, handle) is None
    for updates in ({}, {"value": True, "removed": True}, {"removed": True}, {"props": {}}):
        kind, _ = wl.gui_update_refusal(_messages.GuiUpdateMessage(uuid, updates), handle)
        assert kind == wl.REFUSED_FIELDS
    kind, _ = wl.gui_update_refusal(ok, None)
    assert kind == wl.REFUSED_WIDGET


def test_whitelist_normalises_a_drag_and_refuses_a_bad_one():
    from viser import _messages

    def update(q, p=(0.0, 0.0, 1.0), name="/drag", owner=""):
        return _messages.TransformControlsUpdateMessage(name, q, p, owner=owner)

    m = update((0.0, 0.0, 0.0, 3.0))
    assert wl.transform_refusal(m, {"/drag"}, "") is None and m.wxyz == (0.0, 0.0, 0.0, 1.0)
    for bad in (
        update((0.0, 0.0, 0.0, 0.0)),
        update((math.nan, 0.0, 0.0, 1.0)),
        update((1e-9, 0.0, 0.0, 0.0)),
        update((1.0, 0.0, 0.0)),
        update((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, wl.DRAG_BOUND * 2)),
        update((1.0, 0.0, 0.0, 0.0), (0.0, math.inf, 0.0)),
        update((1.0, 0.0, 0.0, 0.0), name="/other"),
        update((1.0, 0.0, 0.0, 0.0), owner="client-3"),
    ):
        assert wl.transform_refusal(bad, {"/drag"}, "") is not None


def test_whitelist_refuses_an_insane_camera():
    from viser import _messages

    def cam(**kw):
        args = dict(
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
        args.update(kw)
        return _messages.ViewerCameraMessage(**args)

    assert wl.camera_refusal(cam()) is None
    for bad in (
        dict(wxyz=(0.0, 0.0, 0.0, 0.0)),
        dict(position=(math.nan, 0.0, 0.0)),
        dict(fov=0.0),
        dict(fov=math.inf),
        dict(near=0.0),
        dict(far=0.001),
        dict(image_height=-1),
        dict(image_width=10**9),
        dict(look_at=(1e300, 0.0, 0.0)),
    ):
        assert wl.camera_refusal(cam(**bad)) is not None, bad
