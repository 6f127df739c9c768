"""UDP transport, seeded impairments, and the impairment proxy over real loopback sockets."""

import itertools
import random
import time

import pytest

from app.cli import main as cli_main
from app.link.errors import LinkConfigError
from app.link.impaired import ImpairedChannel, Impairer, Impairment
from app.link.proxy import LinkProxy
from app.link.udp import UdpTransport, parse_address


def _drain(transport, n, timeout=2.0):
    got, deadline = [], time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        transport.wait(0.05)
        got += transport.receive()
    return got


def test_udp_accepts_only_its_peer_and_binds_loopback_only():
    with UdpTransport() as a, UdpTransport() as b, UdpTransport() as stranger:
        a.peer, b.peer = b.address, a.address
        assert a.send(b"ping") and stranger.send(b"spoof", to=b.address)
        got = _drain(b, 1)
        time.sleep(0.05)
        got += b.receive()
        assert got == [(b"ping", a.address)] and b.foreign == 1 and b.received == 1
    with pytest.raises(LinkConfigError, match="not loopback"):
        UdpTransport(bind=("0.0.0.0", 0))
    with UdpTransport() as taken, pytest.raises(LinkConfigError, match="cannot bind"):
        UdpTransport(bind=taken.address)


def test_a_stamped_transport_keeps_the_kernels_arrival_time_not_the_read_time():
    with UdpTransport(stamp_arrivals=True) as a, UdpTransport() as b:
        a.peer, b.peer = b.address, a.address
        assert a.arrival_ns is None
        before = time.time_ns()
        assert b.send(b"state")
        assert a.wait(2.0)
        sent_by = time.time_ns()
        time.sleep(0.05)  # the reader is late: the datagram waits in the socket
        read_from = time.time_ns()
        assert a.receive() == [(b"state", b.address)]
        assert before <= a.arrival_ns <= sent_by < read_from - 45_000_000
        stranger = UdpTransport()
        stranger.send(b"spoof", to=a.address)
        time.sleep(0.02)
        kept = a.arrival_ns
        assert a.receive() == [] and a.arrival_ns == kept  # only the peer's datagrams count
        stranger.close()
    with UdpTransport() as a, UdpTransport() as b:  # unstamped: the read time stands in
        a.peer, b.peer = b.address, a.address
        b.send(b"state")
        assert a.wait(2.0)
        time.sleep(0.05)
        read_from = time.time_ns()
        a.receive()
        assert a.arrival_ns >= read_from


@pytest.mark.parametrize("text", ["127.0.0.1", "127.0.0.1:70000", "host:1", "1.2.3.4:x", ":5"])
def test_bad_addresses_are_refused(text):
    with pytest.raises(LinkConfigError):
        parse_address(text)


def test_parse_address():
    assert parse_address("localhost:8") == ("127.0.0.1", 8)
    assert parse_address("127.0.0.2:0") == ("127.0.0.2", 0)


def test_impairments_are_seeded_and_have_their_rates():
    imp = Impairment(loss=0.1, delay_ms=2.0, jitter_ms=1.0, duplicate=0.05, corrupt=0.02)
    runs = []
    for _ in range(2):
        impairer = Impairer(imp, random.Random(42))
        runs.append([impairer.schedule(bytes([i % 256]) * 8, 0.0) for i in range(20000)])
    assert runs[0] == runs[1]  # same seed, same network
    c = impairer.counts
    n = 20000
    assert abs(c["lost"] / n - 0.1) < 4 * (0.1 * 0.9 / n) ** 0.5
    assert abs(c["duplicated"] / (n - c["lost"]) - 0.05) < 4 * (0.05 * 0.95 / n) ** 0.5
    delays = [due for copies in runs[0] for due, _ in copies]
    assert 2e-3 <= min(delays) and max(delays) <= 3e-3
    corrupted = sum(
        1 for i, copies in enumerate(runs[0]) for _, data in copies if data != bytes([i % 256]) * 8
    )
    assert corrupted == c["corrupted"] > 0
    for i, copies in enumerate(runs[0]):  # exactly one bit flipped in a corrupted copy
        for _, data in copies:
            diff = int.from_bytes(data, "little") ^ int.from_bytes(bytes([i % 256]) * 8, "little")
            assert bin(diff).count("1") in (0, 1)


