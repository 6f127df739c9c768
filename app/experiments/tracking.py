"""``tracking`` (paper Fig. 9, Table 3): motion made by FVDAC alone, tracked by the motion
controller under an unknown external force.

No planned trajectory: the robot holds home while +20 N acts upward (F_Z) on the end face for
3 s, then -20 N for 3 s (the same force the sensor feels and the plant receives). The
tracking error is the distance between the compliant reference of the end face (planned pose
(+) x_e, what the admittance law asks for) and the actual end-face position of the plant.
``inertia_at_bound_pct`` is the share of (tick, leg) samples in which ARSMC's inertia
estimate sits at one of its bounds; the record also carries the plant's own leg-space inertia
diagonal (``inertia_true``) beside the estimate. Both controllers get the same nominal model
(robot/nominal.py: nominal payload, no friction); the plant has the true payload (+4 % mass,
offset centre of mass) and leg friction.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.experiments.link_summary import loop_link_block
from app.experiments.recording import (
    out_dir,
    print_summary,
    run_loop,
    stack,
    write_csv,
    write_json,
)
from app.upper.loop import DockingLoop, LoopConfig


def simulate(controller: str, seed: int = 0, force: float = 20.0, progress: bool = True):
    """One tracking run; returns (summary dict, columns dict)."""
    cfg = LoopConfig(
        scenario="tracking",
        scenario_args=(("force", force),),
        motion=controller,
        seed=seed,
    )
    loop = DockingLoop(cfg)
    records, wall = run_loop(
        loop, loop.scenario.duration, label=f"tracking {controller}", progress=progress
    )
    t = stack(records, "t")
    ref = stack(records, "face_reference")
    act = stack(records, "face_actual")
    err = np.linalg.norm(ref[:, :3] - act[:, :3], axis=1)
    i_peak = int(np.argmax(err))
    m_hat, m_true = stack(records, "inertia_estimate"), stack(records, "inertia_true")
    summary = {
        "controller": controller,
        "seed": seed,
        "force_n": force,
        "peak_tracking_error_mm": float(err[i_peak] * 1e3),
        "peak_time_s": float(t[i_peak]),
        "rms_tracking_error_mm": float(np.sqrt(np.mean(err**2)) * 1e3),
        "peak_z_offset_mm": float(np.abs(stack(records, "x_e")[:, 2]).max() * 1e3),
        "inertia_at_bound_pct": inertia_at_bound_pct(m_hat, loop.arsmc_params),
        "inertia_estimate_final_kg": m_hat[-1].tolist(),
        "inertia_true_mean_kg": m_true.mean(axis=0).tolist(),
        "faults": list(loop.faults),
        "sim_time_s": float(t[-1]),
        "wall_time_s": wall,
        "link": loop_link_block(loop),
    }
    home_z = loop.cell.home_face_pose[2]
    columns = {
        "t [s]": t,
        "F_z applied [N]": stack(records, "wrench_injected")[:, 2],
        "F_z sensed at face [N]": stack(records, "wrench_face")[:, 2],
        "z reference [mm]": (ref[:, 2] - home_z) * 1e3,
        "z actual [mm]": (act[:, 2] - home_z) * 1e3,
        "tracking error [mm]": err * 1e3,
        "alpha_z": stack(records, "alpha")[:, 2],
    }
    for i in range(6):
        columns[f"inertia estimate L{i + 1} [kg]"] = m_hat[:, i]
        columns[f"inertia true L{i + 1} [kg]"] = m_true[:, i]
    return summary, columns


def inertia_at_bound_pct(m_hat: np.ndarray, params) -> float:
    """The share of (tick, leg) samples of ARSMC's estimate ``m_hat`` (n, 6) [kg] that sit at
    one of its bounds (within 1e-9 kg) [%]."""
    at = (m_hat <= params.m_min + 1e-9) | (m_hat >= params.m_max - 1e-9)
    return float(100.0 * np.mean(at))


def run(out: Path, controller: str = "arsmc", seed: int = 0, progress: bool = True) -> dict:
    out = out_dir(out)
    summary, columns = simulate(controller, seed, progress=progress)
    summary["paper_peak_tracking_error_mm"] = {"arsmc": 0.57, "inverse-dynamics": 1.18}[controller]
    write_csv(out / "timeseries.csv", columns)
    write_json(out / "summary.json", summary)
    _plot(out / "tracking.png", columns, controller)
    print_summary(f"tracking ({controller}, Fig. 9)", summary)
    return summary


def _plot(path: Path, columns: dict, controller: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = columns["t [s]"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axes[0].plot(t, columns["F_z applied [N]"], label="applied")
    axes[0].plot(t, columns["F_z sensed at face [N]"], lw=0.8, label="sensed, at the face")
    axes[0].set_ylabel("F_Z [N]")
    axes[1].plot(t, columns["z reference [mm]"], label="compliant reference")
    axes[1].plot(t, columns["z actual [mm]"], "--", label="actual")
    axes[1].set_ylabel("end face Z [mm]")
    axes[2].plot(t, columns["tracking error [mm]"], color="C3")
    axes[2].set_ylabel("tracking error [mm]")
    axes[2].set_xlabel("t [s]")
    axes[0].set_title(f"Tracking under an unknown force: {controller}")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend()
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
