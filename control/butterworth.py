"""Streaming Butterworth low-pass in second-order sections, one multichannel sample per call.

The filter is designed once with ``scipy.signal.butter(..., output='sos')`` and then run by
hand, because ``scipy.signal.sosfilt`` costs 10-20 us per call, too much for a 5 ms tick.

State layout is exactly ``sosfilt``'s ``zi`` for a signal of shape ``(n_samples, n_channels)``
filtered along ``axis=0``: shape ``(n_sections, 2, n_channels)``. Each section is a transposed
direct form II biquad::

    y    = b0 u + z0
    z0'  = b1 u - a1 y + z1
    z1'  = b2 u - a2 y

The cascade is linear, so the whole update is folded into one state-space map on the stacked
state ``Z = zi.reshape(2 n_sections, n_channels)``::

    y  = C Z + D x          Z' = A Z + B x

with ``A, B, C, D`` obtained from the biquad recursion above (the state keeps the sosfilt
meaning, so ``sosfilt(sos, x, axis=0, zi=zi)`` and this class agree sample for sample to
rounding). Per call: 2 small matmuls and 4 element-wise ops, whatever the order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.signal

from control.errors import ParameterError


@dataclass(frozen=True)
class ButterworthParams:
    """Low-pass Butterworth design.

    Attributes:
        order: Filter order (1..8); odd orders get one first-order section padded to a biquad.
        cutoff_hz: -3.01 dB frequency [Hz], 0 < cutoff_hz < fs_hz / 2.
        fs_hz: Sampling rate [Hz] (the control tick: 200 Hz for 5 ms).
    """

    order: int = 2
    cutoff_hz: float = 10.0
    fs_hz: float = 200.0

    def __post_init__(self) -> None:
        if isinstance(self.order, bool) or not isinstance(self.order, int | np.integer):
            raise ParameterError(f"order must be an integer, got {self.order!r}")
        if not 1 <= self.order <= 8:
            raise ParameterError(f"order must be in [1, 8], got {self.order}")
        for name in ("cutoff_hz", "fs_hz"):
            value = getattr(self, name)
            if not isinstance(value, int | float | np.floating) or not math.isfinite(value):
                raise ParameterError(f"{name} must be a finite number, got {value!r}")
        if self.fs_hz <= 0.0:
            raise ParameterError(f"fs_hz must be > 0, got {self.fs_hz}")
        if not 0.0 < self.cutoff_hz < 0.5 * self.fs_hz:
            raise ParameterError(
                f"cutoff_hz must be in (0, fs_hz/2) = (0, {0.5 * self.fs_hz}), got {self.cutoff_hz}"
            )


def design_sos(params: ButterworthParams) -> np.ndarray:
    """Second-order sections ``(n_sections, 6)`` of the digital low-pass (bilinear, prewarped)."""
    return scipy.signal.butter(
        params.order, params.cutoff_hz, btype="low", output="sos", fs=params.fs_hz
    )


def analytic_gain(params: ButterworthParams, f_hz: float) -> float:
    """|H(f)| of the prewarped digital Butterworth: 1/sqrt(1 + (tan(pi f/fs)/tan(pi fc/fs))^2n)."""
    ratio = math.tan(math.pi * f_hz / params.fs_hz) / math.tan(
        math.pi * params.cutoff_hz / params.fs_hz
    )
    return 1.0 / math.sqrt(1.0 + ratio ** (2 * params.order))


class SosStateSpace(NamedTuple):
    """State-space form of a biquad cascade acting on sosfilt-layout state (see module doc)."""

    sos: np.ndarray  # (n_sections, 6)
    a: np.ndarray  # (2n, 2n)
    b: np.ndarray  # (2n, 1), a column so that b * x broadcasts to (2n, n_channels)
    c: np.ndarray  # (2n,)
    d: float
    zi_unit: np.ndarray  # (2n, 1): steady state for a unit constant input (sosfilt_zi)


def state_space(sos: np.ndarray) -> SosStateSpace:
    """Fold the TDF-II biquad cascade ``sos`` into ``(A, B, C, D)`` on the stacked sosfilt state."""
    sos = np.asarray(sos, dtype=float)
    n = sos.shape[0]
    dim = 2 * n
    # Every signal is an affine form  coef_state @ Z + coef_in * x ; propagate the forms.
    u_state, u_in = np.zeros(dim), 1.0
    a = np.zeros((dim, dim))
    b = np.zeros(dim)
    for j in range(n):
        b0, b1, b2, a0, a1, a2 = sos[j]
        if a0 != 1.0:
            b0, b1, b2, a1, a2 = b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0
        i0, i1 = 2 * j, 2 * j + 1
        y_state = b0 * u_state
        y_state[i0] += 1.0
        y_in = b0 * u_in
        a[i0] = b1 * u_state - a1 * y_state
        a[i0, i1] += 1.0
        b[i0] = b1 * u_in - a1 * y_in
        a[i1] = b2 * u_state - a2 * y_state
        b[i1] = b2 * u_in - a2 * y_in
        u_state, u_in = y_state, y_in
    zi_unit = scipy.signal.sosfilt_zi(sos).reshape(dim, 1)
    return SosStateSpace(sos, a, b.reshape(dim, 1), u_state, float(u_in), zi_unit)


def steady_state(ss: SosStateSpace, value: np.ndarray) -> np.ndarray:
    """State ``(2n, n_channels)`` at rest under the constant input ``value`` (n_channels,).

    DC gain is 1, so the output in that state is ``value`` too (sosfilt_zi scaled per channel).
    """
    return ss.zi_unit * np.asarray(value, dtype=float)


def step(ss: SosStateSpace, z: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One sample: ``x`` (n_channels,), state ``z`` (2n, n_channels) -> ``(y, z_new)``."""
    y = ss.c @ z + ss.d * x
    return y, ss.a @ z + ss.b * x


def as_sosfilt_zi(ss: SosStateSpace, z: np.ndarray) -> np.ndarray:
    """View the stacked state ``(2n, n_channels)`` as sosfilt's ``(n_sections, 2, n_channels)``."""
    return z.reshape(ss.sos.shape[0], 2, -1)
