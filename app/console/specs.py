"""What the operator may set, in the paper's units, and how a browser value is checked.

viser does not clamp client values to a control's min/max, and a crafted client can send
anything the widget's type cast accepts (NaN, inf, 1e300). Every value is therefore parsed
here, on the server, before it becomes a :class:`~app.upper.messages.Command`; a refused value
raises :class:`ConsoleInputError` and changes nothing.

Units shown (and carried by the commands): N, mm, s for translation; N*m, deg, s for rotation
(DESIGN.md section 4). ``Snapshot.params`` reports the runtime's values under the keys
``"<kind>.<arg>"`` (e.g. ``"admittance.beta"``) in the same units and types as the command
args: per-axis values as 6-tuples [X, Y, Z, RX, RY, RZ], the compliance mask as 6 bools.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from app.upper.messages import SCENARIOS, Command

ALPHA_FORMS = ("paper", "normalised")
ORDERS = ("fractional", "integer")
DAMPINGS = ("variable", "fixed")
MOTIONS = ("arsmc", "inverse-dynamics")
AXES = ("X", "Y", "Z", "RX", "RY", "RZ")


class ConsoleInputError(ValueError):
    """A value from a browser control is refused (wrong type, not finite, out of range)."""


@dataclass(frozen=True)
class Interval:
    """A range of accepted numbers; open ends exclude the bound. ``integer`` wants an int."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False

    def text(self) -> str:
        return (
            f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"
        )

    def parse(self, name: str, value) -> float:
        """``value`` as a float (or int) inside the interval, else ConsoleInputError."""
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise ConsoleInputError(f"{name} must be a number, got {value!r}")
        x = float(value)
        if not math.isfinite(x):
            raise ConsoleInputError(f"{name} must be finite, got {value!r}")
        if self.integer and x != round(x):
            raise ConsoleInputError(f"{name} must be a whole number, got {value!r}")
        below = x <= self.lo if self.lo_open else x < self.lo
        above = x >= self.hi if self.hi_open else x > self.hi
        if below or above:
            raise ConsoleInputError(f"{name} = {x:g} is outside {self.text()}")
        return round(x) if self.integer else x


def parse_vector(name: str, value, size: int, intervals: tuple[Interval, ...]) -> tuple:
    """A sequence of ``size`` numbers, component k inside ``intervals[k]``."""
    if isinstance(value, str | bytes) or not hasattr(value, "__len__"):
        raise ConsoleInputError(f"{name} must be {size} numbers, got {value!r}")
    if len(value) != size:
        raise ConsoleInputError(f"{name} must have {size} components, got {len(value)}")
    return tuple(
        iv.parse(f"{name}[{k}]", v) for k, (v, iv) in enumerate(zip(value, intervals, strict=True))
    )


