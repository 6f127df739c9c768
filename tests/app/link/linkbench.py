"""Scripted upper and lower sides over real loopback UDP, for the link's end-to-end tests and
its benchmark.

The lower side's legs are a stand-in leg model for these tests ONLY: they follow the applied
set-point exactly (length and rate integrated from the references, ``Setpoint.at``), which is
enough to check the link's rules, not the robot. The lower side checks every command it
applies against the bytes the upper side really sent (so a corrupted, replayed, spoofed or
stale command applied is caught and listed in ``violations``).
"""

from __future__ import annotations

import math
import threading
import time

from app.link.errors import LinkError
from app.link.interface import LegCommand
from app.link.lower_link import LowerLink
from app.link.lower_rules import LegLimits, LowerConfig, LowerRules
from app.link.protocol import DriveState, decode_command, encode_command, new_session_id
from app.link.udp import UdpTransport
from app.link.udp_lower import UdpLowerComputer
from app.link.upper_rules import UpperConfig, UpperRules

T_NS = 5_000_000
T = 0.005
LIMITS = LegLimits((0.4,) * 6, (0.8,) * 6, rate_max=0.1, accel_max=2.0)
HOME = (0.60, 0.61, 0.62, 0.63, 0.64, 0.65)
ZERO = (0.0,) * 6
AMPLITUDE = 0.005  # [m]
OMEGA = 2 * math.pi * 0.5  # [rad/s]
BLEND = 0.5  # [s]


class ScriptedLower(threading.Thread):
    """The lower computer's link, paced at 200 Hz, with the stand-in leg model."""

    def __init__(self, transport, peer, session=None, length=HOME):
        super().__init__(name="scripted-lower", daemon=True)
        self.transport = transport
        transport.peer = peer
        self.rules = LowerRules(LowerConfig(peer=peer, limits=LIMITS), session or new_session_id())
        self.link = LowerLink(self.transport, self.rules)
        self.sent_by_upper: dict[int, dict[int, bytes]] = {}  # upper session -> seq -> bytes
        self.length, self.rate = tuple(length), ZERO
        self.log = []  # per period: (t_ns, drive_state, length at the start, applied seq or 0)
        self.ends = []  # per period: the set-point's length at its end
        self.violations = []
        self.lateness_ns = []
        self.stop = threading.Event()
        self._last_applied = {}

    def _check(self, sp, newest_before):
        cmd = sp.command
        if cmd is None or sp.drive_state is not DriveState.RUN:
            return
        if cmd.echo != newest_before:
            self.violations.append(f"applied seq {cmd.sequence} echoes {cmd.echo}, not the newest")
        if cmd.sequence <= self._last_applied.get(cmd.session, 0):
            self.violations.append(f"applied seq {cmd.sequence} again or out of order")
        self._last_applied[cmd.session] = cmd.sequence
        sent = self.sent_by_upper.get(cmd.session, {}).get(cmd.sequence)
        if sent != encode_command(cmd):
            self.violations.append(f"applied seq {cmd.sequence} is not what the upper sent")

    def run(self):
        due = time.monotonic_ns()
        periods = 1
        while not self.stop.is_set():
            self.lateness_ns.append(time.monotonic_ns() - due)
            newest_before = self.rules.newest_state
            sp = self.link.period(self.length, self.rate, ZERO, periods=periods)
            self._check(sp, newest_before)
            self.log.append(
                (due, sp.drive_state, sp.length, sp.command.sequence if sp.command else 0)
            )
            self.length, self.rate = sp.at(T)
            self.ends.append(self.length)
            due += T_NS
            now, periods = time.monotonic_ns(), 1
            if now > due:  # skip missed periods (counted by the rules), never burst
                skipped = (now - due) // T_NS + 1
                due += skipped * T_NS
                periods += skipped
            self.link.listen_until(due)
        self.transport.close()


