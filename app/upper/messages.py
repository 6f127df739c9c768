"""What crosses the boundary of the runtime loop: commands in, snapshots out.

The loop (app/upper/runtime.py) owns the plant and every controller state. Anything else (the viser
console callbacks, a test, a headless experiment) only builds :class:`Command` values and
submits them; the loop validates and applies them at the next tick boundary, and publishes an
immutable :class:`Snapshot` after each tick. Both are plain frozen dataclasses of tuples and
floats so they can be pickled to a separate process (the console's default).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from app.lower.interface import LinkStatus

Vec6 = tuple[float, float, float, float, float, float]
ZERO6: Vec6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

SCENARIOS = ("hold", "response", "tracking", "docking")
RUN_STATES = ("paused", "running", "estop", "fault")
WRENCH_PROFILES = ("hold", "step", "pulse", "ramp")


@dataclass(frozen=True)
class Command:
    """A request to the runtime. ``kind`` names it; ``args`` carries its values.

    Kinds and their args (values in the paper's units where the operator types them, see
    app/console for the units shown):

    - ``run``, ``pause``, ``step`` (``ticks``: int), ``reset``, ``estop``, ``clear_estop``
    - ``scenario`` (``name`` in SCENARIOS)
    - ``controllers`` (``order``: fractional|integer, ``damping``: variable|fixed,
      ``motion``: arsmc|inverse-dynamics)
    - ``admittance`` (any of ``M_D``, ``K_Dc``, ``K_Pc`` (6-tuples), ``beta``, ``gamma``,
      ``alpha_form``, ``force_scale``, ``mask`` (6 bools))
    - ``arsmc`` (any of ``c``, ``eta``, ``k``, ``upsilon``, ``a``, ``m_min``, ``m_max``)
    - ``filter`` (``cutoff_hz``), ``tare``, ``gravity_compensation`` (``enabled``: bool)
    - ``inject`` (``profile`` in WRENCH_PROFILES, ``wrench``: Vec6 [N, N*m], ``duration`` [s])
    - ``release`` (ramp the injected wrench to zero)
    - ``drag`` (``wrench``: Vec6, the virtual-spring pull of a dragged handle; ``active``)
    """

    kind: str
    args: tuple[tuple[str, object], ...] = ()
    client: str | None = None
    holder: str | None = None  # who held the console's control lease when it was sent

    def get(self, name: str, default=None):
        for key, value in self.args:
            if key == name:
                return value
        return default

    @staticmethod
    def make(kind: str, client: str | None = None, **args) -> Command:
        return Command(kind=kind, args=tuple(sorted(args.items())), client=client)


@dataclass(frozen=True)
class Snapshot:
    """The state of the loop after one tick. World axes; SI units unless named otherwise."""

    tick: int = 0
    t: float = 0.0
    heartbeat: int = 0  # the loop owner's cycle count, paused cycles too (app/upper/supervisor.py)
    run_state: str = "paused"
    scenario: str = "hold"
    faults: tuple[str, ...] = ()
    last_refusal: str = ""
    # timing of the loop against the wall clock
    real_time_factor: float = 0.0
    lateness_p50_ms: float = 0.0
    lateness_p99_ms: float = 0.0
    overruns: int = 0
    # robot
    platform_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    platform_quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    face_pose: Vec6 = ZERO6
    planned_face_pose: Vec6 = ZERO6
    leg_lengths: Vec6 = ZERO6
    stroke_usage: Vec6 = ZERO6
    leg_forces: Vec6 = ZERO6
    # sensing and admittance
    wrench_raw: Vec6 = ZERO6
    wrench_filtered: Vec6 = ZERO6
    wrench_face: Vec6 = ZERO6
    wrench_injected: Vec6 = ZERO6
    x_e: Vec6 = ZERO6
    alpha: Vec6 = ZERO6
    damping: Vec6 = ZERO6
    # motion control
    tracking_error: Vec6 = ZERO6
    sliding: Vec6 = ZERO6
    inertia_estimate: Vec6 = ZERO6
    inertia_true: Vec6 = ZERO6  # the plant's own leg-space inertia diagonal [kg]
    # docking
    docking_phase: str = "approach"
    contact_force_max: float = 0.0
    pin_depths: Vec6 = ZERO6
    params: tuple[tuple[str, object], ...] = field(default_factory=tuple)
    # step-response readout (app/upper/step_watch.py): the last closed ones (StepReadout), and
    # (t_step [s], axis) of the response being recorded, or None
    step_readouts: tuple = ()
    step_active: tuple | None = None
    # the loop owner's recording (app/sessions/loop_tap.py): path, duration_s, bytes, dropped
    recording: tuple[tuple[str, object], ...] = ()
    # the loop's lower computer and its link (app/lower/interface.py: LowerComputer.status())
    link: LinkStatus = field(default_factory=LinkStatus)
