"""Median per-tick cost of the control parts: sensing step, ARSMC step (budget: whole core
tick sensing + FVDAC + ARSMC <= 60 us; sensing <= ~15 us, ARSMC <= ~12 us).

Run: ``python benchmarks/control_tick.py [--ticks 20000]``
"""

from __future__ import annotations

import argparse
import inspect
import statistics
import time

import numpy as np

from control import arsmc, sensing
from control.inverse_dynamics import InverseDynamicsParams, inverse_dynamics_step
from control.rotations import rpy_to_matrix
from control.trajectory import QuinticTrajectory

DT = 0.005


def _median_us(fn, ticks: int, warmup: int = 2000) -> float:
    for k in range(warmup):
        fn(k)
    samples = []
    clock = time.perf_counter_ns
    for k in range(warmup, warmup + ticks):
        t0 = clock()
        fn(k)
        samples.append(clock() - t0)
    return statistics.median(samples) / 1e3


def _admittance():
    """The FVDAC controller of control/admittance.py if it exists: (step(q), description)."""
    try:
        from control import admittance
    except ImportError:
        return None, "control/admittance.py not present"
    ctl_cls = getattr(admittance, "AdmittanceController", None)
    params_cls = next(
        (
            c
            for _, c in inspect.getmembers(admittance, inspect.isclass)
            if c.__module__ == admittance.__name__ and hasattr(c, "paper_defaults")
        ),
        None,
    )
    if ctl_cls is None or params_cls is None:
        return None, "control/admittance.py has no AdmittanceController / paper_defaults()"
    try:
        ctl = ctl_cls(params_cls.paper_defaults(), DT)
        ctl.step(np.zeros(6))
    except Exception as exc:  # report, do not guess further at another engineer's API
        return None, f"AdmittanceController(paper_defaults(), h).step(Q) failed: {exc!r}"
    return ctl.step, f"{ctl_cls.__name__}({params_cls.__name__}.paper_defaults(), {DT})"


def main(ticks: int = 20000) -> None:
    rng = np.random.default_rng(0)
    n = ticks + 2000
    params = sensing.SensingParams(
        load_mass=52.68,
        load_com=(0.0, 0.45, -0.08),
        r_sensor_to_face=(0.0, 0.95, -0.12),
        saturation=(1500.0,) * 3 + (400.0,) * 3,
    )
    model = sensing.sensing_model(params)
    rot = rpy_to_matrix(0.02, -0.01, 0.03)
    raw = params.gravity_wrench(rot) + rng.normal(scale=0.5, size=(n, 6))
    box = {"s": sensing.initial_state(), "a": arsmc.initial_state(arsmc.ArsmcParams()), "n": 0}

    def sense(k):
        box["n"] += 1  # stamps must advance across all runs
        out, box["s"] = sensing.sensing_step(model, box["s"], raw[k], box["n"], rot)
        return out

    ap = arsmc.ArsmcParams.paper_defaults()
    legs = rng.normal(scale=1e-4, size=(n, 6)) + 0.9
    zero = np.zeros(6)
    u_ff = np.full(6, 150.0)

    def control(k):
        x = legs[k]
        u, box["a"], _ = arsmc.arsmc_step(ap, box["a"], x, zero, x + 1e-4, zero, zero, u_ff, DT)
        return u

    idp = InverseDynamicsParams.paper_defaults()
    m_nom = np.eye(6) * 20.0

    def inverse_dynamics(k):
        x = legs[k]
        return inverse_dynamics_step(idp, x, zero, x + 1e-4, zero, zero, m_nom, u_ff)

    way = np.zeros((3, 6))
    way[:, 1] = [0.0, 0.1, 0.2]
    traj = QuinticTrajectory(way, [5.0, 5.0])

    def sample(k):
        return traj.sample(k * DT % 10.0)

    rows = [
        ("sensing step (tare, gravity, Butterworth 2, face, world)", sense),
        ("ARSMC step, 6 legs", control),
        ("inverse-dynamics step, 6x6 M_nom", inverse_dynamics),
        ("trajectory sample", sample),
    ]
    print(f"median over {ticks} ticks after warm-up [us]")
    for name, fn in rows:
        print(f"  {name:58s} {_median_us(fn, ticks):6.2f}")
    admit, what = _admittance()
    if admit is None:
        print(f"  core tick (sensing + FVDAC + ARSMC): not timed, {what}")
        return

    def core(k):
        q = sense(k).q_i
        admit(q)
        return control(k)

    name = "core tick: sensing + FVDAC + ARSMC"
    print(f"  {name:58s} {_median_us(core, ticks):6.2f}  [{what}]")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000)
    main(parser.parse_args().ticks)