def parse_choice(name: str, value, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ConsoleInputError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
    return value


def parse_bools(name: str, value, size: int) -> tuple[bool, ...]:
    if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != size:
        raise ConsoleInputError(f"{name} must be {size} booleans, got {value!r}")
    if not all(isinstance(v, bool | np.bool_) for v in value):
        raise ConsoleInputError(f"{name} must be {size} booleans, got {value!r}")
    return tuple(bool(v) for v in value)


@dataclass(frozen=True)
class ParamSpec:
    """One runtime parameter the operator tunes.

    ``shape`` is ``"scalar"`` (``interval``), ``"axes"`` (a 6-tuple: ``interval`` for X, Y, Z
    in ``unit``, ``interval_rot`` for RX, RY, RZ in ``unit_rot``), ``"choice"``, ``"bool"`` or
    ``"mask"`` (6 bools). ``bundle`` names sibling args of the same command kind that are sent
    along (the ``controllers`` command carries all three choices).
    """

    kind: str
    arg: str
    label: str
    shape: str
    default: object
    unit: str = ""
    interval: Interval | None = None
    unit_rot: str = ""
    interval_rot: Interval | None = None
    choices: tuple[str, ...] = ()
    step: float = 0.01
    widget: str = "number"
    hint: str = ""
    bundle: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        return f"{self.kind}.{self.arg}"

    def parse(self, value):
        """The canonical value (float, 6-tuple, str, bool) of ``value``, else ConsoleInputError."""
        name = self.label
        if self.shape == "scalar":
            return self.interval.parse(name, value)
        if self.shape == "axes":
            ivs = (self.interval,) * 3 + (self.interval_rot,) * 3
            return parse_vector(name, value, 6, ivs)
        if self.shape == "choice":
            return parse_choice(name, value, self.choices)
        if self.shape == "bool":
            if not isinstance(value, bool | np.bool_):
                raise ConsoleInputError(f"{name} must be true or false, got {value!r}")
            return bool(value)
        if self.shape == "mask":
            return parse_bools(name, value, 6)
        raise ConsoleInputError(f"unknown parameter shape {self.shape!r}")

    def command(self, value, current: Mapping[str, object], client: str | None) -> Command:
        """The command setting this parameter to the (parsed) ``value``."""
        args = {self.arg: value}
        for sibling in self.bundle:
            args[sibling] = current[f"{self.kind}.{sibling}"]
        return Command.make(self.kind, client=client, **args)


def _pos(hi: float, hi_open: bool = False) -> Interval:
    return Interval(0.0, hi, lo_open=True, hi_open=hi_open)


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("scenario", "name", "scenario", "choice", "hold", choices=SCENARIOS),
    ParamSpec(
        "controllers",
        "order",
        "admittance order",
        "choice",
        "fractional",
        choices=ORDERS,
        bundle=("damping", "motion"),
    ),
    ParamSpec(
        "controllers",
        "damping",
        "damping law",
        "choice",
        "variable",
        choices=DAMPINGS,
        bundle=("order", "motion"),
    ),
    ParamSpec(
        "controllers",
        "motion",
        "motion control",
        "choice",
        "arsmc",
        choices=MOTIONS,
        bundle=("order", "damping"),
    ),
    ParamSpec(
        "admittance",
        "M_D",
        "M_D",
        "axes",
        (5.0, 5.0, 5.0, 0.6, 0.6, 0.6),
        unit="N*s^2/mm",
        interval=_pos(1000.0),
        unit_rot="N*m*s^2/deg",
        interval_rot=_pos(1000.0),
        step=0.1,
        hint="desired inertia",
    ),
    ParamSpec(
        "admittance",
        "K_Dc",
        "K_Dc",
        "axes",
        (5.0, 5.0, 5.0, 10.0, 10.0, 10.0),
        unit="N*s^g/mm",
        interval=Interval(0.0, 1000.0),
        unit_rot="N*m*s^g/deg",
        interval_rot=Interval(0.0, 1000.0),
        step=0.1,
        hint="fixed damping; K_D(alpha) = (1 - alpha) K_Dc",
    ),
    ParamSpec(
        "admittance",
        "K_Pc",
        "K_Pc",
        "axes",
        (8.0,) * 6,
        unit="N/mm",
        interval=Interval(0.0, 1000.0),
        unit_rot="N*m/deg",
        interval_rot=Interval(0.0, 1000.0),
        step=0.1,
        hint="stiffness",
    ),
    ParamSpec(
        "admittance",
        "beta",
        "beta (inertia order)",
        "scalar",
        1.2,
        interval=Interval(1.0, 2.0, lo_open=True, hi_open=True),
        widget="slider",
        hint="fractional order of the inertia term, 1 < beta < 2",
    ),
    ParamSpec(
        "admittance",
        "gamma",
        "gamma (damping order)",
        "scalar",
        0.9,
        interval=Interval(0.0, 1.0, lo_open=True, hi_open=True),
        widget="slider",
        hint="fractional order of the damping term, 0 < gamma < 1",
    ),
    ParamSpec(
        "admittance",
        "alpha_form",
        "alpha form",
        "choice",
        "paper",
        choices=ALPHA_FORMS,
        hint="paper: tanh(Q^T Q) (Eq. 9); normalised: per axis, tanh((Q_i / f_i)^2)",
    ),
    ParamSpec(
        "admittance",
        "force_scale",
        "force scale",
        "axes",
        (20.0, 20.0, 20.0, 2.0, 2.0, 2.0),
        unit="N",
        interval=_pos(1000.0),
        unit_rot="N*m",
        interval_rot=_pos(1000.0),
        step=0.5,
        hint="per-axis wrench scale of the normalised alpha form",
    ),
    ParamSpec(
        "admittance",
        "mask",
        "compliant axes",
        "mask",
        (True, False, True, True, True, True),
        hint="axes that follow the wrench; the docking axis Y is held stiff by default",
    ),
    ParamSpec(
        "arsmc",
        "c",
        "c (surface slope)",
        "scalar",
        20.0,
        unit="1/s",
        interval=_pos(1000.0),
        step=1.0,
    ),
    ParamSpec(
        "arsmc",
        "eta",
        "eta (robust gain)",
        "scalar",
        5.0,
        unit="N",
        interval=_pos(1000.0),
        step=0.5,
    ),
    ParamSpec(
        "arsmc",
        "k",
        "k (reaching gain)",
        "scalar",
        2.0,
        unit="N/(mm/s)",
        interval=_pos(100.0),
        step=0.1,
    ),
    ParamSpec(
        "arsmc",
        "upsilon",
        "Upsilon (adaptation gain)",
        "scalar",
        0.5,
        unit="kg*s^2/mm^2",
        interval=_pos(1e5),
        step=0.05,
        hint="inertia adaptation gain (not the fractional order gamma)",
    ),
    ParamSpec(
        "arsmc",
        "a",
        "a (sigmoid slope)",
        "scalar",
        10.0,
        unit="1/(mm/s)",
        interval=_pos(1000.0),
        step=0.5,
    ),
    ParamSpec(
        "arsmc", "m_min", "inertia min", "scalar", 1.0, unit="kg", interval=_pos(1000.0), step=0.5
    ),
    ParamSpec(
        "arsmc", "m_max", "inertia max", "scalar", 200.0, unit="kg", interval=_pos(1000.0), step=0.5
    ),
    ParamSpec(
        "arsmc",
        "dead_zone",
        "adaptation dead zone",
        "scalar",
        1.5,
        unit="mm/s",
        interval=Interval(0.0, 100.0),
        step=0.1,
        hint="|s| inside it leaves the inertia estimate as it is (noise, not inertia error)",
    ),
    ParamSpec(
        "filter",
        "cutoff_hz",
        "filter cutoff",
        "scalar",
        10.0,
        unit="Hz",
        # the loop's filter is singular below ~1e-7 Hz (its steady state cannot be solved):
        # the range is the slider's own, every value of which the loop runs
        interval=Interval(0.5, 99.5),
        widget="slider",
        step=0.5,
        hint="Butterworth low-pass; below half the 200 Hz tick rate",
    ),
    ParamSpec("gravity_compensation", "enabled", "gravity compensation", "bool", True),
)
PARAM_BY_KEY: dict[str, ParamSpec] = {p.key: p for p in PARAMS}

