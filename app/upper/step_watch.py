"""Step-response readout of the loop: after each step of the injected wrench (an injection, a
release, a change of a held wrench), rise time, overshoot, settling time and steady offset of
x_e and of the actual face pose on the pushed axis, against the admittance law's own static
value dQ / K_P, measured on every tick's record with control/step_metrics.py.

- A step starts at the first tick whose injected wrench differs from the previous tick's; a
  ramp (the release ramp too) counts as one step from its first tick. Once the wrench stands
  still again, the pushed axis is the one with the largest change (torques weighted 10 N per
  N*m) and ``dQ`` that change; a change of at most ``threshold`` [N] is no step. Time zero is
  the last tick before the change (the tick whose substeps first see the new wrench), and the
  signals are taken relative to their values there.
- The response is closed (a :class:`StepReadout` published) when the next step starts, when
  the signal has stayed inside the settling band for ``settle_hold_s`` [s], or after
  ``max_window_s`` [s]. The last ``keep`` readouts are kept, each with the gain set (paper
  units) in force at the step.
- Static value: ``dQ / K_P`` of the pushed axis [m or rad]; a held-stiff axis or K_P = 0 has
  none, and then no metric is computed (None).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from control.errors import ParameterError
from control.step_metrics import step_metrics

_TORQUE_WEIGHT = np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0])  # N per N*m, for the pushed axis


@dataclass(frozen=True)
class StepReadout:
    """One closed step response (SI inside; ``shown`` gives the paper's units).

    Attributes:
        axis: pushed axis, 0..5 (X, Y, Z, RX, RY, RZ).
        t_step: sim time of time zero [s]; t_end: sim time of the last sample used [s].
        dq: step of the injected wrench on the axis [N or N*m].
        static: the admittance law's static value dq / K_P [m or rad] (nan: none).
        rise_s, overshoot_pct, settling_s: of x_e (None: not reached / not computed).
        offset: x_e at the end minus the static value [m or rad].
        face_rise_s, face_overshoot_pct, face_settling_s, face_offset: the same of the face's
            actual pose on the axis.
        gains: (M_D, K_Dc, K_Pc) of the axis in the paper's units, beta, gamma, order,
            damping law, as a tuple of (name, value).
    """

    axis: int
    t_step: float
    t_end: float
    dq: float
    static: float
    rise_s: float | None
    overshoot_pct: float | None
    settling_s: float | None
    offset: float
    face_rise_s: float | None
    face_overshoot_pct: float | None
    face_settling_s: float | None
    face_offset: float
    gains: tuple[tuple[str, object], ...]


def gain_set(params, axis: int) -> tuple[tuple[str, object], ...]:
    """The gains of ``axis`` in the paper's units (an AdmittanceParams' to_paper_units)."""
    paper = params.to_paper_units()
    return (
        ("M_D", float(paper["M_D"][axis])),
        ("K_Dc", float(paper["K_Dc"][axis])),
        ("K_Pc", float(paper["K_Pc"][axis])),
        ("beta", float(paper["beta"])),
        ("gamma", float(paper["gamma"])),
        ("order", str(paper["order"])),
        ("damping", str(paper["damping"])),
    )


class StepWatch:
    """Watches the ticks' records; ``observe`` once per tick, ``readouts`` the closed ones."""

    def __init__(
        self,
        threshold: float = 0.5,
        band: float = 0.02,
        settle_hold_s: float = 1.0,
        max_window_s: float = 8.0,
        keep: int = 5,
    ) -> None:
        for name, v in (("threshold", threshold), ("settle_hold_s", settle_hold_s)):
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be a positive number, got {v!r}")
        if not (isinstance(max_window_s, int | float) and max_window_s > settle_hold_s):
            raise ParameterError(f"max_window_s must exceed settle_hold_s, got {max_window_s!r}")
        if not 0.0 < band < 1.0:
            raise ParameterError(f"band must lie in (0, 1), got {band!r}")
        if not isinstance(keep, int) or keep < 1:
            raise ParameterError(f"keep must be a positive integer, got {keep!r}")
        self.threshold, self.band = float(threshold), float(band)
        self.settle_hold_s, self.max_window_s, self.keep = settle_hold_s, max_window_s, keep
        self.readouts: tuple[StepReadout, ...] = ()
        self.reset()

    def reset(self) -> None:
        """Forget the open response (a reset of the run); the closed readouts stay."""
        self._prev: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._open: dict | None = None

    @property
    def active(self) -> tuple[float, int] | None:
        """(t_step [s], axis) of the open response once its wrench stands still, or None."""
        op = self._open
        return None if op is None or op.get("axis") is None else (op["t0"], op["axis"])

    def observe(self, record, params) -> StepReadout | None:
        """One tick's ``record`` (app/upper/loop_config.TickRecord) under admittance ``params``;
        returns the readout closed at this tick, if any."""
        t = float(record.t)
        w = np.array(record.wrench_injected, dtype=float)
        x_e = np.array(record.x_e, dtype=float)
        face = np.array(record.face_actual, dtype=float)
        prev, self._prev = self._prev, (t, w, x_e, face)
        if prev is None or t <= prev[0] or not np.all(np.isfinite(w)):
            self._open = None  # a reset, or no usable previous tick
            return None
        moving = bool(np.any(w != prev[1]))
        closed = None
        op = self._open
        if moving and (op is None or op["still"]):
            closed = self._close()  # a new change of the wrench ends the response before
            op = self._open = dict(
                t0=prev[0], w0=prev[1], params=params, t=[prev[0]], x=[prev[2]], f=[prev[3]]
            )
        if op is None:
            return closed
        op["t"].append(t)
        op["x"].append(x_e)
        op["f"].append(face)
        op["still"] = not moving
        if moving:
            op["axis"] = None
            return closed
        if op.get("axis") is None:  # the wrench stands still again: which axis, how much
            dw = (w - op["w0"]) * _TORQUE_WEIGHT
            axis = int(np.argmax(np.abs(dw)))
            if abs(dw[axis]) <= self.threshold:
                self._open = None  # too small a change to be a step
                return closed
            k_p = float(np.asarray(op["params"].K_Pc)[axis])
            stiff = not op["params"].compliant[axis] or k_p <= 0.0
            op.update(
                axis=axis,
                dq=float(w[axis] - op["w0"][axis]),
                static=math.nan if stiff else float(w[axis] - op["w0"][axis]) / k_p,
                inside_since=None,
            )
        axis, static = op["axis"], op["static"]
        if math.isfinite(static):
            y = float(x_e[axis] - op["x"][0][axis])
            if abs(y - static) > self.band * abs(static):
                op["inside_since"] = None
            elif op["inside_since"] is None:
                op["inside_since"] = t
        held = op["inside_since"] is not None and t - op["inside_since"] >= self.settle_hold_s
        if held or t - op["t0"] >= self.max_window_s:
            return self._close() or closed
        return closed

    def _close(self) -> StepReadout | None:
        op, self._open = self._open, None
        if op is None or op.get("axis") is None or len(op["t"]) < 3:
            return None  # nothing open, or the wrench still moving (closed by a reset)
        axis, static = op["axis"], op["static"]
        t = np.asarray(op["t"]) - op["t0"]
        metrics = {}
        for name, rows in (("", op["x"]), ("face_", op["f"])):
            y = np.array([r[axis] for r in rows]) - rows[0][axis]
            m = None
            if math.isfinite(static):
                try:
                    m = step_metrics(t, y, static, self.band)
                except ParameterError:  # a non-finite sample (a faulted tick): no metrics
                    m = None
            metrics[f"{name}rise_s"] = None if m is None else m.rise_time_s
            metrics[f"{name}overshoot_pct"] = None if m is None else m.overshoot_pct
            metrics[f"{name}settling_s"] = None if m is None else m.settling_time_s
            metrics[f"{name}offset"] = float(y[-1] - static)
        readout = StepReadout(
            axis=axis,
            t_step=float(op["t0"]),
            t_end=float(op["t"][-1]),
            dq=op["dq"],
            static=static,
            gains=gain_set(op["params"], axis),
            **metrics,
        )
        self.readouts = (*self.readouts, readout)[-self.keep :]
        return readout
