"""The embedded lower computer: the simulated robot behind app/lower/interface.py, in process.

It owns what sits below the paper's upper/lower boundary: the Pinocchio plant
(robot/plant.py), the six-axis sensor at the flange (it reports the raw wrench), the pin/hole
contact with the fixed segment, the docking phase, the output gate and the last-resort servo
hold (app/lower/safety.py), the three motion controllers (ARSMC, the inverse-dynamics baseline, the
stiff position servo) with the blend between them, and its own nominal model for the servo's
feed-forward. Per period :meth:`EmbeddedLower.period` runs ``n_sub`` plant substeps on the
command's leg references extrapolated to second order (l + l' tau + l'' tau^2 / 2).

The servo's feed-forward (gravity per leg, leg-space inertia) is the nominal model
(robot/nominal.py) at the platform pose *measured* at the start of the period, as drives
with model-based gravity compensation compute it (libfranka's gravity at the measured q):
the lower computer gets leg references only, and the pose they imply would need a forward
kinematics solve it has no use for otherwise. Before the split the upper computer evaluated
it at the *reference* pose; the two differ by the tracking error (< 0.3 mm in Table 3's run,
against the 0.1 mm the model's cache already accepts: 0.1 N of the 137 N load per leg).
docs/results.md gives the effect on the docking, tracking and Table 3 figures.

In the common case (ARSMC or the position servo, no latched fault, no blend, drive running)
each substep is one compiled call (app/lower/substep_kernel.py) inside
``StewartPlant.run_steps``: THE path. The first substep it does not pass, and every other case,
runs on the general path, substep by substep, with the same arithmetic (the two agree to the
bit: tests/app/test_gated_arsmc.py); the general path is the kernel's reference.

Faults never raise: a gate violation latches its ``gate_*`` / ``leg_*`` name and the
last-resort hold of the measured legs replaces the controller until :meth:`clear` or
:meth:`reset`; a diverged plant latches ``plant_diverged``; an error inside the servo or the
model latches ``internal_error`` and runs the last-resort hold. Mode "hold" or "estop" in a
command holds the legs measured when it arrived (references zero rate) with the servo.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import numpy as np

from app.lower.interface import LegCommand, LinkStatus, LowerError, Measured, SimTelemetry
from app.lower.safety import (
    GateLimits,
    SafetyParams,
    gate_violation,
    hold_forces,
    hold_lengths,
    substep_violation,
)
from app.lower.substep_kernel import (
    MOTION_ARSMC,
    MOTION_POSITION,
    substep_forces,
    substep_references,
)
from app.upper.world import DockingCell
from control.arsmc import ArsmcController, ArsmcParams, kernel_gains
from control.errors import ControlError
from control.inverse_dynamics import InverseDynamicsParams, inverse_dynamics_step
from control.position_servo import PositionServo, PositionServoParams
from control.position_servo import kernel_gains as position_gains
from robot.contact import ContactModel
from robot.docking_state import (
    PHASE_CODE,
    PHASES,
    DockingParams,
    DockingPhase,
    next_phase,
    phase_thresholds,
)
from robot.errors import PlantDivergedError, RobotError
from robot.nominal import NominalModel
from robot.plant import StewartPlant
from robot.plant_params import TruePlantParams
from robot.sensor import SensorParams, SixAxisSensor

MOTION_CONTROLLERS = ("arsmc", "inverse-dynamics", "position")
MOTION_BLEND_TIME = 0.2  # [s] a switch of motion controller blends the two leg forces
_BATCHED = ("arsmc", "position")  # the motion controllers of the compiled substep

_ZERO6 = np.zeros(6)
_ZERO6.setflags(write=False)
_EMBEDDED_STATUS = LinkStatus(kind="embedded")  # in process: no link, nothing to count


class _BatchConstants(NamedTuple):
    """What the batched substep kernel needs that does not change per period."""

    legs_at: np.ndarray  # int64 [first leg q index, first leg v index, stride]
    l0: np.ndarray  # leg lengths at zero prismatic q [m]
    bounds: np.ndarray  # the output gate's fast bounds
    contact: tuple  # (packed constants, p_fixed, R_fixed)
    thresholds: np.ndarray  # robot.docking_state.phase_thresholds
    seat_tolerance: float  # [m]
    out_size: int
    n_pins: int

    @classmethod
    def of(cls, lower: EmbeddedLower) -> _BatchConstants | None:
        """None when the gate's limits have no fast bounds (then every substep is general)."""
        bounds = lower.gate_limits.kernel_bounds
        if bounds is None:
            return None
        layout = lower.plant.force_constants[0]  # [first q, first v, stride, ff_q, ff_v]
        consts, n_pins, size = lower.contact.kernel_inputs
        p_fix, R_fix = lower.fixed_face
        return cls(
            np.ascontiguousarray(layout[:3], dtype=np.int64),
            np.ascontiguousarray(lower.plant.chain.l0, dtype=float),
            bounds,
            (consts, p_fix, R_fix),
            phase_thresholds(lower.docking_params),
            float(lower.contact.params.seat_tolerance),
            size,
            n_pins,
        )


