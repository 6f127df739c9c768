"""``stewart-dock lower-sim``: the simulated robot behind the link, as a lower computer.

The embedded lower computer (app/lower/embedded.py: the Pinocchio plant with its closed
loops, the six-axis sensor, pin/hole contact, the output gate and the leg servo at 1 kHz)
behind :class:`~app.link.lower_link.LowerLink` and :class:`~app.link.lower_rules.LowerRules`,
paced at real time like KUKA's RSI simulators or libfranka's mock server: a tool to
commission the console and the experiments without the robot, and the other end of the
link's acceptance tests.

Per 5 ms period, at its boundary k: the rules decide (the coasting of the last set-point, the
ramp to rest of a hold, the E-stop's measured pose, or a command that came too late for its
own period), and the State with the legs and the raw wrench measured at the boundary goes
up. Then the embedded lower computer runs the period's 1 ms substeps
(:meth:`EmbeddedLower.run_substeps`): those that start before the command answering State k
arrived on the boundary's set-point, from the first that starts after its arrival on the
command's (a drive taking a new set-point at its next servo cycle), computed once the
command is there (:meth:`LowerLink.listen_for_switch`), or once the substeps have started
with nothing arrived. Until the next boundary :meth:`LowerLink.listen_until`
checks every datagram as it arrives. An E-stop latches in the rules at once; one that
arrives before the period's command stops the substeps from the one after its arrival, one
that arrives after it (the period's substeps already computed) from the next boundary, at
most 4 ms later.

A fault the embedded servo latches (its output gate's ``gate_*`` / ``leg_*``, a diverged
plant) holds the robot there (the drive's own reaction) and is reported as drive fault bit
16 (``DRIVE_FAULT``) in an ESTOP drive state: the upper computer faults, and the operator's
clear (HOLD + CLEAR_ESTOP) releases it into HOLD with the servo restarted from the
measured legs. The plant starts at rest where ``--scenario`` starts (with the fixed segment
where ``--misalignment`` puts it), so a run over the link starts at the same pose as the
embedded one. SIGTERM or SIGINT end it, with a one-line summary of its counts.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from app.link.cli_args import address_arg, seconds_arg
from app.link.errors import LinkConfigError
from app.link.lower_link import LowerLink
from app.link.lower_rules import (
    APPLY_AT,
    Address,
    LegLimits,
    LowerConfig,
    LowerRules,
    Setpoint,
    check_address,
)
from app.link.protocol import DriveState, Mode, encode_command, new_session_id
from app.link.realtime import freeze_heap, set_realtime
from app.link.udp import UdpTransport, is_loopback

DRIVE_FAULT = 1 << 16  # fault bit: the embedded servo latched a fault (named on stderr)
# the largest leg acceleration a RUN command may carry [m/s^2]: the legs' 3000 N rated force
# on the ~100 kg leg-space inertia gives ~30 m/s^2; no planned reference comes near it
ACCEL_MAX = 30.0
SCENARIOS = ("hold", "response", "tracking", "docking")
MOTIONS = ("arsmc", "inverse-dynamics", "position")


def leg_limits(geometry) -> LegLimits:
    """The references the lower computer accepts: the output gate's stroke (with its margin),
    the legs' rated speed [m/s] and :data:`ACCEL_MAX`."""
    from app.lower.safety import GateLimits, SafetyParams

    gate = GateLimits.for_geometry(geometry, SafetyParams())
    return LegLimits(
        tuple(float(v) for v in gate.length_min),
        tuple(float(v) for v in gate.length_max),
        rate_max=float(geometry.max_leg_speed),
        accel_max=ACCEL_MAX,
    )


@dataclass(frozen=True)
class LowerSimConfig:
    """What lower-sim runs: its ``listen`` address, the only ``peer`` it accepts, the
    ``scenario`` whose start pose the plant starts at, the servo (``motion``), the fixed
    segment's ``misalignment`` ("X,Z,RX,RY,RZ" [mm, deg] or None), the noise ``seed``,
    ``allow_remote`` (non-loopback addresses), ``duration`` [s] (0: until stopped) and
    ``apply_at`` (when a command takes effect: app.link.lower_rules.LowerConfig)."""

    listen: Address
    peer: Address
    scenario: str = "hold"
    motion: str = "arsmc"
    misalignment: str | None = None
    seed: int = 0
    allow_remote: bool = False
    duration: float = 0.0
    apply_at: str = "arrival"

    def __post_init__(self):
        for name in ("listen", "peer"):
            addr = check_address(name, getattr(self, name))
            if not self.allow_remote and not is_loopback(addr):
                raise LinkConfigError(f"--{name} {addr[0]} is not loopback (--allow-remote)")
        if self.scenario not in SCENARIOS:
            raise LinkConfigError(f"scenario must be one of {SCENARIOS}, got {self.scenario!r}")
        if self.motion not in MOTIONS:
            raise LinkConfigError(f"controller must be one of {MOTIONS}, got {self.motion!r}")
        if not (np.isfinite(self.duration) and self.duration >= 0):
            raise LinkConfigError(f"duration must be >= 0 s, got {self.duration}")
        if self.apply_at not in APPLY_AT:
            raise LinkConfigError(f"apply_at must be one of {APPLY_AT}, got {self.apply_at!r}")


