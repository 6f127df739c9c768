"""``docking`` (paper Figs. 10-12): the segment docking run end to end.

Process 1 brings the movable segment along +Y toward the (misaligned) fixed segment without
contact; Process 2 inserts the six locating pins while FVDAC adjusts X, Z and the three
rotations from the interaction wrench, Y following the plan. With ``compliance="off"`` the
robot only follows the planned trajectory. The run stops when the segments are docked (all
pins at full depth, faces seated) and held for ``hold_after_dock`` [s], or when a contact
force exceeds the rigid-collision limit (the loop then holds the robot).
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
from app.upper.world import Misalignment
from robot.docking_state import DockingPhase

AXES = ("X", "Y", "Z", "RX", "RY", "RZ")


def simulate(
    compliance: bool = True,
    misalignment: Misalignment | None = None,
    seed: int = 0,
    motion: str = "arsmc",
    hold_after_dock: float = 1.0,
    progress: bool = True,
    robot=None,
):
    """One docking run; returns (summary, columns, records, loop). ``robot``: the
    app.link.robot_options.RobotOptions of the run (None: the embedded simulation); over the
    link the run is paced by the lower computer (real time) and the contact, which only a
    simulation knows, is not in the summary (lower-sim prints its own peak and phase)."""
    from app.link.remote_lower import lower_for

    cfg = LoopConfig(
        scenario="docking",
        compliance=compliance,
        misalignment=misalignment or Misalignment(),
        seed=seed,
        motion=motion,
    )
    lower = lower_for(robot, cfg)  # None: the embedded simulation
    loop = DockingLoop(cfg, lower=lower)
    if lower is not None:  # a full collection of the heap would stall past the link's watchdog
        from app.link.realtime import freeze_heap

        freeze_heap()
    docked_at: list[float] = []
    collided_at: list[float] = []

    def stop(lp: DockingLoop) -> bool:
        """Stop ``hold_after_dock`` after docking, or 1 s after a rigid collision (back-off)."""
        if lp.phase is DockingPhase.DOCKED and not docked_at:
            docked_at.append(lp.t)
        if "rigid_collision" in lp.faults and not collided_at:
            collided_at.append(lp.t)
        if docked_at and lp.t >= docked_at[0] + hold_after_dock:
            return True
        return bool(collided_at) and lp.t >= collided_at[0] + 1.0

    label = f"docking compliance {'on' if compliance else 'off'}"
    try:
        records, wall = run_loop(
            loop, loop.scenario.duration, label=label, stop=stop, progress=progress
        )
    finally:
        if lower is not None:
            lower.close()
    t = stack(records, "t")
    phases = [r.phase for r in records]
    force = stack(records, "contact_force_max")
    first_docked = next((t[i] for i, p in enumerate(phases) if p == "docked"), None)
    summary = {
        "compliance": "on" if compliance else "off",
        "misalignment": {
            "x_mm": cfg.misalignment.x_mm,
            "z_mm": cfg.misalignment.z_mm,
            "rx_deg": cfg.misalignment.rx_deg,
            "ry_deg": cfg.misalignment.ry_deg,
            "rz_deg": cfg.misalignment.rz_deg,
        },
        "seed": seed,
        "motion": motion,
        "docked": first_docked is not None and "rigid_collision" not in phases,
        "rigid_collision": "rigid_collision" in phases,
        "peak_contact_force_n": float(force.max()),
        "peak_pin_lateral_force_n": float(stack(records, "pin_lateral_max").max()),
        "peak_face_wrench": {
            a: float(np.abs(stack(records, "wrench_contact")[:, i]).max())
            for i, a in enumerate(AXES)
        },
        "time_to_dock_s": float(first_docked) if first_docked is not None else None,
        "final_phase": phases[-1],
        "faults": list(loop.faults),
        "sim_time_s": float(t[-1]),
        "wall_time_s": wall,
        "sim_seconds_per_wall_second": float(t[-1] / wall) if wall > 0 else None,
        "link": loop_link_block(loop),
    }
    if lower is not None:
        summary.update(_over_link(records))
    columns = _columns(records, loop)
    return summary, columns, records, loop


def _over_link(records) -> dict:
    """What the upper computer knows of a run over the link: no contact (the lower computer's
    simulation has it), the wrench it sensed at the end face."""
    face = stack(records, "wrench_face")
    return {
        "docked": None,
        "rigid_collision": None,
        "peak_contact_force_n": None,
        "peak_pin_lateral_force_n": None,
        "peak_face_wrench": None,
        "time_to_dock_s": None,
        "final_phase": None,
        "contact": "known only to the lower computer (lower-sim prints its peak and phase)",
        "peak_sensed_face_force_n": float(np.nanmax(np.linalg.norm(face[:, :3], axis=1))),
    }


def _columns(records, loop) -> dict:
    t = stack(records, "t")
    contact = stack(records, "wrench_contact")
    sensed = stack(records, "wrench_face")
    act = stack(records, "face_actual")
    plan = stack(records, "face_planned")
    alpha = stack(records, "alpha")
    damping = stack(records, "damping")
    cols = {"t [s]": t}
    for i, a in enumerate(AXES):
        unit = "N" if i < 3 else "N*m"
        cols[f"contact {a} [{unit}]"] = contact[:, i]
        cols[f"sensed {a} [{unit}]"] = sensed[:, i]
    start = loop.scenario.start_face_pose
    for i, a in enumerate(AXES):
        scale, unit = (1e3, "mm") if i < 3 else (np.degrees(1.0), "deg")
        cols[f"pose {a} [{unit}]"] = (act[:, i] - start[i]) * scale
        cols[f"planned {a} [{unit}]"] = (plan[:, i] - start[i]) * scale
    cols["alpha X"] = alpha[:, 0]
    cols["K_D X [N*s^gamma/m]"] = damping[:, 0]
    cols["max contact force [N]"] = stack(records, "contact_force_max")
    depths = stack(records, "pin_depths")
    for k in range(depths.shape[1]):
        cols[f"pin {k + 1} depth [mm]"] = depths[:, k] * 1e3
    return cols


def run(
    out: Path,
    compliance: str = "on",
    misalignment: str | None = None,
    seed: int = 0,
    motion: str = "arsmc",
    progress: bool = True,
    robot=None,
) -> dict:
    out = out_dir(out)
    mis = Misalignment.parse(misalignment) if misalignment else Misalignment()
    summary, columns, _, _ = simulate(
        compliance == "on", mis, seed, motion, progress=progress, robot=robot
    )
    summary["paper"] = {"peak_force_x_n": 96.7, "peak_force_z_n": 48.4, "docked_at_s": 20.0}
    write_csv(out / "timeseries.csv", columns)
    write_json(out / "summary.json", summary)
    _plot_wrench_pose(out / "wrench_pose.png", columns)
    _plot_alpha(out / "alpha_damping_x.png", columns)
    print_summary(f"docking (compliance {compliance})", summary)
    return summary


def _plot_wrench_pose(path: Path, c: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = c["t [s]"]
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    for col, (lo, unit_f, unit_p) in enumerate(((0, "N", "mm"), (3, "N*m", "deg"))):
        for i in range(lo, lo + 3):
            a = AXES[i]
            axes[0, col].plot(t, c[f"contact {a} [{unit_f}]"], label=a)
            axes[1, col].plot(t, c[f"pose {a} [{unit_p}]"], label=a)
        axes[0, col].set_ylabel(f"interaction {'force' if lo == 0 else 'moment'} [{unit_f}]")
        axes[1, col].set_ylabel(f"{'position' if lo == 0 else 'attitude'} change [{unit_p}]")
        axes[1, col].set_xlabel("t [s]")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle("Interaction wrench and end-face pose during docking (cf. paper Fig. 11)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_alpha(path: Path, c: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = c["t [s]"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axes[0].plot(t, c["contact X [N]"])
    axes[0].set_ylabel("F_X [N]")
    axes[1].plot(t, c["alpha X"], color="C1")
    axes[1].set_ylabel("alpha")
    axes[2].plot(t, np.asarray(c["K_D X [N*s^gamma/m]"]) * 1e-3, color="C2")
    axes[2].set_ylabel("K_D X [N*s^gamma/mm]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("Adjustment coefficient and damping on X (cf. paper Fig. 12)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