class ScriptedUpper(threading.Thread):
    """The upper computer's link: answers each State with a sine about the pose it armed at,
    and re-arms (the operator) ``rearm_after`` [s] after a fault once States arrive."""

    def __init__(self, transport, lower, sent_by_upper, rearm_after=0.05, rtt_window=4000):
        super().__init__(name="scripted-upper", daemon=True)
        self.transport = transport
        transport.peer = lower
        config = UpperConfig(lower=lower, rtt_window=rtt_window)
        self.rules = UpperRules(config, new_session_id(), time.monotonic_ns())
        self.lower = UdpLowerComputer(self.transport, self.rules)
        self.sent = sent_by_upper.setdefault(self.rules.session, {})
        send = self.transport.send

        def recording_send(data, to=None):
            self.sent[decode_command(data).sequence] = data
            return send(data, to)

        self.transport.send = recording_send
        self.raw_send = send  # a test's own datagrams from this socket, not recorded
        self.rearm_after = rearm_after
        self.arms = []  # (t_ns, measured length armed at)
        self.faults = []  # (t_ns, fault)
        self.stop = threading.Event()
        self._origin = None

    def _references(self, now_ns):
        """A sine about HOME on the run's clock; after each arm, the offset of the pose armed
        at decays to zero over BLEND seconds (a smoothstep), so the references start at the
        measured pose and never wander off with repeated re-arms."""
        if self._origin is None:
            return LegCommand(HOME, ZERO, ZERO)
        t_arm, l_arm = self._origin
        t = (now_ns - self.rules.start_ns) * 1e-9
        s, c = math.sin(OMEGA * t), math.cos(OMEGA * t)
        u = min(max((now_ns - t_arm) * 1e-9 / BLEND, 0.0), 1.0)
        w = 1.0 - 3.0 * u * u + 2.0 * u**3
        dw = (-6.0 * u + 6.0 * u * u) / BLEND if u < 1.0 else 0.0
        ddw = (-6.0 + 12.0 * u) / BLEND**2 if u < 1.0 else 0.0
        t_a = (t_arm - self.rules.start_ns) * 1e-9
        offset = [
            x - h - AMPLITUDE * math.sin(OMEGA * t_a) for x, h in zip(l_arm, HOME, strict=True)
        ]
        return LegCommand(
            tuple(h + AMPLITUDE * s + e * w for h, e in zip(HOME, offset, strict=True)),
            tuple(AMPLITUDE * OMEGA * c + e * dw for e in offset),
            tuple(-AMPLITUDE * OMEGA**2 * s + e * ddw for e in offset),
        )

    def _operator(self, now_ns):
        if self.rules.armed:
            return
        if self.faults and now_ns - self.faults[-1][0] < self.rearm_after * 1e9:
            return
        state = self.rules.newest
        if state is None:
            return
        try:
            self.lower.arm()
        except LinkError:
            return
        self._origin = (time.monotonic_ns(), state.leg_length)
        self.arms.append((self._origin[0], state.leg_length))

    def run(self):
        while not self.stop.is_set():
            now = time.monotonic_ns()
            fault = self.rules.fault
            if fault and (not self.faults or self.faults[-1][1] != fault or self._origin):
                self.faults.append((now, fault))
                self._origin = None
            self._operator(now)
            self.lower.exchange(self._references(time.monotonic_ns()))
        self.transport.close()


def direct_pair(lower_port=0, upper_port=0):
    """A lower and an upper side talking directly (not started)."""
    lower_transport = UdpTransport(("127.0.0.1", lower_port))
    upper_transport = UdpTransport(("127.0.0.1", upper_port))
    lower = ScriptedLower(lower_transport, upper_transport.address)
    upper = ScriptedUpper(upper_transport, lower_transport.address, lower.sent_by_upper)
    return lower, upper


def proxied_pair(impairment, seed=0):
    """A lower and an upper side talking through a LinkProxy (not started; proxy running)."""
    from app.link.proxy import LinkProxy

    lower_transport, upper_transport = UdpTransport(), UdpTransport()
    proxy = LinkProxy(
        ("127.0.0.1", 0),
        ("127.0.0.1", 0),
        lower_transport.address,
        impairment,
        seed=seed,
        upper=upper_transport.address,
    ).start()
    lower = ScriptedLower(lower_transport, proxy.lower_sock.address)
    upper = ScriptedUpper(upper_transport, proxy.upper_sock.address, lower.sent_by_upper)
    return lower, upper, proxy


def stop_all(*parts):
    for part in parts:
        part.stop.set()
    for part in parts:
        if isinstance(part, threading.Thread) and part.is_alive():
            part.join(timeout=2.0)
