"""A 2-D rigid-body world (pymunk), top-down, as a :class:`~corral.sim.stages.Plant`.

What is in it:

* **arena walls**: four static segments whose inner faces are the rectangle
  from (0, 0) to ``size`` (optional);
* **boxes**: dynamic rigid polygons with their mass and size, attached to
  nothing.  Coulomb ground friction acts through two force-limited constraints
  to the static body (``max_bias = 0``, so they only ever oppose motion): a
  ``PivotJoint`` at the box centre (the force, at most ``F_max = friction * mass
  * 9.81``) and a ``GearJoint`` (the torque, at most ``tau_max = F_max r``, r
  the box's mean radius: the mean distance of its footprint from its centre, the
  torsional friction of a uniformly loaded base).  The two are coupled by an
  ellipsoidal limit surface, ``(F / F_max)^2 + (tau / tau_max)^2 <= 1``: before
  every sub-step the caps are set from the box's velocity ``(v, omega r)`` to
  the point of the ellipse of maximal dissipation, ``F_max |v| / n`` and
  ``tau_max |omega| r / n`` with ``n = |(v, omega r)|``, so a box that slides
  while it turns is resisted by a friction wrench on the ellipse, not by both
  full caps at once (independent caps over-resist that motion by up to
  sqrt 2).  A box at rest (n below :data:`STICK`) gets both full caps: sticking
  is decided by the independent caps, one sub-step long;
* **robots**: dynamic discs of their radius, mass and inertia, driven by the
  force along the heading and the torque of the unicycle model, eq. (4).  The
  wheels' lateral no-slip condition is a ``GrooveJoint`` from a kinematic "rail"
  body that is laid along the robot's heading before every sub-step: the
  robot's centre may move freely along the groove (its heading) and not across
  it.  Being a constraint, it is solved together with the contacts in the same
  iterations, so a contact that pushes a robot sideways is resisted by its
  wheels instead of being cancelled after the fact (which a velocity projection
  would do, leaving the contact solver and the projection to fight over the
  overlap).  The constraint is rigid: wheels never skid sideways.

Nothing else acts on a robot but contacts: they are disturbances the
controller sees only through the tracked poses that :meth:`World.sense`
reports.  Each plant step ``dt`` is split into sub-steps of at most
``substep``; the actuator (the robot's own inner loop, e.g. the head-point
:class:`~corral.sim.plants.HeadPointActuator` with its ``max_force`` /
``max_torque`` clipping) is evaluated at every sub-step on the current
unicycle state, and the forward and angular speeds are clipped to
``max_speed`` / ``max_angular_speed`` after every sub-step, so what is logged
respects them.  pymunk integrates semi-implicitly (first order): in free space
the head points follow the RK4 unicycle plant to about 4 mm with 10 ms
sub-steps and 1 mm with 2.5 ms (``tests/test_transport.py``).

Contact forces: the contact impulses on each robot are summed over the plant
step and divided by ``dt`` (the force averaged over a step: per-sub-step peaks
are impact spikes that depend on the sub-step, see
``shared/reference/transport-notes.md``).

Metres and seconds throughout; pymunk's default ``collision_slop`` (0.1) would
allow centimetres of overlap, so it is set to ``1e-4``.  The world holds one
copy of a run (batch size 1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import pymunk

from .._arrays import Array, Mask
from ..model import Robots
from ..obstacles import Obstacle
from .plants import HeadPointActuator
from .stages import Actuator, Sensed

#: Below this speed (m/s) of a box, ``|(v, omega r)|``, it is at rest and its friction
#: caps are the full force and torque (the limit surface needs a direction of motion).
STICK = 1e-6
#: Standard gravity (m/s^2), for the ground friction of the boxes.
GRAVITY = 9.81
#: Largest overlap pymunk leaves between touching shapes (m).
COLLISION_SLOP = 1e-4
#: Thickness of the arena walls (m); their inner faces are the arena's edges.
WALL_THICKNESS = 0.02

_ROBOT, _BOX, _WALL = 1, 2, 3
# The bodies' property setters: pymunk routes every attribute write through a
# Python-level __setattr__ (a typing helper); these skip it in the inner loop.
_set_force = vars(pymunk.Body)["force"].fset
_set_torque = vars(pymunk.Body)["torque"].fset
_set_position = vars(pymunk.Body)["position"].fset
_set_angle = vars(pymunk.Body)["angle"].fset


@dataclass(frozen=True)
class Box:
    """A box of the world: a rigid rectangle that only contacts move.

    Attributes
    ----------
    id : str
        The box's id (the scenario's ``[[boxes]]``).
    size : (float, float)
        Its width and height (m) along its own x and y.
    position : (float, float)
        Its centre at the start (m).
    heading : float
        Its heading at the start (rad).
    mass : float
        Its mass (kg).
    friction : float
        Its ground (Coulomb) friction coefficient.

    Examples
    --------
    >>> b = Box("B1", size=(1.0, 1.0), position=(0.0, 0.0), heading=0.0, mass=2.0, friction=0.5)
    >>> round(b.friction_force, 3), round(b.mean_radius, 4)  # N; m
    (9.81, 0.3826)
    """

    id: str
    size: tuple[float, float]
    position: tuple[float, float]
    heading: float
    mass: float
    friction: float

    @property
    def mean_radius(self) -> float:
        """Mean distance of the footprint from its centre (m)."""
        return mean_radius(self.size)

    @property
    def friction_force(self) -> float:
        """Largest ground friction force (N), ``friction * mass * g``."""
        return self.friction * self.mass * GRAVITY


def mean_radius(size: Sequence[float]) -> float:
    """Mean distance from the centre of a w x h rectangle (closed form).

    Parameters
    ----------
    size : sequence of float
        The rectangle's width and height (m), both positive.

    Returns
    -------
    float
        The mean distance (m) of its points from its centre: the lever arm of
        the torsional friction of a uniformly loaded base.

    Examples
    --------
    >>> round(mean_radius((1.0, 1.0)), 4)  # a unit square: (sqrt(2) + asinh(1)) / 6
    0.3826
    >>> round(mean_radius((2.0, 2.0)), 4)  # it scales with the size
    0.7652
    """
    p, q = 0.5 * float(size[0]), 0.5 * float(size[1])
    d = math.hypot(p, q)
    integral = (2 * p * q * d + p**3 * math.log((q + d) / p) + q**3 * math.log((p + d) / q)) / 6.0
    return integral / (p * q)


class WorldState:
    """The live pymunk space and its bodies (mutable; the engine only passes it back).

    :meth:`World.initial_state` builds it; creating it registers the contact
    handler that sums the impulses on the robots.

    Parameters
    ----------
    space : pymunk.Space
        The space, with the robots (and their rails) in it.
    robots : list of pymunk.Body
        The robot bodies, file order.
    rails : list of pymunk.Body
        Each robot's kinematic rail (its groove along the heading).

    Attributes
    ----------
    boxes : list of pymunk.Body
        The box bodies, in the order of :attr:`World.boxes`.
    friction : list of tuple
        Each box's ground friction: its ``PivotJoint`` and ``GearJoint``, the
        full force and torque caps (N, N m) and its mean radius (m).
    reading : (M, 6) ndarray
        ``[x, y, heading, vx, vy, w]`` of the robot bodies as of the last sub-step.
    impulse : (M, 2) ndarray
        Contact impulses on each robot summed over the current step (N s).
    contact_force : (M,) ndarray
        Each robot's contact force averaged over the last step (N).
    contact_force_peak : (M,) ndarray
        The largest of those over every step so far (N; the logs see only the
        logged steps).
    time : float
        The simulated time (s).
    """

    def __init__(self, space: pymunk.Space, robots: list[pymunk.Body], rails: list[pymunk.Body]) -> None:
        self.space = space
        self.robots = robots
        self.rails = rails
        self.boxes: list[pymunk.Body] = []
        self.friction: list[tuple[pymunk.PivotJoint, pymunk.GearJoint, float, float, float]] = []
        self.index = {shape: i for i, body in enumerate(robots) for shape in body.shapes}
        self.impulse = np.zeros((len(robots), 2))
        self.contact_force = np.zeros(len(robots))
        self.contact_force_peak = np.zeros(len(robots))
        self.reading = np.zeros((len(robots), 6))
        self.time = 0.0
        self.read()
        space.on_collision(_ROBOT, None, post_solve=self._contact)

    def read(self) -> Array:
        """Refresh :attr:`reading` from the bodies.

        Returns
        -------
        (M, 6) ndarray
            :attr:`reading` itself (updated in place).
        """
        self.reading[:] = [(*b.position, b.angle, *b.velocity, b.angular_velocity) for b in self.robots]
        return self.reading

    def _contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        """Post-solve: add a contact's impulse to its robot.

        pymunk calls this once per robot of a touching pair, that robot's shape
        first; the impulse is the one on it.
        """
        i = self.index[arbiter.shapes[0]]
        j = arbiter.total_impulse
        self.impulse[i, 0] += j[0]
        self.impulse[i, 1] += j[1]


@dataclass(frozen=True)
class World:
    """The rigid-body world as a plant (see the module docstring); one copy (batch size 1).

    Attributes
    ----------
    robots : Robots
        The followers' parameters (radius, mass, inertia, head offset, limits).
    boxes : tuple of Box
        The boxes.
    size : (float, float) or None
        The arena (w, h) from (0, 0) (m), or None for an unbounded floor.
    walls : bool
        Whether the arena has walls.
    substep : float
        The longest physics sub-step (s).
    contact_friction : float
        Coulomb coefficient of every contact (robot-box, robot-robot, box-box,
        against the walls).
    iterations : int
        Solver iterations per sub-step.
    name : str
        The plant's name (a Result's ``dynamics``).
    obstacles : tuple of Circle, Polygon or Wall
        Static obstacles (:mod:`corral.obstacles`), static bodies of the space
        (:func:`add_obstacles`).
    speed_limit : (M, 2) ndarray
        Each robot's ``[max_speed, max_angular_speed]`` (derived from ``robots``).
    max_batch : int
        The most copies one run of the world holds: 1 (a sweep runs it seed by seed).
    """

    max_batch: ClassVar[int] = 1

    robots: Robots
    boxes: tuple[Box, ...] = ()
    size: tuple[float, float] | None = None
    walls: bool = True
    substep: float = 0.01
    contact_friction: float = 0.3
    iterations: int = 20
    name: str = "rigid-body unicycle"
    obstacles: tuple[Obstacle, ...] = ()
    speed_limit: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lim = np.stack([self.robots.max_speed, self.robots.max_angular_speed], axis=-1)
        object.__setattr__(self, "speed_limit", lim)

    # ----------------------------------------------------------------------------- building
    def initial_state(self, pose0: Array) -> WorldState:
        """A new space with the robots at rest in ``pose0`` and the boxes in place.

        Parameters
        ----------
        pose0 : (1, M, 3) ndarray
            The robot centres' poses ``[x, y, heading]`` (m, rad).

        Returns
        -------
        WorldState
            The live space, the arena's walls (if any), robots and boxes in it.

        Raises
        ------
        ValueError
            When ``pose0`` is not of shape (1, M, 3): the world runs one copy at a time.
        """
        pose0 = np.asarray(pose0, dtype=float)
        if pose0.ndim != 3 or pose0.shape[0] != 1:
            raise ValueError(
                f"the rigid-body world runs one copy at a time (batch size 1), got poses of shape {pose0.shape}"
            )
        r = self.robots
        space = pymunk.Space()
        space.iterations = self.iterations
        space.collision_slop = COLLISION_SLOP
        space.gravity = (0.0, 0.0)
        grip = math.sqrt(self.contact_friction)  # pymunk multiplies the two shapes' coefficients
        if self.walls and self.size is not None:
            self._add_walls(space, grip)
        add_obstacles(space, self.obstacles, grip)
        robots, rails = [], []
        for i, (x, y, th) in enumerate(pose0[0]):
            body = pymunk.Body(float(r.mass[i]), float(r.inertia[i]))
            body.position = (float(x), float(y))
            body.angle = float(th)
            disc = pymunk.Circle(body, float(r.radius[i]))
            disc.friction, disc.elasticity, disc.collision_type = grip, 0.0, _ROBOT
            rail = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            rail.position, rail.angle = body.position, body.angle
            groove = pymunk.GrooveJoint(rail, body, (-1.0, 0.0), (1.0, 0.0), (0.0, 0.0))
            groove.collide_bodies = False
            space.add(body, disc, rail, groove)
            robots.append(body)
            rails.append(rail)
        state = WorldState(space, robots, rails)
        for b in self.boxes:
            body, slide, turn = self._add_box(space, b, grip)
            state.boxes.append(body)
            state.friction.append((slide, turn, b.friction_force, b.friction_force * b.mean_radius, b.mean_radius))
        return state

    def _add_walls(self, space: pymunk.Space, grip: float) -> None:
        assert self.size is not None
        w, h = self.size
        t = 0.5 * WALL_THICKNESS
        lo, hi = -2 * t, 2 * t
        for a, b in (
            ((lo, -t), (w + hi, -t)),
            ((lo, h + t), (w + hi, h + t)),
            ((-t, lo), (-t, h + hi)),
            ((w + t, lo), (w + t, h + hi)),
        ):
            seg = pymunk.Segment(space.static_body, a, b, t)
            seg.friction, seg.elasticity, seg.collision_type = grip, 0.0, _WALL
            space.add(seg)

    def _add_box(
        self, space: pymunk.Space, b: Box, grip: float
    ) -> tuple[pymunk.Body, pymunk.PivotJoint, pymunk.GearJoint]:
        body = pymunk.Body(b.mass, pymunk.moment_for_box(b.mass, b.size))
        body.position = b.position
        body.angle = b.heading
        poly = pymunk.Poly.create_box(body, b.size)
        poly.friction, poly.elasticity, poly.collision_type = grip, 0.0, _BOX
        slide = pymunk.PivotJoint(space.static_body, body, b.position)
        slide.max_bias, slide.max_force = 0.0, b.friction_force
        turn = pymunk.GearJoint(space.static_body, body, 0.0, 1.0)
        turn.max_bias, turn.max_force = 0.0, b.friction_force * b.mean_radius  # max_force is the torque here
        space.add(body, poly, slide, turn)
        return body, slide, turn

    @staticmethod
    def _limit_surface(state: WorldState) -> None:
        """Set each box's friction caps from its velocity (full caps at rest).

        At the point of maximal dissipation of the ellipse ``(F / F_max)^2 +
        (tau / tau_max)^2 = 1``.
        """
        for body, (slide, turn, f_max, t_max, r) in zip(state.boxes, state.friction, strict=True):
            vx, vy = body.velocity
            a, b = math.hypot(vx, vy), abs(body.angular_velocity) * r
            n = math.hypot(a, b)
            if n < STICK:
                slide.max_force, turn.max_force = f_max, t_max
            else:
                slide.max_force, turn.max_force = f_max * a / n, t_max * b / n  # max_force is the torque here

    # ----------------------------------------------------------------------------- the Plant protocol
    @staticmethod
    def _unicycle(reading: Array) -> Array:
        """(1, M, 5) ``[x, y, heading, forward speed, angular speed]`` from a reading (M, 6)."""
        x, y, th, vx, vy, w = reading.T
        return np.stack([x, y, th, vx * np.cos(th) + vy * np.sin(th), w], axis=-1)[None]

    def sense(self, state: WorldState) -> Sensed:
        """Head points, centres and poses from the bodies' poses and velocities.

        Parameters
        ----------
        state : WorldState
            The live space (its :attr:`~WorldState.reading`).

        Returns
        -------
        Sensed
            ``heads`` (1, M, 4), ``centres`` (1, M, 2) and ``pose`` (1, M, 3);
            ``extra`` holds ``boxes`` (1, nb, 3) ``[x, y, heading]``,
            ``contact_force`` (1, M) and ``contact_force_peak`` (1, M) (N).
        """
        s = state.reading
        x, y, th, vx, vy, w = s.T
        l = self.robots.head_offset
        c, sn = np.cos(th), np.sin(th)
        heads = np.stack([x + l * c, vx - l * w * sn, y + l * sn, vy + l * w * c], axis=-1)[None]
        boxes = np.array([(*b.position, b.angle) for b in state.boxes], dtype=float).reshape(1, -1, 3)
        return Sensed(
            heads=heads,
            centres=s[None, :, :2].copy(),
            pose=s[None, :, :3].copy(),
            extra={
                "boxes": boxes,
                "contact_force": state.contact_force[None].copy(),
                "contact_force_peak": state.contact_force_peak[None].copy(),
            },
        )

    def step(self, state: WorldState, u: Array, dt: float, actuator: Actuator) -> tuple[WorldState, Mask]:
        """Advance the space by dt under head accelerations u held over the step.

        The step is split into ``ceil(dt / substep)`` equal sub-steps; the
        actuator runs at each on the current unicycle state, and speeds over the
        limits are clipped after each.

        Parameters
        ----------
        state : WorldState
            The live space; it is advanced in place.
        u : (1, M, 2) ndarray
            The head accelerations (m/s^2).
        dt : float
            The plant step (s).
        actuator : Actuator
            The robots' inner loop: ``[x, y, heading, v, w]`` rows and u to
            force and torque (e.g. :meth:`actuator`).

        Returns
        -------
        state : WorldState
            ``state`` itself, advanced by dt.
        limited : (1,) bool ndarray
            Whether the actuator clipped an input or a speed was clipped in the step.
        """
        n = max(1, math.ceil(dt / self.substep - 1e-9))
        h = dt / n
        vmax, wmax = self.speed_limit[:, 0], self.speed_limit[:, 1]
        robots, rails = state.robots, state.rails
        state.impulse[:] = 0.0
        limited = False
        for _ in range(n):
            x = self._unicycle(state.reading)
            ft, hit = actuator(x, u)
            limited = limited or bool(np.asarray(hit).any())
            th, f = x[0, :, 2], ft[0, :, 0]
            rows = np.stack([f * np.cos(th), f * np.sin(th), ft[0, :, 1], x[0, :, 0], x[0, :, 1], th], axis=-1)
            for body, rail, (fx, fy, tq, px, py, a) in zip(robots, rails, rows.tolist(), strict=True):
                _set_force(body, (fx, fy))
                _set_torque(body, tq)
                _set_position(rail, (px, py))  # the groove along the heading, through the centre
                _set_angle(rail, a)
            if state.boxes:
                self._limit_surface(state)
            state.space.step(h)
            r = state.read()
            v = r[:, 3] * np.cos(r[:, 2]) + r[:, 4] * np.sin(r[:, 2])
            over = (np.abs(v) > vmax) | (np.abs(r[:, 5]) > wmax)
            if over.any():
                limited = True
                for i in np.flatnonzero(over):
                    self._clip_speed(robots[i], r[i], float(v[i]), float(vmax[i]), float(wmax[i]))
        state.contact_force = np.sqrt((state.impulse * state.impulse).sum(axis=1)) / dt
        np.maximum(state.contact_force_peak, state.contact_force, out=state.contact_force_peak)
        state.time += dt
        return state, np.array([limited])

    @staticmethod
    def _clip_speed(body: pymunk.Body, row: Array, v: float, vmax: float, wmax: float) -> None:
        """Clip the forward speed v and the angular speed of ``body`` (and its reading row)."""
        th = row[2]
        if abs(v) > vmax:
            dv = math.copysign(vmax, v) - v
            row[3] += dv * math.cos(th)
            row[4] += dv * math.sin(th)
            body.velocity = (float(row[3]), float(row[4]))
        if abs(row[5]) > wmax:
            row[5] = math.copysign(wmax, row[5])
            body.angular_velocity = float(row[5])

    def actuator(self) -> Actuator:
        """The world's default actuator: the robots' head-point inner loop.

        Returns
        -------
        HeadPointActuator
            For :attr:`robots`, with their ``max_force`` / ``max_torque`` clipping.
        """
        return HeadPointActuator(self.robots)


def add_obstacles(space: pymunk.Space, obstacles: tuple[Obstacle, ...], grip: float) -> None:
    """Add the ``[[obstacles]]`` to ``space`` as static shapes, with the walls' friction and collision type.

    A circle is a static circle, a polygon a static convex polygon, a wall a
    static segment of no thickness (the geometry the metrics and the filter
    measure against).
    """
    from ..obstacles import Circle, Polygon

    for ob in obstacles:
        shape: pymunk.Shape
        if isinstance(ob, Circle):
            shape = pymunk.Circle(space.static_body, float(ob.radius), (float(ob.center[0]), float(ob.center[1])))
        elif isinstance(ob, Polygon):
            shape = pymunk.Poly(space.static_body, [(float(x), float(y)) for x, y in ob.vertices])
        else:
            (ax, ay), (bx, by) = ob.points
            a, b = (float(ax), float(ay)), (float(bx), float(by))
            shape = pymunk.Segment(space.static_body, a, b, 0.0)
        shape.friction, shape.elasticity, shape.collision_type = grip, 0.0, _WALL
        space.add(shape)
