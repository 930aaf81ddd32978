"""Plants: what the robots physically are, and their actuators.

A plant describes dynamics and never changes while it runs; its state is a
value the engine advances (Drake's System/Context split).  Both plants here are
integrated with fixed-step RK4, hold the head-point acceleration u (B, M, 2)
over the step and drive themselves through an :class:`~corral.sim.stages.Actuator`
called inside every RK4 stage (the robot's own inner loop, which needs only its
own state).  A rigid-body world (boxes pushed by contact) is another plant with
the same three methods.

Each plant and actuator here also declares its compiled form (``kernel()``, a
:class:`~corral.sim.layout.KernelSpec` with the robot parameters it integrates
with), which :mod:`corral.sim.compiled` runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .._arrays import Array, Mask
from ..model import Robots, head_state, inverse_input_map, linear_rhs, unicycle_rhs
from .layout import KernelSpec, f64
from .stages import Actuator, Sensed


def rk4(f: Callable[[Array], Array], s: Array, dt: float) -> Array:
    """One classical Runge-Kutta step of ``s' = f(s)``.

    Parameters
    ----------
    f : callable
        The right-hand side, ``f(s)`` of the shape of ``s``.
    s : ndarray
        The state.
    dt : float
        The step (s).

    Returns
    -------
    ndarray
        The state after ``dt``.
    """
    k1 = f(s)
    k2 = f(s + 0.5 * dt * k1)
    k3 = f(s + 0.5 * dt * k2)
    k4 = f(s + dt * k3)
    return np.asarray(s + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4))


def _at_rest(pose0: Array) -> Array:
    """(B, M, 5) unicycle states at rest in the poses (B, M, 3)."""
    pose0 = np.asarray(pose0, dtype=float)
    s = np.zeros((*pose0.shape[:-1], 5))
    s[..., :3] = pose0
    return s


@dataclass(frozen=True)
class AccelerationActuator:
    """The double integrator's actuator: the head acceleration is the input; no limits."""

    def __call__(self, state: Array, u: Array) -> tuple[Array, Mask]:
        """``u`` itself, and (B,) False: no limit acts."""
        return u, np.zeros(u.shape[:-2], dtype=bool)

    def kernel(self) -> KernelSpec:
        """The compiled form: the identity, no parameters."""
        return KernelSpec("actuator", "acceleration")


@dataclass(frozen=True)
class HeadPointActuator:
    """Force and torque through the corrected inverse input map (gcc-math.md s.2).

    Clipped to ``max_force`` / ``max_torque``.

    Attributes
    ----------
    robots : Robots
        The robots' bodies and limits.
    limit : (M, 2) ndarray
        ``[max_force, max_torque]`` per robot (N, N m), from ``robots``.
    """

    robots: Robots
    limit: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "limit", np.stack([self.robots.max_force, self.robots.max_torque], axis=-1))

    def __call__(self, state: Array, u: Array) -> tuple[Array, Mask]:
        """(B, M, 2) force and torque for the unicycle states (B, M, 5) and ``u`` (B, M, 2).

        Returns them clipped to the limits, and (B,) whether a limit acted.
        """
        r = self.robots
        ft = inverse_input_map(state, u, r.head_offset, r.mass, r.inertia)
        hit = (np.abs(ft) > self.limit).any(axis=(-2, -1))
        if hit.any():
            ft = np.clip(ft, -self.limit, self.limit)
        return ft, np.asarray(hit)

    def kernel(self) -> KernelSpec:
        """The compiled form: the inverse input map of these robots, with their limits."""
        r = self.robots
        names = ("head_offset", "mass", "inertia", "max_force", "max_torque")
        return KernelSpec("actuator", "head-point", {k: f64(getattr(r, k)) for k in names})


@dataclass(frozen=True)
class DoubleIntegrator:
    """Eq. (6): ``x' = A x + B u`` per robot; state (B, M, 4), the head points.

    Attributes
    ----------
    robots : Robots
        The robots (their head offsets place the initial head points).
    name : str
        The dynamics' name.
    """

    robots: Robots
    name: str = "double-integrator"

    def initial_state(self, pose0: Array) -> Array:
        """(B, M, 4) head points at rest for the centre poses ``pose0`` (B, M, 3)."""
        return head_state(_at_rest(pose0), self.robots.head_offset)

    def sense(self, state: Array) -> Sensed:
        """The head points; the centres are taken at the head points (no heading)."""
        return Sensed(heads=state, centres=state[..., [0, 2]])

    def step(self, state: Array, u: Array, dt: float, actuator: Actuator) -> tuple[Array, Mask]:
        """One RK4 step of dt under ``u`` (B, M, 2) through ``actuator``; and (B,) saturation."""
        acc, hit = actuator(state, u)
        return rk4(lambda x: linear_rhs(x, acc), state, dt), hit

    def actuator(self) -> Actuator:
        """The default actuator: :class:`AccelerationActuator`."""
        return AccelerationActuator()

    def kernel(self) -> KernelSpec:
        """The compiled form: RK4 of eq. (6); the head offsets place the initial head points."""
        return KernelSpec("plant", "double-integrator", {"head_offset": f64(self.robots.head_offset)})


