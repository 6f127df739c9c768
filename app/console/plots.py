"""Live uPlot charts of the loop: a fixed window of the last ``window`` seconds of sim time.

The x data is a fixed "seconds ago" grid (-window .. 0) with an explicit x range: an uPlot
with an automatic x-scale goes blank after a browser tab switch (DESIGN.md section 6). Each
console frame appends the newest snapshot to a ring buffer of channels; :meth:`LivePlots.refresh`
resamples every channel onto the grid and assigns each chart's whole ``data`` tuple (the only
update path that viser ships efficiently). A reset of the runtime (sim time going backwards)
clears the history. While the loop is paused the charts stand still.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.console.specs import AXES

COLORS = ("#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4")
LEGS = tuple(f"L{i + 1}" for i in range(6))
_MM = 1000.0
_DEG = 180.0 / math.pi
_AXIS_UNIT = np.array([_MM, _MM, _MM, _DEG, _DEG, _DEG])  # SI -> mm / deg per axis


@dataclass(frozen=True)
class Channel:
    """Six numbers of a snapshot (``field``), times ``scale``, as six series."""

    field: str
    labels: tuple[str, ...]
    scale: object = 1.0  # float or (6,) array
    dash: bool = False


@dataclass(frozen=True)
class Chart:
    title: str
    channels: tuple[Channel, ...]
    y_range: tuple[float, float] | None = None


CHARTS: tuple[Chart, ...] = (
    Chart("alpha [-]", (Channel("alpha", AXES),), y_range=(0.0, 1.05)),
    Chart(
        "damping K_D(alpha) [N*s^g/mm, N*m*s^g/deg]",
        (Channel("damping", AXES, scale=(1 / _MM,) * 3 + (1 / _DEG,) * 3),),
    ),
    Chart(
        "end-face force raw (dashed) / filtered [N]",
        (
            Channel("wrench_raw", tuple(f"{a} raw" for a in AXES), dash=True),
            Channel("wrench_filtered", AXES),
        ),
    ),
    Chart("compliant offset x_e [mm, deg]", (Channel("x_e", AXES, scale=_AXIS_UNIT),)),
    Chart("tracking error [mm]", (Channel("tracking_error", LEGS, scale=_MM),)),
    Chart("sliding variable s [mm/s]", (Channel("sliding", LEGS, scale=_MM),)),
    Chart(
        "inertia estimate / true (dashed) [kg]",
        (
            Channel("inertia_estimate", LEGS),
            Channel("inertia_true", tuple(f"{leg} true" for leg in LEGS), dash=True),
        ),
    ),
    Chart("leg forces [N]", (Channel("leg_forces", LEGS),)),
    Chart("stroke used [%]", (Channel("stroke_usage", LEGS, scale=100.0),), y_range=(-100, 100)),
)


def _chart_series(chart: Chart) -> list[tuple[int, str, str, bool]]:
    """(channel column, label, colour, dashed) per series; the wrench chart shows forces only."""
    out = []
    for channel in chart.channels:
        col0 = _channel_offset(channel.field)
        n = 3 if channel.field.startswith("wrench") else 6
        for i in range(n):
            out.append((col0 + i, channel.labels[i], COLORS[i], channel.dash))
    return out


_FIELDS = tuple(dict.fromkeys(ch.field for chart in CHARTS for ch in chart.channels))
_SCALES = {ch.field: ch.scale for chart in CHARTS for ch in chart.channels}


def _channel_offset(field: str) -> int:
    return 6 * _FIELDS.index(field)


def snapshot_row(snap) -> np.ndarray:
    """All plotted channels of ``snap`` as one row, in the plotted units."""
    row = np.empty(6 * len(_FIELDS))
    for k, field in enumerate(_FIELDS):
        row[6 * k : 6 * k + 6] = np.asarray(getattr(snap, field), dtype=float) * _SCALES[field]
    return row


class History:
    """Ring buffer of (sim time, channel row) samples [s]."""

    def __init__(self, capacity: int, width: int) -> None:
        self.capacity = capacity
        self.t = np.zeros(capacity)
        self.rows = np.zeros((capacity, width))
        self.count = 0
        self.head = 0

    def clear(self) -> None:
        self.count = self.head = 0

    @property
    def last_t(self) -> float:
        return float(self.t[self.head - 1]) if self.count else -math.inf

    def append(self, t: float, row: np.ndarray) -> None:
        self.t[self.head] = t
        self.rows[self.head] = row
        self.head = (self.head + 1) % self.capacity
        self.count = min(self.count + 1, self.capacity)

    def ordered(self) -> tuple[np.ndarray, np.ndarray]:
        if self.count < self.capacity:
            return self.t[: self.count], self.rows[: self.count]
        idx = np.r_[self.head : self.capacity, 0 : self.head]
        return self.t[idx], self.rows[idx]

    def resample(self, ago: np.ndarray) -> np.ndarray:
        """Channels at times ``newest + ago`` (ago <= 0), shape (len(ago), width).

        Before the first sample the first value is held (no NaN: uPlot's auto y-range
        would go blank on it); with no samples at all, zeros.
        """
        t, rows = self.ordered()
        out = np.zeros((len(ago), rows.shape[1]))
        if len(t) == 0:
            return out
        query = t[-1] + ago
        finite = np.isfinite(rows)
        for j in range(rows.shape[1]):
            ok = finite[:, j]
            if ok.any():
                out[:, j] = np.interp(query, t[ok], rows[ok, j])
        return out


class LivePlots:
    """The uPlot charts; ``sample(snap)`` each console frame, ``refresh()`` at 10-30 Hz."""

    def __init__(
        self,
        gui,
        *,
        window: float = 10.0,
        points: int = 201,
        capacity: int = 1000,
        folder: Callable | None = None,
    ) -> None:
        from viser import uplot

        self.window = window
        self.ago = np.linspace(-window, 0.0, points)
        self.history = History(capacity, 6 * len(_FIELDS))
        self.handles = []
        self._series = []
        for chart in CHARTS:
            series = _chart_series(chart)
            spec = [uplot.Series(label="s ago")]
            for _, label, color, dashed in series:
                s = uplot.Series(label=label, stroke=color, width=1.0 if dashed else 1.5)
                if dashed:
                    s["dash"] = (4.0, 3.0)
                spec.append(s)
            scales = {"x": uplot.Scale(time=False, auto=False, range=(-window, 0.0))}
            if chart.y_range is not None:
                scales["y"] = uplot.Scale(auto=False, range=chart.y_range)
            data = (self.ago.copy(), *tuple(np.zeros(points) for _ in series))
            self.handles.append(
                gui.add_uplot(
                    data,
                    tuple(spec),
                    title=chart.title,
                    scales=scales,
                    aspect=2.0,
                    legend=uplot.Legend(show=True),
                )
            )
            self._series.append([col for col, *_ in series])

    def sample(self, snap) -> bool:
        """Append ``snap`` if its sim time advanced; clears on a reset. True if appended."""
        t = float(snap.t)
        if not math.isfinite(t):
            return False
        if t < self.history.last_t:
            self.history.clear()
        elif t == self.history.last_t:
            return False
        self.history.append(t, snapshot_row(snap))
        return True

    def data(self) -> list[tuple[np.ndarray, ...]]:
        """Each chart's data tuple (x = seconds ago, then its series)."""
        grid = self.history.resample(self.ago)
        return [(self.ago, *tuple(grid[:, c] for c in cols)) for cols in self._series]

    def refresh(self) -> None:
        for handle, data in zip(self.handles, self.data(), strict=True):
            handle.data = data
