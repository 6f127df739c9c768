"""A lower computer across the UDP link, as the upper computer's loop sees every lower
computer: an :class:`app.lower.interface.LowerComputer`.

Per control period :meth:`RemoteLower.period` answers the newest State with the period's
:class:`~app.lower.interface.LegCommand` (through :class:`~app.link.udp_lower.UdpLowerComputer`
and :class:`~app.link.upper_rules.UpperRules`: RUN while armed, HOLD otherwise, ESTOP at once)
and waits for the next State, so the lower computer's clock paces the loop (real time). The
platform pose is not on the wire: it is the forward kinematics of the measured legs
(robot.kinematics.forward_kinematics), warm-started from the last pose, so the solution stays
on the robot's assembly branch and takes two or three Newton steps.

Decisions, as a real robot imposes them:

- ``reset`` is refused: the real robot is where it is; a run starts from the measured pose.
  (A "reset" to where the robot already is, at rest, changes nothing and is accepted: a run
  whose scenario starts where lower-sim put the robot.)
- ``configure`` (the servo's controller and gains) is refused: the servo belongs to the lower
  computer (``stewart-dock lower-sim --controller``; a drive's own commissioning); a call
  that changes nothing is accepted.
- An injected wrench is refused, and latches the link fault ``injection_refused`` (the loop
  holds): protocol version 1 carries no wrench down, and a virtual wrench added to the sensed
  one would move a real robot in the cell by a force nobody applied. Injection tests run on
  the embedded simulation.
- While the loop does not call :meth:`period` for 16 periods (the console paused, or the
  seconds a loop takes to start), a keeper thread answers each State with HOLD, so the lower
  computer is never left unanswered (it would time out into its own hold) and the upper's
  watchdog keeps running.
  The next RUN period re-arms from the measured pose; so does the first one of a run. After a
  link fault (no State for 3 periods, a restarted lower computer, a hold it reports), an
  explicit :meth:`arm` by the operator is needed.
- Drive-specific fault bits (16..31) of a State read as the lower computer's fault
  ``drive_fault`` (lower-sim sets bit 16 when its servo latched a fault; it stops, in ESTOP).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from app.link.errors import LinkError
from app.link.lower_rules import ZERO6, Address
from app.link.protocol import DriveState, State, new_session_id
from app.link.udp import UdpTransport
from app.link.udp_lower import UdpLowerComputer
from app.link.upper_rules import UpperConfig, UpperCounts, UpperRules
from app.lower.interface import LegCommand, LinkStatus, LowerError, Measured

DRIVE_FAULT_MASK = 0xFFFF0000
INJECTION_REFUSED = "injection_refused"
# periods without a call of period() before the keeper answers HOLD: a loop that has stopped
# calling (paused, starting), never a stall of a running one (76 ms seen here at SCHED_FIFO);
# below the lower computer's own 20-period timeout, which it would otherwise run into
KEEPER_AFTER = 16
RESET_TOLERANCE = 1e-3  # [m] a "reset" to where the robot is: the lower's ARM tolerance
RESET_SPEED = 5e-3  # [m/s] and at rest (the loop's own at-rest speed)


class RemoteLowerError(LinkError, LowerError):
    """A request a lower computer across the link refuses (nothing changed)."""


def _ro(values) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


class RemoteLower:
    """A LowerComputer across UDP: ``link`` is the upper end; ``geometry`` the robot's (for
    the forward kinematics); ``n_sub`` the lower computer's substeps per period [-] (the
    loop's); ``measuring_range`` (6,) the sensor's saturation per channel [N, N*m];
    ``connect_timeout`` [s] for the first State; ``motion`` the servo the lower computer is
    said to run (it is chosen there: :meth:`configure` only accepts it unchanged)."""

    def __init__(
        self,
        link: UdpLowerComputer,
        geometry,
        n_sub: int = 5,
        measuring_range=None,
        connect_timeout: float = 3.0,
        clock: Callable[[], int] = time.monotonic_ns,
        motion: str = "arsmc",
    ):
        from robot.sensor import SensorParams

        self.motion = motion  # the servo the lower computer is said to run (its own choice)
        self.link = link
        self.rules: UpperRules = link.rules
        self.geometry = geometry
        self.n_sub = int(n_sub)
        rng = SensorParams().measuring_range if measuring_range is None else measuring_range
        self._range = np.asarray(rng, dtype=float)
        self._clock = clock
        self._period_ns = round(self.rules.config.period * 1e9)
        self._lock = threading.Lock()
        self._pose = (np.array(geometry.home_position, dtype=float), np.eye(3))
        self._measured: Measured | None = None
        self._measured_of: State | None = None
        self._t0_ns: int | None = None
        self._status_cache: tuple[float, LinkStatus] | None = None  # (time.monotonic, status)
        self._fk_failed = False
        self._injection_refused = False
        self._auto_arm = True  # the next RUN period arms (a run's first one, after a pause)
        self._armed_once = False
        self.periods = 0  # calls of period() [-]
        self._last_period_ns = 0
        self._closed = threading.Event()
        self._keeper = threading.Thread(target=self._keep, name="link-keeper", daemon=True)
        self._keeper.start()
        if self._wait_first(connect_timeout) is None:
            self.close()
            lower = self.rules.config.lower
            raise RemoteLowerError(
                f"no State from the lower computer at {lower[0]}:{lower[1]} within "
                f"{connect_timeout} s (is it running, with this side's address as its --peer?)"
            )
        self._warm_forward()

    @classmethod
    def connect(
        cls,
        lower: Address,
        listen: Address,
        geometry,
        n_sub: int = 5,
        allow_remote: bool = False,
        connect_timeout: float = 3.0,
        motion: str = "arsmc",
    ) -> RemoteLower:
        """Bind ``listen``, talk to ``lower``; RemoteLowerError when no State comes."""
        transport = UdpTransport(
            listen, peer=lower, allow_remote=allow_remote, stamp_arrivals=True
        )  # the kernel's arrival stamps: the runtime's lateness over the link (LinkPacer)
        try:
            rules = UpperRules(UpperConfig(lower=lower), new_session_id(), time.monotonic_ns())
            link = UdpLowerComputer(transport, rules)
            return cls(link, geometry, n_sub, None, connect_timeout, motion=motion)
        except BaseException:
            transport.close()
            raise

    # -- the keeper --------------------------------------------------------------------------
    def _keep(self) -> None:
        """Answer each State with HOLD while :meth:`period` is not being called."""
        wait = self._period_ns * 1e-9 / 4
        while not self._closed.wait(wait):
            with self._lock:
                if self._clock() - self._last_period_ns < KEEPER_AFTER * self._period_ns:
                    continue
                self._hold_idle()

    def idle(self) -> None:
        """The loop is not running periods (paused): hold now, answering the newest State
        with HOLD; its next RUN period re-arms from the measured pose (a runtime's pacer
        calls this at once, the keeper only after 16 silent periods)."""
        with self._lock:
            self._hold_idle()

    def _hold_idle(self) -> None:
        self.link.poll()
        state = self.rules.newest
        if state is None:
            return
        if self.rules.armed:  # the loop stopped calling: hold, re-arm on its return
            self.rules.disarm()
            self._auto_arm = self.rules.fault is None
        data = self.rules.command(self._clock(), state.leg_length, ZERO6, ZERO6)
        if data is not None:
            self.link.transport.send(data)

    def _wait_first(self, timeout: float) -> State | None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                self.link.poll()
                if self.rules.newest is not None:
                    return self.rules.newest
            time.sleep(0.002)
        return None

    # -- the LowerComputer interface ---------------------------------------------------------
    def measure(self) -> Measured:
        """The measurement of the newest State."""
        with self._lock:
            return self._measurement(self.rules.newest)

    def period(self, command: LegCommand, injected: np.ndarray | None) -> Measured:
        """Send ``command`` for the coming period; the measurement of the next State. A State
        lost or late is waited for (the rules count it lost or late) until the watchdog trips
        (the link faults: the newest measurement is returned, the loop holds)."""
        if not isinstance(command, LegCommand):
            raise RemoteLowerError(f"need a LegCommand, got {type(command).__name__}")
        if injected is not None and np.any(np.asarray(injected, dtype=float) != 0.0):
            self._injection_refused = True  # a link fault: the loop latches it and holds
        with self._lock:
            rules = self.rules
            if command.mode == "hold" or self._injection_refused:
                rules.disarm()
                self._auto_arm = False
            elif command.mode == "run" and not rules.armed and self._auto_arm:
                self._try_arm()
            before = rules.newest
            try:
                state = self.link.exchange(command)
            except LinkError as exc:  # e.g. a non-finite reference the datagram cannot carry
                raise RemoteLowerError(f"command not sent: {exc}") from None
            self.periods += 1
            if state is before:  # lost or late: wait for it (a tick is one new measurement)
                state = self._wait_new(before)
            self._last_period_ns = self._clock()
            return self._measurement(state)

    def _wait_new(self, before: State | None) -> State | None:
        """Wait for a State newer than ``before`` until the watchdog trips; the newest then.
        Returning the same State again would feed the sensing the same sensor sample twice
        (a frozen sensor to its check) and run the upper computer ahead of its measurements."""
        period = self.rules.config.period
        deadline = self._clock() + round((self.rules.config.timeout_periods + 1) * period * 1e9)
        state = before
        while state is before and self.rules.fault is None and self._clock() < deadline:
            state = self.link.wait_state(period / 2)
        return state

    def _try_arm(self) -> None:
        """The automatic arm of a run's first RUN period (and after a pause). A link fault
        latched before the first arm (the watchdog tripping while the loop was still being
        built: the lower computer, in INIT, never moved) is cleared by it; after that only
        the operator's :meth:`arm` clears one."""
        newest = self.rules.newest
        if newest is None or (self.rules.fault is not None and self._armed_once):
            return
        if newest.drive_state is DriveState.ESTOP:
            return
        try:
            self.link.arm()
        except LinkError:
            return  # no State in the last period: the next period tries again
        self._auto_arm = False
        self._armed_once = True

    def wait_unanswered(self, timeout: float) -> bool:
        """Block up to ``timeout`` [s] until a State no Command has answered yet is the
        newest (the moment to tick, so the answer reaches the lower computer well inside its
        period); True if there is one. A loop paced by this never runs ahead of its lower
        computer, and a paused one (the keeper answering) cycles once per ``timeout``."""
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                self.link.poll()
                newest = self.rules.newest
                if newest is not None and newest.sequence > self.rules.answered:
                    return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.link.transport.wait(min(left, self._period_ns * 1e-9 / 4))

    def configure(self, motion=None, arsmc=None, inverse_dynamics=None, position=None) -> None:
        """Refused (RemoteLowerError) unless it changes nothing: ``motion`` None or the
        servo this side was told the lower computer runs (:attr:`motion`), no parameters."""
        if (motion is None or motion == self.motion) and (
            arsmc is None and inverse_dynamics is None and position is None
        ):
            return
        raise RemoteLowerError(
            "the leg servo belongs to the lower computer across the link: choose it there "
            "(stewart-dock lower-sim --controller), not from the upper computer"
        )

    def reset(self, p, R) -> None:
        """A real robot cannot be reset: accepted (changing nothing) only where the robot
        already is, at rest: every leg of the pose (p [m], R) within the lower computer's
        ARM tolerance (1 mm) of the measured legs and slower than 5 mm/s (a run then starts
        from the measured pose); RemoteLowerError otherwise."""
        from robot.errors import RobotError
        from robot.kinematics import inverse_kinematics

        try:
            legs = inverse_kinematics(self.geometry, p, R)
        except RobotError as exc:
            raise RemoteLowerError(f"reset to an invalid pose: {exc}") from None
        m = self.measure()
        off = float(np.max(np.abs(legs - m.leg_lengths)))
        speed = float(np.max(np.abs(m.leg_rates)))
        if off > RESET_TOLERANCE or speed > RESET_SPEED:
            raise RemoteLowerError(
                "a lower computer across the link cannot be reset: the robot is where it is "
                f"(a leg {off * 1e3:.1f} mm from the requested start, legs at up to "
                f"{speed * 1e3:.1f} mm/s); the run starts from the measured pose: bring the robot "
                "to the scenario's start on the lower computer (lower-sim --scenario)"
            )

    def arm(self) -> None:
        """The operator's re-arm: clears the latched link fault, RUN + ARM from the measured
        pose. RemoteLowerError while no State arrives or the lower computer is E-stopped."""
        with self._lock:
            if self._injection_refused:
                self._injection_refused = False
            try:
                self.link.arm()
            except LinkError as exc:
                raise RemoteLowerError(str(exc)) from None
            self._auto_arm = False
            self._armed_once = True

    def clear(self) -> None:
        """Release the lower computer's latched E-stop (or drive fault) into HOLD: HOLD +
        CLEAR_ESTOP answers each State until one reports the lower computer out of ESTOP
        (within 10 periods, else RemoteLowerError); the link then holds until :meth:`arm`."""
        with self._lock:
            rules = self.rules
            rules.clear_estop()
            rules.disarm()
            self._injection_refused = False
            self._fk_failed = False
            self._auto_arm = False
            period = rules.config.period
            deadline = self._clock() + round(10 * period * 1e9)
            state = rules.newest
            while state is not None and state.drive_state is DriveState.ESTOP:
                if self._clock() > deadline:
                    raise RemoteLowerError("the lower computer did not release its E-stop")
                data = rules.command(self._clock(), state.leg_length, ZERO6, ZERO6)
                if data is not None:
                    self.link.transport.send(data)
                state = self.link.wait_state(period)
            self._last_period_ns = self._clock()

    @property
    def fault(self) -> str | None:
        if self._injection_refused:
            return INJECTION_REFUSED
        return self.rules.fault

    STATUS_EVERY_S = 0.1  # [s] the counters and RTT percentiles are recomputed this often

    def status(self) -> LinkStatus:
        """The link's status; a new fault shows at once, the counters and RTT percentiles
        are at most ``STATUS_EVERY_S`` old (the loop asks every period, and percentiles over
        the 4000-sample RTT window cost ~0.35 ms: 7 % of a period if computed each time)."""
        now = time.monotonic()
        cached = self._status_cache
        if cached is not None and now - cached[0] < self.STATUS_EVERY_S:
            if cached[1].fault == self.fault:
                return cached[1]
        status = self._current_status()
        self._status_cache = (now, status)
        return status

    def _current_status(self) -> LinkStatus:
        c = self.counts()
        rtt = np.asarray(c.rtt_us, dtype=float) * 1e-3
        p50, p99 = (float(np.percentile(rtt, q)) for q in (50, 99)) if rtt.size else (0.0, 0.0)
        lower, tr = self.rules.config.lower, self.link.transport
        dropped = dict(c.dropped)
        if tr.foreign:
            dropped["source"] = dropped.get("source", 0) + tr.foreign
        return LinkStatus(
            kind="udp",
            peer=f"{lower[0]}:{lower[1]}",
            rtt_p50_ms=p50,
            rtt_p99_ms=p99,
            sent=tr.sent,
            received=tr.received + tr.foreign,
            late=c.late,
            lost=c.lost,
            holds=c.timeouts + c.lower_holds + c.lower_restarts,
            dropped=tuple(sorted(dropped.items())),
            fault=self.fault,
        )

    def counts(self) -> UpperCounts:
        return self.rules.counts()

    def summary(self) -> dict:
        """The link block of a run's summary.json: this side's datagrams and rules' counts,
        RTT percentiles, and the lower computer's own counters from its newest State."""
        s, c, newest = self._current_status(), self.counts(), self.rules.newest
        return {
            "robot": "udp",
            "lower": s.peer,
            "sent": s.sent,
            "received": s.received,
            "accepted": c.accepted,
            "dropped": dict(s.dropped),
            "lost": c.lost,
            "late": c.late,
            "timeouts": c.timeouts,
            "holds": s.holds,
            "lower_restarts": c.lower_restarts,
            "estops": c.estops,
            "rtt_p50_ms": s.rtt_p50_ms,
            "rtt_p99_ms": s.rtt_p99_ms,
            "fault": s.fault,
            "lower_missed": newest.missed if newest is not None else None,
            "lower_rejected": newest.rejected if newest is not None else None,
        }

    def close(self) -> None:
        self._closed.set()
        if self._keeper.is_alive() and self._keeper is not threading.current_thread():
            self._keeper.join(timeout=1.0)
        self.link.transport.close()

    # -- measurement -------------------------------------------------------------------------
    def _measurement(self, state: State | None) -> Measured:
        if state is None:
            raise RemoteLowerError("no State from the lower computer yet")
        if state is self._measured_of and self._measured is not None:
            return self._measured
        if self._t0_ns is None:
            self._t0_ns = state.timestamp_ns
        legs = _ro(state.leg_length)
        self._forward(legs)
        p, R = self._pose
        wrench = _ro(state.wrench)
        faults = []
        if state.fault_bits & DRIVE_FAULT_MASK:
            faults.append("drive_fault")
        if self._fk_failed:
            faults.append("forward_kinematics")
        m = Measured(
            time=(state.timestamp_ns - self._t0_ns) * 1e-9,
            leg_lengths=legs,
            leg_rates=_ro(state.leg_rate),
            wrench_raw=wrench,
            wrench_sample=state.wrench_sample,
            wrench_saturated=bool(np.any(np.abs(wrench) >= self._range)),
            p=_ro(p),
            R=_ro(R),
            drive=state.drive_state.name.lower(),
            faults=tuple(faults),
        )
        self._measured, self._measured_of = m, state
        return m

    def _warm_forward(self) -> None:
        """Compile (or load) every kernel of the forward kinematics now, with a Newton step
        taken (a first one mid-run holds this thread, and the lock, for about a second)."""
        from robot.kinematics import forward_kinematics

        m = self.measure()
        forward_kinematics(self.geometry, m.leg_lengths + 1e-5, m.p, m.R, check_workspace=False)

    def _forward(self, legs: np.ndarray) -> None:
        """The platform pose of ``legs`` by Newton from the last pose; on failure the last
        pose is kept and the fault ``forward_kinematics`` latched (cleared by :meth:`clear`)."""
        from robot.errors import RobotError
        from robot.kinematics import forward_kinematics

        try:
            p, R = forward_kinematics(self.geometry, legs, *self._pose, check_workspace=False)
        except RobotError:
            self._fk_failed = True
            return
        self._pose = (p, R)


def lower_for(robot, config) -> RemoteLower | None:
    """The lower computer a run's :class:`~app.link.robot_options.RobotOptions` name: None for
    ``--robot sim`` (the loop builds its embedded simulation), else a connected RemoteLower
    (RemoteLowerError when no lower computer answers). ``config``: the run's LoopConfig."""
    if robot is None or not robot.over_link:
        return None
    from robot.geometry import StewartGeometry

    return RemoteLower.connect(
        robot.lower,
        robot.listen,
        StewartGeometry(),
        n_sub=config.n_sub,
        allow_remote=robot.allow_remote,
        motion=config.motion,
    )
