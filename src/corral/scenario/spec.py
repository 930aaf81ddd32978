"""The typed scenario: frozen dataclasses, one per section of a scenario file, and
the constants that name what a file may say.

This module knows nothing of TOML or validation; :mod:`.sections` turns plain data
into these objects and back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

DYNAMICS = ("unicycle", "double-integrator")
MOTIONS = ("static", "constant-velocity", "waypoints")
SHAPES = ("circle", "polygon", "offsets", "none")
#: The control laws (the same names as :data:`corral.law.LAWS`, kept here so that
#: reading a scenario needs none of the mathematics).
LAW_NAMES = ("continuous", "discontinuous")
#: Factor applied to the larger c bound when ``c = "auto"`` (equals
#: :data:`corral.design.DEFAULT_C_SAFETY`; a test keeps the two equal).
DEFAULT_C_SAFETY = 1.5
ROBOT_KEYS = (
    "radius",
    "head_offset",
    "mass",
    "inertia",
    "max_speed",
    "max_angular_speed",
    "max_force",
    "max_torque",
)
#: Largest number of plant steps a scenario may ask for.
MAX_STEPS = 10**8
#: Largest size of the logged arrays (bytes); ``log_every`` bounds it.
MAX_LOG_BYTES = 4 * 2**30

_IDENTITY_4 = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))


@dataclass(frozen=True)
class ControllerSpec:
    """The ``[controller]`` table."""

    law: str = "continuous"
    c: float | None = None  #: None means "auto"
    c_safety: float = DEFAULT_C_SAFETY
    mu: float = 0.1
    kappa: float = 0.01
    Q: tuple[tuple[float, ...], ...] = _IDENTITY_4
    R: tuple[tuple[float, ...], ...] = ((1.0, 0.0), (0.0, 1.0))


@dataclass(frozen=True)
class RobotSpec:
    """Physical parameters of one follower (SI units); ``None`` limits are off."""

    radius: float = 0.04
    head_offset: float = 0.03
    mass: float = 0.2
    inertia: float = 1.6e-4
    max_speed: float | None = None
    max_angular_speed: float | None = None
    max_force: float | None = None
    max_torque: float | None = None


@dataclass(frozen=True)
class TargetSpec:
    """One ``[[targets]]`` entry."""

    id: str
    position: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)
    motion: str = "static"
    waypoints: tuple[tuple[float, float], ...] = ()
    speed: float | None = None
    max_accel: float | None = None


@dataclass(frozen=True)
class FormationSpec:
    """The ``formation`` of a subgroup."""

    shape: str = "none"
    radius: float = 0.0
    angular_speed: float = 0.0
    rotation: float = 0.0
    offsets: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class SubgroupSpec:
    """One ``[[subgroups]]`` entry."""

    id: str
    targets: tuple[str, ...]
    formation: FormationSpec


@dataclass(frozen=True)
class FollowerSpec:
    """One ``[[followers]]`` entry; ``robot`` is ``[robot]`` with its overrides."""

    id: str
    subgroup: str
    pose: tuple[float, float, float]
    robot: RobotSpec


@dataclass(frozen=True)
class EdgeSpec:
    """One ``[[edges]]`` entry: ``sink`` listens to ``source``."""

    source: str
    sink: str
    weight: float


@dataclass(frozen=True)
class DivergenceSpec:
    """``[divergence]``: when a run whose error grows counts as diverged.  A follower
    whose formation error exceeds both ``growth`` times its initial error and
    ``min_error`` (m) stops the run as diverged (non-finite states always do).
    """

    growth: float = 1000.0
    min_error: float = 1.0


@dataclass(frozen=True)
class WorldSpec:
    """``[world]``: the rigid-body world the robots drive in (top-down).

    size : the arena (w, h), from (0, 0) to (w, h), m; walls : whether its edges
    are walls; substep : the longest physics sub-step (s); contact_friction :
    the Coulomb coefficient of every contact (robot-box, robot-robot, box-box,
    walls).
    """

    size: tuple[float, float]
    walls: bool = True
    substep: float = 0.01
    contact_friction: float = 0.3


@dataclass(frozen=True)
class BoxSpec:
    """One ``[[boxes]]`` entry: a rigid box moved only by contact.  size (w, h)
    along its own axes (m), centre position, heading (rad), mass (kg), ground
    friction coefficient and the goal its centre is to be delivered to.
    """

    id: str
    size: tuple[float, float]
    position: tuple[float, float]
    mass: float
    friction: float
    goal: tuple[float, float]
    heading: float = 0.0


@dataclass(frozen=True)
class TransportSpec:
    """``[transport]``: the hold-back rule and the delivery criterion.

    hold_back : pause the targets while the formation error is above
    ``hold_threshold`` (m); hold_ramp : seconds the targets' clock takes to
    slow from full speed to a stop (and back); deliver_tolerance : a box is
    delivered when its centre ends within this distance of its goal (m).
    """

    hold_back: bool = True
    hold_threshold: float = 0.03
    deliver_tolerance: float = 0.05
    hold_ramp: float = 1.0


@dataclass(frozen=True)
class SwarmSpec:
    """``[swarm]``: a generated team (:mod:`.generate` writes its targets,
    subgroups, followers and edges).  ``subgroups`` subgroups of ``size``
    followers, one static target per subgroup on a square grid ``spacing`` m
    apart, a circle formation of ``radius`` turning at ``angular_speed`` around
    each target; inside a subgroup a directed ring plus one informed follower,
    and from each subgroup to the next a signed zero-sum pair of ``link_weight``.
    Followers start at rest on a circle of ``start_radius`` around their target,
    each at its own slot's phase, facing along the circle.
    """

    subgroups: int = 30
    size: int = 10
    spacing: float = 2.0
    radius: float = 0.3
    angular_speed: float = 0.15
    start_radius: float = 0.6
    link_weight: float = 0.01


@dataclass(frozen=True)
class RandomizeSpec:
    """``[randomize]``: uniform half-widths of random perturbations of the start,
    drawn from the scenario's ``seed`` (:mod:`corral.sim.starts`).  pose : added
    to every follower's initial ``[x, y, heading]``; target_position : added to
    every target's position (its whole motion is shifted).
    """

    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target_position: tuple[float, float] = (0.0, 0.0)

    @property
    def active(self) -> bool:
        """Whether anything is randomised (some half-width is non-zero)."""
        return any(self.pose) or any(self.target_position)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.  ``source`` is where it came from (for messages)."""

    name: str
    duration: float
    dt: float
    dynamics: str
    controller: ControllerSpec
    robot: RobotSpec
    targets: tuple[TargetSpec, ...]
    subgroups: tuple[SubgroupSpec, ...]
    followers: tuple[FollowerSpec, ...]
    edges: tuple[EdgeSpec, ...]
    control_rate: float
    description: str = ""
    seed: int = 0
    log_every: int = 1
    tolerance: float = 0.01
    divergence: DivergenceSpec = DivergenceSpec()
    world: WorldSpec | None = None
    boxes: tuple[BoxSpec, ...] = ()
    transport: TransportSpec = TransportSpec()
    swarm: SwarmSpec | None = None
    randomize: RandomizeSpec = RandomizeSpec()
    source: str = "<scenario>"

    @property
    def steps(self) -> int:
        """Number of plant steps, ``round(duration / dt)``."""
        return max(1, round(self.duration / self.dt))

    @property
    def hold(self) -> int:
        """Plant steps per control update, ``1 / (control_rate dt)``."""
        return round(1.0 / (self.control_rate * self.dt))

    def to_dict(self) -> dict[str, Any]:
        """Fully explicit plain data (every default written out), TOML-ready: what
        the writers of :data:`~corral.scenario.sections.SECTIONS` produce.
        """
        from .sections import to_dict

        return to_dict(self)
