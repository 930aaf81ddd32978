"""Plants: what the robots physically are.  A plant describes dynamics and never
changes while it runs; its state is an array the engine advances (Drake's
System/Context split).  Both plants are integrated with fixed-step RK4 and take
the head-point acceleration u (M, 2) held constant over the step.

A later rigid-body world (boxes pushed by contact) is another :class:`Plant`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ._arrays import Array
from .model import head_state, inverse_input_map, linear_rhs, unicycle_rhs
from .problem import Problem, Robots


def rk4(f: Callable[[Array], Array], s: Array, dt: float) -> Array:
    """One classical Runge-Kutta step of ``s' = f(s)``."""
    k1 = f(s)
    k2 = f(s + 0.5 * dt * k1)
    k3 = f(s + 0.5 * dt * k2)
    k4 = f(s + dt * k3)
    return np.asarray(s + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4))


class Plant(Protocol):
    """The plant interface the engine uses."""

    @property
    def name(self) -> str: ...

    def initial_state(self, pb: Problem) -> Array: ...

    def head(self, s: Array) -> Array:
        """(M, 4) linear head-point states."""
        ...

    def centres(self, s: Array) -> Array:
        """(M, 2) robot centre positions (for distances)."""
        ...

    def pose(self, s: Array) -> Array | None:
        """(M, 3) ``[x, y, heading]`` of the robot centres, or None if the plant has no heading."""
        ...

    def step(self, s: Array, u: Array, dt: float) -> tuple[Array, bool]:
        """Advance by dt under u (M, 2); returns the new state and whether a limit acted."""
        ...


@dataclass(frozen=True)
class DoubleIntegrator:
    """Eq. (6): ``x' = A x + B u`` per robot; state (M, 4)."""

    name: str = "double-integrator"

    def initial_state(self, pb: Problem) -> Array:
        return np.array(pb.x0, dtype=float)

    def head(self, s: Array) -> Array:
        return s

    def centres(self, s: Array) -> Array:
        return s[:, [0, 2]]

    def pose(self, s: Array) -> Array | None:
        return None

    def step(self, s: Array, u: Array, dt: float) -> tuple[Array, bool]:
        return rk4(lambda x: linear_rhs(x, u), s, dt), False


@dataclass(frozen=True)
class Unicycle:
    """Eq. (4) driven by force and torque through the corrected inverse input map.

    State (M, 5) ``[px, py, th, v, w]``.  The map is evaluated inside every RK4
    stage (the robot's own inner loop), so without limits the head point obeys
    the double integrator exactly.  Force and torque are clipped to
    ``max_force``/``max_torque``; after each step v and w are clipped to
    ``max_speed``/``max_angular_speed``.  A step where any clipping acted is
    reported as saturated.
    """

    robots: Robots
    name: str = "unicycle"

    def initial_state(self, pb: Problem) -> Array:
        s = np.zeros((len(pb.pose0), 5))
        s[:, :3] = pb.pose0
        return s

    def head(self, s: Array) -> Array:
        return head_state(s, self.robots.head_offset)

    def centres(self, s: Array) -> Array:
        return s[:, :2]

    def pose(self, s: Array) -> Array | None:
        return s[:, :3]

    def step(self, s: Array, u: Array, dt: float) -> tuple[Array, bool]:
        r = self.robots
        sat = False

        def f(x: Array) -> Array:
            nonlocal sat
            ft = inverse_input_map(x, u, r.head_offset, r.mass, r.inertia)
            lim = np.stack([r.max_force, r.max_torque], axis=1)
            if np.any(np.abs(ft) > lim):
                sat = True
                ft = np.clip(ft, -lim, lim)
            return unicycle_rhs(x, ft, r.mass, r.inertia)

        out = rk4(f, s, dt)
        vw = out[:, 3:5]
        lim = np.stack([r.max_speed, r.max_angular_speed], axis=1)
        if np.any(np.abs(vw) > lim):
            sat = True
            out[:, 3:5] = np.clip(vw, -lim, lim)
        return out, sat


def plant_for(pb: Problem) -> Plant:
    """The plant named by the scenario's ``dynamics``."""
    if pb.scenario.dynamics == "unicycle":
        return Unicycle(pb.robots)
    return DoubleIntegrator()
