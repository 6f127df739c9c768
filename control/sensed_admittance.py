"""One tick's sensing and admittance law in one compiled call: the docking loop's common case.

:func:`sensed_admittance_step` is :func:`control.sensing.sensing_step` followed by
:func:`control.admittance.admittance_step` on the wrench it produces (Q_i, end face, world
axes), with the same arithmetic in the same order, so the same numbers to the bit
(tests/control/test_sensed_admittance.py). Its compiled kernel runs the sensing stages 1-4
(``_pipeline``), the paper's alpha = tanh(Q^T Q) (or fixed damping), K_D, the compliance
mask and the fractional solver step (``_step_kernel``) on one set of buffers; the sample
checks, the states and the outputs are made in Python as the two functions make them.

The fused call covers what a running loop meets on nearly every tick: no tare in progress,
no release ramp of a newly stiffened axis, the 'paper' alpha (or fixed damping), and a good
sample. Anything else, and every bad sample or wrench, is handed to the two functions from
the untouched states, so errors and their reasons are theirs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from control.admittance import (
    _ONES6,
    AdmittanceController,
    AdmittanceOutput,
    AdmittanceParams,
    AdmittanceState,
    _mask,
    _plan,
    admittance_step,
)
from control.fractional import FractionalState, _step_kernel
from control.sensing import (
    SensingModel,
    SensingOutput,
    SensingPipeline,
    SensingState,
    _pipeline,
    checked_sample,
    sensing_step,
)

_OK = 0  # the kernel's status when both halves ran (else control.sensing's)


@njit(cache=True, nogil=True)
def _kernel(saturation, gravity_map, g_world, compensate, c, d, a, b, face_map,
            variable, K_Dc, mask, w_hist, m_col, k_lin, c_lin, ones, stiffness, inv_hs,
            decay_tick, feed, advance,
            x, bias, r, z_in, z, hist,
            tared, gravity, comp, y, z_out, q_i, alpha, K_D, force,
            z_new, acc_new, hist_new):  # fmt: skip
    """Sensing stages 1-4 into tared ... q_i and z_out (control.sensing._pipeline, the filter
    running), then, if they passed, the admittance step on Q = q_i: alpha (6,) = tanh(Q^T Q)
    when ``variable`` (else 0), K_D = (1 - alpha) K_Dc (else K_Dc), force = Q * mask (1 on
    compliant axes, 0 on stiff ones) and the fractional step (control.fractional._step_kernel)
    into z_new, acc_new, hist_new. The constants (model and plan) come first, then the
    tick's inputs and outputs. Returns _OK or control.sensing's status (then the admittance
    outputs are not written). _pipeline refuses a q_i whose sum of squares, taken in the same
    order as Q^T Q here, is not finite: the admittance law's "wrench too large" cannot occur."""
    status = _pipeline(x, bias, saturation, gravity_map, g_world, r, compensate, z_in, False,
                       c, d, a, b, face_map, tared, gravity, comp, y, z_out, q_i)  # fmt: skip
    if status != _OK:
        return status
    qq = q_i[0] * q_i[0] + q_i[1] * q_i[1] + q_i[2] * q_i[2] + q_i[3] * q_i[3]  # left to right,
    qq = qq + q_i[4] * q_i[4] + q_i[5] * q_i[5]  # as control.admittance._squared_norm
    a_k = math.tanh(qq) if variable else 0.0
    for i in range(6):
        alpha[i] = a_k
        K_D[i] = (1.0 - a_k) * K_Dc[i] if variable else K_Dc[i]
        force[i] = q_i[i] * mask[i]
    _step_kernel(z, hist, K_D, force, w_hist, m_col, k_lin, c_lin, ones, stiffness, inv_hs,
                 decay_tick, feed, advance, z_new, acc_new, hist_new)  # fmt: skip
    return _OK


# (model, params, h, the kernel's constant arguments, plan) of the last call: replaced whole
_LAST: tuple = (None, None, None, (), None)


def _constants(model: SensingModel, params: AdmittanceParams, h: float):
    """(the kernel's constant arguments, the fractional plan) for model, params and h."""
    global _LAST
    last = _LAST
    if last[0] is model and last[1] is params and last[2] == h:
        return last[3], last[4]
    ss, plan, mask = model.ss, _plan(params, float(h)), _mask(params)
    consts = (
        model.saturation_limits, model.gravity_map, model.g_world,
        bool(model.params.gravity_compensation), ss.c, ss.d, ss.a, ss.b, model.face_map,
        params.damping == "variable", params.K_Dc, _ONES6 if mask is None else mask,
        plan.w_hist, plan.m_col, plan.k_lin, plan.c_lin, plan.ones, plan.stiffness,
        plan.inv_hs, plan.decay_tick, plan.feed, plan.advance,
    )  # fmt: skip
    _LAST = (model, params, h, consts, plan)
    return consts, plan


