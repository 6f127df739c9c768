"""A non-blocking UDP transport for the link, bound to loopback unless told otherwise.

One socket, one peer: :meth:`UdpTransport.send` goes to the peer, :meth:`UdpTransport.receive`
returns only datagrams whose source is exactly the peer (IP and port); anything else is
dropped here and counted in ``foreign`` (the rules check the source again).

With ``stamp_arrivals`` the kernel stamps each datagram when it arrives (Linux
SO_TIMESTAMPNS, CLOCK_REALTIME) and :attr:`UdpTransport.arrival_ns` keeps the stamp of the
newest one from the peer: how long a datagram waited before its reader ran, which the read
time alone cannot say (a reader stalled waiting for a core or the GIL reads late). Where the
OS has no such stamp, the read time stands in.
"""

from __future__ import annotations

import ipaddress
import select
import socket
import struct
import sys
import time

from app.link.errors import LinkConfigError
from app.link.lower_rules import Address, check_address

MAX_DATAGRAM = 2048  # larger than any link datagram: an oversized one arrives cut, and is refused
# Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS; asm-generic and x86): not in Python's socket module
SO_TIMESTAMPNS = 35 if sys.platform == "linux" else None
_TIMESPEC = struct.Struct("@qq")  # struct timespec on a 64-bit Linux: tv_sec, tv_nsec


def parse_address(text: str) -> Address:
    """``HOST:PORT`` (IPv4 address or ``localhost``; port 0..65535) as a (host, port) pair."""
    if not isinstance(text, str) or text.count(":") != 1:
        raise LinkConfigError(f"address must be HOST:PORT, got {text!r}")
    host, _, port_text = text.partition(":")
    host = "127.0.0.1" if host == "localhost" else host
    try:
        ipaddress.IPv4Address(host)
    except ValueError as exc:
        raise LinkConfigError(f"host must be an IPv4 address or localhost, got {host!r}") from exc
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise LinkConfigError(f"port must be an integer in 0..65535, got {port_text!r}")
    return host, int(port_text)


_ANC_SPACE = socket.CMSG_SPACE(_TIMESPEC.size)


def _arrival_ns(ancillary) -> int:
    """The kernel's arrival stamp among ``ancillary`` (recvmsg's), else now [ns, realtime]."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(data)
            return sec * 1_000_000_000 + nsec
    return time.time_ns()


def is_loopback(address: Address) -> bool:
    return ipaddress.IPv4Address(address[0]).is_loopback


class UdpTransport:
    """A bound, non-blocking UDP socket talking to one ``peer``.

    ``bind`` must be a loopback address unless ``allow_remote`` (a cell network is a
    deliberate choice, never a default). ``peer`` may be set later (a proxy learns it).
    """

    def __init__(
        self,
        bind: Address = ("127.0.0.1", 0),
        peer: Address | None = None,
        allow_remote: bool = False,
        stamp_arrivals: bool = False,
    ):
        check_address("bind", bind)
        if not allow_remote and not is_loopback(bind):
            raise LinkConfigError(
                f"bind {bind[0]} is not loopback (allow_remote / --allow-remote to use it)"
            )
        self.peer = check_address("peer", peer) if peer is not None else None
        self.sent = self.received = self.foreign = self.send_errors = 0
        # CLOCK_REALTIME [ns] the newest datagram from the peer arrived (None before one)
        self.arrival_ns: int | None = None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setblocking(False)
            self._sock.bind(bind)
        except OSError as exc:
            self._sock.close()
            raise LinkConfigError(f"cannot bind UDP {bind[0]}:{bind[1]}: {exc}") from exc
        self._stamped = False
        if stamp_arrivals and SO_TIMESTAMPNS is not None:
            try:
                self._sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self._stamped = True
            except OSError:  # not offered: the read time stands in
                pass

    @property
    def address(self) -> Address:
        """The bound (host, port), the real port when bound to port 0."""
        return self._sock.getsockname()

    def fileno(self) -> int:
        return self._sock.fileno()

    def send(self, data: bytes, to: Address | None = None) -> bool:
        """Send one datagram to the peer (or ``to``); False if the OS refused it."""
        target = to if to is not None else self.peer
        if target is None:
            raise LinkConfigError("no peer to send to")
        try:
            self._sock.sendto(data, target)
        except OSError:  # buffer full, unreachable: the link counts it as loss
            self.send_errors += 1
            return False
        self.sent += 1
        return True

    def receive_any(
        self, limit: int = 256, stamps: list | None = None
    ) -> list[tuple[bytes, Address]]:
        """Every datagram waiting (up to ``limit``), whatever its source; ``stamps``, if
        given, gets each one's arrival [ns, CLOCK_REALTIME] (kernel stamp, else read time)."""
        out = []
        for _ in range(limit):
            try:
                if self._stamped:
                    data, anc, _, source = self._sock.recvmsg(MAX_DATAGRAM, _ANC_SPACE)
                else:
                    data, source = self._sock.recvfrom(MAX_DATAGRAM)
                    anc = ()
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # an ICMP error reported on the socket: nothing to read
                continue
            out.append((data, source))
            if stamps is not None:
                stamps.append(_arrival_ns(anc))
        return out

    def receive(self, limit: int = 256) -> list[tuple[bytes, Address]]:
        """The datagrams waiting from the peer; others are dropped and counted in ``foreign``."""
        out, stamps = [], []
        got = self.receive_any(limit, stamps)
        for (data, source), stamp in zip(got, stamps, strict=True):
            if self.peer is None or source != self.peer:
                self.foreign += 1
                continue
            out.append((data, source))
            self.arrival_ns = stamp
        self.received += len(out)
        return out

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` [s] for a datagram to read; True if one is waiting."""
        readable, _, _ = select.select([self._sock], [], [], max(0.0, timeout))
        return bool(readable)

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> UdpTransport:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