@dataclass(frozen=True)
class Unicycle:
    """Eq. (4) driven by force and torque; state (B, M, 5) ``[px, py, th, v, w]``.

    The actuator is evaluated inside every RK4 stage, so without limits the head
    point obeys the double integrator exactly.  Speed limits hold at every
    instant: inside every stage the robot moves and turns (and the actuator
    sees it move) at v and w clipped to ``max_speed``/``max_angular_speed``, and
    after each step v and w are clipped, so the logged poses never move faster
    than the limits (the RK4 weights are positive and sum to one).  A step where
    any limit acted is reported as saturated.

    Attributes
    ----------
    robots : Robots
        The robots' bodies and limits.
    name : str
        The dynamics' name.
    speed_limit : (M, 2) ndarray
        ``[max_speed, max_angular_speed]`` per robot (m/s, rad/s), from ``robots``.
    limited : bool
        Whether any speed limit is finite.

    Examples
    --------
    >>> import numpy as np
    >>> from corral import assemble, load
    >>> pb = assemble(load("rendezvous", ["duration=0.2"]))
    >>> plant = plant_for(pb.scenario.dynamics, pb.robots)
    >>> plant.name, type(plant.actuator()).__name__
    ('unicycle', 'HeadPointActuator')
    >>> s = plant.initial_state(np.zeros((1, 4, 3)))  # one copy, four robots at the origin
    >>> s, saturated = plant.step(s, np.ones((1, 4, 2)), 0.01, plant.actuator())
    >>> s.shape, saturated.tolist(), plant.sense(s).heads.shape
    ((1, 4, 5), [False], (1, 4, 4))
    """

    robots: Robots
    name: str = "unicycle"
    speed_limit: Array = field(init=False, repr=False)
    limited: bool = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lim = np.stack([self.robots.max_speed, self.robots.max_angular_speed], axis=-1)
        object.__setattr__(self, "speed_limit", lim)
        object.__setattr__(self, "limited", bool(np.isfinite(lim).any()))

    def initial_state(self, pose0: Array) -> Array:
        """(B, M, 5) states at rest in the centre poses ``pose0`` (B, M, 3)."""
        return _at_rest(pose0)

    def sense(self, state: Array) -> Sensed:
        """The head points, centres and poses of the states (B, M, 5)."""
        return Sensed(heads=head_state(state, self.robots.head_offset), centres=state[..., :2], pose=state[..., :3])

    def step(self, state: Array, u: Array, dt: float, actuator: Actuator) -> tuple[Array, Mask]:
        """One RK4 step of dt under ``u`` (B, M, 2) held over it, through ``actuator``.

        Parameters
        ----------
        state : (B, M, 5) ndarray
            ``[px, py, th, v, w]`` per robot.
        u : (B, M, 2) ndarray
            Head-point accelerations (m/s^2).
        dt : float
            The step (s).
        actuator : Actuator
            Turns ``u`` into force and torque inside every RK4 stage.

        Returns
        -------
        tuple of ndarray
            The new state (B, M, 5) and (B,) whether any limit acted.
        """
        r = self.robots
        sat = np.zeros(state.shape[:-2], dtype=bool)

        def f(x: Array) -> Array:
            nonlocal sat
            if self.limited:  # the wheels never turn faster than the limits, inside the step too
                vw = x[..., 3:5]
                over = (np.abs(vw) > self.speed_limit).any(axis=(-2, -1))
                if over.any():
                    sat = sat | over
                    x = x.copy()
                    x[..., 3:5] = np.clip(vw, -self.speed_limit, self.speed_limit)
            ft, hit = actuator(x, u)
            sat = sat | hit
            return unicycle_rhs(x, ft, r.mass, r.inertia)

        out = rk4(f, state, dt)
        vw = out[..., 3:5]
        over = (np.abs(vw) > self.speed_limit).any(axis=(-2, -1))
        if over.any():
            out[..., 3:5] = np.clip(vw, -self.speed_limit, self.speed_limit)
        return out, sat | over

    def actuator(self) -> Actuator:
        """The default actuator: :class:`HeadPointActuator` of these robots."""
        return HeadPointActuator(self.robots)

    def kernel(self) -> KernelSpec:
        """The compiled form: RK4 of eq. (4) with these robots' bodies and speed limits.

        The actuator, run inside every stage, brings the inverse input map.
        """
        r = self.robots
        names = ("head_offset", "mass", "inertia", "max_speed", "max_angular_speed")
        return KernelSpec("plant", "unicycle", {k: f64(getattr(r, k)) for k in names})


def plant_for(dynamics: str, robots: Robots) -> DoubleIntegrator | Unicycle:
    """The plant named by a scenario's ``dynamics``.

    Parameters
    ----------
    dynamics : str
        ``"unicycle"``, else the double integrator.
    robots : Robots
        The robots' bodies and limits.

    Returns
    -------
    DoubleIntegrator or Unicycle
        The plant.
    """
    return Unicycle(robots) if dynamics == "unicycle" else DoubleIntegrator(robots)
