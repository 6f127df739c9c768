"""``response`` (paper Fig. 8, Table 2): step response of the whole robot, fractional vs integer.

The robot holds still; at ``t_step`` a step wrench acts at the end face (20 N in F_Z, and
2 N*m in T_Z: the paper's text says both "2 N*m" and "20 N*m"; we use 2 N*m, which moves the
face 0.25 deg on K_P = 8 N*m/deg, the same relative size as 20 N on 8 N/mm). The measured
signal is the actual end-face displacement on that axis (plant, not the admittance state).

Metrics per run (control/step_metrics): rise time 10-90 % (the "response speed"), time to
peak, overshoot, 2 % settling time, against the admittance law's static value Q / K_P. The
robot does not end exactly there: under ARSMC (no integral action, k c = 40 N/mm per leg)
the legs give way under the step's extra load, and the face ends 6-7 % beyond Q / K_P
(measured), so a 2 % band around Q / K_P is never entered. Each run therefore also reports
its end value (the mean of the last ``END_WINDOW``) over Q / K_P and its 2 % settling time
around that end value. ``damping`` (variable: Eq. 10's K_D(alpha); fixed: K_Dc) and
``alpha_form`` (paper: Eq. 9's tanh(Q^T Q); normalised: per axis tanh((Q_i / f_i)^2)) choose
the admittance law's reading; the robot, its controller and the noise are the same for every
reading. Improvement rates as the paper defines them, fractional relative to integer order:
speed = (t_int - t_frac) / t_int, overshoot = (OS_frac - OS_int) / OS_int.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.experiments.link_summary import combined_block, loop_link_block
from app.experiments.recording import (
    out_dir,
    print_summary,
    run_loop,
    stack,
    write_csv,
    write_json,
)
from app.upper.loop import DockingLoop, LoopConfig
from control.admittance import AdmittanceParams
from control.step_metrics import peak_time, settling_time, step_metrics

CASES = (("z", 2, 20.0), ("rz", 5, 2.0))
END_WINDOW = 0.5  # [s] the record's end value: the mean displacement over its last 0.5 s
ORDERS = ("fractional", "integer")


def _rate(new, old) -> float | None:
    if new is None or old is None or old == 0:
        return None
    return 100.0 * (new - old) / old


def run_case(
    axis: int,
    value: float,
    order: str,
    damping: str,
    seed: int,
    duration: float,
    t_step: float,
    progress: bool = True,
    alpha_form: str = "paper",
):
    """One step response; returns (t, displacement, records, loop)."""
    cfg = LoopConfig(
        scenario="response",
        scenario_args=(
            ("axis", axis),
            ("value", value),
            ("t_step", t_step),
            ("duration", duration),
        ),
        order=order,
        damping=damping,
        seed=seed,
    )
    admittance = AdmittanceParams.paper_defaults(
        order=order, damping=damping, alpha_form=alpha_form
    )
    loop = DockingLoop(cfg, admittance=admittance)
    records, _ = run_loop(loop, duration, label=f"response {order} axis {axis}", progress=progress)
    t = stack(records, "t")
    y = stack(records, "face_actual")[:, axis]
    before = y[t <= t_step]
    y0 = before[-1] if before.size else y[0]
    return t, y - y0, records, loop


def run(
    out: Path,
    seed: int = 0,
    damping: str = "variable",
    duration: float = 10.0,
    t_step: float = 0.5,
    progress: bool = True,
    alpha_form: str = "paper",
) -> dict:
    out = out_dir(out)
    summary: dict = {
        "seed": seed,
        "damping": damping,
        "alpha_form": alpha_form,
        "t_step_s": t_step,
        "runs": {},
    }
    columns: dict[str, np.ndarray] = {}
    curves = {}
    for name, axis, value in CASES:
        for order in ORDERS:
            t, y, records, loop = run_case(
                axis, value, order, damping, seed, duration, t_step, progress, alpha_form
            )
            k_p = loop.admittance.params.K_Pc[axis]
            final = value / k_p
            sel = t >= t_step
            m = step_metrics(t[sel] - t_step, y[sel], final)
            end = float(np.mean(y[t >= t[-1] - END_WINDOW]))
            unit, scale = ("mm", 1e3) if axis < 3 else ("deg", np.degrees(1.0))
            summary["runs"][f"{name}_{order}"] = {
                "rise_time_s": m.rise_time_s,
                "peak_time_s": peak_time(t[sel] - t_step, y[sel], final),
                "overshoot_pct": m.overshoot_pct,
                "settling_time_s": m.settling_time_s,
                "settling_to_end_value_s": settling_time(t[sel] - t_step, y[sel], end),
                "end_value_ratio": end / final,
                "final_value": final * scale,
                "final_unit": unit,
                "measured_end_value": float(y[-1] * scale),
                "link": loop_link_block(loop),
            }
            columns.setdefault("t [s]", t)
            columns[f"{name}_{order} [{unit}]"] = y * scale
            columns[f"alpha_{name}_{order}"] = stack(records, "alpha")[:, axis]
            curves[(name, order)] = (t, y * scale, final * scale, unit)
    runs = summary["runs"]
    summary["link"] = combined_block(r["link"] for r in runs.values())
    for name, _, _ in CASES:
        frac, intg = runs[f"{name}_fractional"], runs[f"{name}_integer"]
        speed = _rate(intg["rise_time_s"], frac["rise_time_s"])
        summary[f"{name}_speed_improvement_pct"] = (
            None
            if speed is None
            else 100.0 * (intg["rise_time_s"] - frac["rise_time_s"]) / intg["rise_time_s"]
        )
        summary[f"{name}_overshoot_change_pct"] = _rate(
            frac["overshoot_pct"], intg["overshoot_pct"]
        )
        for order in ORDERS:
            summary[f"{name}_{order}_rise_time_s"] = runs[f"{name}_{order}"]["rise_time_s"]
            for metric in (
                "peak_time_s",
                "overshoot_pct",
                "settling_time_s",
                "settling_to_end_value_s",
                "end_value_ratio",
            ):
                summary[f"{name}_{order}_{metric}"] = runs[f"{name}_{order}"][metric]
    summary["paper"] = {
        "z_speed_improvement_pct": 51.16,
        "z_overshoot_change_pct": -21.83,
        "rz_speed_improvement_pct": 41.71,
        "rz_overshoot_change_pct": 4.39,
    }
    write_csv(out / "timeseries.csv", columns)
    write_json(out / "summary.json", summary)
    _plot(out / "response.png", curves, f"{damping} damping, {alpha_form} alpha")
    print_summary("response (Fig. 8, Table 2)", summary)
    return summary


def _plot(path: Path, curves: dict, reading: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, (name, label) in zip(
        axes, (("z", "Translation along Z"), ("rz", "Rotation about Z")), strict=True
    ):
        for order, style in (("integer", "--"), ("fractional", "-")):
            t, y, final, unit = curves[(name, order)]
            ax.plot(t, y, style, label=f"{order} order")
        ax.axhline(final, color="0.5", lw=0.8, ls=":", label="Q / K_P")
        ax.set_title(f"{label} ({reading})")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"end-face displacement [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
