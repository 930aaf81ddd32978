"""The typed scenario: frozen dataclasses, and the constants naming what a file may say.

There is one dataclass per section of a scenario file.

This module knows nothing of TOML or validation; :mod:`.sections` turns plain data
into these objects and back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

DYNAMICS = ("unicycle", "double-integrator")
MOTIONS = ("static", "constant-velocity", "waypoints", "circle", "lissajous", "spline")
#: The formation shapes of a :class:`FormationSpec` (a file may also say ``"cage"``,
#: read as the ``"offsets"`` it stands for: :mod:`.cages`).
SHAPES = ("circle", "polygon", "offsets", "none")
#: The control laws (the same names as :data:`corral.law.LAWS`, kept here so that
#: reading a scenario needs none of the mathematics).
LAW_NAMES = ("continuous", "discontinuous")
#: The ``[controller] feedforward`` modes: exact for the zero-order hold, or gamma(t_k) held.
FEEDFORWARDS = ("sampled", "continuous")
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
#: The ``[[obstacles]]`` shapes.
OBSTACLE_SHAPES = ("circle", "polygon", "wall")
#: The ``[safety]`` methods: no avoidance, artificial potential fields, a control-barrier-function filter.
SAFETY_METHODS = ("none", "apf", "cbf")
#: The ``[safety]`` gains of each method and their defaults (the fields of
#: :class:`corral.safety.SafetySettings` beyond ``method``, ``margin`` and ``range``,
#: kept here so that reading a scenario needs none of the mathematics; a test keeps
#: the two equal).
SAFETY_GAINS: dict[str, float] = {
    "k1": 4.0,
    "k0": 4.0,
    "brake": 5.0,
    "apf_gain": 10.0,
    "apf_range": 0.1,
    "apf_damping": 10.0,
    "apf_distance": 0.02,
    "deadlock_speed": 0.05,
    "deadlock_bias": 0.5,
    "speed_gain": 4.0,
    "deadlock_distance": 0.1,
}
#: Largest number of plant steps a scenario may ask for.
MAX_STEPS = 10**8
#: Largest size of the logged arrays (bytes); ``log_every`` bounds it.
MAX_LOG_BYTES = 4 * 2**30
#: Largest subgroup (followers): the design computes each subgroup's block of L1
#: densely (its eigenvalues and Phi, O(n^3)); checked when the file is read, before
#: anything of that size is built.
SUBGROUP_MAX = 4000
#: Most rigid-body sub-steps of a ``[world]`` in one plant step (``dt / substep``).
MAX_SUBSTEPS = 10**4

_IDENTITY_4 = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))


@dataclass(frozen=True)
class ControllerSpec:
    """The ``[controller]`` table.

    Attributes
    ----------
    law : str
        One of :data:`LAW_NAMES`.
    c : float or None
        The coupling gain; None means ``"auto"``.
    c_safety : float
        The factor of ``c = "auto"`` over the proven bound.
    mu, kappa : float
        Switching gain and boundary-layer width.
    Q : tuple of tuple of float
        4 x 4 state weight, as rows.
    R : tuple of tuple of float
        2 x 2 input weight, as rows.
    feedforward : str
        ``"sampled"`` (the formation feed-forward exact for the zero-order hold:
        a ring is tracked exactly at the samples) or ``"continuous"`` (its
        acceleration at the sampling instant, held: an O(T) residual); see
        :func:`corral.formation.sampled_reference`.
    """

    law: str = "continuous"
    c: float | None = None  #: None means "auto"
    c_safety: float = DEFAULT_C_SAFETY
    mu: float = 0.1
    kappa: float = 0.01
    Q: tuple[tuple[float, ...], ...] = _IDENTITY_4
    R: tuple[tuple[float, ...], ...] = ((1.0, 0.0), (0.0, 1.0))
    feedforward: str = "sampled"


@dataclass(frozen=True)
class RobotSpec:
    """Physical parameters of one follower (SI units); ``None`` limits are off.

    Attributes
    ----------
    radius : float
        Body radius (m).
    head_offset : float
        Distance of the head point ahead of the centre (m).
    mass : float
        Mass (kg).
    inertia : float
        Moment of inertia (kg m^2).
    max_speed, max_angular_speed : float or None
        Saturation of v (m/s) and w (rad/s).
    max_force, max_torque : float or None
        Saturation of the force (N) and torque (N m).
    """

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
    """One ``[[targets]]`` entry.

    Attributes
    ----------
    id : str
        Its id.
    position : (float, float)
        Start position (m).
    velocity : (float, float)
        Constant velocity (m/s); ``(0, 0)`` unless ``constant-velocity``.
    motion : str
        One of :data:`MOTIONS`.
    waypoints : tuple of (float, float)
        For ``waypoints``: the points visited in order (after ``position``); for
        ``spline``: the points the spline passes through, the first its start.
    speed, max_accel : float or None
        For ``waypoints``: cruise speed (m/s) and acceleration (m/s^2); for
        ``spline``: the mean speed (m/s).
    center : (float, float) or None
        For ``circle``: its centre (m); ``position`` is then derived.
    radius, angular_speed : float or None
        For ``circle``: m, rad/s.
    phase : float or (float, float) or None
        For ``circle``: the angle at t = 0 (rad); for ``lissajous``: ``[px, py]`` (rad).
    amplitude, frequency : (float, float) or None
        For ``lissajous``: ``[ax, ay]`` (m) and ``[wx, wy]`` (rad/s) about ``position``.
    closed : bool or None
        For ``spline``: periodic through the first waypoint again (True) or
        clamped, at rest at both ends (False).
    """

    id: str
    position: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)
    motion: str = "static"
    waypoints: tuple[tuple[float, float], ...] = ()
    speed: float | None = None
    max_accel: float | None = None
    center: tuple[float, float] | None = None
    radius: float | None = None
    angular_speed: float | None = None
    phase: float | tuple[float, float] | None = None
    amplitude: tuple[float, float] | None = None
    frequency: tuple[float, float] | None = None
    closed: bool | None = None


@dataclass(frozen=True)
class FormationSpec:
    """The ``formation`` of a subgroup.

    Attributes
    ----------
    shape : str
        One of :data:`SHAPES`.
    radius, angular_speed, rotation : float
        For ``circle`` and ``polygon``: m, rad/s, rad.
    offsets : tuple of (float, float)
        For ``offsets``: one ``(dx, dy)`` per follower of the subgroup, file order.
    """

    shape: str = "none"
    radius: float = 0.0
    angular_speed: float = 0.0
    rotation: float = 0.0
    offsets: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class SubgroupSpec:
    """One ``[[subgroups]]`` entry.

    Attributes
    ----------
    id : str
        Its id.
    targets : tuple of str
        Its targets (another subgroup may list one too: a shared target, the
        same as a copy of it per subgroup).
    formation : FormationSpec
        Its formation (a file's ``shape = "cage"`` is read as the ``offsets``
        it stands for, :mod:`.cages`).

    The file's ``topology``, ``informed`` and ``weight`` keys are not kept:
    they are read as the edges they generate (:mod:`.topology`), in
    ``Scenario.edges``.
    """

    id: str
    targets: tuple[str, ...]
    formation: FormationSpec


@dataclass(frozen=True)
class FollowerSpec:
    """One ``[[followers]]`` entry.

    Attributes
    ----------
    id : str
        Its id (no target has it).
    subgroup : str
        Its subgroup's id.
    pose : (float, float, float)
        Start pose ``[x, y, heading]`` of its centre (m, m, rad).
    robot : RobotSpec
        ``[robot]`` with its overrides.
    """

    id: str
    subgroup: str
    pose: tuple[float, float, float]
    robot: RobotSpec


@dataclass(frozen=True)
class EdgeSpec:
    """One ``[[edges]]`` entry: ``sink`` listens to ``source``.

    Attributes
    ----------
    source : str
        The ``from`` node, a follower or a target.
    sink : str
        The ``to`` node, a follower.
    weight : float
        Non-zero; negative only between subgroups.
    """

    source: str
    sink: str
    weight: float


@dataclass(frozen=True)
class DivergenceSpec:
    """``[divergence]``: when a run whose error grows counts as diverged.

    A follower whose formation error exceeds both ``growth`` times its initial
    error and ``min_error`` (m) stops the run as diverged (non-finite states
    always do).

    Attributes
    ----------
    growth : float
        Above 1: the factor on each follower's initial error.
    min_error : float
        The error (m) below which a run never counts as diverged.
    """

    growth: float = 1000.0
    min_error: float = 1.0


@dataclass(frozen=True)
class WorldSpec:
    """``[world]``: the rigid-body world the robots drive in (top-down).

    Attributes
    ----------
    size : (float, float)
        The arena (w, h), from (0, 0) to (w, h), m.
    walls : bool
        Whether its edges are walls.
    substep : float
        The longest physics sub-step (s).
    contact_friction : float
        The Coulomb coefficient of every contact (robot-box, robot-robot,
        box-box, walls).
    """

    size: tuple[float, float]
    walls: bool = True
    substep: float = 0.01
    contact_friction: float = 0.3


@dataclass(frozen=True)
class BoxSpec:
    """One ``[[boxes]]`` entry: a rigid box moved only by contact.

    Attributes
    ----------
    id : str
        Its id.
    size : (float, float)
        (w, h) along its own axes (m).
    position : (float, float)
        Centre position (m).
    mass : float
        Mass (kg).
    friction : float
        Ground friction coefficient.
    goal : (float, float)
        Where its centre is to be delivered (m).
    heading : float
        Heading (rad).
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

    Attributes
    ----------
    hold_back : bool
        Pause the targets while the formation error is above ``hold_threshold``.
    hold_threshold : float
        The formation error (m) above which the targets are held.
    deliver_tolerance : float
        A box is delivered when its centre ends within this distance of its goal (m).
    hold_ramp : float
        Seconds the targets' clock takes to slow from full speed to a stop (and back).
    """

    hold_back: bool = True
    hold_threshold: float = 0.03
    deliver_tolerance: float = 0.05
    hold_ramp: float = 1.0


@dataclass(frozen=True)
class SwarmSpec:
    """``[swarm]``: a generated team.

    :mod:`.generate` writes its targets, subgroups, followers and edges:
    ``subgroups`` subgroups of ``size`` followers, one static target per subgroup
    on a square grid ``spacing`` m apart, a circle formation of ``radius`` turning
    at ``angular_speed`` around each target; inside a subgroup a directed ring
    plus one informed follower, and from each subgroup to the next a signed
    zero-sum pair of ``link_weight``.  Followers start at rest on a circle of
    ``start_radius`` around their target, each at its own slot's phase, facing
    along the circle.

    Attributes
    ----------
    subgroups : int
        Number of subgroups.
    size : int
        Followers per subgroup.
    spacing : float
        Grid spacing of the targets (m).
    radius : float
        Formation radius (m).
    angular_speed : float
        Formation turning rate (rad/s).
    start_radius : float
        Radius of the start circle (m).
    link_weight : float
        Magnitude of the signed pair between consecutive subgroups.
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
    """``[randomize]``: uniform half-widths of random perturbations of the start.

    Drawn from the scenario's ``seed`` (:mod:`corral.sim.starts`).

    Attributes
    ----------
    pose : (float, float, float)
        Added to every follower's initial ``[x, y, heading]`` (m, m, rad).
    target_position : (float, float)
        Added to every target's position (its whole motion is shifted), m.
    """

    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target_position: tuple[float, float] = (0.0, 0.0)

    @property
    def active(self) -> bool:
        """Whether anything is randomised (some half-width is non-zero)."""
        return any(self.pose) or any(self.target_position)