def build_embedded(config: LowerSimConfig):
    """The embedded lower computer at rest where the scenario starts (LinkConfigError on a
    bad misalignment)."""
    from app.lower.embedded import EmbeddedLower
    from app.upper.scenarios import make
    from app.upper.world import DockingCell, Misalignment, WorldError
    from robot.geometry import StewartGeometry
    from robot.kinematics import pose_to_matrix

    try:
        mis = Misalignment.parse(config.misalignment) if config.misalignment else Misalignment()
    except WorldError as exc:
        raise LinkConfigError(str(exc)) from exc
    cell = DockingCell(geometry=StewartGeometry(), misalignment=mis)
    lower = EmbeddedLower(cell, seed=config.seed, motion=config.motion)
    p_face, R = pose_to_matrix(make(config.scenario, cell).start_face_pose)
    lower.reset(p_face - R @ cell.geometry.face_in_platform, R)
    return lower


class LowerSim:
    """One embedded lower computer served over ``link``, paced by ``clock`` [ns]."""

    def __init__(
        self,
        embedded,
        link: LowerLink,
        clock: Callable[[], int] = time.monotonic_ns,
        audit: bool = False,
    ):
        self.embedded = embedded
        self.link = link
        self.rules = link.rules
        self._clock = clock
        self._period_ns = round(self.rules.config.period * 1e9)
        self._zero = np.zeros(6)
        self._stopped = False  # the embedded servo holds in its own E-stop
        self.periods = 0
        self.skipped = 0
        self.overruns = 0  # boundaries served late by less than a period
        self.drive_faults: tuple[str, ...] = ()
        self.peak_contact_n = 0.0  # the largest pin/face contact force seen [N]
        self.phase = ""  # the docking phase after the last period
        self.run_since: float | None = None  # plant time [s] of the first period in RUN
        self.docked_after: float | None = None  # [s] from run_since to the phase "docked"
        # the peak contact force [N] until 1 s after docked: the docking experiment's window
        self.peak_to_docked_1s = 0.0
        # per applied RUN command: (upper session, sequence, echo, the newest State when it
        # was applied, CRC-32 of its datagram's bytes before its CRC field (that of a whole
        # valid datagram is the same constant for all), the first substep of its period it
        # drove (n_sub: none, applied from the next boundary), its arrival after that State
        # [us]): what an audit checks against what the upper sent
        self.applied: list[tuple[int, ...]] | None = [] if audit else None
        self.measured = embedded.measure()

    def _command(self, sp: Setpoint):
        """The embedded lower computer's command for the rules' set-point."""
        from app.lower.interface import LegCommand

        emb = self.embedded
        if sp.drive_state is DriveState.ESTOP:
            self._stopped = True
            return LegCommand(np.array(sp.length), self._zero, self._zero, mode="estop")
        if self._stopped:  # CLEAR_ESTOP applied: the servo restarts from the measured legs
            emb.clear()
            emb.arm()
            self._stopped = False
            self.drive_faults = ()
        return LegCommand(np.array(sp.length), np.array(sp.rate), np.array(sp.accel))

    def _follow(self, sp: Setpoint):
        """Run the period on the rules' set-point ``sp`` until the period's command (or an
        E-stop) arrives, then on that from the first substep that starts after its arrival,
        the rest of the period at once. The substeps before the arrival cannot depend on it,
        so this is what stepping each substep at its wall time gives. Listened for until
        the last substep but one starts (then those started run) and then until the last
        starts: at most one substep is left to compute in the period's last millisecond.
        With ``apply_at`` "boundary" the whole period runs at once at its start (an E-stop
        then stops the drives from the next boundary)."""
        emb, rules, n = self.embedded, self.rules, self.embedded.n_sub
        before = self._command(sp)
        emb.begin_period(None)
        k, switch = 0, None
        if rules.config.apply_at == "boundary":  # the whole period at once, at its start
            emb.run_substeps(before, n)
            k = n
        for stop in (n - 2, n - 1):  # listen until substep ``stop`` starts; nothing arrived:
            if stop < k:  # ... the substeps up to it (they have started) run on ``sp``
                continue
            switch = self.link.listen_for_switch(rules.substep_start_ns(stop))
            if switch is not None:
                break
            k = stop + 1
            emb.run_substeps(before, k)
        if switch is not None:
            j = max(k, switch.substep)
            if j > k:
                emb.run_substeps(before, j)
            self._audit(switch.setpoint, rules.newest_state, j)
            emb.run_substeps(self._command(switch.setpoint), n)
        m = emb.end_period()
        if m.sim is not None:
            if m.sim.contact is not None:
                force = float(m.sim.contact.max_contact_force)
                self.peak_contact_n = max(self.peak_contact_n, force)
            self.phase = getattr(m.sim.phase, "value", str(m.sim.phase))
        if m.faults and not self.drive_faults:
            self.drive_faults = tuple(m.faults)
            self.rules.drive_stop(DRIVE_FAULT)
            print(f"lower-sim: drive fault {', '.join(m.faults)}: stopped", file=sys.stderr)
        return m

    def boundary(self, periods: int = 1) -> None:
        """One period boundary: decide, send the State measured now, run the period (each
        substep at its start, switched to the State's answer from the substep after it
        arrived)."""
        m = self.measured
        newest = self.rules.newest_state
        sp = self.link.period(
            m.leg_lengths, m.leg_rates, m.wrench_raw, int(m.wrench_sample) & 0xFFFFFFFF, periods
        )
        self._audit(sp, newest, self.embedded.n_sub)
        start = m.time
        self.measured = self._follow(sp)
        self.periods += 1
        if self.run_since is None and self.rules.drive_state is DriveState.RUN:
            self.run_since = start
        if self.docked_after is None and self.run_since is not None and self.phase == "docked":
            self.docked_after = self.measured.time - self.run_since
        if self.docked_after is None or (
            self.measured.time - self.run_since <= self.docked_after + 1.0
        ):
            self.peak_to_docked_1s = self.peak_contact_n

    def _audit(self, sp: Setpoint, newest: int, substep: int) -> None:
        cmd = sp.command
        applied = cmd is not None and cmd.mode is Mode.RUN and sp.drive_state is DriveState.RUN
        if self.applied is not None and applied:
            crc = zlib.crc32(encode_command(cmd)[:-4])  # its content (its CRC field)
            rtt = self.rules.applied_rtt_us
            self.applied.append((cmd.session, cmd.sequence, cmd.echo, newest, crc, substep, rtt))

    def run(self, stop: threading.Event, duration: float = 0.0) -> None:
        """Serve at real time until ``stop`` is set (or ``duration`` [s] has passed). A
        period whose substeps end after the next boundary was due (its last substep is
        computed in the period's last millisecond when no command came) sends the next State
        at once, late by the overrun (counted in ``overruns``); a boundary more than a
        period late skips the periods it missed (counted as missed by the rules). It never
        bursts to catch up."""
        due = start = self._clock()
        end = start + round(duration * 1e9) if duration > 0 else None
        periods = 1
        while not stop.is_set() and (end is None or due < end):
            self.boundary(periods)
            due += self._period_ns
            now, periods = self._clock(), 1
            if now > due + self._period_ns:
                skipped = (now - due) // self._period_ns
                due += skipped * self._period_ns
                periods += skipped
                self.skipped += skipped
            elif now > due:
                self.overruns += 1
            self.link.listen_until(due)

    def summary(self) -> str:
        """One line of the counts since start."""
        c = self.link.counts()
        dropped = ", ".join(f"{r} {n}" for r, n in c.dropped) or "none"
        faults = ", ".join(self.drive_faults) or "none"
        docked = ""
        if self.docked_after is not None:
            docked = (
                f" (docked {self.docked_after:.3f} s after the first period in RUN; peak "
                f"contact force until 1 s after {self.peak_to_docked_1s:.1f} N)"
            )
        return (
            f"lower-sim: session {self.rules.session:#010x}, {self.periods} periods "
            f"({self.skipped} skipped, {self.overruns} served late), received {c.received}, "
            f"accepted {c.accepted}, applied {c.applied}, dropped {c.dropped_total} "
            f"({dropped}), missed {c.missed} "
            f"(late {c.late}), "
            f"timeouts {c.timeouts}, holds {c.holds}, peer restarts {c.peer_restarts}, "
            f"E-stops {c.estops}, drive faults {faults}, final state "
            f"{self.rules.drive_state.name}, peak contact force {self.peak_contact_n:.1f} N, "
            f"phase {self.phase or 'none'}{docked}"
        )

    def write_audit(self, path) -> None:
        """The applied RUN commands, one JSON list per line (see :attr:`applied`)."""
        with open(path, "w") as fh:
            for row in self.applied or ():
                fh.write(json.dumps(row) + "\n")


