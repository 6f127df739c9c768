"""The live strip: two compact uPlot charts of one axis, in the docked Live panel, so the
operator sees the response while turning a knob on the Tune or Inject tab.

- "alpha / K_D": alpha [-] (left scale, 0..1.05) and the damping K_D(alpha) (right scale).
- "x_e / face / wrench": the compliant offset x_e and the face's actual offset from its
  planned trajectory (dashed; x_e plus the motion controller's tracking error) on the left
  scale [mm or deg]; the end-face wrench (filtered, at the face) and the injected wrench
  (dashed) on the right scale [N or N*m]. A pinned response ("Pin as
  reference") is drawn faintly, aligned so its step coincides with the newest step.

The x data is a fixed "seconds ago" grid with an explicit range, as in app/console/plots.py
(an automatic x-scale goes blank after a tab switch). The axis shown follows what the operator
tunes or pushes (:func:`followed_axis`), or the strip's own axis chooser.
"""

from __future__ import annotations

import math

import numpy as np

from app.console.plots import History
from app.console.specs import AXES
from app.upper.messages import Command

_MM, _DEG = 1000.0, 180.0 / math.pi
_SI_TO_SHOWN = np.array([_MM, _MM, _MM, _DEG, _DEG, _DEG])  # m, rad -> mm, deg
_KD_TO_SHOWN = np.array([1 / _MM] * 3 + [1 / _DEG] * 3)  # N*s^g/m -> N*s^g/mm, per deg
# the columns of a strip row: six each
FIELDS = ("alpha", "damping", "x_e", "face_offset", "wrench_face", "wrench_injected")
_GAIN_ARGS = ("M_D", "K_Dc", "K_Pc", "force_scale")


def units(axis: int) -> tuple[str, str, str]:
    """(offset unit, wrench unit, damping unit) shown for ``axis`` (0-2: X-Z, 3-5: RX-RZ)."""
    if axis < 3:
        return "mm", "N", "N*s^g/mm"
    return "deg", "N*m", "N*m*s^g/deg"


def strip_row(snap) -> np.ndarray:
    """The strip's channels of ``snap`` (all six axes), in the shown units."""
    # the face's actual offset from the planned trajectory: (face - compliant reference) + x_e,
    # the Snapshot's planned_face_pose being the compliant reference x_c = plan (+) x_e
    # (exact for translation, to first order for the small rotations of a step)
    face = (
        np.asarray(snap.face_pose, float)
        - np.asarray(snap.planned_face_pose, float)
        + np.asarray(snap.x_e, float)
    )
    return np.concatenate(
        [
            np.asarray(snap.alpha, float),
            np.asarray(snap.damping, float) * _KD_TO_SHOWN,
            np.asarray(snap.x_e, float) * _SI_TO_SHOWN,
            face * _SI_TO_SHOWN,
            np.asarray(snap.wrench_face, float),
            np.asarray(snap.wrench_injected, float),
        ]
    )


def followed_axis(command: Command, current: dict) -> int | None:
    """The axis the operator works on with ``command`` (None: no single axis).

    An injection or a drag: the largest component of its wrench, forces against torques in
    the paper's ratio of units (1 N*m to 10 N). A per-axis gain: the component that changed
    against ``current`` (the console's current parameter values)."""
    if command.kind in ("inject", "drag"):
        w = np.abs(np.asarray(command.get("wrench", (0.0,) * 6), float))
        if w.shape != (6,) or not np.all(np.isfinite(w)) or not w.any():
            return None
        return int(np.argmax(w * np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0])))
    if command.kind == "admittance":
        for arg in _GAIN_ARGS:
            new = command.get(arg)
            old = current.get(f"admittance.{arg}")
            if new is None or old is None or len(new) != 6 or len(old) != 6:
                continue
            changed = [k for k in range(6) if not math.isclose(new[k], old[k])]
            if len(changed) == 1:
                return changed[0]
    return None


