"""The runtime loop: one owner of the plant and every controller state, 5 ms ticks.

Per tick (sim time exact: ``control_dt`` per tick, ``n_sub`` plant substeps of ``plant_dt``):

1. apply the commands queued since the last tick (validated; a refused one changes nothing);
2. sample the six-axis sensor (robot/sensor.py) and run the sensing pipeline (control/sensing):
   tare, gravity compensation, Butterworth, wrench moved to the end face, world axes -> Q_i;
3. FVDAC (control/admittance) turns Q_i into the compliant offset x_e (masked axes stiff);
   in the common case (no tare, no gain ramp, no hold) stages 2 and 3 are one compiled call
   (control/sensed_admittance.py) with the same numbers as the two;
4. the planned face trajectory (+) x_e -> platform reference -> leg references (app/reference);
   the reference pose is gated by the reachability check (robot/reachability), computed in
   the same compiled call as the reference (app.reference.checked_leg_reference);
5. the nominal model (robot/nominal) gives the gravity load per leg and the leg-space inertia at
   the reference pose, the same for both motion controllers; it is re-evaluated when the pose
   has moved by more than 0.1 mm (or 1e-4 in a rotation entry, 0.006 deg) since the last
   evaluation: over 0.1 mm (or 1e-4 rad) the gravity load per leg (137 N at home) changes by at
   most 0.10 N and the leg-space inertia by 1.2e-4 of itself, against 15 N of leg friction
   and a 4 % payload error the controller does not model;
6. ``n_sub`` plant substeps: the motion controller (ARSMC, the inverse-dynamics baseline or
   the stiff position servo of control/position_servo.py) runs
   at the plant rate, as a servo drive's lower computer does, on the 5 ms leg reference
   extrapolated to second order; contact (robot/contact) and the injected wrench act at the
   end face; the docking phase (robot/docking_state) is updated. In the common case (ARSMC
   or the position servo, no latched fault, no motion blend) each substep is one compiled call
   (app/substep_kernel.py) inside ``StewartPlant.run_steps``; the first substep it does not
   pass, and every other case, runs on the general path, substep by substep, with the same
   arithmetic (the two paths agree to the bit: tests/app/test_gated_arsmc.py).

Faults never crash the loop: bad sensor data, an unreachable reference or a diverging plant
latch a named fault and the robot holds its measured pose. Sensor data is never replaced by a
zero wrench (that would read as "no contact").

The safety layer (app/safety.py) sits between the motion controller and ``plant.step``: every
substep the measured legs and the leg reference are gated before the controller runs, its
forces after; a violation latches ``gate_*`` / ``leg_*`` and the last-resort leg servo hold
replaces the controller until a reset. ``note_overruns`` (called by the loop's owner with the
pacer's skipped periods) latches ``tick_overrun`` after ``overrun_limit`` late ticks in a row.
A rigid collision holds, then backs off ``backoff_distance`` along -Y (quintic) and holds
there. Recovery is ``clear_estop`` (refused until the robot is at rest) or ``reset``.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from typing import NamedTuple

import numpy as np

from app.injection import InjectionError, WrenchInjector
from app.loop_config import MOTION_CONTROLLERS, LoopConfig, LoopError, TickRecord
from app.reference import LegReference, checked_leg_reference, leg_reference
from app.safety import (
    GateLimits,
    OverrunWatchdog,
    backoff_offset,
    gate_violation,
    hold_forces,
    hold_lengths,
    substep_violation,
)
from app.scenarios import Scenario, ScenarioError, make
from app.step_watch import StepWatch
from app.substep_kernel import (
    MOTION_ARSMC,
    MOTION_POSITION,
    substep_forces,
    substep_references,
)
from app.tuning import GAIN_RAMP_TICKS, blended_admittance, merged_admittance
from app.world import DockingCell
from control.admittance import AdmittanceController, AdmittanceParams
from control.arsmc import ArsmcController, ArsmcParams, kernel_gains
from control.errors import ControlError, SensorDataError
from control.inverse_dynamics import InverseDynamicsParams, inverse_dynamics_step
from control.position_servo import PositionServo, PositionServoParams
from control.position_servo import kernel_gains as position_gains
from control.sensed_admittance import sense_and_admit, sensed_admittance_step
from control.sensing import SensingParams, SensingPipeline, sensing_model, sensing_step
from control.sensing import initial_state as sensing_initial_state
from control.trajectory import QuinticTrajectory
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
from robot.geometry import StewartGeometry
from robot.kinematics import matrix_to_pose
from robot.nominal import NominalModel
from robot.plant import StewartPlant
from robot.plant_params import TruePlantParams
from robot.reachability import check_pose
from robot.sensor import SensorParams, SixAxisSensor

MOTION_BLEND_TIME = 0.2  # [s] a switch of motion controller blends the two leg forces
_BATCHED = ("arsmc", "position")  # the motion controllers of the compiled substep

_ZERO6 = np.zeros(6)
_ZERO6.setflags(write=False)


def _largest(x: np.ndarray) -> float:
    """max(x) of a small float array, NaN if it holds one (as numpy's max), in Python floats
    (a numpy reduction costs ~0.7 us)."""
    values = x.tolist()
    return (
        max(values) if math.isfinite(sum(values)) or not any(map(math.isnan, values)) else math.nan
    )


class _BatchConstants(NamedTuple):
    """What the batched substep kernel needs from the loop that does not change per tick."""

    legs_at: np.ndarray  # int64 [first leg q index, first leg v index, stride]
    l0: np.ndarray  # leg lengths at zero prismatic q [m]
    bounds: np.ndarray  # the output gate's fast bounds
    contact: tuple  # (packed constants, p_fixed, R_fixed)
    thresholds: np.ndarray  # robot.docking_state.phase_thresholds
    seat_tolerance: float  # [m]
    out_size: int
    n_pins: int

    @classmethod
    def of(cls, loop: DockingLoop) -> _BatchConstants | None:
        """None when the gate's limits have no fast bounds (then every substep is general)."""
        bounds = loop.gate_limits.kernel_bounds
        if bounds is None:
            return None
        layout = loop.plant.force_constants[0]  # [first q, first v, stride, ff_q, ff_v]
        consts, n_pins, size = loop.contact.kernel_inputs
        p_fix, R_fix = loop.fixed_face
        return cls(
            np.ascontiguousarray(layout[:3], dtype=np.int64),
            np.ascontiguousarray(loop.plant.chain.l0, dtype=float),
            bounds,
            (consts, p_fix, R_fix),
            phase_thresholds(loop.docking_params),
            float(loop.contact.params.seat_tolerance),
            size,
            n_pins,
        )


class DockingLoop:
    """The deterministic loop. ``tick()`` advances one control period when running."""

    def __init__(
        self,
        config: LoopConfig | None = None,
        geometry: StewartGeometry | None = None,
        plant_params: TruePlantParams | None = None,
        admittance: AdmittanceParams | None = None,
        arsmc: ArsmcParams | None = None,
        inverse_dynamics: InverseDynamicsParams | None = None,
        position: PositionServoParams | None = None,
    ):
        self.config = config or LoopConfig()
        cfg = self.config
        self._substep_times = np.arange(cfg.n_sub) * cfg.plant_dt  # (n_sub,) [s]
        self._substep_half_squares = 0.5 * self._substep_times * self._substep_times  # [s^2]
        self.geometry = geometry or StewartGeometry()
        self.cell = DockingCell(geometry=self.geometry, misalignment=self.config.misalignment)
        self.plant = StewartPlant(self.geometry, plant_params)
        self.admittance_params = admittance or AdmittanceParams.paper_defaults(
            order=self.config.order, damping=self.config.damping
        )
        self.motion = self.config.motion
        self._blend: tuple[str, float] | None = None  # (previous motion, start time)
        self._adm_ramp = None  # (old params, new params, start tick)
        self.arsmc = ArsmcController(arsmc or ArsmcParams.paper_defaults())
        self._arsmc_gains = (None, None)  # (params, kernel_gains array) of the batched path
        self.inverse_dynamics = inverse_dynamics or InverseDynamicsParams.paper_defaults()
        self.nominal = NominalModel(self.geometry, cache_tolerance=1e-4)
        # the plant's own leg-space inertia (true payload), reported beside ARSMC's estimate
        self._true_model = NominalModel(
            self.geometry, self.plant.params.gravity, 1e-4, payload=self.plant.payload
        )
        self.position = PositionServo(position or self._commissioned_position_servo())
        self._position_gains = np.array(position_gains(self.position.params, cfg.plant_dt))
        self.contact = ContactModel(self.cell.segments)
        self.docking_params = DockingParams.for_geometry(
            self.cell.segments, force_limit=self.config.collision_limit
        )
        self.fixed_face = self.cell.fixed_face()
        # compile (or load from numba's cache) the contact, leg-reference and reachability
        # kernels now, not in the first tick (with the argument kinds the tick uses): a paced
        # loop would read the delay as overruns
        self.plant.warm_contact_step(self.contact, *self.fixed_face)
        warm = self._hold_reference(self.plant.platform_pose())
        check_pose(self.geometry, warm.p, warm.R, margin=self.config.reference_margin)
        face = warm.face
        checked_leg_reference(self.geometry, face, _ZERO6, _ZERO6, _ZERO6, _ZERO6, _ZERO6)
        rows = np.empty((2, self.config.n_sub, 6))
        taus, half_squares = self._substep_times, self._substep_half_squares
        substep_references(warm.lengths, warm.rates, warm.accelerations, taus, half_squares, rows)
        self.injector = WrenchInjector()
        self.gate_limits = GateLimits.for_geometry(self.geometry, self.config.safety)
        self._batch_constants = _BatchConstants.of(self)
        if self._batch_constants is not None:
            self._warm_batched(warm)
        self._warm_control(warm)
        self._home_lengths = self.geometry.home_leg_lengths
        self._half_stroke = 0.5 * self.geometry.stroke
        self.overrun_watchdog = OverrunWatchdog(self.config.safety.overrun_limit)
        self.last_command: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._batch_command = None  # (commanded, lengths, rates, phase) of a batched run
        self._commands: deque = deque()
        # command_tap(loop, command, apply): called instead of apply(command) when set
        self.command_tap: Callable | None = None
        self._lock = threading.Lock()
        self.run_state = "paused"
        self.faults: list[str] = []
        self.last_refusal = ""
        self.tick_count = 0
        self._steps_pending = 0
        self.step_watch = StepWatch()  # step-response readout of the injected wrench
        self.load_scenario(self.config.scenario, dict(self.config.scenario_args))

    # -- setup ---------------------------------------------------------------------------------
    def _sensing_params(self) -> SensingParams:
        g = self.geometry
        return SensingParams(
            load_mass=g.payload_mass,
            load_com=g.payload_com_in_sensor,
            r_sensor_to_face=g.face_in_sensor,
            fs_hz=1.0 / self.config.control_dt,
            # a noisy sensor never repeats a sample bit for bit: the 3rd identical one in a row
            # is a fault, 2 ticks after the freeze (issue 6: data faults within 2 ticks)
            frozen_ticks=3 if self.config.sensor_noise else 0,
            # a reading at the sensor's range limit is no measurement of the load
            saturation=SensorParams().measuring_range,
        )

    def start_scenario(self, scenario: Scenario) -> None:
        """Put the robot at rest at the start of a scenario built elsewhere (an experiment's
        own trajectory), every state fresh (tick 0)."""
        if not isinstance(scenario, Scenario):
            raise LoopError(f"need a Scenario, got {type(scenario).__name__}")
        self._start(scenario)

    def load_scenario(self, name: str, args: dict | None = None) -> None:
        """Put the robot at rest at the scenario's start, every state fresh (tick 0)."""
        scenario = make(name, self.cell, **(args or {}))
        if name == "docking" and not self.config.compliance:
            scenario = replace(scenario, mask=(False,) * 6)
        self._start(scenario)

    def _start(self, scenario: Scenario, resume: bool = False) -> None:
        """Fresh controller state for ``scenario``. A new run resets the plant to the
        scenario's start at rest, with a new sensor tared at rest; ``resume`` (after an
        E-stop or fault) keeps the plant where it stands, the sensor and its tare."""
        from robot.kinematics import pose_to_matrix

        if not resume:
            p_face, R = pose_to_matrix(scenario.start_face_pose)
            p = p_face - R @ self.geometry.face_in_platform
            self.plant.reset(p, R)  # raises UnreachablePoseError, nothing changed
            rng = np.random.default_rng(self.config.seed)
            sensor_params = SensorParams() if self.config.sensor_noise else SensorParams.ideal()
            self.sensor = SixAxisSensor(rng, sensor_params)
            self.sensing = SensingPipeline(self._sensing_params())
            self.sensing.tare()  # zero drift (and payload error) removed at rest, first 0.2 s
            self.tick_count = 0
        else:
            self.sensing.reset()  # filter restarts from the next sample; the bias is kept
        self.scenario = scenario
        self._t0 = self.t
        self.admittance_params = replace(self.admittance_params, compliant=scenario.mask)
        self.admittance = AdmittanceController(self.admittance_params, h=self.config.control_dt)
        self._blend = None
        self._adm_ramp = None
        self.arsmc.reset()
        self.position.reset()
        self.injector.reset()
        self._pending_injections = sorted(scenario.injections, key=lambda i: i.t)
        self._pending_releases = sorted(scenario.release_at)
        self.phase = DockingPhase.APPROACH
        self.hold_pose: tuple[np.ndarray, np.ndarray] | None = None
        self._safe_hold: np.ndarray | None = None  # leg lengths of the last-resort servo hold
        self._backoff: float | None = None  # sim time the rigid-collision back-off started
        self.overrun_watchdog.reset()
        self.step_watch.reset()
        self.faults = []
        self.record: TickRecord | None = None
        self._u = np.zeros(6)
        self._sliding = np.zeros(6)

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

    @property
    def t(self) -> float:
        """Sim time [s]: exact, ``tick_count * control_dt``."""
        return self.tick_count * self.config.control_dt

    # -- commands ------------------------------------------------------------------------------
    def submit(self, command) -> None:
        """Queue a command (thread-safe); it is validated and applied at the next tick."""
        with self._lock:
            self._commands.append(command)

    def _drain(self) -> None:
        with self._lock:
            commands = list(self._commands)
            self._commands.clear()
        for command in commands:
            try:
                if self.command_tap is None:
                    self.apply(command)
                else:  # an observer (the session's audit trail) around the same apply
                    self.command_tap(self, command, self.apply)
            except (ValueError, TypeError) as exc:
                self.last_refusal = f"{command.kind}: {exc}"

    def apply(self, command) -> None:
        """Apply one command now (between ticks). Raises ValueError on a refused one."""
        kind = command.kind
        if kind == "run":
            if self.run_state in ("paused",):
                self.run_state = "running"
        elif kind == "pause":
            if self.run_state == "running":
                self.run_state = "paused"
        elif kind == "step":
            ticks = command.get("ticks", 1)
            if not isinstance(ticks, int) or isinstance(ticks, bool) or not 1 <= ticks <= 10000:
                raise ValueError(f"ticks must be an integer in [1, 10000], got {ticks!r}")
            if self.run_state == "paused":
                self._steps_pending += ticks
        elif kind == "estop":
            self.estop()
        elif kind == "clear_estop":
            self.clear_estop()
        elif kind == "reset":
            self.load_scenario(self.scenario.name)
            self.run_state = "paused"
        elif kind == "scenario":
            name = command.get("name")
            try:
                self.load_scenario(name)
            except ScenarioError as exc:
                raise ValueError(str(exc)) from None
            self.run_state = "paused"
        elif (
            kind in ("inject", "drag") and command.get("active", True) and self.run_state == "estop"
        ):
            raise ValueError("E-stop latched: no wrench may be injected until it is cleared")
        elif kind == "inject":
            self.injector.apply(
                command.get("profile"),
                command.get("wrench"),
                self.t,
                duration=command.get("duration", 0.0),
            )
        elif kind == "release":
            self.injector.release(self.t)
        elif kind == "drag":
            if command.get("active", True):
                self.injector.drag(command.get("wrench"), self.t, owner=command.client)
            else:
                self.injector.end_drag(self.t, owner=command.client)
        elif kind == "tare":
            self.sensing.tare()
        elif kind == "admittance":
            self._retune_admittance(dict(command.args))
        elif kind == "controllers":
            self._set_controllers(dict(command.args))
        elif kind == "arsmc":
            merged = {**self.arsmc.params.to_paper_units(), **dict(command.args)}
            self.arsmc.retune(ArsmcParams.from_paper_units(**merged))
        elif kind == "filter":
            self.sensing.retune(replace(self.sensing.params, cutoff_hz=command.get("cutoff_hz")))
        elif kind == "gravity_compensation":
            enabled = command.get("enabled")
            if not isinstance(enabled, bool):
                raise ValueError(f"enabled must be true or false, got {enabled!r}")
            self.sensing.retune(replace(self.sensing.params, gravity_compensation=enabled))
        else:
            raise ValueError(f"unknown command {kind!r}")

    def _retune_admittance(self, args: dict) -> None:
        """New admittance parameters in paper units, ramped in from the next tick."""
        new = merged_admittance(self.admittance_params, args)
        old = self.admittance_params
        if self._adm_ramp is not None:  # mid-ramp (a slider drag): from where the law is now
            r_old, r_new, start = self._adm_ramp
            old = blended_admittance(
                r_old, r_new, min(1.0, (self.tick_count - start) / GAIN_RAMP_TICKS)
            )
        self._adm_ramp = (old, new, self.tick_count)
        self.admittance_params = new

    def settle_tuning(self) -> None:
        """Finish a pending admittance ramp at once. Only before the first tick, when nothing has
        moved: a headless run started from a preset runs on its values from t = 0."""
        if self.tick_count != 0:
            raise LoopError("settle_tuning is only allowed before the first tick")
        if self._adm_ramp is not None:
            self.admittance.retune(self._adm_ramp[1])
            self.admittance.reset()  # at rest, no memory yet: the new law from now
            self._adm_ramp = None

    def _ramp_admittance(self) -> None:
        """Move the law's coefficients toward the operator's new ones (app/tuning.py)."""
        if self._adm_ramp is None:
            return
        old, new, start = self._adm_ramp
        lam = min(1.0, (self.tick_count - start + 1) / GAIN_RAMP_TICKS)
        if lam >= 1.0:
            self._adm_ramp = None
        self.admittance.retune(new if lam >= 1.0 else blended_admittance(old, new, lam))

    def _set_controllers(self, args: dict) -> None:
        motion = args.pop("motion", self.motion)
        if motion not in MOTION_CONTROLLERS:
            raise ValueError(f"motion must be one of {MOTION_CONTROLLERS}, got {motion!r}")
        if args:
            self._retune_admittance(args)
        if motion != self.motion:
            self._blend = (self.motion, self.t)
            self.motion = motion

    def estop(self) -> None:
        """Latch the E-stop: hold the measured pose until ``clear_estop``."""
        if self.run_state != "estop":
            self.hold_pose = self._backoff_pose() if self._backoff is not None else None
            self.hold_pose = self.hold_pose or self.plant.platform_pose()
            self._backoff = None  # stop right here, back-off included
            self.run_state = "estop"
            self.injector.release(self.t)  # the console's virtual forces ramp to zero
            self.injector.end_drag(self.t)
            self._add_fault("estop")

    def at_rest(self, speed: float = 5e-3) -> bool:
        """Whether every leg moves slower than ``speed`` [m/s] and no back-off is running."""
        if self._backoff is not None and not self._backoff_done():
            return False
        v = np.asarray(self.plant.leg_velocities)
        return bool(np.all(np.isfinite(v)) and np.abs(v).max() < speed)

    def note_overruns(self, missed_periods: int) -> None:
        """Called by the loop's owner before a tick that skipped ``missed_periods`` periods
        (app/pacing.py); ``overrun_limit`` late ticks in a row latch 'tick_overrun'."""
        missed = int(missed_periods) if self.run_state == "running" else 0
        if self.overrun_watchdog.observe(missed):
            self._fault("tick_overrun")

    def clear_estop(self) -> None:
        """Leave the E-stop paused, resuming from the measured pose at rest."""
        if self.run_state in ("estop", "fault"):
            if not self.at_rest():
                raise ValueError("the robot is still moving: clear once it is at rest")
            p, R = self.plant.platform_pose()
            face = matrix_to_pose(p + R @ self.geometry.face_in_platform, R)
            from app.scenarios import hold

            self._start(replace(hold(self.cell, face), mask=self.scenario.mask), resume=True)
            self.run_state = "paused"

    def _add_fault(self, name: str) -> None:
        if name not in self.faults:
            self.faults.append(name)

    def _fault(self, name: str) -> None:
        """Latch ``name`` and hold the measured pose."""
        self._add_fault(name)
        if self.hold_pose is None:
            self.hold_pose = self.plant.platform_pose()
        if self.run_state != "estop":  # a fault always holds actively, even from a step
            self.run_state = "fault"
        self._steps_pending = 0

    # -- the tick ------------------------------------------------------------------------------
    def tick(self) -> bool:
        """Apply queued commands, then advance one control period if running or stepping.

        Returns True when sim time advanced.
        """
        self._drain()
        holding = self.run_state in ("estop", "fault")
        if not (self.run_state == "running" or self._steps_pending or holding):
            return False
        if self._steps_pending:
            self._steps_pending -= 1
        try:
            self._control_period()
        except (RobotError, ControlError) as exc:  # a fault, never a crash
            self.last_refusal = f"tick: {exc}"
            self._fault("internal_error")
            self._safe_period()
        else:
            self.step_watch.observe(self.record, self.admittance_params)
        return True

    def _safe_period(self) -> None:
        """One control period of the last-resort servo hold alone (after an error in the
        tick): the plant keeps being commanded, never left without a command."""
        plant, lim = self.plant, self.gate_limits
        if self._safe_hold is None:
            self._safe_hold = hold_lengths(lim, plant.leg_lengths)
        try:
            dyn = self.nominal.leg_dynamics(*plant.platform_pose())
            inertia, gravity = dyn.inertia, dyn.gravity_forces
        except (RobotError, ControlError):
            inertia, gravity = None, None
        t0 = self.t
        for k in range(self.config.n_sub):
            x, x_dot = plant.leg_lengths, plant.leg_velocities
            u = hold_forces(lim, self.config.safety, x, x_dot, self._safe_hold, inertia, gravity)
            self.last_command = (u, self._safe_hold, _ZERO6)
            self._u = u
            try:  # the held segment still meets the fixed one
                contact = plant.step_in_contact(
                    u, self.injector.wrench(t0 + k * self.config.plant_dt), self.contact,
                    *self.fixed_face,
                )  # fmt: skip
            except RobotError:
                self._add_fault("plant_diverged")
                break
            self.phase = next_phase(self.phase, contact, self.docking_params)
        self.tick_count += 1

    def _scheduled(self, t: float) -> None:
        while self._pending_injections and self._pending_injections[0].t <= t + 1e-12:
            inj = self._pending_injections.pop(0)
            try:
                self.injector.apply(inj.profile, inj.wrench, t, duration=inj.duration)
            except InjectionError as exc:
                self.last_refusal = f"scenario injection: {exc}"
        while self._pending_releases and self._pending_releases[0] <= t + 1e-12:
            self._pending_releases.pop(0)
            self.injector.release(t)

    def _control_period(self) -> None:
        plant = self.plant
        t = self.t
        self._scheduled(t)
        sample = self.sensor.read(plant)
        R_ws = plant.platform_pose()[1]  # the sensor axes are the platform's
        sensed = adm = None
        # sensing and FVDAC in one compiled call where it applies (control/sensed_admittance)
        fuse = self._adm_ramp is None and self.hold_pose is None and not self.sensing.taring
        try:
            if fuse:
                sensed, adm = sense_and_admit(
                    self.sensing, self.admittance, sample.wrench_in_sensor, sample.seq, R_ws
                )
            else:
                sensed = self.sensing.step(sample.wrench_in_sensor, sample.seq, R_ws)
        except SensorDataError as exc:
            self._fault(f"sensor_{exc.reason}")
        self._ramp_admittance()
        if adm is None and sensed is not None and self.hold_pose is None:
            if not self.sensing.taring:
                adm = self.admittance.step(sensed.q_i)
        plan = self.scenario.plan.sample(t - self._t0)
        ref = self._reference(plan, adm)
        dyn = self.nominal.leg_dynamics(ref.p, ref.R)
        contact_wrench, contact = self._substeps(ref, dyn, t)
        if self.phase is DockingPhase.RIGID_COLLISION and "rigid_collision" not in self.faults:
            self._fault("rigid_collision")  # holds the measured pose, then backs off along -Y
            if self.run_state != "estop":
                self._backoff = self.t + self.config.control_dt
        self.tick_count += 1
        face_p, face_R = plant.face_pose()
        self.record = TickRecord(
            t=self.t,
            face_planned=plan[0],
            face_reference=ref.face,
            face_actual=matrix_to_pose(face_p, face_R),
            wrench_raw=sample.wrench_in_sensor,
            wrench_filtered=sensed.filtered if sensed is not None else _ZERO6 * np.nan,
            wrench_face=sensed.q_i if sensed is not None else _ZERO6 * np.nan,
            wrench_contact=contact_wrench,
            wrench_injected=self.injector.wrench(self.t),
            x_e=adm.x_e if adm is not None else self._last_x_e(),
            alpha=adm.alpha if adm is not None else _ZERO6,
            damping=adm.K_D if adm is not None else _ZERO6,
            leg_lengths=plant.leg_lengths,
            leg_reference=ref.lengths,
            leg_forces=self._u.copy(),
            stroke_usage=(ref.lengths - self._home_lengths) / self._half_stroke,
            sliding=self._sliding.copy(),
            inertia_estimate=np.asarray(self.arsmc.state.m_hat).copy(),
            contact_force_max=contact.max_contact_force if contact is not None else 0.0,
            pin_lateral_max=_largest(contact.pin_lateral_force) if contact is not None else 0.0,
            pin_depths=contact.insertion_depth if contact is not None else np.zeros(6),
            phase=self.phase.value,
            inertia_true=self._true_inertia(),
        )

    def _backoff_done(self) -> bool:
        return self.t - self._backoff >= self.config.safety.backoff_time

    def _backoff_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The hold pose moved along -Y by the back-off reached now."""
        p, R = self.hold_pose
        sp = self.config.safety
        d, _, _ = backoff_offset(self.t - self._backoff, sp.backoff_distance, sp.backoff_time)
        return p - np.array([0.0, d, 0.0]), R

    def _backoff_reference(self, face: np.ndarray) -> LegReference:
        """Retreat along the docking axis (-Y), quintic rest to rest, then hold there."""
        g, sp = self.geometry, self.config.safety
        d, v, a = backoff_offset(self.t - self._backoff, sp.backoff_distance, sp.backoff_time)
        y = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
        ref = leg_reference(g, face - d * y, -v * y, -a * y, _ZERO6, _ZERO6, _ZERO6)
        if not check_pose(g, ref.p, ref.R, margin=self.config.reference_margin).reachable:
            self.hold_pose = self.plant.platform_pose()  # stop backing off, hold here
            self._backoff = None
            self._add_fault("backoff_unreachable")
            return self._hold_reference(self.hold_pose)
        if self._backoff_done():  # arrived: hold the end of the retreat
            self.hold_pose = (ref.p, ref.R)
            self._backoff = None
        return ref

    def _last_x_e(self) -> np.ndarray:
        return self.record.x_e if self.record is not None else _ZERO6

    def _hold_reference(self, pose: tuple[np.ndarray, np.ndarray]) -> LegReference:
        """Leg references that hold the platform at ``pose`` (p, R), at rest."""
        p, R = pose
        face = matrix_to_pose(p + R @ self.geometry.face_in_platform, R)
        return leg_reference(self.geometry, face, _ZERO6, _ZERO6, _ZERO6, _ZERO6, _ZERO6)

    def _reference(self, plan, adm) -> LegReference:
        g = self.geometry
        if self.hold_pose is not None:
            if self._backoff is not None:
                p, R = self.hold_pose
                return self._backoff_reference(matrix_to_pose(p + R @ g.face_in_platform, R))
            return self._hold_reference(self.hold_pose)
        x_d, v_d, a_d = plan
        x_e, x_e_dot = (self._last_x_e(), _ZERO6) if adm is None else (adm.x_e, adm.x_e_dot)
        # x_e'' is not fed forward: see app/reference.py
        margin = self.config.reference_margin
        ref, reachable = checked_leg_reference(g, x_d, v_d, a_d, x_e, x_e_dot, _ZERO6, margin)
        if not reachable:
            self._fault("unreachable_reference")
            return self._hold_reference(self.hold_pose)
        return ref

    def _warm_control(self, warm: LegReference) -> None:
        """Compile (or load) control/'s kernels (sensing, fractional admittance, ARSMC) on
        throw-away states, so that the first tick does not pay for it."""
        model = sensing_model(self._sensing_params())
        R_ws = self.plant.platform_pose()[1]  # read-only, like the sensor's samples
        state = sensing_initial_state()
        for stamp in (0.0, 1.0):  # the first sample starts the filter, the next goes on
            sample = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3]) + stamp
            sample.setflags(write=False)
            _, state = sensing_step(model, state, sample, stamp, R_ws)
        for damping in ("variable", "fixed"):  # K_D a fresh array, or the read-only K_Dc
            params = replace(self.admittance_params, damping=damping)
            ctl = AdmittanceController(params, h=self.config.control_dt)
            ctl.step(np.zeros(6))
            sample = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3]) + 2.0
            sample.setflags(write=False)
            sensed_admittance_step(
                model, state, sample, 2.0, R_ws, params, ctl.state, self.config.control_dt
            )  # the compiled call with the filter running
        QuinticTrajectory(np.zeros((2, 6)), np.ones(1)).sample(0.5)  # a planned segment's rows
        dyn = self.nominal.leg_dynamics(warm.p, warm.R)
        ArsmcController(self.arsmc.params).step(
            warm.lengths, warm.rates, warm.lengths, warm.rates, warm.accelerations,
            dyn.gravity_forces, self.config.plant_dt,
        )  # fmt: skip
        PositionServo(self.position.params).step(
            warm.lengths, warm.rates, warm.lengths, warm.rates, dyn.gravity_forces,
            self.config.plant_dt,
        )  # fmt: skip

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

    def _warm_batched(self, warm: LegReference) -> None:
        """Compile (or load) the batched substep's kernel now, for both kinds of plant state
        it sees (the snapshot's read-only arrays, run_steps' own); nothing is advanced."""
        fc, n = self._batch_constants, self.config.n_sub
        st = self.plant.snapshot()
        rows = np.tile(warm.lengths, (n, 1)), np.zeros((n, 6))
        gains = np.array(kernel_gains(self.arsmc.params, self.config.plant_dt))
        u_ff = self.nominal.leg_dynamics(warm.p, warm.R).gravity_forces
        for q, v in ((st.q, st.v), (st.q.copy(), st.v.copy())):
            substep_forces(
                fc.legs_at, fc.l0, fc.bounds, *rows, warm.accelerations, u_ff, MOTION_ARSMC, gains,
                self.injector.wrenches([0.0] * n), *self.plant.force_constants, *fc.contact,
                fc.thresholds, fc.seat_tolerance, self.arsmc.state.m_hat.copy(), np.empty((2, 6)),
                np.zeros(3, np.int64), np.empty(fc.out_size), np.empty(fc.n_pins, np.bool_),
                np.empty(5), q, v, 0, np.zeros(st.v.shape[0]), np.empty((3, 6)),
                np.zeros(6, bool), np.empty(6),
            )  # fmt: skip

    def _substeps(self, ref: LegReference, dyn, t0: float):
        cfg, plant = self.config, self.plant
        h = cfg.plant_dt
        p_fix, R_fix = self.fixed_face
        # the leg reference at each substep: l + l' tau + l'' tau^2 / 2, l' + l'' tau (rows)
        rows = np.empty((2, cfg.n_sub, 6))
        taus, half_squares = self._substep_times, self._substep_half_squares
        substep_references(ref.lengths, ref.rates, ref.accelerations, taus, half_squares, rows)
        lengths, rates = rows
        start, contact = 0, None
        if self._safe_hold is None and self._blend is None and self.motion in _BATCHED:
            try:
                start, contact = self._batched_substeps(ref, dyn, t0, lengths, rates)
            except PlantDivergedError:
                self._fault("plant_diverged")
                return _ZERO6, None
        gated, injected, step = self._gated_command, self.injector.wrench, plant.step_in_contact
        model, docking = self.contact, self.docking_params
        for k in range(start, cfg.n_sub):  # the general path, substep by substep
            t = t0 + k * h
            x, x_dot = plant.leg_lengths, plant.leg_velocities
            u, _, _ = gated(x, x_dot, lengths[k], rates[k], ref, dyn, t)
            self._u = u
            try:  # contact at the state this step starts from, its wrench + the injected one
                contact = step(u, injected(t), model, p_fix, R_fix)
            except PlantDivergedError:
                self._fault("plant_diverged")
                break
            except RobotError:
                self._fault("command_rejected")
                break
            self.phase = next_phase(self.phase, contact, docking)
        return (contact.wrench if contact is not None else _ZERO6), contact

    def _batched_substeps(self, ref: LegReference, dyn, t0: float, lengths, rates):
        """The substeps of the common case (ARSMC or the position servo, no latched fault, no
        blend) in
        :meth:`robot.plant.StewartPlant.run_steps`, each one compiled call
        (app/substep_kernel.py), until done or until one the kernel does not pass, which is
        left to the general path. Returns (substeps taken, the last one's ContactResult)."""
        cfg, ctl, fc = self.config, self.arsmc, self._batch_constants
        if fc is None:
            return 0, None
        n, h = cfg.n_sub, cfg.plant_dt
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
        injected = self.injector.wrenches([t0 + k * h for k in range(n)])
        commanded = np.empty((2, 6))
        # [phase code, the code before the last substep taken, substeps taken]
        phase = np.array([PHASE_CODE[self.phase], PHASE_CODE[self.phase], 0])
        out, engaged, scalars = np.empty(fc.out_size), np.empty(fc.n_pins, np.bool_), np.empty(5)
        forces = partial(
            substep_forces, fc.legs_at, fc.l0, fc.bounds, lengths, rates, ref.accelerations,
            dyn.gravity_forces, motion, gains, injected, *self.plant.force_constants, *fc.contact,
            fc.thresholds, fc.seat_tolerance, m_hat, commanded, phase, out, engaged, scalars,
        )  # fmt: skip
        self._batch_command = (commanded, lengths, rates, phase)
        try:
            taken = self.plant.run_steps(n, forces)
        except PlantDivergedError:
            # as the general path: the controller has run for the step that diverged, the
            # phase has not (it advances after a step), the tick's contact is not reported
            phase[0] = phase[1]
            raise
        finally:
            self._batch_command = None
            self.phase = PHASES[int(phase[0])]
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

    def _gated_command(self, x, x_dot, l_d, ld_dot, ref, dyn, t):
        """The motion controller's leg forces through the output gate (app/safety.py).

        The measured legs and the leg reference are checked before the controller runs (a bad
        reference never reaches its state), its forces after. A violation latches a fault and
        from then until a reset the last-resort servo hold of the measured leg lengths (clipped
        into the stroke) replaces the controller. Returns (u, l_d, ld_dot) as commanded.
        """
        lim = self.gate_limits
        if self._safe_hold is None:
            bad = substep_violation(lim, x, x_dot, None, l_d, ld_dot)
            if bad is None:
                u = self._motion_step(
                    self.motion, x, x_dot, l_d, ld_dot, ref, dyn, self.config.plant_dt
                )
                if self._blend is not None:
                    previous, t_switch = self._blend
                    lam = (t - t_switch) / MOTION_BLEND_TIME
                    if lam >= 1.0:
                        self._blend = None
                    else:
                        u_old = self._motion_step(
                            previous, x, x_dot, l_d, ld_dot, ref, dyn, self.config.plant_dt
                        )
                        u = lam * u + (1.0 - lam) * u_old
                bad = gate_violation(lim, u, l_d, ld_dot)
            if bad is not None:
                self._fault(bad)
                self._safe_hold = hold_lengths(lim, x)
        if self._safe_hold is not None:
            l_d, ld_dot = self._safe_hold, _ZERO6
            u = hold_forces(
                self.gate_limits, self.config.safety, x, x_dot, l_d, dyn.inertia, dyn.gravity_forces
            )
        self.last_command = (u, l_d, ld_dot)
        return u, l_d, ld_dot

    def _motion_step(self, motion, x, x_dot, l_d, ld_dot, ref, dyn, h) -> np.ndarray:
        if motion == "arsmc":
            u = self.arsmc.step(x, x_dot, l_d, ld_dot, ref.accelerations, dyn.gravity_forces, h)
            self._sliding = self.arsmc.s
            return u
        if motion == "position":
            return self.position.step(x, x_dot, l_d, ld_dot, dyn.gravity_forces, h)
        return inverse_dynamics_step(
            self.inverse_dynamics,
            x,
            x_dot,
            l_d,
            ld_dot,
            ref.accelerations,
            dyn.inertia,
            dyn.gravity_forces,
        )


__all__ = ["DockingLoop", "LoopConfig", "LoopError", "TickRecord"]