def start(config: LowerSimConfig, session: int | None = None, audit: bool = False) -> LowerSim:
    """Bind (first, so a bad address fails before the plant is built), build, and return a
    LowerSim ready to :meth:`LowerSim.run`; LinkConfigError when it cannot start."""
    transport = UdpTransport(config.listen, peer=config.peer, allow_remote=config.allow_remote)
    try:
        embedded = build_embedded(config)
        rules = LowerRules(
            LowerConfig(
                peer=config.peer, limits=leg_limits(embedded.geometry), apply_at=config.apply_at
            ),
            session or new_session_id(),
        )
        return LowerSim(embedded, LowerLink(transport, rules), audit=audit)
    except BaseException:
        transport.close()
        raise


class ServeThread(threading.Thread):
    """lower-sim in a daemon thread of this process (for tests and benchmarks)."""

    def __init__(self, sim: LowerSim, duration: float = 0.0):
        super().__init__(name="lower-sim", daemon=True)
        self.sim, self.duration, self.stop = sim, duration, threading.Event()

    def run(self) -> None:
        try:
            self.sim.run(self.stop, self.duration)
        finally:
            self.sim.link.transport.close()

    def close(self) -> None:
        self.stop.set()
        if self.is_alive():
            self.join(timeout=5.0)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``lower-sim`` subcommand's options (argparse exits with code 2 on a bad one)."""
    p.add_argument(
        "--listen", type=address_arg, required=True, help="HOST:PORT this lower computer binds"
    )
    p.add_argument(
        "--peer",
        type=address_arg,
        required=True,
        help="HOST:PORT of the upper computer (its --listen, or a link-proxy's --lower-side): "
        "the only source accepted",
    )
    p.add_argument("--scenario", default="hold", choices=SCENARIOS, help="where the plant starts")
    p.add_argument("--controller", default="arsmc", choices=MOTIONS, help="the leg servo")
    p.add_argument(
        "--misalignment",
        default=None,
        help="X,Z,RX,RY,RZ of the fixed segment [mm, mm, deg, deg, deg]; with a leading minus "
        "write --misalignment=-3,3,0.5,-0.5,0.5",
    )
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    p.add_argument("--duration", type=seconds_arg, default=0.0, help="stop after [s]; 0: run on")
    p.add_argument("--allow-remote", action="store_true", help="allow non-loopback addresses")
    p.add_argument(
        "--apply-at",
        default="arrival",
        choices=APPLY_AT,
        help="a command takes effect from the substep after its arrival (default) or from the "
        "next boundary, one period later (the protocol's first timing)",
    )
    p.add_argument(
        "--audit",
        default=None,
        metavar="PATH",
        help="at exit, write every applied RUN command (upper session, sequence, echo, newest "
        "State, CRC-32 of its datagram before its CRC field, the first substep of its period it "
        "drove (5: from the next boundary), its arrival after that State [us]) to PATH, one "
        "JSON list per line",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        choices=range(0, 100),
        metavar="0..99",
        help="SCHED_FIFO priority of the servo loop, as a drive's (0: normal priority)",
    )