@dataclass(frozen=True)
class ObstacleSpec:
    """One ``[[obstacles]]`` entry: a static obstacle the robots must keep clear of.

    Attributes
    ----------
    id : str
        Its id.
    shape : str
        One of :data:`OBSTACLE_SHAPES`.
    center : (float, float)
        For ``circle``: its centre (m).
    radius : float
        For ``circle``: its radius (m).
    vertices : tuple of (float, float)
        For ``polygon``: its corners in file order (convex, either orientation).
    points : tuple of (float, float)
        For ``wall``: the two ends of the segment (m).
    """

    id: str
    shape: str
    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0
    vertices: tuple[tuple[float, float], ...] = ()
    points: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class SafetySpec:
    """``[safety]``: how the robots avoid the obstacles and each other.

    Attributes
    ----------
    method : str
        One of :data:`SAFETY_METHODS`.
    margin : float
        Extra clearance kept between robot bodies and obstacles (m).
    range : float
        Sensing range: obstacles and robots farther than this are ignored (m).
    gains : tuple of (str, float)
        Every gain of :data:`SAFETY_GAINS`, in its order.
    """

    method: str = "none"
    margin: float = 0.01
    range: float = 0.5
    gains: tuple[tuple[str, float], ...] = tuple(SAFETY_GAINS.items())


