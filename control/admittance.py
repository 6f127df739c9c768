"""The admittance family (paper Eqs. 8-13): classical, VDAC and FVDAC, per Cartesian axis.

Per axis i of [X, Y, Z, RX, RY, RZ], with x = x_e the compliant offset [m or rad]:

    integer   (Eq. 8, and VDAC Eqs. 9-10):  M x'' + K_D x' + K_P x = Q_i
    fractional (Eq. 13 with the K_P x term of Eq. 8 kept):
                                         M D^beta x + K_D D^gamma x + K_P x = Q_i

    K_D = K_Dc                           damping = 'fixed'
    K_D = (1 - alpha) K_Dc               damping = 'variable' (Eq. 10), with
    alpha = tanh(Q^T Q)                  alpha_form = 'paper' (Eq. 9): one scalar for all axes,
                                         Q the full wrench in N and N*m as the paper writes it
    alpha_i = tanh((Q_i / f_i)^2)        alpha_form = 'normalised': per axis, force scale f_i

Integer order runs the same solver with beta = 2, gamma = 1 (exactly the trapezoidal rule),
so switching order live keeps x_e and x_e' continuous (control/fractional.py). Axes with
``compliant[i] = False`` are stiff: x_e_i = 0 with zero rates (the docking axis Y in docking,
`DOCKING_COMPLIANCE`); the default is all compliant.

Where the paper is wrong or silent (DESIGN.md section 5), decided here and tested in
tests/control/test_admittance.py:
- Eq. 9 adds N^2 and (N*m)^2 in Q^T Q, and tanh(Q^T Q) > 0.97 once |Q| > 1.5 N: any real
  contact force saturates alpha at 1. Kept as the default ('paper'); 'normalised' offers a
  per-axis form with a force scale (default 20 N and 2 N*m, the paper's test wrenches).
- With alpha -> 1 the damping vanishes. In integer order M x'' + K_P x = Q is then an
  undamped oscillator: a step of force makes x_e oscillate about Q/K_P for ever. The
  fractional inertia term (beta < 2) still dissipates (M D^beta x + K_P x = Q settles like a
  Mittag-Leffler function). Shown, not hidden: see the tests and the admittance-step
  experiment ('integer' + 'variable' + 'paper' never settles).

Units: SI inside. Paper units (N, mm, s for translation; N*m, deg, s for rotation) convert
once in `AdmittanceParams.from_paper_units`: a translational coefficient in N*s^k/mm is
1000 N*s^k/m, a rotational one in N*m*s^k/deg is 180/pi N*m*s^k/rad.

Retuning (`AdmittanceController.retune`) is applied at the next tick: gains and orders change
coefficients only, the fractional memory is kept (x_e, x_e' continuous). An axis made stiff
while displaced is released to 0 along a cubic Hermite ramp of `RELEASE_TIME` seconds that
starts from its current offset and rate (continuous x_e and x_e'); a newly compliant axis
starts from rest at 0.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from control.errors import ParameterError, SensorDataError
from control.fractional import (
    FractionalPlan,
    FractionalState,
    fractional_step,
    initial_state,
    make_plan,
)

AXES = ("x", "y", "z", "rx", "ry", "rz")
ALL_COMPLIANT = (True,) * 6
DOCKING_COMPLIANCE = (True, False, True, True, True, True)  # docking axis Y held stiff
RELEASE_TIME = 0.5  # [s] ramp that brings a newly stiffened axis back to 0
PAPER_TO_SI = np.array([1000.0] * 3 + [180.0 / math.pi] * 3)  # per-axis coefficient factor
PAPER_TO_SI.flags.writeable = False

_ONES6 = np.ones(6)
_ONES6.flags.writeable = False
_ORDERS = ("fractional", "integer")
_DAMPINGS = ("variable", "fixed")
_ALPHA_FORMS = ("paper", "normalised")


def _vector6(name: str, value, positive: bool) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be 6 numbers") from exc
    if arr.shape != (6,):
        raise ParameterError(f"{name} must have shape (6,), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ParameterError(f"{name} must be finite, got {arr}")
    if positive and not (arr > 0).all():
        raise ParameterError(f"{name} must be > 0, got {arr}")
    if not (arr >= 0).all():
        raise ParameterError(f"{name} must be >= 0, got {arr}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class AdmittanceParams:
    """Admittance law parameters (SI), per axis [X, Y, Z, RX, RY, RZ].

    Attributes:
        M_D: Desired inertia (6,) [N*s^beta/m, N*m*s^beta/rad], > 0.
        K_Dc: Nominal damping (6,) [N*s^gamma/m, N*m*s^gamma/rad], >= 0.
        K_Pc: Stiffness (6,) [N/m, N*m/rad], >= 0.
        beta: Inertia order, in (1, 2) for 'fractional' (kept but unused for 'integer').
        gamma: Damping order, in (0, 1) for 'fractional' (kept but unused for 'integer').
        order: 'fractional' (Eq. 13 + K_P) or 'integer' (Eq. 8, beta = 2, gamma = 1).
        damping: 'variable' (Eq. 10, K_D = (1 - alpha) K_Dc) or 'fixed' (K_D = K_Dc).
        alpha_form: 'paper' (Eq. 9) or 'normalised' (per axis, see the module docstring).
        force_scale: f (6,) [N, N*m], > 0, used by 'normalised'.
        compliant: 6 bools; False holds that axis stiff (x_e = 0).
    """

    M_D: np.ndarray
    K_Dc: np.ndarray
    K_Pc: np.ndarray
    beta: float = 1.2
    gamma: float = 0.9
    order: str = "fractional"
    damping: str = "variable"
    alpha_form: str = "paper"
    force_scale: tuple | np.ndarray = (20.0, 20.0, 20.0, 2.0, 2.0, 2.0)
    compliant: tuple = ALL_COMPLIANT

    def __post_init__(self) -> None:
        setf = functools.partial(object.__setattr__, self)
        setf("M_D", _vector6("M_D", self.M_D, positive=True))
        setf("K_Dc", _vector6("K_Dc", self.K_Dc, positive=False))
        setf("K_Pc", _vector6("K_Pc", self.K_Pc, positive=False))
        setf("force_scale", _vector6("force_scale", self.force_scale, positive=True))
        if self.order not in _ORDERS:
            raise ParameterError(f"order must be one of {_ORDERS}, got {self.order!r}")
        if self.damping not in _DAMPINGS:
            raise ParameterError(f"damping must be one of {_DAMPINGS}, got {self.damping!r}")
        if self.alpha_form not in _ALPHA_FORMS:
            raise ParameterError(f"alpha_form must be one of {_ALPHA_FORMS}")
        for name in ("beta", "gamma"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ParameterError(f"{name} must be a number, got {value!r}")
            setf(name, float(value))
        strict = self.order == "fractional"
        if not (1.0 < self.beta < 2.0 or (not strict and self.beta == 2.0)):
            raise ParameterError(f"beta = {self.beta} must lie in (1, 2)")
        if not (0.0 < self.gamma < 1.0 or (not strict and self.gamma == 1.0)):
            raise ParameterError(f"gamma = {self.gamma} must lie in (0, 1)")
        mask = tuple(self.compliant)
        if len(mask) != 6 or not all(isinstance(b, bool | np.bool_) for b in mask):
            raise ParameterError(f"compliant must be 6 bools, got {self.compliant!r}")
        setf("compliant", tuple(bool(b) for b in mask))

    @property
    def solver_orders(self) -> tuple[float, float]:
        """(beta, gamma) the solver runs: (2, 1) for 'integer'."""
        return (2.0, 1.0) if self.order == "integer" else (self.beta, self.gamma)

    def replace(self, **changes) -> AdmittanceParams:
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_paper_units(cls, M_D, K_Dc, K_Pc, **kwargs) -> AdmittanceParams:
        """From the paper's units: translation N*s^k/mm, rotation N*m*s^k/deg (k = beta, gamma,
        0 for M_D, K_Dc, K_Pc). Other fields (orders, modes, force_scale [N, N*m]) as is."""
        conv = [np.asarray(v, dtype=float) * PAPER_TO_SI for v in (M_D, K_Dc, K_Pc)]
        return cls(*conv, **kwargs)

    @classmethod
    def paper_defaults(cls, **kwargs) -> AdmittanceParams:
        """Paper, "Experimental settings": M_D = diag{5,5,5,0.6,0.6,0.6}, K_Dc =
        diag{5,5,5,10,10,10}, K_Pc = diag{8,...}, beta = 1.2, gamma = 0.9 (paper units)."""
        return cls.from_paper_units(
            [5.0, 5.0, 5.0, 0.6, 0.6, 0.6], [5.0, 5.0, 5.0, 10.0, 10.0, 10.0], [8.0] * 6, **kwargs
        )

    def to_paper_units(self) -> dict:
        """Coefficients back in the paper's units (lists), plus the other fields."""
        out = {
            name: (getattr(self, name) / PAPER_TO_SI).tolist() for name in ("M_D", "K_Dc", "K_Pc")
        }
        out.update(
            beta=self.beta,
            gamma=self.gamma,
            order=self.order,
            damping=self.damping,
            alpha_form=self.alpha_form,
            force_scale=self.force_scale.tolist(),
            compliant=list(self.compliant),
        )
        return out


