"""The boundary between the upper computer (app/upper/loop.py) and its lower computer.

Once per control period the upper computer sends a :class:`LegCommand` (leg references for
the period and a mode) and gets a :class:`Measured` back; it never sees more of the lower
computer than this. A :class:`LowerComputer` is the embedded simulation
(app/lower/embedded.py: the plant, sensor, contact, output gate and leg servo in process) or
a lower computer across the UDP link (app/link/). Everything is SI; leg quantities are (6,)
float64 arrays, read-only.

Per period (``n_sub`` substeps of the lower computer's own rate, 1 kHz here)::

    m = lower.measure()                     # the newest measurement: legs, raw wrench, pose
    ... sensing -> FVDAC -> reference -> LegCommand ...
    m = lower.period(command, injected)     # run the period, measured at its end

A lower computer checks every command itself (its output gate: stroke, speed, force, finite
numbers); a violation latches a fault name in ``Measured.faults`` and it holds by itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

MODES = ("run", "hold", "estop")
DRIVE_STATES = ("init", "run", "hold", "estop")
LINK_KINDS = ("embedded", "udp")
_LEG_FIELDS = ("length_ref", "rate_ref", "accel_ref")
_F64, _SHAPE6 = np.dtype(np.float64), (6,)


class LowerError(ValueError):
    """A request the lower computer refuses (a bad command or setting, a reset of a real
    robot, arming while E-stopped): nothing changed."""


def _vec(name: str, value, shape=(6,)) -> np.ndarray:
    """``value`` as a read-only float64 array of ``shape`` (no copy when it already is one).
    Finiteness is not checked here: non-finite references are the lower computer's output
    gate's to refuse (fault ``gate_non_finite``), as a drive's own checks would."""
    if type(value) is not np.ndarray or value.dtype != np.float64:
        try:
            value = np.array(value, dtype=float)
        except (TypeError, ValueError, OverflowError) as exc:
            raise LowerError(f"{name} must be numbers of shape {shape}, got {value!r}") from exc
    if value.shape != shape:
        raise LowerError(f"{name} must have shape {shape}, got {value.shape}")
    if value.flags.writeable:
        value = value.copy()
        value.setflags(write=False)
    return value


def _kept(value) -> bool:
    return (
        type(value) is np.ndarray
        and value.dtype == _F64
        and value.shape == _SHAPE6
        and not value.flags.writeable
    )


@dataclass(frozen=True, eq=False)
class LegCommand:
    """The upper computer's references for one control period.

    ``length_ref`` [m], ``rate_ref`` [m/s], ``accel_ref`` [m/s^2] per leg at the period's
    start (the lower computer extrapolates them to second order over its substeps);
    ``mode``: "run" (follow the references), "hold" (hold the measured legs, references
    ignored, until re-armed) or "estop" (latched E-stop: hold the measured legs until
    :meth:`LowerComputer.clear`). Stored as read-only float64 arrays.
    """

    length_ref: np.ndarray
    rate_ref: np.ndarray
    accel_ref: np.ndarray
    mode: str = "run"

    def __post_init__(self) -> None:
        if not (  # read-only float64 (6,) arrays are kept as they are (the loop's, per tick)
            _kept(self.length_ref) and _kept(self.rate_ref) and _kept(self.accel_ref)
        ):
            for name in _LEG_FIELDS:
                object.__setattr__(self, name, _vec(name, getattr(self, name)))
        if self.mode not in MODES:
            raise LowerError(f"mode must be one of {MODES}, got {self.mode!r}")

    @property
    def estop(self) -> bool:
        """Whether this command asks for the E-stop."""
        return self.mode == "estop"


class SimTelemetry(NamedTuple):
    """What only a simulated lower computer knows (None over a real link). World axes, SI.
    Immutable (a NamedTuple, as app.upper.loop_config.TickRecord: built every period).

    contact_wrench: (6,) contact wrench on the movable segment at its end face of the last
        substep [N, N*m]; contact: that substep's robot.contact.ContactResult (None when no
        substep ran); phase: robot.docking_state.DockingPhase after the period;
    leg_forces: (6,) leg forces of the last substep [N]; sliding: (6,) ARSMC's sliding
        variable s [m/s] (the last one computed); inertia_estimate: (6,) ARSMC's Mhat [kg];
    inertia_true: (6,) diagonal of the plant's own leg-space mass matrix [kg] (NaN if the
        plant diverged).
    """

    contact_wrench: np.ndarray
    contact: Any
    phase: Any
    leg_forces: np.ndarray
    sliding: np.ndarray
    inertia_estimate: np.ndarray
    inertia_true: np.ndarray


class Measured(NamedTuple):
    """One measurement of the lower computer, at its ``time`` [s]. Immutable (a NamedTuple,
    as app.upper.loop_config.TickRecord: built every period, ~0.4 us against ~1.6 us for a frozen
    dataclass); its arrays are read-only.

    leg_lengths [m], leg_rates [m/s]: (6,) measured legs;
    wrench_raw: (6,) the six-axis sensor's raw wrench in sensor axes [N, N*m], as sampled
        (bias, noise, the load's gravity and inertia inside), and its ``wrench_sample``
        number (the sensor's sequence number: the sensing pipeline's stamp);
    wrench_saturated: whether that sample is at the sensor's measuring range;
    p (3,) [m], R (3, 3): the platform pose the legs give in the world (exact from the
        embedded plant; forward kinematics of the measured legs over a real link);
    drive: the lower computer's state, one of DRIVE_STATES;
    faults: its latched fault names in the order they latched (the output gate's
        "gate_*", "leg_*", "state_non_finite", and "plant_diverged", "command_rejected");
        cleared by :meth:`LowerComputer.clear` or a reset;
    sim: :class:`SimTelemetry` of a simulated lower computer, None over a real link.
    """

    time: float
    leg_lengths: np.ndarray
    leg_rates: np.ndarray
    wrench_raw: np.ndarray
    wrench_sample: int
    wrench_saturated: bool
    p: np.ndarray
    R: np.ndarray
    drive: str
    faults: tuple[str, ...]
    sim: SimTelemetry | None = None


@dataclass(frozen=True)
class LinkStatus:
    """How the link to the lower computer is doing (the console and summary.json show it).

    kind: "embedded" or "udp"; peer: the lower computer's address ("" when embedded);
    rtt_p50_ms, rtt_p99_ms: round-trip time percentiles [ms] (0 when embedded);
    sent, received: datagrams; late: late or missing periods; holds: holds entered by the
    link's rules; dropped: (reason, count) pairs of datagrams dropped; fault: the latched link
    fault name (the loop latches it as ``link_<fault>``), None when none; lost: States that
    never arrived (gaps in the lower computer's sequence numbers; the console's loss).
    """

    kind: str = "embedded"
    peer: str = ""
    rtt_p50_ms: float = 0.0
    rtt_p99_ms: float = 0.0
    sent: int = 0
    received: int = 0
    late: int = 0
    lost: int = 0
    holds: int = 0
    dropped: tuple[tuple[str, int], ...] = ()
    fault: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in LINK_KINDS:
            raise LowerError(f"kind must be one of {LINK_KINDS}, got {self.kind!r}")
        for name in ("rtt_p50_ms", "rtt_p99_ms"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise LowerError(f"{name} must be a finite number >= 0, got {value!r}")
        for name in ("sent", "received", "late", "holds", "lost"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                raise LowerError(f"{name} must be an integer >= 0, got {value!r}")


class LowerComputer(Protocol):
    """A lower computer as the upper computer sees it."""

    n_sub: int  # substeps per control period [-]

    def measure(self) -> Measured:
        """The newest measurement (the embedded one: of the plant now)."""

    def period(self, command: LegCommand, injected: np.ndarray | None) -> Measured:
        """Run one control period on ``command``; measured at its end. ``injected``: (n_sub,
        6) the wrench injected at the end face at each substep [N, N*m] (simulation only;
        None: none, and ignored by a real lower computer)."""

    def configure(
        self,
        motion: str | None = None,
        arsmc=None,
        inverse_dynamics=None,
        position=None,
    ) -> None:
        """The servo's settings from the next period: ``motion`` ("arsmc",
        "inverse-dynamics", "position"; a switch blends the two controllers' forces over
        0.2 s), control.arsmc.ArsmcParams, control.inverse_dynamics.InverseDynamicsParams,
        control.position_servo.PositionServoParams. Raises LowerError, nothing changed."""

    def reset(self, p: np.ndarray, R: np.ndarray) -> None:
        """Simulation only: put the robot at rest with its platform at (p [m], R), fresh
        sensor, servo, faults and drive state "run". A real lower computer raises
        LowerError (of its link's own type)."""

    def arm(self) -> None:
        """Leave "hold" for "run" (raises LowerError while E-stopped: :meth:`clear` first)."""

    def clear(self) -> None:
        """Release a latched E-stop and the latched faults into "hold", the servo restarted
        from the measured legs (its integrators and estimates fresh)."""

    def status(self) -> LinkStatus:
        """The link's counts and fault (kind "embedded" and zero counts in process)."""


__all__ = [
    "DRIVE_STATES",
    "LINK_KINDS",
    "MODES",
    "LegCommand",
    "LinkStatus",
    "LowerComputer",
    "LowerError",
    "Measured",
    "SimTelemetry",
]
