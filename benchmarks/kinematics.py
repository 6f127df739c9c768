"""Costs of the kinematics the 5 ms control loop calls, and the workspace along each axis.

Run: ``python benchmarks/kinematics.py`` (prints medians; numbers depend on machine load).
"""

from __future__ import annotations

import itertools
import math
import statistics
import sys
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from robot import kinematics as kin
from robot import reachability as rc
from robot.geometry import StewartGeometry


def median_us(fn, number: int = 2000, repeat: int = 7) -> tuple[float, float]:
    """(median, min) over ``repeat`` batches of the mean cost of one call [us]; the min is the
    better estimate on a machine shared with other jobs."""
    times = timeit.repeat(fn, number=number, repeat=repeat)
    return statistics.median(times) / number * 1e6, min(times) / number * 1e6


def costs(g: StewartGeometry) -> None:
    rng = np.random.default_rng(0)
    pose6 = rc.sample_reachable(g, rng, 1)[0]
    p, R = kin.pose_to_matrix(pose6)
    v, w, a, w_dot = (rng.normal(size=3) * 0.1 for _ in range(4))
    lengths = kin.inverse_kinematics(g, p, R)
    # a warm start: the pose one 5 ms tick earlier at 0.1 m/s and 0.1 rad/s
    p_prev, R_prev = p - 0.005 * 0.1 * np.ones(3) / math.sqrt(3), kin.so3_exp([0, 0, -5e-4]) @ R
    rows = [
        ("pose_to_matrix", lambda: kin.pose_to_matrix(pose6), 2000),
        ("inverse_kinematics", lambda: kin.inverse_kinematics(g, p, R), 2000),
        ("jacobian", lambda: kin.jacobian(g, p, R), 2000),
        ("jacobian_dot", lambda: kin.jacobian_dot(g, p, R, v, w), 2000),
        ("leg_rates", lambda: kin.leg_rates(g, p, R, v, w), 2000),
        ("leg_accelerations", lambda: kin.leg_accelerations(g, p, R, v, w, a, w_dot), 2000),
        ("cartesian_jacobian_rpy", lambda: kin.cartesian_jacobian_rpy(g, pose6), 2000),
        ("singularity_measure", lambda: kin.singularity_measure(g, p, R), 2000),
        ("check_pose", lambda: rc.check_pose(g, p, R), 2000),
        ("check_pose6", lambda: rc.check_pose6(g, pose6), 2000),
        ("forward_kinematics (from home)", lambda: kin.forward_kinematics(g, lengths), 200),
        (
            "forward_kinematics (warm, 1 tick)",
            lambda: kin.forward_kinematics(g, lengths, p_prev, R_prev),
            200,
        ),
        (
            "forward_kinematics (warm, no check)",
            lambda: kin.forward_kinematics(g, lengths, p_prev, R_prev, check_workspace=False),
            200,
        ),
    ]
    print(f"cost per call [us]                     {'median':>8s} {'min':>8s}")
    for name, fn, number in rows:
        med, low = median_us(fn, number)
        print(f"  {name:36s} {med:8.1f} {low:8.1f}")


def workspace(g: StewartGeometry) -> None:
    for margin in (0.0, 0.1):
        print(f"\nworkspace along each axis alone from home (margin {margin}):")
        for r in rc.axis_ranges(g, margin=margin, tol=1e-7):
            unit, scale = ("mm", 1e3) if r.axis in ("X", "Y", "Z") else ("deg", math.degrees(1))
            why_lo = _kind(r.lower_reasons)
            why_hi = _kind(r.upper_reasons)
            print(
                f"  {r.axis:2s} {r.lower * scale:+9.2f} .. {r.upper * scale:+8.2f} {unit:3s}"
                f"   (limits: - {why_lo}, + {why_hi})"
            )


DOCKING_HALF_BOX = (0.02, 0.02, 0.02, *[math.radians(2.0)] * 3)  # [m, m, m, rad, rad, rad]


def docking_box(g: StewartGeometry, half=DOCKING_HALF_BOX) -> None:
    """Where along Y does the whole +-20 mm / +-2 deg box (all 64 corners) stay reachable?"""
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=6))) * np.asarray(half)
    home = np.r_[g.home_position, 0.0, 0.0, 0.0]

    def box_ok(y: float, z: float = 0.0) -> bool:
        centre = home + np.array([0.0, y, z, 0.0, 0.0, 0.0])
        return all(rc.check_pose6(g, centre + c).reachable for c in corners)

    ys = np.arange(-0.25, 0.2501, 0.0025)
    ok = [y for y in ys if box_ok(y)]
    print("\n+-20 mm / +-2 deg box (64 corners) reachable around (0, y, home z):")
    if ok:
        print(f"  y from {1e3 * min(ok):+.1f} to {1e3 * max(ok):+.1f} mm (2.5 mm grid)")
    else:
        print("  nowhere on the Y axis")


def _kind(reasons: tuple[str, ...]) -> str:
    if not reasons:
        return "search span"
    kinds = []
    for r in reasons:
        k = (
            "stroke"
            if "length" in r
            else "universal"
            if "universal" in r
            else "spherical"
            if "spherical" in r
            else "1/cond"
        )
        if k not in kinds:
            kinds.append(k)
    return "+".join(kinds)


def main() -> None:
    g = StewartGeometry()
    costs(g)
    workspace(g)
    docking_box(g)


if __name__ == "__main__":
    main()