class Release(NamedTuple):
    """Cubic ramp to 0 of newly stiffened axes: start offset x0 [m|rad], rate v0, elapsed [s]."""

    x0: np.ndarray
    v0: np.ndarray
    elapsed: float


class AdmittanceState(NamedTuple):
    """law: the fractional solver's state (x_e, x_e', x_e'', memory); release: ramp or None."""

    law: FractionalState
    release: Release | None = None


class AdmittanceOutput(NamedTuple):
    """Per tick, all (6,) SI: offset x_e [m|rad], its rate and acceleration, the alpha applied
    (the paper's scalar broadcast; 0 for fixed damping), and the damping K_D used."""

    x_e: np.ndarray
    x_e_dot: np.ndarray
    x_e_ddot: np.ndarray
    alpha: np.ndarray
    K_D: np.ndarray


@functools.lru_cache(maxsize=64)
def _plan(params: AdmittanceParams, h: float) -> FractionalPlan:
    beta, gamma = params.solver_orders
    return make_plan(params.M_D, params.K_Pc, beta, gamma, h)


@functools.lru_cache(maxsize=64)
def _mask(params: AdmittanceParams) -> np.ndarray | None:
    if all(params.compliant):
        return None
    mask = np.array(params.compliant, dtype=float)
    mask.flags.writeable = False
    return mask