def run_from_args(args: argparse.Namespace) -> int:
    """Run lower-sim as the CLI asked; 2 on a configuration it cannot start with."""
    try:
        config = LowerSimConfig(
            listen=args.listen,
            peer=args.peer,
            scenario=args.scenario,
            motion=args.controller,
            misalignment=args.misalignment,
            seed=args.seed,
            allow_remote=args.allow_remote,
            duration=args.duration,
            apply_at=args.apply_at,
        )
        sim = start(config, audit=bool(args.audit))
    except LinkConfigError as exc:
        print(f"lower-sim: {exc}", file=sys.stderr)
        return 2
    freeze_heap()  # the plant's, Pinocchio's and numba's objects: no full collection stalls it
    scheduling = set_realtime(args.rt_priority)
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
    host, port = sim.link.transport.address
    print(
        f"lower-sim: listening on {host}:{port}, peer {config.peer[0]}:{config.peer[1]}, "
        f"session {sim.rules.session:#010x}, scenario {config.scenario}, "
        f"controller {config.motion}, {scheduling}",
        flush=True,
    )
    try:
        sim.run(stop, config.duration)
    finally:
        sim.link.transport.close()
    if args.audit:
        sim.write_audit(args.audit)
    print(sim.summary(), flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="stewart-dock lower-sim", description=__doc__)
    add_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