#: How the world of a distributed run takes each robot's command.
RUNTIME_COMMANDS = ("acceleration", "twist")


@dataclass(frozen=True)
class RuntimeSpec:
    """``[runtime]``: how a distributed run (``corral launch``, ``agent``, ``world``) behaves.

    Attributes
    ----------
    predict : bool
        Extrapolate each neighbour's state from the time it was measured to the
        agent's control instant (``False``: use it as it is).
    max_delay : float or None
        The delay (s) the design must tolerate: with ``c = "auto"`` the gain is
        chosen so that the sampled loop's delay margin covers it (None: no demand).
    stale_timeout : float
        Neighbour data older than this (s) is stale: the agent holds its last command.
    stop_after : float
        Holding a command longer than this (s) past the timeout, the agent commands a stop.
    tracker_rate : float
        How often the world publishes the poses it tracks (Hz), like a camera system.
    tracker_noise : float
        Standard deviation of the tracked positions' noise (m).
    tracker_heading_noise : float
        Standard deviation of the tracked headings' noise (rad).
    tracker_latency : float
        Delay between a pose's measurement and its publication (s).
    command : str
        One of :data:`RUNTIME_COMMANDS`: the world applies the agents' head-point
        accelerations through the robots' actuators (as ``corral run``), or their
        velocity commands (Twist) as a velocity-controlled robot would.
    key_prefix : str
        The Zenoh key prefix and the corral DDS topics' prefix.
    """

    predict: bool = True
    max_delay: float | None = None
    stale_timeout: float = 0.2
    stop_after: float = 0.5
    tracker_rate: float = 100.0
    tracker_noise: float = 0.0
    tracker_heading_noise: float = 0.0
    tracker_latency: float = 0.0
    command: str = "acceleration"
    key_prefix: str = "corral"


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; built by :func:`~corral.scenario.load` or :func:`~corral.scenario.loads`.

    Attributes
    ----------
    name : str
        Names the output folder.
    duration : float
        Simulated time (s), a whole number of steps ``dt``.
    dt : float
        Plant step (s).
    dynamics : str
        One of :data:`DYNAMICS`.
    controller : ControllerSpec
        The ``[controller]`` table.
    robot : RobotSpec
        The ``[robot]`` table (each follower may override it).
    targets, subgroups, followers, edges : tuple
        The entries of the arrays of tables, file order.
    control_rate : float
        Control updates per second (Hz); ``1 / (control_rate dt)`` is whole.
    description : str
        One line.
    seed : int
        Seeds the random perturbations (``[randomize]``).
    log_every : int
        Log one sample every this many plant steps.
    tolerance : float
        The largest formation error (m) below which the run counts as converged.
    divergence : DivergenceSpec
        When a run counts as diverged.
    world : WorldSpec or None
        The rigid-body world, if any.
    boxes : tuple of BoxSpec
        The boxes of the world.
    transport : TransportSpec
        How the boxes are transported.
    swarm : SwarmSpec or None
        The ``[swarm]`` that generated the lists, if any.
    randomize : RandomizeSpec
        Perturbations of the start.
    obstacles : tuple of ObstacleSpec
        The static obstacles.
    safety : SafetySpec
        How the robots avoid them and each other.
    runtime : RuntimeSpec
        How a distributed run behaves (``[runtime]``).
    source : str
        Where it came from (for messages).
    """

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
    obstacles: tuple[ObstacleSpec, ...] = ()
    safety: SafetySpec = SafetySpec()
    runtime: RuntimeSpec = RuntimeSpec()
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
        """Fully explicit plain data (every default written out), TOML-ready.

        What the writers of :data:`~corral.scenario.sections.SECTIONS` produce
        (:func:`~corral.scenario.sections.to_dict`).
        """
        from .sections import to_dict

        return to_dict(self)
