"""The simulated Stewart platform: Pinocchio closed chain, friction, end-stops, 1 ms steps.

The tree of robot/urdf.py (legs of universal + prismatic joints, free-flying platform) is closed
by six ``CONTACT_3D`` constraints (robot/pin_model.py) and integrated with the exact KKT solve
of ``pin.constraintDynamics`` (``ProximalSettings(1e-12, 0, 1)``, Baumgarte stabilisation) and
semi-implicit Euler: ``v += a dt; q = integrate(q, v dt)``. Pinocchio computes the mass matrix
and the bias forces (``pin.crba``, ``pin.nonLinearEffects``); the loops' Jacobian and drift, the
solve and the integration are one compiled call for this tree
(robot/closed_chain_kernel.py: the constraint forces of ``constraintDynamics`` to ~1e-14, its
accelerations to ~1e-12 m/s^2 and ``integrate``'s q to the bit,
tests/robot/test_closed_chain_kernel.py), ~7 us a step against ~13 us.

Per step the generalised force on each prismatic joint is the actuator force (saturated at the
force limit) + leg friction + end-stop force; the external wrench (what the environment exerts
on the movable segment, at the end-face centre, world axes) is applied to the platform body.
The plant uses :class:`robot.plant_params.TruePlantParams` (true payload, friction), which the
controllers do not know (they get robot/nominal.py).

Stroke limits are not enforced by the constraint solver: they are stiff unilateral
spring-dampers, so a leg driven past its end penetrates by (force / stiffness) and the contact is
reported per leg (:attr:`StewartPlant.end_stop_contact`, :attr:`StewartPlant.end_stop_forces`).

Every state is an immutable :class:`PlantSnapshot`; ``snapshot()``/``restore()`` swap them.
A step whose result is non-finite raises :class:`PlantDivergedError` and keeps the state.

Loop closure: Baumgarte alone leaves a drift of order ``gamma / (2 Kp)`` (gamma: the loops'
centripetal acceleration terms), ~1e-7 m in smooth motion but ~1e-5 m under violent, saturated
leg forces. Every ``check_every`` steps (default 10) the residual is measured and, above
``projection_tolerance`` (1e-7 m), removed by re-solving the legs' passive joints from the
platform pose (:meth:`robot.pin_model.ChainModel.close_loops`, compiled, ~2 us every 10th step).
Above ``max_constraint_residual`` the plant returns to the last state that passed the check
(at most ``check_every`` steps old) and raises :class:`PlantDivergedError`.

Poses and twists (:meth:`StewartPlant.platform_pose`, ``face_pose``, ``face_twist``, ...) are
computed on first use, once per state, and returned as read-only arrays.

The step's own arithmetic (saturation, friction, end-stops, the face wrench reduced to the
platform joint) is compiled too (robot/plant_kernel.py). Three ways in:
:meth:`StewartPlant.step` (forces and a wrench), :meth:`StewartPlant.step_in_contact` (the
fixed segment's contact added, one compiled call: robot/contact_step.py) and
:meth:`StewartPlant.run_steps` (several steps whose forces a compiled caller fills, one
snapshot at the end: the docking loop's substeps).

Measured (benchmarks/plant.py, benchmarks/closed_chain_step.py): ~7 us per step for the
dynamics and the integration; 60 s of leg-PD motion with a loop residual ~6e-8 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, NoReturn

import numpy as np
import pinocchio as pin

from robot.closed_chain_kernel import closed_chain_constants, closed_chain_step
from robot.contact_step import contact_step_forces
from robot.errors import PlantDivergedError, RobotError
from robot.geometry import StewartGeometry
from robot.kinematics import jacobian
from robot.pin_model import N_LEGS, ChainModel
from robot.plant_kernel import generalized_forces, load_wrench, state_frames
from robot.plant_params import PayloadSpec, SimulationParams, TruePlantParams
from robot.reachability import require_reachable


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=a.dtype if isinstance(a, np.ndarray) else float)
    a.setflags(write=False)
    return a


def _as_slice(idx: np.ndarray):
    """A basic slice for an arithmetic index array (views instead of fancy-index copies)."""
    step = int(idx[1] - idx[0])
    if step > 0 and np.array_equal(idx, np.arange(idx[0], idx[-1] + 1, step)):
        return slice(int(idx[0]), int(idx[-1]) + 1, step)
    return idx


class _StateFrames:
    """World-axes pose and twist of the platform and end face for one (immutable) state: the
    rows of :func:`robot.plant_kernel.state_frames`, turned into read-only views on first use
    (:meth:`views`) and shared by every accessor call on that state."""

    __slots__ = ("face", "face_offset", "face_twist", "pose", "rows", "state", "twist")

    def __init__(self, state, rows=None):
        self.state, self.rows = state, rows
        self.pose = self.face = self.face_offset = self.twist = self.face_twist = None

    def views(self) -> _StateFrames:
        if self.pose is None:
            rows = self.rows
            rows.setflags(write=False)  # the views below are read-only too
            p, R, v, w, p_face, offset, v_face = rows[0], rows[1:4], *rows[4:]
            self.twist, self.face, self.face_offset = (v, w), (p_face, R), offset
            self.face_twist = (v_face, w)
            self.pose = (p, R)  # last: another thread seeing pose set sees the rest set
        return self


def _floats(x, name: str) -> np.ndarray:
    """``x`` as a float array (no copy for one), or RobotError."""
    if type(x) is np.ndarray and x.dtype == np.float64:
        return x
    try:
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise RobotError(f"{name} must be numbers: {exc}") from None


def _step_inputs(leg_forces, wrench) -> tuple[np.ndarray, np.ndarray]:
    """(forces (6,), wrench (6,)) as float arrays (no wrench: zero), or RobotError naming the
    bad one (finiteness is the step kernels' to test)."""
    f_cmd = _floats(leg_forces, "leg_forces")
    w = _ZERO6 if wrench is None else _floats(wrench, "wrench")
    if f_cmd.shape != (N_LEGS,) or w.shape != (6,):
        _refuse(leg_forces, wrench)
    return f_cmd, w


def _refuse(leg_forces, wrench) -> NoReturn:
    """RobotError with the reason: a shape or a non-finite value of the forces or wrench."""
    _input(leg_forces, N_LEGS, "leg_forces")
    if wrench is not None:
        _input(wrench, 6, "wrench")
    raise RobotError("leg_forces and wrench must be finite")  # (not reached)


def _input(x, n: int, name: str) -> np.ndarray:
    arr = _floats(x, name)
    if arr.shape != (n,):
        raise RobotError(f"{name} must have shape ({n},), got {arr.shape}")
    if not math.isfinite(float(arr.sum())):  # any NaN/inf makes the sum non-finite
        raise RobotError(f"{name} must be finite, got {arr}")
    return arr


_ZERO6 = _frozen(np.zeros(6))
_NO_CONTACT = _frozen(np.zeros(6, dtype=bool))


class PlantSnapshot(NamedTuple):
    """The full plant state (arrays read-only; a tuple: cheap to make once per step).

    Attributes:
        step_count: steps since the last reset; time = step_count * dt.
        q, v: Pinocchio configuration (25,) and velocity (24,).
        prev_q, prev_v, ddq: state the last step started from and its acceleration (24,).
        leg_forces_applied: actuator forces of the last step after saturation [N].
        friction_forces, end_stop_forces: [N], (6,) each, positive extends.
        end_stop_contact: legs past a stroke end in the last step, (6,) bool.
        face_wrench_world: external wrench of the last step at the end face, world [N, N*m].
        constraint_forces: the loops' forces of the last step (18,), Pinocchio's
            ``data.lambda_c`` convention: three per loop, on the leg tip, in its frame [N].
    """

    step_count: int
    q: np.ndarray
    v: np.ndarray
    prev_q: np.ndarray
    prev_v: np.ndarray
    ddq: np.ndarray
    leg_forces_applied: np.ndarray = _ZERO6
    friction_forces: np.ndarray = _ZERO6
    end_stop_forces: np.ndarray = _ZERO6
    end_stop_contact: np.ndarray = _NO_CONTACT
    face_wrench_world: np.ndarray = _ZERO6
    constraint_forces: np.ndarray = _frozen(np.zeros(18))


@dataclass(frozen=True)
class LoadMotion:
    """Motion of the load beyond the sensor flange over the last step (world axes).

    Evaluated at the state the last step started from (one physics step, 1 ms, before
    :attr:`StewartPlant.time`), consistently: pose, rates and accelerations of the same instant.

    Attributes:
        R_world_sensor: sensor axes in the world (3, 3).
        sensor_position, face_position, com_position: [m] (3,) each.
        com_acceleration: classical acceleration of the load's centre of mass [m/s^2].
        angular_velocity [rad/s], angular_acceleration [rad/s^2]: of the platform body.
        gravity: [m/s^2]. face_wrench_world: contact wrench at the end face [N, N*m].
        payload: the true load.
    """

    R_world_sensor: np.ndarray
    sensor_position: np.ndarray
    face_position: np.ndarray
    com_position: np.ndarray
    com_acceleration: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray
    gravity: np.ndarray
    face_wrench_world: np.ndarray
    payload: PayloadSpec


class StewartPlant:
    """The closed-chain Stewart platform simulator, at rest at ``pose`` (default home).

    Args:
        geometry: the platform (default :class:`StewartGeometry`).
        params: the true plant (default :class:`TruePlantParams`: +4 % payload, friction).
        sim: integrator settings (default :class:`SimulationParams`: 1 ms steps).
        pose: initial (p [m], R); default home.
    """

    def __init__(
        self,
        geometry: StewartGeometry | None = None,
        params: TruePlantParams | None = None,
        sim: SimulationParams | None = None,
        pose: tuple | None = None,
    ):
        self.geometry = geometry or StewartGeometry()
        self.params = params or TruePlantParams()
        self.sim = sim or SimulationParams()
        for value, kind in (
            (self.geometry, StewartGeometry),
            (self.params, TruePlantParams),
            (self.sim, SimulationParams),
        ):
            if not isinstance(value, kind):
                raise RobotError(f"expected a {kind.__name__}, got {type(value).__name__}")
        self.payload = self.params.payload(self.geometry)
        self._chain = ChainModel(
            self.geometry,
            payload=self.payload,
            gravity=self.params.gravity,
            baumgarte=(self.sim.baumgarte_kp, self.sim.baumgarte_kd),
        )
        c = self._chain
        self._iq, self._iv = _as_slice(c.idx.prismatic_q), _as_slice(c.idx.prismatic_v)
        self._ff_q, self._ff_v = c.idx.ff_q, c.idx.ff_v
        self._half_stroke = 0.5 * self.geometry.stroke
        friction, stop = self.params.friction, self.params.end_stop
        iq, iv = c.idx.prismatic_q, c.idx.prismatic_v
        stride = int(iq[1] - iq[0])
        if not (np.all(np.diff(iq) == stride) and np.all(np.diff(iv) == stride)):
            raise RobotError("prismatic joints are not evenly spaced in q and v")
        self._layout = np.array([iq[0], iv[0], stride, c.idx.ff_q, c.idx.ff_v])
        self._limits = np.array(
            [
                self.params.force_limit(self.geometry),
                friction.viscous,
                friction.coulomb,
                friction.velocity_scale,
                self._half_stroke,
                stop.stiffness,
                stop.damping,
            ]
        )
        placement = c.model.jointPlacements[c.idx.platform_joint]
        self._R0 = np.array(placement.rotation)
        self._p0 = np.array(placement.translation)
        self._dt = self.sim.dt
        (self._closed_chain,) = closed_chain_constants(c)
        self._gravity = _frozen(self.params.gravity)
        self._face_in_platform = self.geometry.face_in_platform
        # the plant's constants of contact_step_forces, in its argument order
        self._force_args = (self._layout, self._limits, self._R0, self._p0, self._face_in_platform)
        self._sensor_in_platform = self.geometry.sensor_in_platform
        self._com_in_platform = self._sensor_in_platform + np.asarray(self.payload.com_in_sensor)
        self._load_points = (
            self._sensor_in_platform.tolist(),
            self._face_in_platform.tolist(),
            self._com_in_platform.tolist(),
        )
        self._load_rows = np.array(self._load_points)  # sensor origin, face, load com
        self._load_inertia = np.asarray(self.payload.inertia, dtype=float)
        self._check_every = self.sim.check_every
        self._nv = self._chain.model.nv
        self._frames = _StateFrames(None)
        self._prev_frames = self._frames
        self._state: PlantSnapshot
        self._checkpoint: PlantSnapshot
        p, R = pose if pose is not None else (self.geometry.home_position, np.eye(3))
        self.reset(p, R)
        self._warm_kernels()

    def _warm_kernels(self) -> None:
        """Compile (or load from numba's cache) the step kernels now rather than in the first
        step: ~1 s cold, ~0.1 s cached, which a paced loop would read as overruns."""
        st = self._state
        args = (self._layout, self._limits, self._R0, self._face_in_platform)
        for wrench in (_ZERO6, np.zeros(6)):  # the read-only default and a caller's array
            out = (np.zeros(self._nv), np.empty((3, 6)), np.zeros(6, dtype=bool))
            generalized_forces(np.zeros(6), wrench, st.q, st.v, *args, *out)
        self._state_frames()
        self._chain.close_loops(st.q)  # read-only, as in the check
        self.load_wrench_in_sensor()
        # a step starts from a state's read-only (q, v) or, inside run_steps, from the
        # writable ones of the step before
        for q, v in ((st.q, st.v), (st.q.copy(), st.v.copy())):
            self._integrate(q, v, np.zeros(self._nv), st.step_count)

    def warm_contact_step(self, contact, p_fixed, R_fixed) -> None:
        """Compile (or load) :meth:`step_in_contact`'s kernel for ``contact`` now, with the
        argument kinds of a step (the external wrench read-only); the state is not touched."""
        st = self._state
        consts, n, size = contact.kernel_inputs
        contact_step_forces(
            np.zeros(6), _ZERO6, st.q, st.v, self._layout, self._limits, self._R0,
            self._p0, self._face_in_platform, consts, p_fixed, R_fixed, np.empty((9, 3)),
            np.empty(size), np.empty(n, np.bool_), np.empty(6), np.zeros(self._nv),
            np.empty((3, 6)), np.zeros(6, dtype=bool),
        )  # fmt: skip

    # -- state ---------------------------------------------------------------------------------
    def reset(self, p, R, v_origin=None, w=None) -> None:
        """Put the platform at the pose (p [m], R) with twist (v_origin [m/s], w [rad/s],
        world axes; default at rest), time 0. Raises UnreachablePoseError (state unchanged)
        for a pose outside the workspace (stroke, joint angles, conditioning)."""
        require_reachable(self.geometry, p, R)  # also refuses non-finite or non-rotation R
        p, R = np.asarray(p, dtype=float), np.asarray(R, dtype=float)
        u, _, vt = np.linalg.svd(R)
        R = u @ vt  # nearest rotation: the quaternion and the legs then agree exactly
        v_origin = np.zeros(3) if v_origin is None else _input(v_origin, 3, "v_origin")
        w = np.zeros(3) if w is None else _input(w, 3, "w")
        c = self._chain
        q = c.configuration(p, R)
        v = c.twist_to_velocity(q, v_origin, w) if np.any(v_origin) or np.any(w) else np.zeros(24)
        q, v = _frozen(q), _frozen(v)
        state = PlantSnapshot(0, q, v, q, v, _frozen(np.zeros(c.model.nv)))
        self._state = self._checkpoint = state

    def snapshot(self) -> PlantSnapshot:
        """The full current state (immutable)."""
        return self._state

    def restore(self, snapshot: PlantSnapshot) -> None:
        """Return to a state from :meth:`snapshot` of a plant with the same model."""
        if not isinstance(snapshot, PlantSnapshot):
            raise RobotError(f"expected a PlantSnapshot, got {type(snapshot).__name__}")
        nq, nv = self._chain.model.nq, self._chain.model.nv
        if snapshot.q.shape != (nq,) or snapshot.v.shape != (nv,):
            raise RobotError("snapshot does not match this plant's model")
        self._state = self._checkpoint = snapshot

    # -- stepping ------------------------------------------------------------------------------
    def step(self, leg_forces, face_wrench_world=None) -> None:
        """Advance one step ``dt`` with actuator forces ``leg_forces`` (6,) [N] (positive
        extends; saturated at the force limit) and the external wrench ``face_wrench_world``
        (6,) [N, N*m] the environment exerts on the movable segment at the end-face centre,
        world axes (default none). Non-finite input raises RobotError, state unchanged."""
        f_cmd, wrench = _step_inputs(leg_forces, face_wrench_world)
        st = self._state
        tau, legs, stops = np.zeros(self._nv), np.empty((3, 6)), np.zeros(6, dtype=bool)
        finite = generalized_forces(
            f_cmd, wrench, st.q, st.v, self._layout, self._limits, self._R0,
            self._face_in_platform, tau, legs, stops,
        )  # fmt: skip
        if not finite:  # NaN/inf in the command or the wrench: nothing changed
            _refuse(leg_forces, face_wrench_world)
        self._advance(st, tau, legs, stops, wrench if wrench is _ZERO6 else _frozen(wrench))

    def step_in_contact(self, leg_forces, injected_wrench, contact, p_fixed, R_fixed):
        """:meth:`step` with the wrench of the fixed segment's contact added to
        ``injected_wrench`` (6,) [N, N*m] (world, at the end-face centre).

        ``contact`` is a :class:`robot.contact.ContactModel`, evaluated at the end-face pose
        and twist of the state the step starts from against the fixed face (p_fixed [m],
        R_fixed), float arrays (3,) and (3, 3). Equal to evaluating the contact, adding its
        wrench to the injected one and calling :meth:`step`, in one compiled call
        (:mod:`robot.contact_step`). Returns that state's ContactResult. Non-finite input
        raises RobotError, state unchanged.
        """
        f_cmd, injected = _step_inputs(leg_forces, injected_wrench)
        st = self._state
        consts, n, size = contact.kernel_inputs
        frames, out, engaged = np.empty((9, 3)), np.empty(size), np.empty(n, np.bool_)
        wrench, tau = np.empty(6), np.zeros(self._nv)
        legs, stops = np.empty((3, 6)), np.zeros(6, dtype=bool)
        finite, status, gap, f_max, energy = contact_step_forces(
            f_cmd, injected, st.q, st.v, *self._force_args, consts, p_fixed, R_fixed, frames,
            out, engaged, wrench, tau, legs, stops,
        )  # fmt: skip
        if self._frames.state is not st:  # the frames of st came with the contact
            self._frames = _StateFrames(st, frames)  # views made on first use
        result = contact.result_of(out, engaged, status, gap, f_max, energy)
        if not finite:  # NaN/inf in the command or the injected wrench: nothing changed
            _refuse(leg_forces, injected_wrench)
        wrench.setflags(write=False)
        self._advance(st, tau, legs, stops, wrench)
        return result

    @property
    def force_constants(self) -> tuple[np.ndarray, ...]:
        """(layout, limits, R0, p0, face): the plant's constants of
        :func:`robot.plant_kernel.generalized_forces` / :func:`robot.contact_step.
        contact_step_forces`, in their argument order after q and v (read-only)."""
        return self._force_args

    def run_steps(self, n: int, forces) -> int:
        """Take up to ``n`` steps whose forces the caller computes: the batched :meth:`step`
        of a caller whose forces are compiled (the docking loop's substeps).

        Before each step, ``forces(q, v, k, tau, legs, stops, wrench)`` gets the
        configuration (nq,) and velocity (nv,) the step starts from and its index k, and fills
        what :func:`robot.plant_kernel.generalized_forces` fills, with the plant's
        :attr:`force_constants`: ``tau`` (nv,) (zeros on entry), ``legs`` (3, 6) actuator /
        friction / end-stop forces [N], ``stops`` (6,) end-stop contact (False on entry), and
        ``wrench`` (6,) the external wrench at the end face [N, N*m]; it returns True to take
        the step, False to stop before it. Only the state after the last step is built as a
        :class:`PlantSnapshot` (and at the loop-closure checks), which is what saves the time;
        it equals what :meth:`step` would leave. Returns the number of steps taken. An
        exception from ``forces`` or a non-finite state leaves the state of the last step
        taken; a failed loop-closure check returns to the last checked state and raises
        PlantDivergedError, as :meth:`step` does.
        """
        nv, every = self._nv, self._check_every
        st = self._state
        q, v, count = st.q, st.v, st.step_count
        last = None  # (prev_q, prev_v, ddq, legs, stops, wrench, lambda) of the last step
        # the buffers a state keeps (legs, stops, wrench): two sets in turn, so that an attempt
        # the caller refuses never writes into those of the last step taken
        spare = np.empty((3, 6)), np.zeros(6, dtype=bool), np.empty(6)
        tau = np.empty(nv)  # read by the step's solve only: one buffer, zeroed per step
        try:
            for k in range(n):
                tau.fill(0.0)
                legs, stops, wrench = spare
                stops.fill(False)
                if not forces(q, v, k, tau, legs, stops, wrench):
                    break
                q_new, v_new, ddq, lam = self._integrate(q, v, tau, count)
                if last is None:  # the previous step's buffers are held by a state
                    spare = np.empty((3, 6)), np.zeros(6, dtype=bool), np.empty(6)
                else:
                    spare = last[3:6]
                last = (q, v, ddq, legs, stops, wrench, lam)
                q, v, count = q_new, v_new, count + 1
                if count % every == 0:  # checked (and maybe projected) like step() does
                    done, last = last, None  # committed once, even if the check raises
                    self._commit(count, q, v, *done)
                    q, v = self._state.q, self._state.v
        finally:
            if last is not None:
                self._commit(count, q, v, *last)
        return count - st.step_count

    def _advance(self, st: PlantSnapshot, tau, legs, stops, wrench) -> None:
        """Integrate one step from ``st`` under the generalized forces ``tau`` (nv,); ``legs``
        (3, 6) [N] actuator/friction/end-stop forces, ``stops`` (6,) end-stop contact and
        ``wrench`` (6,) are recorded in the new state."""
        q_new, v_new, ddq, lam = self._integrate(st.q, st.v, tau, st.step_count)
        self._commit(st.step_count + 1, q_new, v_new, st.q, st.v, ddq, legs, stops, wrench, lam)

    def _integrate(self, q, v, tau, count: int):
        """(q_new, v_new, ddq, lambda) of one step from (q, v) under ``tau``: Pinocchio's mass
        matrix and bias forces (``pin.crba``, ``pin.nonLinearEffects``), then one compiled
        call (:func:`robot.closed_chain_kernel.closed_chain_step`) for the closed-chain
        acceleration and constraint forces (what ``pin.constraintDynamics`` gives, to round-off),
        v_new = v + ddq dt and q_new = q (+) v_new dt (``pin.integrate``, bit for bit).
        PlantDivergedError, reporting step ``count``'s start time, if the new state is not
        finite or the closed chain is singular there (a leg's loop block, the platform's
        reduced mass matrix)."""
        model, data = self._chain.model, self._chain.data
        M = pin.crba(model, data, q)
        nle = pin.nonLinearEffects(model, data, q, v)
        nv = self._nv
        q_new, v_new, ddq, lam = np.empty(nv + 1), np.empty(nv), np.empty(nv), np.empty(18)
        if not closed_chain_step(
            q, v, tau, M, nle, self._closed_chain, self._dt, q_new, v_new, ddq, lam
        ):
            t = count * self._dt
            raise PlantDivergedError(
                f"plant state went non-finite (or the closed chain singular) at t = {t:.4f} s"
            )
        return q_new, v_new, ddq, lam

    def _commit(self, count, q, v, prev_q, prev_v, ddq, legs, stops, wrench, lam) -> None:
        """Make the state after step ``count`` (arrays made read-only; ``lam`` the step's
        constraint forces, in ``data.lambda_c``'s convention), with the loop-closure
        check on its steps."""
        for a in (q, v, prev_q, prev_v, ddq, legs, stops, wrench, lam):  # prev_q: batched
            a.setflags(write=False)
        f_act, f_fric, f_stop = legs  # rows: actuator, friction, end-stop (read-only views)
        new = PlantSnapshot(
            count, q, v, prev_q, prev_v, ddq, f_act, f_fric, f_stop, stops, wrench, lam
        )
        if count % self._check_every == 0:
            new = self._check_closure(new)
        self._prev_frames = self._frames  # the frames of an earlier state, if computed
        self._state = new

    def _check_closure(self, new: PlantSnapshot) -> PlantSnapshot:
        """Loop-closure check of ``new``: project it back onto the loops above the projection
        tolerance; above the divergence bound, return to the last checked state and raise."""
        q_closed, residual = self._chain.close_loops(new.q)
        if not residual <= self.sim.max_constraint_residual:
            self._state = self._checkpoint
            raise PlantDivergedError(
                f"loop-closure residual {residual:.3g} m above "
                f"{self.sim.max_constraint_residual:.3g} m at t = {new.step_count * self.dt:.4f} s;"
                " returned to the last checked state"
            )
        if residual > self.sim.projection_tolerance:
            q_closed.setflags(write=False)
            new = new._replace(q=q_closed)
        self._checkpoint = new
        return new

    # -- accessors (world axes) ----------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time since the last reset [s]."""
        return self._state.step_count * self.sim.dt

    @property
    def dt(self) -> float:
        """Physics step [s]."""
        return self.sim.dt

    @property
    def q(self) -> np.ndarray:
        """Pinocchio configuration (25,) of the tree (read-only), for visualisation."""
        return self._state.q

    @property
    def chain(self) -> ChainModel:
        """The plant's own Pinocchio chain (do not modify)."""
        return self._chain

    @property
    def leg_lengths(self) -> np.ndarray:
        """Leg lengths [m] (6,)."""
        return self._chain.l0 + self._state.q[self._iq]

    @property
    def leg_velocities(self) -> np.ndarray:
        """Leg rates [m/s] (6,)."""
        return self._state.v[self._iv].copy()  # a strided view otherwise

    @property
    def leg_forces_applied(self) -> np.ndarray:
        """Actuator forces of the last step after saturation [N] (6,)."""
        return self._state.leg_forces_applied

    @property
    def friction_forces(self) -> np.ndarray:
        """Leg friction of the last step [N] (6,)."""
        return self._state.friction_forces

    @property
    def end_stop_forces(self) -> np.ndarray:
        """End-stop forces of the last step [N] (6,), positive extends."""
        return self._state.end_stop_forces

    @property
    def end_stop_contact(self) -> np.ndarray:
        """Legs that were past a stroke end in the last step, (6,) bool."""
        return self._state.end_stop_contact

    @property
    def face_wrench_applied(self) -> np.ndarray:
        """External wrench of the last step at the end face, world axes [N, N*m] (6,)."""
        return self._state.face_wrench_world

    def stroke_penetration(self) -> np.ndarray:
        """How far each leg is past its stroke end [m] (6,), 0 inside the stroke."""
        s = self._state.q[self._iq]
        return np.maximum(np.abs(s) - self._half_stroke, 0.0)

    # Pose and twist accessors: computed once per state (the state is immutable, one kernel
    # call) and returned as read-only arrays shared by every call on that state.
    def _state_frames(self) -> _StateFrames:
        fr = self._frames
        st = self._state
        if fr.state is not st:
            rows = np.empty((9, 3))
            state_frames(
                st.q, st.v, self._ff_q, self._ff_v, self._R0, self._p0, self._face_in_platform,
                rows,
            )  # fmt: skip
            fr = self._frames = _StateFrames(st, rows)
        return fr.views()

    def platform_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Platform frame (p [m], R) in the world (read-only arrays)."""
        return self._state_frames().pose

    def platform_twist(self) -> tuple[np.ndarray, np.ndarray]:
        """(velocity of the platform origin [m/s], angular velocity [rad/s]), world axes
        (read-only arrays)."""
        return self._state_frames().twist

    def face_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """End-face centre [m] and its axes (parallel to the platform's) in the world
        (read-only arrays)."""
        return self._state_frames().face

    def face_twist(self) -> tuple[np.ndarray, np.ndarray]:
        """(velocity of the end-face centre [m/s], angular velocity [rad/s]), world axes
        (read-only arrays)."""
        return self._state_frames().face_twist

    def sensor_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Sensor flange origin [m] and axes in the world (R read-only)."""
        p, R = self.platform_pose()
        return p + R @ self._sensor_in_platform, R

    def leg_jacobian(self) -> np.ndarray:
        """J (6, 6) at the current pose: leg rates = J @ [v_origin; w]."""
        return jacobian(self.geometry, *self.platform_pose())

    def constraint_residual(self) -> float:
        """Largest distance between a leg tip and its platform joint point [m]."""
        return self._chain.constraint_residual(self._state.q)

    def kinetic_energy(self) -> float:
        """Kinetic energy of the whole moving system [J]."""
        c = self._chain
        st = self._state
        return float(0.5 * st.v @ pin.crba(c.model, c.data, st.q) @ st.v)

    def leg_link_forces(self) -> np.ndarray:
        """Force each leg exerts on the platform at its joint point in the last step,
        world axes, (6, 3) [N] (from the constraint forces)."""
        pin.forwardKinematics(self._chain.model, self._chain.data, self._state.prev_q)
        oMi = self._chain.data.oMi
        lam = self._state.constraint_forces.reshape(N_LEGS, 3)
        out = np.empty((N_LEGS, 3))
        for i, (j, tip) in enumerate(
            zip(self._chain.idx.prismatic_joints, self._chain.tip_placements, strict=True)
        ):
            # lambda_c is the force on the leg tip (joint1) in its contact frame
            out[i] = -((oMi[j] * tip).rotation @ lam[i])
        return out

    def load_motion(self) -> LoadMotion:
        """Motion of the load beyond the flange over the last step, for the sensor model."""
        st = self._state
        f = self._ff_v
        p, R = self._pose_of(st.prev_q)
        vx, vy, vz, wx, wy, wz = st.prev_v[f : f + 6].tolist()
        ax, ay, az, dx, dy, dz = st.ddq[f : f + 6].tolist()
        rx, ry, rz = self._com_in_platform.tolist()
        # classical acceleration of a body-fixed point from the spatial (body) acceleration,
        # a + dw x r + w x (v + w x r), platform axes
        ux, uy, uz = vx + (wy * rz - wz * ry), vy + (wz * rx - wx * rz), vz + (wx * ry - wy * rx)
        a_body = [
            ax + (dy * rz - dz * ry) + (wy * uz - wz * uy),
            ay + (dz * rx - dx * rz) + (wz * ux - wx * uz),
            az + (dx * ry - dy * rx) + (wx * uy - wy * ux),
        ]
        # rows: sensor, face, com offsets, com acceleration, w, dw; rotated into world axes
        rows = np.array([*self._load_points, a_body, [wx, wy, wz], [dx, dy, dz]]) @ R.T
        points = rows[:3] + p
        return LoadMotion(
            R_world_sensor=R,
            sensor_position=points[0],
            face_position=points[1],
            com_position=points[2],
            com_acceleration=rows[3],
            angular_velocity=rows[4],
            angular_acceleration=rows[5],
            gravity=self._gravity,
            face_wrench_world=st.face_wrench_world,
            payload=self.payload,
        )

    def load_wrench_in_sensor(self) -> np.ndarray:
        """The true wrench (6,) [N, N*m] the load exerts on the sensor, at its origin, sensor
        axes, at the instant of :meth:`load_motion`: equal (to round-off) to
        ``robot.sensor.load_wrench_in_sensor(self.load_motion())``, in one compiled call
        (:func:`robot.plant_kernel.load_wrench`, ~2 us against ~20 us)."""
        st = self._state
        out = np.empty(6)
        load_wrench(
            st.prev_q, st.prev_v, st.ddq, self._ff_q, self._ff_v, self._R0, self._load_rows,
            self._gravity, st.face_wrench_world, self.payload.mass, self._load_inertia, out,
        )  # fmt: skip
        return out

    def _pose_of(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Platform pose of the configuration ``q``, from the per-state cache when ``q`` is the
        configuration of the current or the previous state."""
        for fr in (self._frames, self._prev_frames):
            if fr.state is not None and fr.state.q is q:
                return fr.views().pose
        return self._chain.platform_pose(q)
