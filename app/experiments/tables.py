"""``table2`` and ``table3``: five repetitions with different noise seeds, their means, and a
Markdown table side by side with the paper's numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.experiments import response, tracking
from app.experiments.link_summary import combined_block
from app.experiments.recording import out_dir, print_summary, write_json

PAPER_TABLE2 = {
    "z_speed_improvement_pct": 51.16,
    "z_overshoot_change_pct": -21.83,
    "rz_speed_improvement_pct": 41.71,
    "rz_overshoot_change_pct": 4.39,
}
PAPER_TABLE3 = {"inverse-dynamics": 1.20, "arsmc": 0.59, "reduction_pct": -50.83}


def _mean(values) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def _fmt(v, unit: str = "") -> str:
    return "n/a" if v is None else f"{v:+.2f}{unit}" if unit == " %" else f"{v:.3f}{unit}"


def table2(
    out: Path,
    seeds=(0, 1, 2, 3, 4),
    damping: str = "variable",
    progress: bool = True,
    alpha_form: str = "paper",
) -> dict:
    """Table 2 for one reading of the admittance law (``damping`` x ``alpha_form``): the
    response experiment over ``seeds``, the means of the improvement rates and of each run's
    rise time, time to peak, overshoot, 2 % settling time (around Q / K_P and around the
    run's own end value) and end value over Q / K_P (a settling time is reported only if every
    seed settled within the record; overshoot and settling are relative to Q / K_P)."""
    out = out_dir(out)
    runs = []
    for seed in seeds:
        runs.append(
            response.run(
                out / f"seed{seed}",
                seed=seed,
                damping=damping,
                progress=progress,
                alpha_form=alpha_form,
            )
        )
    keys = [
        "z_speed_improvement_pct",
        "z_overshoot_change_pct",
        "rz_speed_improvement_pct",
        "rz_overshoot_change_pct",
    ]
    metrics = (
        "rise_time_s",
        "peak_time_s",
        "overshoot_pct",
        "settling_time_s",
        "settling_to_end_value_s",
        "end_value_ratio",
    )
    run_keys = [
        f"{axis}_{order}_{m}"
        for axis in ("z", "rz")
        for order in ("fractional", "integer")
        for m in metrics
    ]
    means = {k: _mean(r[k] for r in runs) for k in keys + run_keys}
    for k in run_keys:
        if "settling" in k and any(r[k] is None for r in runs):
            means[k] = None  # some seed had not settled by the end of its record
    summary = {
        "seeds": list(seeds),
        "damping": damping,
        "alpha_form": alpha_form,
        "mean": means,
        "paper": PAPER_TABLE2,
        "link": combined_block(c["link"] for r in runs for c in r["runs"].values()),
    }
    rows = [
        ("Z translation, 20 N: response speed", "z_speed_improvement_pct"),
        ("Z translation, 20 N: overshoot", "z_overshoot_change_pct"),
        ("Z rotation, 2 N*m: response speed", "rz_speed_improvement_pct"),
        ("Z rotation, 2 N*m: overshoot", "rz_overshoot_change_pct"),
    ]
    lines = [
        f"| Table 2: fractional vs integer order ({damping} damping, {alpha_form} alpha, "
        f"mean of {len(seeds)} seeds) | simulation | paper |",
        "|---|---|---|",
    ]
    lines += [
        f"| {label} | {_fmt(means[k], ' %')} | {PAPER_TABLE2[k]:+.2f} % |" for label, k in rows
    ]
    lines += [
        "",
        "| run (mean) | rise time 10-90 % [s] | time to peak [s] | overshoot [%] "
        "| settling time 2 % [s] | settling 2 % of the end value [s] | end value / (Q/K_P) |",
        "|---|---|---|---|---|---|---|",
    ]
    for axis, label in (("z", "Z, 20 N"), ("rz", "RZ, 2 N*m")):
        for order in ("fractional", "integer"):
            cells = " | ".join(_fmt(means[f"{axis}_{order}_{m}"]) for m in metrics)
            lines.append(f"| {label}, {order} | {cells} |")
    markdown = "\n".join(lines) + "\n"
    (out / "table2.md").write_text(markdown)
    write_json(out / "summary.json", summary)
    print(markdown)
    return summary


def table3(out: Path, seeds=(0, 1, 2, 3, 4), progress: bool = True) -> dict:
    out = out_dir(out)
    peaks: dict[str, list[float]] = {"inverse-dynamics": [], "arsmc": []}
    links = []
    for controller in peaks:
        for seed in seeds:
            s = tracking.run(
                out / f"{controller}_seed{seed}",
                controller=controller,
                seed=seed,
                progress=progress,
            )
            peaks[controller].append(s["peak_tracking_error_mm"])
            links.append(s["link"])
    mean_id = float(np.mean(peaks["inverse-dynamics"]))
    mean_sm = float(np.mean(peaks["arsmc"]))
    reduction = 100.0 * (mean_sm - mean_id) / mean_id
    summary = {
        "seeds": list(seeds),
        "peak_tracking_error_mm": peaks,
        "mean_peak_tracking_error_mm": {"inverse-dynamics": mean_id, "arsmc": mean_sm},
        "reduction_pct": reduction,
        "paper": PAPER_TABLE3,
        "link": combined_block(links),
    }
    lines = [
        f"| Table 3: peak tracking error (mean of {len(seeds)} seeds) | simulation | paper |",
        "|---|---|---|",
        f"| inverse dynamics (Eq. 25) | {mean_id:.3f} mm | "
        f"{PAPER_TABLE3['inverse-dynamics']:.2f} mm |",
        f"| ARSMC | {mean_sm:.3f} mm | {PAPER_TABLE3['arsmc']:.2f} mm |",
        f"| reduction | {reduction:+.2f} % | {PAPER_TABLE3['reduction_pct']:+.2f} % |",
        "",
        "| seed | " + " | ".join(str(s) for s in seeds) + " |",
        "|---|" + "---|" * len(seeds),
    ]
    for controller, values in peaks.items():
        lines.append(f"| {controller} [mm] | " + " | ".join(f"{v:.3f}" for v in values) + " |")
    markdown = "\n".join(lines) + "\n"
    (out / "table3.md").write_text(markdown)
    write_json(out / "summary.json", summary)
    print_summary(
        "table3", {"reduction_pct": reduction, "arsmc_mm": mean_sm, "inverse_dynamics_mm": mean_id}
    )
    print(markdown)
    return summary