def initial_admittance_state(params: AdmittanceParams, h: float = 0.005) -> AdmittanceState:
    """At rest at x_e = 0 with no memory."""
    return AdmittanceState(initial_state(_plan(params, float(h))))


def alpha_of(params: AdmittanceParams, wrench: np.ndarray) -> np.ndarray:
    """alpha (6,) for the wrench Q [N, N*m] (Eq. 9 or the normalised form); 0 if fixed."""
    Q = _wrench(wrench)
    return _alpha(params, Q, _squared_norm(Q))


def _wrench(wrench) -> np.ndarray:
    Q = np.asarray(wrench, dtype=float)
    if Q.shape != (6,):
        raise SensorDataError(f"wrench must have shape (6,), got {Q.shape}")
    return Q


def _squared_norm(Q: np.ndarray) -> float:
    """Q^T Q in Python floats: overflows to inf without a warning, and fast for 6 values."""
    q0, q1, q2, q3, q4, q5 = Q.tolist()
    return q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4 + q5 * q5


def _alpha(params: AdmittanceParams, Q: np.ndarray, qq: float) -> np.ndarray:
    if params.damping == "fixed":
        return np.zeros(6)
    if params.alpha_form == "paper":
        return _ONES6 * math.tanh(qq)  # the scalar on every axis (np.full costs ~1.5 us)
    return np.tanh((Q / params.force_scale) ** 2)


def admittance_step(
    params: AdmittanceParams, state: AdmittanceState, wrench, h: float = 0.005
) -> tuple[AdmittanceState, AdmittanceOutput]:
    """One tick of h [s] under the interaction wrench Q (6,) [N, N*m] (held over the tick).

    Raises SensorDataError on a non-finite or mis-shaped wrench (state unchanged: a new state
    is returned, the old one is never modified).
    """
    Q = _wrench(wrench)
    qq = _squared_norm(Q)
    if not math.isfinite(qq):
        if np.isfinite(Q).all():
            raise SensorDataError(f"wrench too large: {Q}")
        raise SensorDataError(f"non-finite wrench: {Q}")
    plan = _plan(params, h)
    if state.law.hist.shape != (2, 6, plan.n_nodes):
        raise ParameterError("state does not belong to this h (memory size differs)")
    alpha = _alpha(params, Q, qq)
    K_D = params.K_Dc if params.damping == "fixed" else (1.0 - alpha) * params.K_Dc
    mask = _mask(params)
    # a stiff axis gets no force; its state is zero (every state made here), so it stays 0
    law = fractional_step(plan, state.law, K_D, Q if mask is None else Q * mask)
    x, v, a = law.z[0], law.z[1], law.acc
    release = state.release
    if release is not None:
        elapsed = release.elapsed + h
        rx, rv, ra = _hermite_to_zero(release, elapsed)
        x, v, a = x + rx, v + rv, a + ra
        release = None if elapsed >= RELEASE_TIME else release._replace(elapsed=elapsed)
    return AdmittanceState(law, release), AdmittanceOutput(x, v, a, alpha, K_D)