class _PeriodPart:
    """A period being run in parts (mutable, internal): its ``start`` time [s], the
    ``injected`` wrench, the next substep to run, the feed-forward, the last part's
    (contact wrench, contact), and whether it stopped early."""

    __slots__ = ("contact", "done", "dyn", "injected", "next", "start")

    def __init__(self, start: float, injected: np.ndarray):
        self.start, self.injected, self.next = start, injected, 0
        self.dyn, self.contact, self.done = None, (_ZERO6, None), False


class EmbeddedLower:
    """The simulated lower computer (see the module docstring); a :class:`LowerComputer`.

    ``cell``: the docking cell (geometry, segments, the fixed face's actual pose);
    ``plant_dt`` [s] the substep, ``n_sub`` substeps per period; ``seed`` the sensor's noise;
    ``sensor_noise`` False for an ideal sensor; ``safety`` the gate's limits and the
    last-resort hold; ``collision_limit`` [N] the rigid-collision force of the docking phase;
    ``motion`` and the three controllers' parameters as :meth:`configure` takes them.
    """

    def __init__(
        self,
        cell: DockingCell,
        plant_dt: float = 0.001,
        n_sub: int = 5,
        plant_params: TruePlantParams | None = None,
        seed: int = 0,
        sensor_noise: bool = True,
        safety: SafetyParams | None = None,
        collision_limit: float = 200.0,
        motion: str = "arsmc",
        arsmc: ArsmcParams | None = None,
        inverse_dynamics: InverseDynamicsParams | None = None,
        position: PositionServoParams | None = None,
    ):
        if not isinstance(cell, DockingCell):
            raise LowerError(f"cell must be a DockingCell, got {type(cell).__name__}")
        if not (isinstance(n_sub, int) and not isinstance(n_sub, bool) and n_sub >= 1):
            raise LowerError(f"n_sub must be an integer >= 1, got {n_sub!r}")
        if motion not in MOTION_CONTROLLERS:
            raise LowerError(f"motion must be one of {MOTION_CONTROLLERS}, got {motion!r}")
        self.cell, self.geometry = cell, cell.geometry
        self.plant_dt, self.n_sub = float(plant_dt), n_sub
        self.seed, self.sensor_noise = seed, bool(sensor_noise)
        self.safety = safety or SafetyParams()
        self._substep_times = np.arange(n_sub) * self.plant_dt  # (n_sub,) [s]
        self._substep_half_squares = 0.5 * self._substep_times * self._substep_times  # [s^2]
        self._no_injection = np.zeros((n_sub, 6))
        self._no_injection.setflags(write=False)
        self.plant = StewartPlant(self.geometry, plant_params)
        self.motion = motion
        self._blend: tuple[str, float] | None = None  # (previous motion, start time [s])
        self.arsmc = ArsmcController(arsmc or ArsmcParams.paper_defaults())
        self._arsmc_gains = (None, None)  # (params, kernel_gains array) of the batched path
        self.inverse_dynamics = inverse_dynamics or InverseDynamicsParams.paper_defaults()
        self.nominal = NominalModel(self.geometry, cache_tolerance=1e-4)
        # the plant's own leg-space inertia (true payload), reported beside ARSMC's estimate
        self._true_model = NominalModel(
            self.geometry, self.plant.params.gravity, 1e-4, payload=self.plant.payload
        )
        self.position = PositionServo(position or self._commissioned_position_servo())
        self._position_gains = np.array(position_gains(self.position.params, self.plant_dt))
        self.contact = ContactModel(cell.segments)
        self.docking_params = DockingParams.for_geometry(cell.segments, force_limit=collision_limit)
        self.fixed_face = cell.fixed_face()
        self.gate_limits = GateLimits.for_geometry(self.geometry, self.safety)
        self._batch_constants = _BatchConstants.of(self)
        self.last_command: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._batch_command = None  # (commanded, lengths, rates, phase) of a batched run
        self._part: _PeriodPart | None = None  # the period being run (begin_period)
        self.last_error = ""  # the message of the last internal error
        p, R = self.plant.platform_pose()
        self.reset(p.copy(), R.copy())
        self._warm()

    # -- the interface -------------------------------------------------------------------------
    def status(self) -> LinkStatus:
        return _EMBEDDED_STATUS

    def measure(self) -> Measured:
        """The plant now: legs, the sensor's sample for this instant (read at most once per
        sample period: robot/sensor.py), the exact platform pose."""
        plant = self.plant
        sample = self.sensor.read(plant)
        cached = self._measured
        if cached is not None and sample is self._measured_sample and cached.time == plant.time:
            return cached
        p, R = plant.platform_pose()
        lengths, rates = plant.leg_lengths, plant.leg_velocities
        lengths.setflags(write=False)
        rates.setflags(write=False)
        if sample is None:  # before the sensor's first sample: no reading, never a zero one
            wrench, seq, saturated = _ZERO6 * np.nan, -1, False
        else:
            wrench, seq, saturated = sample.wrench_in_sensor, sample.seq, sample.saturated
        measured = Measured(
            plant.time, lengths, rates, wrench, seq, saturated, p, R, self.drive,
            tuple(self.faults), self._sim,
        )  # fmt: skip
        self._measured, self._measured_sample = measured, sample
        return measured

    def period(self, command: LegCommand, injected: np.ndarray | None) -> Measured:
        if type(command) is not LegCommand:
            raise LowerError(f"need a LegCommand, got {type(command).__name__}")
        self.begin_period(injected)
        self.run_substeps(command, self.n_sub)
        return self.end_period()

    def period_switching(
        self, before: LegCommand, after: LegCommand, switch: int, injected: np.ndarray | None
    ) -> Measured:
        """One period whose references switch at substep ``switch``: substeps 0 ..
        ``switch`` - 1 follow ``before``, ``switch`` .. ``n_sub`` - 1 follow ``after`` (a
        drive that takes a new set-point at its next servo cycle, the command having arrived
        within the period: app/link/lower_sim.py). ``switch`` = 0 is :meth:`period`
        (``before`` unused), ``switch`` = ``n_sub`` runs the whole period on ``before``. The
        same as :meth:`begin_period`, :meth:`run_substeps` of each part, :meth:`end_period`."""
        if type(switch) is not int or not 0 <= switch <= self.n_sub:
            raise LowerError(f"switch must be an integer in 0..{self.n_sub}, got {switch!r}")
        for command in (before, after):
            if type(command) is not LegCommand:
                raise LowerError(f"need a LegCommand, got {type(command).__name__}")
        self.begin_period(injected)
        if switch:
            self.run_substeps(before, switch)
        self.run_substeps(after, self.n_sub)
        return self.end_period()

    def begin_period(self, injected: np.ndarray | None = None) -> None:
        """Start a period to be run in parts (:meth:`run_substeps`, then :meth:`end_period`):
        a lower computer that steps its substeps as the wall clock reaches them. ``injected``
        as :meth:`period`'s. The servo's feed-forward is the nominal model at the pose
        measured at the period's start, for all its substeps."""
        if injected is None:
            injected = self._no_injection
        elif (
            type(injected) is not np.ndarray
            or injected.shape != (self.n_sub, 6)
            or injected.dtype != np.float64
        ):
            raise LowerError(f"injected must be a float ({self.n_sub}, 6) array, got {injected!r}")
        self._part = _PeriodPart(self.plant.time, injected)

    def run_substeps(self, command: LegCommand, end: int) -> None:
        """Run the period's next substeps, up to (not including) ``end``, on ``command``: its
        references extrapolated from the period's start (tau = k * plant_dt at substep k),
        its mode taking effect at the first of them (an "estop" holds the legs measured
        then)."""
        part = self._part
        if part is None:
            raise LowerError("no period begun (begin_period)")
        if type(command) is not LegCommand:
            raise LowerError(f"need a LegCommand, got {type(command).__name__}")
        first = part.next
        if type(end) is not int or not first <= end <= self.n_sub:
            raise LowerError(f"end must be an integer in {first}..{self.n_sub}, got {end!r}")
        self._follow_mode(command.mode)
        part.next = end
        if part.done or first == end:
            return
        if round((self.plant.time - part.start) / self.plant_dt) < first:
            part.done = True  # an earlier part stopped early (a diverged plant): the period too
            return
        try:
            if part.dyn is None:  # the first part: at the period's start
                part.dyn = self.nominal.leg_dynamics(*self.plant.platform_pose())
            ref = self._references(command)
            part.contact = self._substeps(ref, part.dyn, part.injected, first, end)
        except (RobotError, ControlError) as exc:  # a fault, never a crash
            self.last_error = f"lower: {exc}"
            self._add_fault("internal_error")
            taken = round((self.plant.time - part.start) / self.plant_dt)
            part.contact = self._safe_period(part.injected, taken)
            part.done = True

    def end_period(self) -> Measured:
        """End the period begun (every substep run): measured at its end."""
        part = self._part
        if part is None or part.next != self.n_sub:
            raise LowerError("the period's substeps are not all run (run_substeps)")
        self._part = None
        self._sim = self._telemetry(*part.contact)
        self._measured = None
        return self.measure()

    def _references(self, command: LegCommand) -> tuple:
        """(lengths, rates (n_sub, 6) [m, m/s] at each substep, the acceleration (6,)
        [m/s^2]) the servo follows for ``command`` in the drive's present state."""
        if self.drive == "run":
            legs, l_dot, l_ddot = command.length_ref, command.rate_ref, command.accel_ref
        else:
            legs, l_dot, l_ddot = self._hold_legs, _ZERO6, _ZERO6
        rows = np.empty((2, self.n_sub, 6))
        taus, half_squares = self._substep_times, self._substep_half_squares
        substep_references(legs, l_dot, l_ddot, taus, half_squares, rows)
        return rows[0], rows[1], l_ddot

    def configure(
        self,
        motion: str | None = None,
        arsmc: ArsmcParams | None = None,
        inverse_dynamics: InverseDynamicsParams | None = None,
        position: PositionServoParams | None = None,
    ) -> None:
        if motion is not None and motion not in MOTION_CONTROLLERS:
            raise LowerError(f"motion must be one of {MOTION_CONTROLLERS}, got {motion!r}")
        for name, value, kind in (
            ("arsmc", arsmc, ArsmcParams),
            ("inverse_dynamics", inverse_dynamics, InverseDynamicsParams),
            ("position", position, PositionServoParams),
        ):
            if value is not None and not isinstance(value, kind):
                raise LowerError(f"{name} must be {kind.__name__}, got {type(value).__name__}")
        if arsmc is not None:
            self.arsmc.retune(arsmc)
        if inverse_dynamics is not None:
            self.inverse_dynamics = inverse_dynamics
        if position is not None:
            self.position = PositionServo(position)
            self._position_gains = np.array(position_gains(position, self.plant_dt))
        if motion is not None and motion != self.motion:
            self._blend = (self.motion, self.plant.time)
            self.motion = motion

    def reset(self, p: np.ndarray, R: np.ndarray) -> None:
        """The platform at (p [m], R) at rest (raises robot's UnreachablePoseError, nothing
        changed), a new sensor seeded by ``seed``, the servo, faults and phase fresh."""
        self.plant.reset(p, R)
        params = SensorParams() if self.sensor_noise else SensorParams.ideal()
        self.sensor = SixAxisSensor(np.random.default_rng(self.seed), params)
        self._restart()
        self.drive = "run"

    def arm(self) -> None:
        if self.drive == "estop":
            raise LowerError("E-stop latched: clear it before arming")
        self.drive = "run"
        self._measured = None

    def clear(self) -> None:
        self._restart()
        self.drive = "hold"
        self._hold_legs = self._held_legs()

    # -- simulation access ---------------------------------------------------------------------
    @property
    def phase(self) -> DockingPhase:
        """The docking phase after the last substep."""
        return self._phase

    @property
    def last_command(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(leg forces [N], leg lengths [m], leg rates [m/s]) of the last command that passed
        the output gate; in a batched run, that of the last substep taken so far (read from
        the kernel's outputs, so a wrapper of the plant's steps sees each substep's)."""
        batch = self._batch_command
        if batch is not None:
            commanded, lengths, rates, phase = batch
            k = int(phase[2])
            if k:
                return commanded[0], lengths[k - 1], rates[k - 1]
        return self._last_command

    @last_command.setter
    def last_command(self, command) -> None:
        self._last_command = command

    # -- internals -----------------------------------------------------------------------------
    def _restart(self) -> None:
        """Fresh servo, faults, docking phase, telemetry (the plant where it stands)."""
        self._blend = None
        self.arsmc.reset()
        self.position.reset()
        self._phase = DockingPhase.APPROACH
        self._safe_hold: np.ndarray | None = None  # leg lengths of the last-resort hold
        self.faults: list[str] = []
        self._u = np.zeros(6)
        self._sliding = np.zeros(6)
        self._hold_legs = None
        self._sim = self._telemetry(_ZERO6, None)
        self._measured, self._measured_sample = None, None

    def _held_legs(self) -> np.ndarray:
        legs = np.array(self.plant.leg_lengths, dtype=float)
        legs.setflags(write=False)
        return legs

    def _follow_mode(self, mode: str) -> None:
        """A command's mode: "estop" latches at once; "hold" holds a running drive; "run"
        runs only a running drive (a held one waits for :meth:`arm`)."""
        if mode == "run" or self.drive == "estop":
            return
        if mode == "estop" or self.drive == "run":
            self._hold_legs = self._held_legs()
        self.drive = "estop" if mode == "estop" else "hold"

    def _add_fault(self, name: str) -> None:
        if name not in self.faults:
            self.faults.append(name)

    def _fault(self, name: str) -> None:
        self._add_fault(name)

    def _telemetry(self, contact_wrench: np.ndarray, contact) -> SimTelemetry:
        return SimTelemetry(
            contact_wrench=contact_wrench,
            contact=contact,
            phase=self._phase,
            leg_forces=self._u.copy(),
            sliding=self._sliding.copy(),
            inertia_estimate=np.asarray(self.arsmc.state.m_hat).copy(),
            inertia_true=self._true_inertia(),
        )

    def _true_inertia(self) -> np.ndarray:
        """The diagonal of the plant's leg-space mass matrix S^T M S (true payload) at the
        platform's pose [kg] (cached within 0.1 mm, as the nominal model); NaN if the pose
        has no terms (a diverged plant)."""
        try:
            inertia = self._true_model.leg_dynamics(*self.plant.platform_pose()).inertia
        except RobotError:
            return _ZERO6 * np.nan
        return np.diag(inertia).copy()

    def _commissioned_position_servo(self) -> PositionServoParams:
        """The position servo as commissioned on this robot: its gains designed for the mean
        diagonal of the nominal leg-space inertia at home (control/position_servo.py), its
        force limit the legs' rated force."""
        g = self.geometry
        inertia = self.nominal.leg_dynamics(g.home_position, np.eye(3)).inertia
        return PositionServoParams(
            inertia=float(np.mean(np.diag(inertia))), force_limit=float(g.max_leg_force)
        )

    def _warm(self) -> None:
        """Compile (or load from numba's cache) the contact, leg-reference, batched-substep
        and servo kernels now, not in the first period (with the argument kinds the periods
        use): a paced loop would read the delay as overruns. Nothing is advanced."""
        plant, n = self.plant, self.n_sub
        plant.warm_contact_step(self.contact, *self.fixed_face)
        legs = self._held_legs()
        rows = np.empty((2, n, 6))
        taus, half_squares = self._substep_times, self._substep_half_squares
        substep_references(legs, _ZERO6, _ZERO6, taus, half_squares, rows)
        dyn = self.nominal.leg_dynamics(*plant.platform_pose())
        fc = self._batch_constants
        if fc is not None:
            st = plant.snapshot()
            gains = np.array(kernel_gains(self.arsmc.params, self.plant_dt))
            for q, v in ((st.q, st.v), (st.q.copy(), st.v.copy())):
                substep_forces(
                    fc.legs_at, fc.l0, fc.bounds, rows[0], rows[1], _ZERO6, dyn.gravity_forces,
                    MOTION_ARSMC, gains, self._no_injection, *plant.force_constants, *fc.contact,
                    fc.thresholds, fc.seat_tolerance, self.arsmc.state.m_hat.copy(),
                    np.empty((2, 6)), np.zeros(3, np.int64), np.empty(fc.out_size),
                    np.empty(fc.n_pins, np.bool_), np.empty(5), q, v, 0,
                    np.zeros(st.v.shape[0]), np.empty((3, 6)), np.zeros(6, bool), np.empty(6),
                )  # fmt: skip
        # the general path's argument kinds: the plant's fresh arrays, rows of the references
        x, x_dot, l_d, ld_dot = plant.leg_lengths, plant.leg_velocities, rows[0][0], rows[1][0]
        u_ff, h = dyn.gravity_forces, self.plant_dt
        ArsmcController(self.arsmc.params).step(x, x_dot, l_d, ld_dot, _ZERO6, u_ff, h)
        PositionServo(self.position.params).step(x, x_dot, l_d, ld_dot, u_ff, h)

    def _safe_period(self, injected: np.ndarray, taken: int):
        """The period's substeps after the first ``taken`` on the last-resort servo hold
        alone (after an internal error): the plant keeps being commanded, never left without
        a command; from then on the hold replaces the controller until :meth:`clear`."""
        plant, lim = self.plant, self.gate_limits
        if self._safe_hold is None:
            self._safe_hold = hold_lengths(lim, plant.leg_lengths)
        try:
            dyn = self.nominal.leg_dynamics(*plant.platform_pose())
            inertia, gravity = dyn.inertia, dyn.gravity_forces
        except (RobotError, ControlError):
            inertia, gravity = None, None
        contact = None
        for k in range(taken, self.n_sub):
            x, x_dot = plant.leg_lengths, plant.leg_velocities
            u = hold_forces(lim, self.safety, x, x_dot, self._safe_hold, inertia, gravity)
            self.last_command = (u, self._safe_hold, _ZERO6)
            self._u = u
            try:  # the held segment still meets the fixed one
                contact = plant.step_in_contact(u, injected[k], self.contact, *self.fixed_face)
            except RobotError:
                self._add_fault("plant_diverged")
                break
            self._phase = next_phase(self._phase, contact, self.docking_params)
        return (contact.wrench if contact is not None else _ZERO6), contact

    def _substeps(self, ref: tuple, dyn, injected: np.ndarray, first: int, end: int):
        """The period's substeps ``first`` .. ``end`` - 1; ``ref`` = (lengths, rates (n, 6)
        [m, m/s] at each substep of the period, its acceleration (6,) [m/s^2])."""
        plant, h = self.plant, self.plant_dt
        p_fix, R_fix = self.fixed_face
        lengths, rates, l_ddot = ref
        start, contact = first, None
        if self._safe_hold is None and self._blend is None and self.motion in _BATCHED:
            part, inj = ref, injected
            if first or end != self.n_sub:  # a part of the period: its substeps' rows
                part, inj = (lengths[first:end], rates[first:end], l_ddot), injected[first:end]
            try:
                taken, contact = self._batched_substeps(part, dyn, inj)
            except PlantDivergedError:
                self._fault("plant_diverged")
                return _ZERO6, None
            start += taken
        gated, step = self._gated_command, plant.step_in_contact
        model, docking = self.contact, self.docking_params
        t0 = plant.time - start * h
        for k in range(start, end):  # the general path, substep by substep
            t = t0 + k * h
            x, x_dot = plant.leg_lengths, plant.leg_velocities
            u, _, _ = gated(x, x_dot, lengths[k], rates[k], ref, dyn, t)
            self._u = u
            try:  # contact at the state this step starts from, its wrench + the injected one
                contact = step(u, injected[k], model, p_fix, R_fix)
            except PlantDivergedError:
                self._fault("plant_diverged")
                break
            except RobotError:
                self._fault("command_rejected")
                break
            self._phase = next_phase(self._phase, contact, docking)
        return (contact.wrench if contact is not None else _ZERO6), contact

    def _batched_substeps(self, ref: tuple, dyn, injected: np.ndarray):
        """The substeps of the common case (ARSMC or the position servo, no latched fault, no
        blend) in :meth:`robot.plant.StewartPlant.run_steps`, each one compiled call
        (app/lower/substep_kernel.py), until done or until one the kernel does not pass, which
        is left to the general path. Returns (substeps taken, the last one's ContactResult)."""
        ctl, fc, h = self.arsmc, self._batch_constants, self.plant_dt
        if fc is None:
            return 0, None
        lengths, rates, l_ddot = ref
        if self.motion == "position":
            motion, servo = MOTION_POSITION, self.position
            gains, m_hat = self._position_gains, servo.state.integral.copy()
        else:
            motion = MOTION_ARSMC
            params, gains = self._arsmc_gains
            if params is not ctl.params:  # retuned: the gains of the new parameters
                gains = np.array(kernel_gains(ctl.params, h))
                self._arsmc_gains = (ctl.params, gains)
            m_hat = ctl.state.m_hat.copy()
        commanded = np.empty((2, 6))
        # [phase code, the code before the last substep taken, substeps taken]
        code = PHASE_CODE[self._phase]
        phase = np.array([code, code, 0])
        out, engaged, scalars = np.empty(fc.out_size), np.empty(fc.n_pins, np.bool_), np.empty(5)
        forces = partial(
            substep_forces, fc.legs_at, fc.l0, fc.bounds, lengths, rates, l_ddot,
            dyn.gravity_forces, motion, gains, injected, *self.plant.force_constants, *fc.contact,
            fc.thresholds, fc.seat_tolerance, m_hat, commanded, phase, out, engaged, scalars,
        )  # fmt: skip
        self._batch_command = (commanded, lengths, rates, phase)
        try:
            taken = self.plant.run_steps(lengths.shape[0], forces)
        except PlantDivergedError:
            # as the general path: the controller has run for the step that diverged, the
            # phase has not (it advances after a step), the period's contact is not reported
            phase[0] = phase[1]
            raise
        finally:
            self._batch_command = None
            self._phase = PHASES[int(phase[0])]
            passed = int(phase[2])
            if passed:
                u, s = commanded[0].copy(), commanded[1].copy()
                if motion == MOTION_POSITION:
                    servo.commit(m_hat, s)
                    self._u = u
                else:
                    ctl.commit(m_hat, s)
                    self._u, self._sliding = u, s
                self.last_command = (u, lengths[passed - 1], rates[passed - 1])
        if not taken:
            return 0, None
        status, gap, f_max, energy, _ = scalars.tolist()
        return taken, self.contact.result_of(out, engaged, int(status), gap, f_max, energy)

    def _gated_command(self, x, x_dot, l_d, ld_dot, ref: tuple, dyn, t):
        """The motion controller's leg forces through the output gate (app/lower/safety.py).

        The measured legs and the leg reference are checked before the controller runs (a bad
        reference never reaches its state), its forces after. A violation latches a fault and
        from then until a reset the last-resort servo hold of the measured leg lengths (clipped
        into the stroke) replaces the controller. Returns (u, l_d, ld_dot) as commanded.
        """
        lim = self.gate_limits
        if self._safe_hold is None:
            bad = substep_violation(lim, x, x_dot, None, l_d, ld_dot)
            if bad is None:
                u = self._motion_step(self.motion, x, x_dot, l_d, ld_dot, ref, dyn, self.plant_dt)
                if self._blend is not None:
                    previous, t_switch = self._blend
                    lam = (t - t_switch) / MOTION_BLEND_TIME
                    if lam >= 1.0:
                        self._blend = None
                    else:
                        u_old = self._motion_step(
                            previous, x, x_dot, l_d, ld_dot, ref, dyn, self.plant_dt
                        )
                        u = lam * u + (1.0 - lam) * u_old
                bad = gate_violation(lim, u, l_d, ld_dot)
            if bad is not None:
                self._fault(bad)
                self._safe_hold = hold_lengths(lim, x)
        if self._safe_hold is not None:
            l_d, ld_dot = self._safe_hold, _ZERO6
            u = hold_forces(lim, self.safety, x, x_dot, l_d, dyn.inertia, dyn.gravity_forces)
        self.last_command = (u, l_d, ld_dot)
        return u, l_d, ld_dot

    def _motion_step(self, motion, x, x_dot, l_d, ld_dot, ref: tuple, dyn, h) -> np.ndarray:
        if motion == "arsmc":
            u = self.arsmc.step(x, x_dot, l_d, ld_dot, ref[2], dyn.gravity_forces, h)
            self._sliding = self.arsmc.s
            return u
        if motion == "position":
            return self.position.step(x, x_dot, l_d, ld_dot, dyn.gravity_forces, h)
        return inverse_dynamics_step(
            self.inverse_dynamics, x, x_dot, l_d, ld_dot, ref[2], dyn.inertia,
            dyn.gravity_forces,
        )  # fmt: skip


__all__ = ["MOTION_BLEND_TIME", "MOTION_CONTROLLERS", "EmbeddedLower"]