class LiveStrip:
    """The two strip charts; ``sample(snap)`` each console frame, ``refresh()`` at 10 Hz."""

    def __init__(self, gui, *, window: float = 10.0, points: int = 201, capacity: int = 1000):
        from viser import uplot

        self._uplot = uplot
        self.window = window
        self.ago = np.linspace(-window, 0.0, points)
        self.history = History(capacity, 6 * len(FIELDS))
        self.axis = 0
        self.pinned: tuple[np.ndarray, np.ndarray, str] | None = None  # (t - t_step, x_e, label)
        self.step_t: float | None = None  # sim time of the newest step [s]
        x = {"x": uplot.Scale(time=False, auto=False, range=(-window, 0.0))}
        zeros = np.zeros(points)
        self.alpha_chart = gui.add_uplot(
            (self.ago.copy(), zeros, zeros),
            self._alpha_series(),
            title=self._alpha_title(),
            scales={**x, "y": uplot.Scale(auto=False, range=(0.0, 1.05)), "kd": uplot.Scale()},
            axes=(uplot.Axis(), uplot.Axis(scale="y"), uplot.Axis(scale="kd", side=1)),
            aspect=3.4,
            legend=uplot.Legend(show=True),
        )
        self.offset_chart = gui.add_uplot(
            (self.ago.copy(), *(zeros,) * 5),
            self._offset_series(),
            title=self._offset_title(),
            scales={**x, "y": uplot.Scale(), "f": uplot.Scale()},
            axes=(uplot.Axis(), uplot.Axis(scale="y"), uplot.Axis(scale="f", side=1)),
            aspect=2.6,
            legend=uplot.Legend(show=True),
        )

    # -- labels ----------------------------------------------------------------------------
    def _alpha_title(self) -> str:
        return f"{AXES[self.axis]}: alpha [-] / K_D [{units(self.axis)[2]}] (right)"

    def _offset_title(self) -> str:
        off, f, _ = units(self.axis)
        return f"{AXES[self.axis]}: x_e, face offset (dashed) [{off}] / wrench [{f}] (right)"

    def _alpha_series(self) -> tuple:
        s = self._uplot.Series
        return (
            s(label="s ago"),
            s(label="alpha", stroke="#e6194b", width=1.5, scale="y"),
            s(label="K_D", stroke="#4363d8", width=1.5, scale="kd"),
        )

    def _offset_series(self) -> tuple:
        s = self._uplot.Series
        pin = self.pinned[2] if self.pinned is not None else "pinned x_e"
        return (
            s(label="s ago"),
            s(label="x_e", stroke="#3cb44b", width=1.5, scale="y"),
            s(label="face", stroke="#911eb4", width=1.0, scale="y", dash=(4.0, 3.0)),
            s(label="wrench", stroke="#f58231", width=1.5, scale="f"),
            s(label="injected", stroke="#808080", width=1.0, scale="f", dash=(4.0, 3.0)),
            s(
                label=pin,
                stroke="rgba(60,180,75,0.3)",
                width=3.0,
                scale="y",
                show=self.pinned is not None,
            ),
        )

    # -- state -----------------------------------------------------------------------------
    def set_axis(self, axis: int) -> None:
        """Show ``axis`` (0..5); relabels both charts."""
        if not isinstance(axis, int) or not 0 <= axis < 6:
            raise ValueError(f"axis must be an integer in 0..5, got {axis!r}")
        if axis == self.axis:
            return
        self.axis = axis
        self.alpha_chart.title = self._alpha_title()
        self.offset_chart.title = self._offset_title()

    def sample(self, snap) -> bool:
        """Append ``snap`` if its sim time advanced; a reset clears the history."""
        t = float(snap.t)
        if not math.isfinite(t):
            return False
        if t < self.history.last_t:
            self.history.clear()
            self.step_t = None
        elif t == self.history.last_t:
            return False
        self.history.append(t, strip_row(snap))
        return True

    def pin(self, t_step: float, label: str) -> bool:
        """Keep x_e of the chosen axis from ``t_step`` [s] on as the faint reference."""
        t, rows = self.history.ordered()
        keep = t >= t_step
        if keep.sum() < 2:
            return False
        col = 6 * FIELDS.index("x_e") + self.axis
        self.pinned = (t[keep] - t_step, rows[keep, col].copy(), label)
        self.offset_chart.series = self._offset_series()
        return True

    def unpin(self) -> None:
        self.pinned = None
        self.offset_chart.series = self._offset_series()

    # -- output ----------------------------------------------------------------------------
    def data(self) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
        """The two charts' data tuples (x = seconds ago, then their series)."""
        grid = self.history.resample(self.ago)
        k = self.axis

        def col(field: str) -> np.ndarray:
            return grid[:, 6 * FIELDS.index(field) + k]

        # no NaN (uPlot's auto range would go blank): unpinned, a hidden copy of x_e; pinned,
        # the reference held at its ends outside its own span
        pinned = col("x_e")
        if self.pinned is not None and self.step_t is not None and self.history.count:
            rel, y, _ = self.pinned
            since = self.history.last_t + self.ago - self.step_t  # time since the newest step
            pinned = np.interp(since, rel, y)
        alpha = (self.ago, col("alpha"), col("damping"))
        offset = (
            self.ago,
            col("x_e"),
            col("face_offset"),
            col("wrench_face"),
            col("wrench_injected"),
            pinned,
        )
        return alpha, offset

    def refresh(self) -> None:
        alpha, offset = self.data()
        self.alpha_chart.data = alpha
        self.offset_chart.data = offset
