"""``adaptation``: does ARSMC's inertia adaptation adapt? An ablation.

Four motion controllers, each with the same nominal model: ARSMC as published
(``arsmc-paper``: :meth:`control.arsmc.ArsmcParams.paper_law`), ARSMC with the adaptation
made meaningful (``arsmc``: the project's defaults, Upsilon's time-scale reading and a dead
zone on s), the same law with Mhat fixed at its initial value (``arsmc-fixed``: upsilon = 0),
and the inverse-dynamics baseline; on two
tasks, each with the plant's payload mass off the nominal one by -25, +4, +25 and +50 %:

- ``tracking``: the paper's tracking task (Fig. 9, app/experiments/tracking.py): all motion
  made by FVDAC from +-20 N along Z, so every leg moves nearly alike and slowly;
- ``exciting``: a persistently exciting trajectory in leg space, compliance off: every
  ``segment`` [s] each leg steps by an independent random increment of up to ``leg_step``
  [m] (rest to rest, quintic), mapped to the face through the inverse of the leg Jacobian at
  home. Independent increments make the legs' accelerations uncorrelated on average, the
  condition under which a per-leg scalar estimate can converge to the diagonal of the
  leg-space mass matrix rather than to a mixture of its rows.

Reported per run: peak and RMS tracking error of the end face [mm] (as tracking), the share
of leg-ticks the estimate spends at a bound, the estimate averaged over the last quarter of
the run against the true per-leg effective inertia over the same window (the diagonal of the
plant's own leg-space mass matrix, ``TickRecord.inertia_true``), and their relative error.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from app.experiments.link_summary import combined_block, loop_link_block
from app.experiments.recording import out_dir, run_loop, stack, write_json
from app.experiments.tracking import inertia_at_bound_pct
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.reference import leg_reference
from app.upper.scenarios import NONE_COMPLIANT, Scenario
from control.arsmc import ArsmcParams
from control.trajectory import QuinticTrajectory
from robot.plant_params import TruePlantParams

PAYLOAD_ERRORS_PCT = (-25.0, 4.0, 25.0, 50.0)
TASKS = ("tracking", "exciting")
VARIANTS = ("arsmc-paper", "arsmc", "arsmc-fixed", "inverse-dynamics")
_Z6 = np.zeros(6)


def face_jacobian(geometry, face: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """d(leg lengths) / d(face pose) (6, 6) at ``face`` [m, rad], central differences."""
    J = np.empty((6, 6))
    for j in range(6):
        d = np.zeros(6)
        d[j] = step
        hi = leg_reference(geometry, face + d, _Z6, _Z6, _Z6, _Z6, _Z6).lengths
        lo = leg_reference(geometry, face - d, _Z6, _Z6, _Z6, _Z6, _Z6).lengths
        J[:, j] = (hi - lo) / (2.0 * step)
    return J


def exciting_scenario(
    cell,
    geometry,
    seed: int = 0,
    segments: int = 40,
    segment: float = 0.4,
    leg_step: float = 2e-3,
) -> Scenario:
    """The leg-space exciting trajectory (see the module docstring): ``segments`` rest-to-rest
    moves of ``segment`` [s], each leg's increment uniform in +-``leg_step`` [m] and
    independent of the others', the leg excursion kept within +-2 ``leg_step`` of home (a
    step that would leave it is mirrored), back home at the end; compliance off."""
    rng = np.random.default_rng(seed)
    home = np.asarray(cell.home_face_pose, dtype=float)
    J_inv = np.linalg.inv(face_jacobian(geometry, home))
    offsets, legs = [np.zeros(6)], np.zeros(6)
    for _ in range(segments - 1):
        step = rng.uniform(-leg_step, leg_step, 6)
        outside = np.abs(legs + step) > 2.0 * leg_step
        step[outside] = -step[outside]
        legs = legs + step
        offsets.append(legs.copy())
    offsets.append(np.zeros(6))
    waypoints = np.array([home + J_inv @ dl for dl in offsets])
    plan = QuinticTrajectory(waypoints, np.full(len(waypoints) - 1, segment))
    return Scenario("exciting", plan, NONE_COMPLIANT, duration=plan.duration + 0.5)


def _arsmc_params(base: ArsmcParams, variant: str) -> ArsmcParams:
    if variant == "arsmc-paper":
        return ArsmcParams.paper_law()
    return replace(base, upsilon=0.0) if variant == "arsmc-fixed" else base


def simulate(
    task: str,
    variant: str,
    payload_error_pct: float,
    seed: int = 0,
    arsmc: ArsmcParams | None = None,
    progress: bool = False,
) -> dict:
    """One run; returns its summary (see the module docstring)."""
    base = arsmc or ArsmcParams.paper_defaults()
    params = _arsmc_params(base, variant)
    motion = "inverse-dynamics" if variant == "inverse-dynamics" else "arsmc"
    plant = TruePlantParams(payload_mass_factor=1.0 + payload_error_pct / 100.0)
    if task == "tracking":
        cfg = LoopConfig(scenario="tracking", motion=motion, seed=seed)
        loop = DockingLoop(cfg, plant_params=plant, arsmc=params)
    else:
        cfg = LoopConfig(scenario="hold", motion=motion, seed=seed)
        loop = DockingLoop(cfg, plant_params=plant, arsmc=params)
        loop.start_scenario(exciting_scenario(loop.cell, loop.geometry, seed))
    label = f"{task} {variant} {payload_error_pct:+.0f} %"
    records, wall = run_loop(loop, loop.scenario.duration, label=label, progress=progress)
    ref, act = stack(records, "face_reference"), stack(records, "face_actual")
    err = np.linalg.norm(ref[:, :3] - act[:, :3], axis=1) * 1e3
    m_hat, m_true = stack(records, "inertia_estimate"), stack(records, "inertia_true")
    last = slice(3 * len(records) // 4, None)
    est, true = m_hat[last].mean(axis=0), m_true[last].mean(axis=0)
    adaptive = variant in ("arsmc", "arsmc-paper")
    return {
        "task": task,
        "variant": variant,
        "payload_error_pct": payload_error_pct,
        "seed": seed,
        "peak_tracking_error_mm": float(err.max()),
        "rms_tracking_error_mm": float(np.sqrt(np.mean(err**2))),
        "inertia_at_bound_pct": inertia_at_bound_pct(m_hat, params) if adaptive else None,
        "inertia_estimate_last_quarter_kg": est.tolist(),
        "inertia_true_last_quarter_kg": true.tolist(),
        "inertia_relative_error_pct": (100.0 * (est / true - 1.0)).tolist(),
        "faults": list(loop.faults),
        "sim_time_s": float(stack(records, "t")[-1]),
        "wall_time_s": wall,
        "link": loop_link_block(loop),
    }


def run(out: Path, seed: int = 0, progress: bool = True) -> dict:
    """Every task x variant x payload error; writes summary.json and adaptation.md."""
    out = out_dir(out)
    arsmc = ArsmcParams.paper_defaults()
    runs = [
        simulate(task, variant, err, seed, arsmc, progress)
        for task in TASKS
        for err in PAYLOAD_ERRORS_PCT
        for variant in VARIANTS
    ]
    summary = {"seed": seed, "arsmc": arsmc.to_paper_units(), "runs": runs}
    summary["link"] = combined_block(r["link"] for r in runs)
    markdown = table(runs, arsmc)
    (out / "adaptation.md").write_text(markdown)
    write_json(out / "summary.json", summary)
    print(markdown)
    return summary


def _cell(v, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def table(runs: list[dict], arsmc: ArsmcParams) -> str:
    """The ablation as a Markdown table."""
    p = arsmc.to_paper_units()
    law = ArsmcParams.paper_law().to_paper_units()
    lines = [
        f"arsmc (and arsmc-fixed, Upsilon = 0): c = {p['c']:g}, k = {p['k']:g}, eta = "
        f"{p['eta']:g}, Upsilon = {p['upsilon']:g} kg*s^2/mm^2, Mhat in [{p['m_min']:g}, "
        f"{p['m_max']:g}] kg from {p['m_hat0']:g} kg, dead zone {p['dead_zone']:g} mm/s; "
        f"arsmc-paper: Upsilon = {law['upsilon']:g}, Mhat in [{law['m_min']:g}, "
        f"{law['m_max']:g}] kg, no dead zone",
        "",
        "| task | payload | controller | peak error [mm] | RMS error [mm] | at a bound [%] "
        "| estimate, last quarter [kg] | true diagonal [kg] | estimate vs true [%] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        est, true = (
            np.array(r["inertia_estimate_last_quarter_kg"]),
            r["inertia_true_last_quarter_kg"],
        )
        rel = np.array(r["inertia_relative_error_pct"])
        show = r["variant"] != "inverse-dynamics"
        lines.append(
            f"| {r['task']} | {r['payload_error_pct']:+.0f} % | {r['variant']} | "
            f"{r['peak_tracking_error_mm']:.3f} | {r['rms_tracking_error_mm']:.3f} | "
            f"{_cell(r['inertia_at_bound_pct'], '.1f')} | "
            + (f"{est.min():.1f}-{est.max():.1f}" if show else "-")
            + f" | {min(true):.1f}-{max(true):.1f} | "
            + (f"{rel.min():+.0f} to {rel.max():+.0f}" if show else "-")
            + (f" (faults: {', '.join(r['faults'])})" if r["faults"] else "")
            + " |"
        )
    return "\n".join(lines) + "\n"


__all__ = ["exciting_scenario", "face_jacobian", "run", "simulate", "table"]