def _hermite_to_zero(rel: Release, elapsed: float):
    """Cubic from (x0, v0) at 0 to (0, 0) at RELEASE_TIME: offset, rate, acceleration."""
    T = RELEASE_TIME
    tau = min(elapsed / T, 1.0)
    h00 = 1 - 3 * tau**2 + 2 * tau**3
    h10 = tau - 2 * tau**2 + tau**3
    d00 = (-6 * tau + 6 * tau**2) / T
    d10 = 1 - 4 * tau + 3 * tau**2
    dd00 = (-6 + 12 * tau) / T**2
    dd10 = (-4 + 6 * tau) / T
    if tau >= 1.0:
        zero = np.zeros(6)
        return zero, zero, zero
    return (
        h00 * rel.x0 + h10 * T * rel.v0,
        d00 * rel.x0 + d10 * rel.v0,
        dd00 * rel.x0 + dd10 * rel.v0,
    )


def retune_state(
    old: AdmittanceParams, new: AdmittanceParams, state: AdmittanceState
) -> AdmittanceState:
    """The state to continue with under `new`, bumpless in x_e and x_e'.

    Same compliance mask: the state is kept as is (gains and orders are coefficients; the
    memory is order-independent). A changed mask, per axis: stiff under `new` -> solver state
    zeroed and the current offset and rate (if any) ramped to 0 (all ramps restart from their
    current values); compliant under `new` but previously stiff -> the solver continues from
    the current offset and rate with its memory restarted on that axis.
    """
    if old.compliant == new.compliant:
        return state
    law = state.law
    x_now, v_now = law.x, law.v
    if state.release is not None:
        rx, rv, _ = _hermite_to_zero(state.release, state.release.elapsed)
        x_now, v_now = x_now + rx, v_now + rv
    new_mask = np.array(new.compliant)
    freed = new_mask & ~np.array(old.compliant)
    keep = new_mask.astype(float)
    hist = law.hist * (keep * ~freed)[:, None]
    law = law._replace(z=np.stack([x_now, v_now]) * keep, acc=law.acc * keep, hist=hist)
    x0 = np.where(new_mask, 0.0, x_now)
    v0 = np.where(new_mask, 0.0, v_now)
    release = Release(x0, v0, 0.0) if (x0.any() or v0.any()) else None
    return AdmittanceState(law, release)


class AdmittanceController:
    """Thin stateful wrapper: `step(Q)` per tick of h [s]; `retune` applies at the next tick."""

    def __init__(self, params: AdmittanceParams, h: float = 0.005) -> None:
        if not isinstance(params, AdmittanceParams):
            raise ParameterError("params must be AdmittanceParams")
        h = float(h)
        if not (math.isfinite(h) and h > 0):
            raise ParameterError(f"h = {h!r} must be finite and > 0")
        self._h = h
        self._params = params
        self._pending: AdmittanceParams | None = None
        self._state = initial_admittance_state(params, h)

    @property
    def params(self) -> AdmittanceParams:
        return self._params

    @property
    def state(self) -> AdmittanceState:
        return self._state

    @property
    def h(self) -> float:
        return self._h

    @property
    def time(self) -> float:
        """Simulated time since the last reset [s]."""
        return self._state.law.steps * self._h

    def step(self, wrench) -> AdmittanceOutput:
        if self._pending is not None:
            self._state = retune_state(self._params, self._pending, self._state)
            self._params, self._pending = self._pending, None
        self._state, out = admittance_step(self._params, self._state, wrench, self._h)
        return out

    @property
    def pending(self) -> AdmittanceParams | None:
        """Parameters queued by :meth:`retune` for the next step (None: none)."""
        return self._pending

    def commit(self, state: AdmittanceState) -> None:
        """Continue from ``state``: what :func:`admittance_step` made from :attr:`state` under
        :attr:`params` (a caller that runs the step itself, control/sensed_admittance.py;
        only with no parameters pending)."""
        if self._pending is not None:
            raise ParameterError("parameters are pending: step() applies them first")
        if not isinstance(state, AdmittanceState):
            raise ParameterError("state must be an AdmittanceState")
        self._state = state

    def retune(self, new_params: AdmittanceParams) -> None:
        """Queue new parameters, applied bumplessly at the start of the next step()."""
        if not isinstance(new_params, AdmittanceParams):
            raise ParameterError("new_params must be AdmittanceParams")
        self._pending = new_params

    def reset(self) -> None:
        """Back to rest at x_e = 0, no memory; pending parameters are applied now."""
        if self._pending is not None:
            self._params, self._pending = self._pending, None
        self._state = initial_admittance_state(self._params, self._h)
