"""Headless `admittance-step` experiment: the admittance law alone under an ideal step wrench.

Reproduces the setting of the paper's Fig. 8 / Table 2 without the robot: the paper's FVDAC
parameters (converted to SI), a constant wrench switched on at t = 0 on one axis (e.g. 20 N
along Z, 2 N*m about Z), integer or fractional order, fixed or variable damping. Writes

- ``timeseries.csv``: columns ``t,x_e,alpha,damping`` (the row at t = 0 is the rest state and
  the alpha / damping applied over the first tick);
- ``summary.json``: ``rise_time_s`` (10-90 %), ``overshoot_pct``, ``settling_time_s`` (2 %
  band; null if the record ends outside it), ``final_value`` (the steady state wrench / K_P,
  used as the reference of the metrics), ``last_value``, the parameters and ``units``;
- ``response.png``: x_e (in mm or deg) and alpha / K_D against time.

With the paper's alpha (Eq. 9) a 20 N force drives alpha to 1 and K_D to 0: integer order
then never settles (undamped), fractional order does (see control/admittance.py).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from app.sessions.session import session_admittance
from control.admittance import AXES, AdmittanceController, AdmittanceParams
from control.errors import ParameterError
from control.step_metrics import step_metrics

__all__ = ["run"]


def run(
    axis: str,
    wrench: float,
    order: str,
    damping: str,
    duration: float,
    out_dir: Path,
    h: float = 0.005,
    alpha_form: str = "paper",
) -> dict:
    """Run the step experiment and write its three files into out_dir; returns the summary.

    Args:
        axis: One of x, y, z, rx, ry, rz.
        wrench: Step value on that axis, SI [N] or [N*m], non-zero.
        order: 'fractional' or 'integer'.
        damping: 'variable' or 'fixed'.
        duration: Simulated time [s], at least two ticks.
        out_dir: Output folder (created if missing).
        h: Control tick [s].
        alpha_form: 'paper' (Eq. 9) or 'normalised'.
    """
    axis = str(axis).lower()
    if axis not in AXES:
        raise ParameterError(f"axis must be one of {AXES}, got {axis!r}")
    i_axis = AXES.index(axis)
    wrench, duration, h = float(wrench), float(duration), float(h)
    if not math.isfinite(wrench) or wrench == 0.0:
        raise ParameterError(f"wrench must be finite and non-zero, got {wrench}")
    if not (math.isfinite(h) and h > 0 and math.isfinite(duration) and duration >= 2 * h):
        raise ParameterError(f"need h > 0 and duration >= 2 h, got {h}, {duration}")
    params = AdmittanceParams.paper_defaults(order=order, damping=damping, alpha_form=alpha_form)
    params = session_admittance(params)  # --preset's gains (app/sessions/session.py)
    if params.K_Pc[i_axis] <= 0:
        raise ParameterError("the step experiment needs K_P > 0 on the axis")
    n = round(duration / h)
    ctrl = AdmittanceController(params, h)
    q = np.zeros(6)
    q[i_axis] = wrench
    x_e, alpha, k_d = np.zeros(n + 1), np.zeros(n + 1), np.zeros(n + 1)
    for k in range(1, n + 1):
        out = ctrl.step(q)
        x_e[k], alpha[k], k_d[k] = out.x_e[i_axis], out.alpha[i_axis], out.K_D[i_axis]
    alpha[0], k_d[0] = alpha[1], k_d[1]
    t = np.arange(n + 1) * h
    final = float(wrench / params.K_Pc[i_axis])
    metrics = step_metrics(t, x_e, final)
    rotation = i_axis >= 3
    summary = {
        "axis": axis,
        "wrench": wrench,
        "order": order,
        "damping": damping,
        "alpha_form": alpha_form,
        "duration_s": n * h,
        "h_s": h,
        "rise_time_s": metrics.rise_time_s,
        "overshoot_pct": metrics.overshoot_pct,
        "settling_time_s": metrics.settling_time_s,
        "final_value": final,
        "last_value": float(x_e[-1]),
        "parameters": {"paper_units": params.to_paper_units(), "si": _si(params)},
        "units": {
            "t": "s",
            "x_e": "rad" if rotation else "m",
            "alpha": "1",
            "damping": "N*m*s^gamma/rad" if rotation else "N*s^gamma/m",
            "wrench": "N*m" if rotation else "N",
            "final_value": "rad" if rotation else "m",
            "rise_time_s": "s",
            "settling_time_s": "s",
            "overshoot_pct": "% of final_value",
        },
        "link": None,  # the law alone drives no lower computer (app/experiments/link_summary.py)
    }
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_csv(out_dir / "timeseries.csv", t, x_e, alpha, k_d)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    _plot(out_dir / "response.png", t, x_e, alpha, k_d, final, summary)
    return summary


def _si(params: AdmittanceParams) -> dict:
    return {name: getattr(params, name).tolist() for name in ("M_D", "K_Dc", "K_Pc")}


def _write_csv(path: Path, t, x_e, alpha, k_d) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["t", "x_e", "alpha", "damping"])
        for row in zip(t, x_e, alpha, k_d, strict=True):
            writer.writerow([repr(float(v)) for v in row])


def _plot(path: Path, t, x_e, alpha, k_d, final, summary) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rotation = summary["units"]["x_e"] == "rad"
    scale, unit = (180.0 / math.pi, "deg") if rotation else (1000.0, "mm")
    fig = Figure(figsize=(8, 6), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t, x_e * scale, label="x_e")
    ax1.axhline(final * scale, color="k", lw=0.8, ls="--", label="wrench / K_P")
    for side in (0.98, 1.02):
        ax1.axhline(final * scale * side, color="0.6", lw=0.5, ls=":")
    ax1.set_ylabel(f"x_e [{unit}]")
    ax1.set_title(
        f"{summary['order']} order, {summary['damping']} damping: "
        f"{summary['wrench']:g} {summary['units']['wrench']} on {summary['axis']}"
    )
    ax1.legend(loc="lower right")
    ax2.plot(t, alpha, label="alpha", color="C1")
    ax2.set_ylabel("alpha [1]")
    ax2.set_ylim(-0.05, 1.05)
    ax2.set_xlabel("t [s]")
    ax3 = ax2.twinx()
    ax3.plot(t, k_d, label="K_D", color="C2")
    ax3.set_ylabel(f"K_D [{summary['units']['damping']}]")
    ax2.legend(handles=ax2.lines + ax3.lines, loc="center right")
    fig.savefig(path, dpi=100)
