"""The console's link line (app/console/link_view.py): what it says for the embedded
simulation and for a UDP lower computer, the loss it computes, and that the console shows the
snapshot's link at its sync rate and a link fault in the frame where the faults change."""

from __future__ import annotations

import pickle
from dataclasses import replace

import pytest

from app.console.link_view import EMBEDDED_TEXT, REPLAY_TEXT, link_markdown, loss_fraction
from app.lower.interface import LinkStatus, LowerError
from app.upper.messages import Snapshot

UDP = LinkStatus(
    kind="udp",
    peer="127.0.0.1:47001",
    rtt_p50_ms=0.5274,
    rtt_p99_ms=0.9391,
    sent=2397,
    received=2397,
    lost=3,
    late=4,
    holds=1,
    dropped=(("crc", 2), ("source", 0), ("stale", 5)),
)


def test_the_embedded_simulation_says_so_and_a_replay_has_no_link():
    assert link_markdown(LinkStatus()) == EMBEDDED_TEXT
    assert "embedded simulation" in EMBEDDED_TEXT
    assert link_markdown(None) == REPLAY_TEXT


def test_a_udp_link_shows_peer_rtt_loss_late_holds_and_drops_by_reason():
    text = link_markdown(UDP)
    assert text == (
        "link: **udp** to 127.0.0.1:47001 | RTT p50 0.527 / p99 0.939 ms | loss 0.12 % "
        "(3 of 2400) | late 4 | holds 1 | sent 2397, received 2397 | dropped: crc 2, stale 5"
    )
    assert "LINK FAULT" not in text


def test_loss_is_lost_states_over_the_states_the_lower_sent():
    assert loss_fraction(UDP) == pytest.approx(3 / 2400, rel=0, abs=1e-15)
    assert loss_fraction(LinkStatus(kind="udp")) == 0.0  # nothing yet: no division by zero
    assert loss_fraction(replace(UDP, received=0, lost=7)) == 1.0


def test_a_link_fault_is_shown_in_bold_and_nothing_dropped_reads_none():
    text = link_markdown(replace(UDP, dropped=(), fault="link_timeout"))
    assert text.endswith("dropped: none | **LINK FAULT: link_timeout**")


@pytest.mark.parametrize("bad", [-1, 1.5, True, None])
def test_a_link_status_refuses_a_lost_count_that_is_not_a_count(bad):
    with pytest.raises(LowerError, match="lost"):
        LinkStatus(kind="udp", lost=bad)


def test_a_snapshot_carries_its_link_across_a_process_boundary():
    snap = Snapshot(tick=3, link=UDP)
    assert pickle.loads(pickle.dumps(snap)).link == UDP
    assert Snapshot().link == LinkStatus()  # the embedded simulation by default


def test_snapshot_of_an_embedded_loop_reports_the_embedded_lower_computer():
    from app.upper.loop import DockingLoop, LoopConfig
    from app.upper.runtime import snapshot_of

    link = snapshot_of(DockingLoop(LoopConfig(scenario="hold"))).link
    assert link.kind == "embedded" and link.fault is None
    assert (link.sent, link.received, link.lost, link.late, link.holds) == (0, 0, 0, 0, 0)


def test_the_lower_computer_is_asked_every_tenth_of_a_second_and_at_once_on_a_fault(
    monkeypatch,
):
    from app.upper.loop import DockingLoop, LoopConfig
    from app.upper.messages import Command
    from app.upper.runtime import LINK_REFRESH_S, link_status

    loop = DockingLoop(LoopConfig(scenario="hold", sensor_noise=False))
    calls = []
    real = loop.lower.status
    monkeypatch.setattr(loop.lower, "status", lambda: calls.append(1) or real())
    asked = []  # the clock readings at which link_status asked the lower computer

    def snapshot_link(now):
        before = len(calls)
        status = link_status(loop, now)
        if len(calls) > before:
            asked.append(round(now, 6))
        return status

    dt = 0.3 * LINK_REFRESH_S  # asked at k = 0, 4, 8 (0.12 s apart)
    for k in range(10):  # paused: no tick advances, the link is still refreshed
        assert snapshot_link(100.0 + k * dt) == LinkStatus()
    assert asked == [100.0, round(100.0 + 4 * dt, 6), round(100.0 + 8 * dt, 6)]
    loop.submit(Command.make("estop"))  # the faults change: asked at once
    loop.tick()
    snapshot_link(100.0 + 8.5 * dt)
    assert asked[-1] == round(100.0 + 8.5 * dt, 6) and len(asked) == 4
    snapshot_link(100.0 + 9 * dt)
    assert len(asked) == 4


@pytest.fixture(scope="module")
def console():
    from app.console import build_console, make_server
    from app.upper.loop import LoopConfig
    from app.upper.runtime import Runtime

    runtime = Runtime(LoopConfig(scenario="hold", sensor_noise=False), speed=0.0)
    server = make_server("127.0.0.1", 0)
    console = build_console(server, runtime, environment_map=False, start=False)
    yield console
    server.stop()


def test_the_console_shows_the_link_at_its_sync_rate_and_a_fault_at_once(console):
    every = console._every_sync
    base = console.runtime.latest()
    for _ in range(every):  # one whole sync period: the line shows the embedded link
        console.update(base)
    assert console.link_line.handle.content == EMBEDDED_TEXT
    udp = replace(base, link=UDP)
    console._frame = 0  # the next frame is not a sync frame: nothing new is shown
    console.update(udp)
    assert console.link_line.handle.content == EMBEDDED_TEXT
    for _ in range(every):
        console.update(udp)
    assert console.link_line.handle.content == link_markdown(UDP)
    # the loop latches the link's fault among its own: shown in the frame it appears
    faulted = replace(
        udp,
        run_state="fault",
        faults=("link_lower_restart",),
        link=replace(UDP, fault="lower_restart"),
    )
    console._frame = 0
    console.update(faulted)
    assert console.link_line.handle.content.endswith("**LINK FAULT: lower_restart**")
    assert "link_lower_restart" in console.status.handle.content
