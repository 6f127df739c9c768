"""Live tuning of the admittance law: the operator's values in the paper's units merged into
the current parameters, and the blend that ramps the law from the old to the new ones.

A step in K_P or M_D is continuous in x_e and its rate, but the fractional law's rate answers
it within a tick (like t^0.2) and the motion controller feeds the rate forward: ramping the
coefficients over ``GAIN_RAMP_TICKS`` keeps the leg forces free of jumps (measured: a 2.3 N
leg-force step without the ramp for K_P 8 -> 4 N/mm under 20 N).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from control.admittance import AdmittanceParams

GAIN_RAMP_TICKS = 50  # 0.25 s at 5 ms ticks
ADMITTANCE_ARGS = frozenset(
    (
        "M_D",
        "K_Dc",
        "K_Pc",
        "beta",
        "gamma",
        "alpha_form",
        "force_scale",
        "mask",
        "order",
        "damping",
    )
)
_BLENDED = ("M_D", "K_Dc", "K_Pc", "force_scale")


def merged_admittance(current: AdmittanceParams, args: dict) -> AdmittanceParams:
    """``current`` with the operator's ``args`` (paper units; ``mask`` = compliant axes).

    Raises ValueError (unknown names) or ParameterError (out of range); nothing changes."""
    unknown = set(args) - ADMITTANCE_ARGS
    if unknown:
        raise ValueError(f"unknown admittance parameter(s) {sorted(unknown)}")
    paper = current.to_paper_units()
    args = dict(args)
    if "mask" in args:
        args["compliant"] = tuple(args.pop("mask"))
    paper.update(args)
    return AdmittanceParams.from_paper_units(
        paper.pop("M_D"), paper.pop("K_Dc"), paper.pop("K_Pc"), **paper
    )


def blended_admittance(old: AdmittanceParams, new: AdmittanceParams, lam: float):
    """The parameters a fraction ``lam`` in [0, 1] of the way from ``old`` to ``new``:
    coefficients (and the orders, within one order family) linear, the rest from ``new``."""
    mix = {
        name: (1.0 - lam) * np.asarray(getattr(old, name)) + lam * np.asarray(getattr(new, name))
        for name in _BLENDED
    }
    if old.order == new.order:
        mix["beta"] = (1.0 - lam) * old.beta + lam * new.beta
        mix["gamma"] = (1.0 - lam) * old.gamma + lam * new.gamma
    return replace(new, **mix)