def fusable(params: AdmittanceParams, s_state: SensingState, a_state: AdmittanceState) -> bool:
    """Whether the compiled call can run for these states: the filter started, no tare in
    progress, no release ramp, and the 'paper' alpha or fixed damping."""
    return (
        s_state.z is not None
        and not s_state.tare_left
        and a_state.release is None
        and (params.alpha_form == "paper" or params.damping == "fixed")
    )


def _fused_step(model, s_state, wrench_in_sensor, stamp, r_world_sensor, params, a_state, h):
    """The four results of the compiled call, or None where it does not apply (not fusable,
    or a sample or wrench the stages refuse: the two functions then name the error).
    SensorDataError / ControlError from the sample's checks, states unchanged."""
    if not fusable(params, s_state, a_state):
        return None
    consts, plan = _constants(model, params, h)
    law = a_state.law
    if law.hist.shape != (2, 6, plan.n_nodes):
        return None  # admittance_step refuses it
    x, r, stamp, raw_bytes, repeats = checked_sample(
        model, s_state, wrench_in_sensor, stamp, r_world_sensor
    )
    tared, gravity, comp, y, q_i, alpha, K_D, force = np.empty((8, 6))  # views of one buffer
    z_filter = np.empty_like(s_state.z)
    z, acc, hist = np.empty_like(law.z), np.empty(plan.n_axes), np.empty_like(law.hist)
    status = _kernel(
        *consts, x, s_state.bias, r, s_state.z, law.z, law.hist, tared, gravity, comp, y,
        z_filter, q_i, alpha, K_D, force, z, acc, hist,
    )  # fmt: skip
    if status != _OK:
        return None
    if not model.params.gravity_compensation:
        comp = tared
    s_new = SensingState(s_state.bias, z_filter, y, stamp, raw_bytes, repeats, 0,
                         s_state.tare_n, s_state.tare_sum)  # fmt: skip
    law_new = FractionalState(z, acc, hist, law.steps + 1)
    if params.damping == "fixed":  # as admittance_step: zeros and the parameters' own K_Dc
        alpha, K_D = np.zeros(6), params.K_Dc
    a_out = AdmittanceOutput(z[0], z[1], acc, alpha, K_D)
    return SensingOutput(tared, comp, y, q_i), s_new, a_out, AdmittanceState(law_new, None)


def sensed_admittance_step(
    model: SensingModel,
    s_state: SensingState,
    wrench_in_sensor: np.ndarray,
    stamp: float,
    r_world_sensor: np.ndarray,
    params: AdmittanceParams,
    a_state: AdmittanceState,
    h: float,
) -> tuple[SensingOutput, SensingState, AdmittanceOutput, AdmittanceState]:
    """``sensing_step(model, s_state, wrench_in_sensor, stamp, r_world_sensor)`` then
    ``admittance_step(params, a_state, output.q_i, h)``: (sensing output, sensing state,
    admittance output, admittance state), one compiled call where it applies
    (:func:`fusable`), else the two functions. Raises what they raise."""
    fused = _fused_step(model, s_state, wrench_in_sensor, stamp, r_world_sensor, params,
                        a_state, h)  # fmt: skip
    if fused is not None:
        return fused
    s_out, s_new = sensing_step(model, s_state, wrench_in_sensor, stamp, r_world_sensor)
    a_new, a_out = admittance_step(params, a_state, s_out.q_i, h)
    return s_out, s_new, a_out, a_new


def sense_and_admit(
    pipeline: SensingPipeline,
    controller: AdmittanceController,
    wrench_in_sensor,
    stamp,
    r_world_sensor,
) -> tuple[SensingOutput, AdmittanceOutput | None]:
    """``pipeline.step(wrench_in_sensor, stamp, r_world_sensor)`` and, in one compiled call
    with it where it applies, ``controller.step(q_i)``: (sensing output, admittance output,
    or None when the admittance step was not taken: parameters pending, a release ramp, the
    normalised alpha or a sample the stages refuse; the caller then runs ``controller.step(q_i)``,
    which applies or refuses them as always). SensorDataError from the sample as
    ``pipeline.step`` raises it, nothing advanced."""
    if controller.pending is None:
        fused = _fused_step(
            pipeline.model, pipeline.state, wrench_in_sensor, stamp, r_world_sensor,
            controller.params, controller.state, controller.h,
        )  # fmt: skip
        if fused is not None:
            s_out, pipeline.state, a_out, a_state = fused
            controller.commit(a_state)
            return s_out, a_out
    return pipeline.step(wrench_in_sensor, stamp, r_world_sensor), None
