"""Plant benchmark: cost of a 1 ms step, real-time factor under leg PD, NominalModel cost, and the
loop-closure drift over 60 s of motion.

Run: ``python benchmarks/plant.py`` (prints medians; the machine is shared, so expect noise).
"""

from __future__ import annotations

import time

import numpy as np

from robot.geometry import StewartGeometry
from robot.kinematics import inverse_kinematics, pose_to_matrix
from robot.nominal import NominalModel
from robot.plant import StewartPlant

GEOMETRY = StewartGeometry()
HOME = np.array([0.0, 0.0, 0.65, 0.0, 0.0, 0.0])
AMPLITUDE = np.array([0.03, 0.03, 0.03, 0.05, 0.05, 0.08])  # [m, rad]


def _target_lengths(duration: float, control_dt: float = 5e-3) -> np.ndarray:
    """Leg-length targets every control tick along a smooth multi-axis motion, (n, 6)."""
    t = np.arange(0.0, duration, control_dt)
    freqs = np.array([0.11, 0.13, 0.07, 0.17, 0.19, 0.05])  # [Hz]
    poses = HOME + AMPLITUDE * np.sin(2 * np.pi * np.outer(t, freqs))
    return np.array([inverse_kinematics(GEOMETRY, *pose_to_matrix(x)) for x in poses])


def bench_step(n: int = 5000) -> float:
    """Median wall time of one plant step under a held PD [us]."""
    plant = StewartPlant(GEOMETRY)
    nominal = NominalModel(GEOMETRY)
    f = nominal.gravity_leg_forces(*plant.platform_pose())
    l0 = GEOMETRY.home_leg_lengths
    times = np.empty(n)
    for k in range(n):
        if k % 5 == 0:
            f = nominal.gravity_leg_forces(*plant.platform_pose()) + 5e4 * (l0 - plant.leg_lengths)
        t0 = time.perf_counter()
        plant.step(f)
        times[k] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def bench_pd_run(duration: float, feed_forward: bool) -> tuple[float, float, float]:
    """(simulated s per wall s, max loop residual [m], max tracking error [m]) of leg PD at
    200 Hz over ``duration`` [s]; targets precomputed, optional nominal gravity feed-forward."""
    targets = _target_lengths(duration)
    plant = StewartPlant(GEOMETRY)
    nominal = NominalModel(GEOMETRY)
    hold = nominal.gravity_leg_forces(*plant.platform_pose())
    kp, kd = 5e4, 2e3
    worst_residual = worst_error = 0.0
    f = hold
    t0 = time.perf_counter()
    for k in range(round(duration / plant.dt)):
        if k % 5 == 0:
            error = targets[k // 5] - plant.leg_lengths
            ff = nominal.gravity_leg_forces(*plant.platform_pose()) if feed_forward else hold
            f = ff + kp * error - kd * plant.leg_velocities
            if k % 1000 == 0:
                worst_error = max(worst_error, float(np.abs(error).max()))
        plant.step(f)
        if k % 1000 == 999:
            worst_residual = max(worst_residual, plant.constraint_residual())
    wall = time.perf_counter() - t0
    return duration / wall, worst_residual, worst_error


def bench_nominal(n: int = 2000) -> dict[str, float]:
    """Median cost [us] of NominalModel calls at fresh poses and at a cached pose."""
    nominal = NominalModel(GEOMETRY)
    rng = np.random.default_rng(0)
    poses = [pose_to_matrix(HOME + AMPLITUDE * rng.uniform(-1, 1, 6)) for _ in range(n)]
    out = {}

    def median(fn) -> float:
        times = np.empty(n)
        for i, (p, R) in enumerate(poses):
            t0 = time.perf_counter()
            fn(p, R)
            times[i] = time.perf_counter() - t0
        return float(np.median(times) * 1e6)

    out["gravity + inertia (leg_dynamics), new pose"] = median(nominal.leg_dynamics)

    def both(p, R):
        nominal.gravity_leg_forces(p + 1e-7, R)
        nominal.leg_inertia(p + 1e-7, R)

    out["gravity_leg_forces + leg_inertia, new pose (2nd call cached)"] = median(both)
    out["gravity_leg_forces, cached pose"] = median(
        lambda p, R: nominal.gravity_leg_forces(poses[0][0], poses[0][1])
    )
    v, w = np.array([0.01, -0.02, 0.01]), np.array([0.05, 0.02, -0.03])
    out["bias_leg_forces, new pose"] = median(lambda p, R: nominal.bias_leg_forces(p, R, v, w))
    return out


def main() -> None:
    print(f"plant step (1 ms, true plant, friction):  median {bench_step():6.1f} us")
    rate, residual, _ = bench_pd_run(60.0, feed_forward=False)
    print(f"60 s leg PD (plant only):                 {rate:6.1f} sim s / wall s")
    print(f"60 s loop-closure residual (max, 1 Hz):   {residual:.2e} m")
    rate_ff, residual_ff, _ = bench_pd_run(20.0, feed_forward=True)
    print(f"20 s leg PD + nominal gravity every 5 ms: {rate_ff:6.1f} sim s / wall s")
    print(f"   residual {residual_ff:.2e} m")
    for name, us in bench_nominal().items():
        print(f"NominalModel {name}: median {us:6.1f} us")


if __name__ == "__main__":
    main()