# Console-side controls that are no runtime parameter (never sent as a command): declared here
# like the parameters, so whatever checks a client's message knows their type and range.
STRIP_AXIS = ParamSpec(
    "strip",
    "axis",
    "strip axis",
    "choice",
    "X",
    choices=AXES,
    hint="the axis the live strip shows; follows the gain or wrench you change",
)
VIEW_SPECS: tuple[ParamSpec, ...] = (STRIP_AXIS,)


def check_relations(key: str, value, current: Mapping[str, object]) -> None:
    """Cross-parameter rules (the inertia bounds must stay ordered)."""
    if key == "arsmc.m_min" and not value < float(current["arsmc.m_max"]):
        raise ConsoleInputError(
            f"inertia min {value:g} must stay below max {current['arsmc.m_max']}"
        )
    if key == "arsmc.m_max" and not value > float(current["arsmc.m_min"]):
        raise ConsoleInputError(
            f"inertia max {value:g} must stay above min {current['arsmc.m_min']}"
        )


def normalise_param(value):
    """A runtime-reported value in the console's canonical types (tuples, floats, bools)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return tuple(normalise_param(v) for v in value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer | np.floating):
        return float(value)
    return value


def same_value(a, b) -> bool:
    """Equal up to float round-off (the runtime may convert to SI and back)."""
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, bool) or isinstance(b, bool):
        return a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def params_view(snapshot) -> dict[str, object]:
    """The runtime's parameters from a Snapshot, keyed ``"<kind>.<arg>"``.

    Bare keys (``"beta"``) are accepted for parameters whose arg name is unique.
    """
    raw = {str(k): normalise_param(v) for k, v in snapshot.params}
    out = {"scenario.name": snapshot.scenario}
    unique = {}
    for spec in PARAMS:
        unique.setdefault(spec.arg, []).append(spec.key)
    for key, value in raw.items():
        if key in PARAM_BY_KEY:
            out[key] = value
        elif len(unique.get(key, ())) == 1:
            out.setdefault(unique[key][0], value)
    return out


@dataclass(frozen=True)
class DragSpring:
    """Virtual spring of the hand-drag handle (paper units), capped to the injection limits.

    Attributes:
        k_force: translational stiffness [N/mm].
        k_torque: rotational stiffness [N*m/deg].
        max_force: cap of the pull's force magnitude [N].
        max_torque: cap of the pull's torque magnitude [N*m].
    """

    k_force: float = 2.0
    k_torque: float = 0.2
    max_force: float = 150.0
    max_torque: float = 15.0

    def __post_init__(self) -> None:
        for name in ("k_force", "k_torque", "max_force", "max_torque"):
            _pos(math.inf).parse(name, getattr(self, name))

    def pull(self, p_handle, R_handle, p_face, R_face) -> tuple[float, ...]:
        """Wrench [N, N*m] (world axes, at the face) pulling the face toward the handle."""
        from scipy.spatial.transform import Rotation

        d = (np.asarray(p_handle, float) - np.asarray(p_face, float)) * 1000.0  # [mm]
        rot = Rotation.from_matrix(np.asarray(R_handle) @ np.asarray(R_face).T).as_rotvec()
        force = self.k_force * d
        torque = self.k_torque * np.degrees(rot)
        for vec, cap in ((force, self.max_force), (torque, self.max_torque)):
            norm = float(np.linalg.norm(vec))
            if norm > cap:
                vec *= cap / norm
        return tuple(float(v) for v in np.concatenate([force, torque]))
