"""The runtime loop, the upper computer: one owner of every upper-side state, 5 ms ticks.

It talks to its lower computer (app/lower/interface.py: the embedded simulation by default,
app/lower/embedded.py, or one across the UDP link) only through ``LegCommand`` down and
``Measured`` up, and imports nothing of the plant.

Per tick (sim time exact: ``control_dt`` per tick, ``n_sub`` plant substeps of ``plant_dt``):

1. apply the commands queued since the last tick (validated; a refused one changes nothing);
2. take the lower computer's newest measurement (legs, pose, the six-axis sensor's raw
   wrench) and run the sensing pipeline (control/sensing):
   tare, gravity compensation, Butterworth, wrench moved to the end face, world axes -> Q_i;
3. FVDAC (control/admittance) turns Q_i into the compliant offset x_e (masked axes stiff);
   in the common case (no tare, no gain ramp, no hold) stages 2 and 3 are one compiled call
   (control/sensed_admittance.py) with the same numbers as the two;
4. the planned face trajectory (+) x_e -> platform reference -> leg references
   (app/upper/reference); the reference pose is gated by the reachability check
   (robot/reachability), computed in the same compiled call as the reference
   (app.upper.reference.checked_leg_reference);
5. the leg references go down as a ``LegCommand`` (mode "estop" while the E-stop is latched,
   "hold" after an internal error of the upper computer, else "run"), with the injected
   wrench's samples of the period; the lower computer runs its ``n_sub`` substeps (output
   gate, motion controller with its nominal feed-forward, plant, contact, docking phase:
   app/lower/embedded.py) and answers with the ``Measured`` at the period's end;
6. faults the lower computer latched (``gate_*``, ``leg_*``, ``plant_diverged`` ...) latch
   here too, a link fault as ``link_<fault>``; the tick's record is built from the two.

Faults never crash the loop: bad sensor data, an unreachable reference or a diverging plant
latch a named fault and the robot holds its measured pose. Sensor data is never replaced by a
zero wrench (that would read as "no contact").

The safety layer's output gate (app/lower/safety.py) is the lower computer's: every substep the
measured legs and the leg reference are gated before the controller runs, its forces after;
a violation latches ``gate_*`` / ``leg_*`` there (and here) and the last-resort leg servo hold
replaces the controller until a reset or a cleared E-stop. ``note_overruns`` (called by the
loop's owner with the pacer's skipped periods) latches ``tick_overrun`` after
``overrun_limit`` late ticks in a row. A rigid collision holds, then backs off
``backoff_distance`` along -Y (quintic) and holds there. Recovery is ``clear_estop``
(refused until the robot is at rest) or ``reset``.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from app.lower.interface import LegCommand, LowerComputer, LowerError, Measured
from app.lower.safety import OverrunWatchdog, backoff_offset
from app.upper.injection import InjectionError, WrenchInjector
from app.upper.loop_config import MOTION_CONTROLLERS, LoopConfig, LoopError, TickRecord
from app.upper.reference import LegReference, checked_leg_reference, leg_reference
from app.upper.scenarios import Scenario, ScenarioError, make
from app.upper.step_watch import StepWatch
from app.upper.tuning import GAIN_RAMP_TICKS, blended_admittance, merged_admittance
from app.upper.world import DockingCell
from control.admittance import AdmittanceController, AdmittanceParams
from control.arsmc import ArsmcParams
from control.errors import ControlError, SensorDataError
from control.inverse_dynamics import InverseDynamicsParams
from control.position_servo import PositionServoParams
from control.sensed_admittance import sense_and_admit, sensed_admittance_step
from control.sensing import SensingParams, SensingPipeline, sensing_model, sensing_step
from control.sensing import initial_state as sensing_initial_state
from control.trajectory import QuinticTrajectory
from robot.docking_state import DockingPhase
from robot.errors import RobotError
from robot.geometry import StewartGeometry
from robot.kinematics import matrix_to_pose
from robot.reachability import check_pose
from robot.sensor import SensorParams

START_TOLERANCE = (1e-3, 1e-3)  # [m, rad] a scenario's start, for a robot not reset there
_ZERO6 = np.zeros(6)
_ZERO6.setflags(write=False)
_NAN6 = np.full(6, np.nan)
_NAN6.setflags(write=False)


def _largest(x: np.ndarray) -> float:
    """max(x) of a small float array, NaN if it holds one (as numpy's max), in Python floats
    (a numpy reduction costs ~0.7 us)."""
    values = x.tolist()
    return (
        max(values) if math.isfinite(sum(values)) or not any(map(math.isnan, values)) else math.nan
    )


class DockingLoop:
    """The deterministic loop, the upper computer. ``tick()`` advances one control period
    when running.

    ``lower``: the lower computer to drive (app/lower/interface.py); None builds the embedded
    simulation from ``config`` (app/lower/embedded.py, with ``plant_params`` and the servo's
    parameters). ``arsmc``, ``inverse_dynamics``, ``position`` go to the lower computer
    either way (``lower.configure``); ``plant_params`` only to one built here.
    """

    def __init__(
        self,
        config: LoopConfig | None = None,
        geometry: StewartGeometry | None = None,
        plant_params=None,
        admittance: AdmittanceParams | None = None,
        arsmc: ArsmcParams | None = None,
        inverse_dynamics: InverseDynamicsParams | None = None,
        position: PositionServoParams | None = None,
        lower: LowerComputer | None = None,
    ):
        self.config = config or LoopConfig()
        cfg = self.config
        self._substep_times = [k * cfg.plant_dt for k in range(cfg.n_sub)]  # [s]
        self.geometry = geometry or StewartGeometry()
        self.cell = DockingCell(geometry=self.geometry, misalignment=self.config.misalignment)
        self.fixed_face = self.cell.fixed_face()  # the fixed segment's actual face (p, R)
        self._face_offset = self.geometry.face_in_platform  # [m] platform axes (a property)
        self.admittance_params = admittance or AdmittanceParams.paper_defaults(
            order=self.config.order, damping=self.config.damping
        )
        self.motion = self.config.motion
        self._adm_ramp = None  # (old params, new params, start tick)
        if lower is None:
            lower = self._embedded_lower(plant_params, arsmc, inverse_dynamics, position)
        else:
            if plant_params is not None:
                raise LoopError("plant_params is for the embedded lower computer built here")
            if getattr(lower, "n_sub", cfg.n_sub) != cfg.n_sub:
                raise LoopError(f"the lower computer runs {lower.n_sub} substeps, not {cfg.n_sub}")
            lower.configure(
                motion=self.motion, arsmc=arsmc, inverse_dynamics=inverse_dynamics,
                position=position,
            )  # fmt: skip
        self.lower = lower
        self.arsmc_params = arsmc or getattr(self.arsmc, "params", None)
        if self.arsmc_params is None:
            self.arsmc_params = ArsmcParams.paper_defaults()
        self._measured: Measured = lower.measure()
        self._lower_faults_seen = 0  # of the lower computer's latched faults, latched here
        # compile (or load from numba's cache) the leg-reference, reachability, sensing and
        # admittance kernels now, not in the first tick (with the argument kinds the tick
        # uses): a paced loop would read the delay as overruns
        warm = self._hold_reference(self._pose())
        check_pose(self.geometry, warm.p, warm.R, margin=self.config.reference_margin)
        face = warm.face
        checked_leg_reference(self.geometry, face, _ZERO6, _ZERO6, _ZERO6, _ZERO6, _ZERO6)
        self.injector = WrenchInjector()
        self._warm_control()
        self._home_lengths = self.geometry.home_leg_lengths
        self._half_stroke = 0.5 * self.geometry.stroke
        self.overrun_watchdog = OverrunWatchdog(self.config.safety.overrun_limit)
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
    def _embedded_lower(self, plant_params, arsmc, inverse_dynamics, position) -> LowerComputer:
        """The default lower computer: the simulation in process (imported here, so that this
        module imports nothing of the plant)."""
        from app.lower.embedded import EmbeddedLower

        cfg = self.config
        return EmbeddedLower(
            self.cell, plant_dt=cfg.plant_dt, n_sub=cfg.n_sub, plant_params=plant_params,
            seed=cfg.seed, sensor_noise=cfg.sensor_noise, safety=cfg.safety,
            collision_limit=cfg.collision_limit, motion=cfg.motion, arsmc=arsmc,
            inverse_dynamics=inverse_dynamics, position=position,
        )  # fmt: skip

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
        """Fresh controller state for ``scenario``. A new run resets the robot to the
        scenario's start at rest (the lower computer's reset: a simulation only), with a new
        sensor tared at rest; ``resume`` (after an E-stop or fault) keeps the robot where it
        stands, the sensor and its tare, and clears and re-arms the lower computer."""
        from robot.kinematics import pose_to_matrix

        if not resume:
            p_face, R = pose_to_matrix(scenario.start_face_pose)
            p = p_face - R @ self.geometry.face_in_platform
            try:
                self.lower.reset(p, R)  # raises UnreachablePoseError, nothing changed
            except LowerError as exc:  # a real robot is not moved there: it must stand there
                scenario = self._from_where_it_stands(scenario, exc)
            params = self._sensing_params()
            tuned = getattr(self, "sensing", None)
            if tuned is not None:  # the operator's filter and gravity compensation stay, as
                # every other tuned parameter does across a scenario change or reset
                params = replace(
                    params,
                    cutoff_hz=tuned.params.cutoff_hz,
                    gravity_compensation=tuned.params.gravity_compensation,
                )
            self.sensing = SensingPipeline(params)
            self.sensing.tare()  # zero drift (and payload error) removed at rest, first 0.2 s
            self.tick_count = 0
        else:
            self.lower.clear()  # its latched faults and E-stop released, its servo fresh
            self.lower.arm()
            self.sensing.reset()  # filter restarts from the next sample; the bias is kept
        self._measured = self.lower.measure()
        self._lower_faults_seen = 0
        self.scenario = scenario
        self._t0 = self.t
        self.admittance_params = replace(self.admittance_params, compliant=scenario.mask)
        self.admittance = AdmittanceController(self.admittance_params, h=self.config.control_dt)
        self._adm_ramp = None
        self.injector.reset()
        self._pending_injections = sorted(scenario.injections, key=lambda i: i.t)
        self._pending_releases = sorted(scenario.release_at)
        self.hold_pose: tuple[np.ndarray, np.ndarray] | None = None
        self._lower_hold = False  # an internal error here: the lower computer told to hold
        self._backoff: float | None = None  # sim time the rigid-collision back-off started
        self.overrun_watchdog.reset()
        self.step_watch.reset()
        self.faults = []
        self.record: TickRecord | None = None

    def _from_where_it_stands(self, scenario: Scenario, refusal: LowerError) -> Scenario:
        """The scenario for a lower computer that cannot be reset (a real robot): "hold"
        holds the measured pose; any other must find the robot within START_TOLERANCE of its
        start (else LoopError, nothing changed)."""
        m = self.lower.measure()
        face = matrix_to_pose(m.p + m.R.dot(self._face_offset), m.R)
        if scenario.name == "hold":
            from app.upper.scenarios import hold

            return replace(hold(self.cell, face), mask=scenario.mask)
        off = face - scenario.start_face_pose
        distance, angle = float(np.linalg.norm(off[:3])), float(np.abs(off[3:]).max())
        if not (distance <= START_TOLERANCE[0] and angle <= START_TOLERANCE[1]):
            raise LoopError(
                f"the lower computer cannot move the robot to the start of {scenario.name!r} "
                f"({refusal}) and it stands {distance * 1e3:.2f} mm / {math.degrees(angle):.3f}"
                " deg from it"
            )
        return scenario

    # -- the lower computer, and simulation access ----------------------------------------------
    @property
    def measured(self) -> Measured:
        """The lower computer's newest measurement (after the last period, a reset or a
        clear)."""
        return self._measured

    def _pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The platform pose (p [m], R) the lower computer measures now."""
        m = self.lower.measure()
        return m.p, m.R

    @property
    def phase(self) -> DockingPhase | None:
        """The docking phase a simulated lower computer reports; None over a real link."""
        sim = self._measured.sim
        return sim.phase if sim is not None else None

    @property
    def plant(self):
        """Simulation access: the embedded lower computer's plant (None over a real link)."""
        return getattr(self.lower, "plant", None)

    @property
    def sensor(self):
        """Simulation access: the embedded lower computer's six-axis sensor (or None)."""
        return getattr(self.lower, "sensor", None)

    @property
    def contact(self):
        """Simulation access: the embedded lower computer's contact model (or None)."""
        return getattr(self.lower, "contact", None)

    @property
    def arsmc(self):
        """Simulation access: the embedded lower computer's ARSMC controller (or None)."""
        return getattr(self.lower, "arsmc", None)

    @property
    def position(self):
        """Simulation access: the embedded lower computer's position servo (or None)."""
        return getattr(self.lower, "position", None)

    @property
    def nominal(self):
        """Simulation access: the embedded lower computer's nominal model (or None)."""
        return getattr(self.lower, "nominal", None)

    @property
    def gate_limits(self):
        """Simulation access: the embedded lower computer's output gate limits (or None)."""
        return getattr(self.lower, "gate_limits", None)

    @property
    def last_command(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Simulation access: (leg forces [N], leg lengths [m], leg rates [m/s]) of the last
        command that passed the embedded lower computer's output gate (None over a link)."""
        return getattr(self.lower, "last_command", None)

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
            merged = {**self.arsmc_params.to_paper_units(), **dict(command.args)}
            params = ArsmcParams.from_paper_units(**merged)
            self.lower.configure(arsmc=params)
            self.arsmc_params = params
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
        """Move the law's coefficients toward the operator's new ones (app/upper/tuning.py)."""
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
        if motion != self.motion:  # the lower computer blends the two controllers' forces
            self.lower.configure(motion=motion)
            self.motion = motion

    def estop(self) -> None:
        """Latch the E-stop: hold the measured pose until ``clear_estop``."""
        if self.run_state != "estop":
            self.hold_pose = self._backoff_pose() if self._backoff is not None else None
            self.hold_pose = self.hold_pose or self._pose()
            self._backoff = None  # stop right here, back-off included
            self.run_state = "estop"
            self.injector.release(self.t)  # the console's virtual forces ramp to zero
            self.injector.end_drag(self.t)
            self._add_fault("estop")

    def at_rest(self, speed: float = 5e-3) -> bool:
        """Whether every leg moves slower than ``speed`` [m/s] and no back-off is running."""
        if self._backoff is not None and not self._backoff_done():
            return False
        v = self.lower.measure().leg_rates
        return bool(np.all(np.isfinite(v)) and np.abs(v).max() < speed)

    def note_overruns(self, missed_periods: int) -> None:
        """Called by the loop's owner before a tick that skipped ``missed_periods`` periods
        (app/upper/pacing.py); ``overrun_limit`` late ticks in a row latch 'tick_overrun'."""
        missed = int(missed_periods) if self.run_state == "running" else 0
        if self.overrun_watchdog.observe(missed):
            self._fault("tick_overrun")

    def clear_estop(self) -> None:
        """Leave the E-stop paused, resuming from the measured pose at rest (the lower
        computer's E-stop and faults cleared, re-armed)."""
        if self.run_state in ("estop", "fault"):
            if not self.at_rest():
                raise ValueError("the robot is still moving: clear once it is at rest")
            p, R = self._pose()
            face = matrix_to_pose(p + R @ self.geometry.face_in_platform, R)
            from app.upper.scenarios import hold

            self._start(replace(hold(self.cell, face), mask=self.scenario.mask), resume=True)
            self.run_state = "paused"

    def _add_fault(self, name: str) -> None:
        if name not in self.faults:
            self.faults.append(name)

    def _fault(self, name: str) -> None:
        """Latch ``name`` and hold the measured pose."""
        self._add_fault(name)
        if self.hold_pose is None:
            self.hold_pose = self._pose()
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
        except (RobotError, ControlError, LowerError) as exc:  # a fault, never a crash
            self.last_refusal = f"tick: {exc}"
            self._fault("internal_error")
            self._hold_period()
        else:
            self.step_watch.observe(self.record, self.admittance_params)
        return True

    def _injected(self, t0: float) -> np.ndarray:
        """The injected wrench at each substep of the period from ``t0`` [s], (n_sub, 6)."""
        return self.injector.wrenches([t0 + tau for tau in self._substep_times])

    def _hold_period(self) -> None:
        """One control period after an internal error here: the lower computer is told to
        hold its measured legs (it keeps its robot commanded, never without a command) and
        holds until the E-stop/fault is cleared."""
        self._lower_hold = True
        m = self.lower.measure()
        command = LegCommand(m.leg_lengths, _ZERO6, _ZERO6, self._mode())
        self._after_period(self.lower.period(command, self._injected(self.t)))
        self.tick_count += 1

    def _mode(self) -> str:
        if self.run_state == "estop":
            return "estop"
        return "hold" if self._lower_hold else "run"

    def _after_period(self, m: Measured) -> None:
        """Take the period's measurement: the lower computer's newly latched faults and a
        link fault latch here (and hold)."""
        self._measured = m
        faults = m.faults
        if len(faults) > self._lower_faults_seen:
            for name in faults[self._lower_faults_seen :]:
                self._fault(name)
            self._lower_faults_seen = len(faults)
        fault = self.lower.status().fault
        if fault is not None:
            name = fault if fault.startswith("link_") else f"link_{fault}"  # never link_link_
            if name not in self.faults:
                self._fault(name)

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
        t = self.t
        self._scheduled(t)
        m = self.lower.measure()
        wrench_raw = m.wrench_raw
        R_ws = m.R  # the sensor axes are the platform's
        sensed = adm = None
        # sensing and FVDAC in one compiled call where it applies (control/sensed_admittance)
        fuse = self._adm_ramp is None and self.hold_pose is None and not self.sensing.taring
        try:
            if fuse:
                sensed, adm = sense_and_admit(
                    self.sensing, self.admittance, wrench_raw, m.wrench_sample, R_ws
                )
            else:
                sensed = self.sensing.step(wrench_raw, m.wrench_sample, R_ws)
        except SensorDataError as exc:
            self._fault(f"sensor_{exc.reason}")
        self._ramp_admittance()
        if adm is None and sensed is not None and self.hold_pose is None:
            if not self.sensing.taring:
                adm = self.admittance.step(sensed.q_i)
        plan = self.scenario.plan.sample(t - self._t0)
        ref = self._reference(plan, adm)
        lengths, rates, accelerations = ref.lengths, ref.rates, ref.accelerations
        for a in (lengths, rates, accelerations):  # this tick's own: handed down, never changed
            a.setflags(write=False)
        command = LegCommand(lengths, rates, accelerations, self._mode())
        m = self.lower.period(command, self._injected(t))
        self._after_period(m)
        sim = m.sim
        phase = sim.phase if sim is not None else None
        if phase is DockingPhase.RIGID_COLLISION and "rigid_collision" not in self.faults:
            self._fault("rigid_collision")  # holds the measured pose, then backs off along -Y
            if self.run_state != "estop":
                self._backoff = self.t + self.config.control_dt
        self.tick_count += 1
        contact = sim.contact if sim is not None else None
        self.record = TickRecord(
            t=self.t,
            face_planned=plan[0],
            face_reference=ref.face,
            face_actual=matrix_to_pose(m.p + m.R.dot(self._face_offset), m.R),
            wrench_raw=wrench_raw,
            wrench_filtered=sensed.filtered if sensed is not None else _NAN6,
            wrench_face=sensed.q_i if sensed is not None else _NAN6,
            wrench_contact=sim.contact_wrench if sim is not None else _NAN6,
            wrench_injected=self.injector.wrench(self.t),
            x_e=adm.x_e if adm is not None else self._last_x_e(),
            alpha=adm.alpha if adm is not None else _ZERO6,
            damping=adm.K_D if adm is not None else _ZERO6,
            leg_lengths=m.leg_lengths,
            leg_reference=ref.lengths,
            leg_forces=sim.leg_forces if sim is not None else _NAN6,
            stroke_usage=(ref.lengths - self._home_lengths) / self._half_stroke,
            sliding=sim.sliding if sim is not None else _NAN6,
            inertia_estimate=sim.inertia_estimate if sim is not None else _NAN6,
            contact_force_max=contact.max_contact_force if contact is not None else 0.0,
            pin_lateral_max=_largest(contact.pin_lateral_force) if contact is not None else 0.0,
            pin_depths=contact.insertion_depth if contact is not None else np.zeros(6),
            phase=phase.value if phase is not None else "unknown",
            inertia_true=sim.inertia_true if sim is not None else None,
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
            self.hold_pose = self._pose()  # stop backing off, hold here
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
        # x_e'' is not fed forward: see app/upper/reference.py
        margin = self.config.reference_margin
        ref, reachable = checked_leg_reference(g, x_d, v_d, a_d, x_e, x_e_dot, _ZERO6, margin)
        if not reachable:
            self._fault("unreachable_reference")
            return self._hold_reference(self.hold_pose)
        return ref

    def _warm_control(self) -> None:
        """Compile (or load) control/'s kernels (sensing, fractional admittance) on
        throw-away states, so that the first tick does not pay for it."""
        model = sensing_model(self._sensing_params())
        R_ws = self._pose()[1]  # read-only, like the measurement's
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


__all__ = ["MOTION_CONTROLLERS", "DockingLoop", "LoopConfig", "LoopError", "TickRecord"]