def test_an_impaired_channel_delivers_in_time_order_and_reorders():
    impairer = Impairer(Impairment(reorder=0.3, reorder_ms=7.5), random.Random(1))
    channel = ImpairedChannel(impairer)
    delivered = []
    for i in range(200):  # one datagram every 5 ms; delivery polled at each send
        now = i * 0.005
        channel.send(i.to_bytes(2, "little"), ("127.0.0.1", 1), now)
        delivered += [(int.from_bytes(d, "little"), now) for d, _ in channel.deliver(now)]
    delivered += [(int.from_bytes(d, "little"), 10.0) for d, _ in channel.deliver(10.0)]
    order = [i for i, _ in delivered]
    assert sorted(order) == list(range(200))  # nothing lost, nothing doubled
    late = [i for i, at in delivered if at > i * 0.005]  # held back by 7.5 ms
    assert len(late) == impairer.counts["reordered"] > 30
    inversions = sum(1 for a, b in itertools.pairwise(order) if a > b)
    assert inversions > 0  # later datagrams overtook the held-back ones
    assert all(at >= i * 0.005 + 7.5e-3 - 1e-12 for i, at in delivered if i in late)


@pytest.mark.parametrize(
    "bad",
    [dict(loss=1.5), dict(corrupt=-0.1), dict(delay_ms=float("nan")), dict(jitter_ms=-1.0)],
)
def test_bad_impairments_are_refused(bad):
    with pytest.raises(LinkConfigError):
        Impairment(**bad)


def test_the_proxy_forwards_both_ways_with_its_delay():
    with UdpTransport() as upper, UdpTransport() as lower:
        proxy = LinkProxy(
            ("127.0.0.1", 0), ("127.0.0.1", 0), lower.address, Impairment(delay_ms=3.0)
        ).start()
        try:
            upper.peer, lower.peer = proxy.upper_sock.address, proxy.lower_sock.address
            t0 = time.perf_counter()
            upper.send(b"command")
            assert _drain(lower, 1)[0][0] == b"command"
            t1 = time.perf_counter()
            lower.send(b"state")
            assert _drain(upper, 1)[0][0] == b"state"
            t2 = time.perf_counter()
            assert t1 - t0 >= 3e-3 and t2 - t1 >= 3e-3
            with UdpTransport() as stranger:  # only --lower may talk to the lower side
                stranger.send(b"x", to=proxy.lower_sock.address)
                time.sleep(0.1)
            assert proxy.counts()["foreign_at_lower_side"] == 1
        finally:
            proxy.close()


@pytest.mark.parametrize(
    "argv",
    [
        ["--upper-side", "127.0.0.1:0", "--lower-side", "127.0.0.1:0"],  # --lower missing
        ["--upper-side", "127.0.0.1", "--lower-side", "127.0.0.1:0", "--lower", "127.0.0.1:9"],
        ["--loss", "2", "--upper-side", "127.0.0.1:0", "--lower-side", ":0", "--lower", ":9"],
        [
            "--upper-side",
            "127.0.0.1:0",
            "--lower-side",
            "127.0.0.1:0",
            "--lower",
            "127.0.0.1:9",
            "--jitter-ms",
            "-1",
        ],
        [
            "--upper-side",
            "127.0.0.1:0",
            "--lower-side",
            "127.0.0.1:0",
            "--lower",
            "127.0.0.1:9",
            "--reorder",
            "x",
        ],
    ],
)
def test_link_proxy_cli_refuses_bad_arguments_with_exit_code_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(["link-proxy", *argv])
    assert exc.value.code == 2 and "error" in capsys.readouterr().err


def test_link_proxy_cli_refuses_what_it_cannot_bind_and_runs_for_its_duration(capsys):
    common = ["--lower-side", "127.0.0.1:0", "--lower", "127.0.0.1:9"]
    assert cli_main(["link-proxy", "--upper-side", "10.1.2.3:0", *common]) == 2
    assert "not loopback" in capsys.readouterr().err
    with UdpTransport() as taken:
        port = taken.address[1]
        assert cli_main(["link-proxy", "--upper-side", f"127.0.0.1:{port}", *common]) == 2
    t0 = time.monotonic()
    argv = ["link-proxy", "--upper-side", "127.0.0.1:0", *common, "--duration", "0.2"]
    assert cli_main(argv) == 0
    assert 0.2 <= time.monotonic() - t0 < 2.0
