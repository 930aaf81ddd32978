"""Target motion models.

Each gives the target's linear state ``[x, vx, y, vy]`` and its input ``u_k``
(acceleration) in closed form at any time, and the bound ``sigma >= |u_k(t)|``
for all t (Assumption 4), computed, never asked for.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ._arrays import Array


class TargetMotion(Protocol):
    """What a target motion must provide: its state, its input and their bound."""

    @property
    def sigma(self) -> float:
        """A bound on ``|u_k(t)|`` over all t (m/s^2), Assumption 4."""
        ...

    def state(self, t: float) -> Array:
        """The target's linear state ``[x, vx, y, vy]`` at time ``t`` (s), (4,)."""
        ...

    def accel(self, t: float) -> Array:
        """The target's input ``u_k`` (acceleration) at time ``t``, (2,)."""
        ...


@dataclass(frozen=True)
class ConstantVelocity:
    """``x(t) = position + velocity t``; ``velocity = 0`` is a static target.  sigma = 0.

    Parameters
    ----------
    position : (float, float)
        Position at ``t = 0`` (m).
    velocity : (float, float), optional
        Constant velocity (m/s); at rest by default.

    Examples
    --------
    >>> ConstantVelocity((1.0, 2.0), (0.5, 0.0)).state(4.0)
    array([3. , 0.5, 2. , 0. ])
    """

    position: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)

    @property
    def sigma(self) -> float:
        """Zero: the target does not accelerate."""
        return 0.0

    def state(self, t: float) -> Array:
        """``[x, vx, y, vy]`` at ``t``, (4,)."""
        (x, y), (vx, vy) = self.position, self.velocity
        return np.array([x + vx * t, vx, y + vy * t, vy])

    def accel(self, t: float) -> Array:
        """Zeros, (2,)."""
        return np.zeros(2)


@dataclass(frozen=True)
class _Segment:
    t0: float
    start: Array
    direction: Array
    t_acc: float
    t_cruise: float
    v_peak: float
    accel: float

    @property
    def duration(self) -> float:
        return 2.0 * self.t_acc + self.t_cruise

    def s_v_a(self, tau: float) -> tuple[float, float, float]:
        a, ta, tc, vp = self.accel, self.t_acc, self.t_cruise, self.v_peak
        if tau <= ta:
            return 0.5 * a * tau * tau, a * tau, a
        s1 = 0.5 * a * ta * ta
        if tau <= ta + tc:
            return s1 + vp * (tau - ta), vp, 0.0
        r = min(tau - ta - tc, ta)
        return s1 + vp * tc + vp * r - 0.5 * a * r * r, vp - a * r, -a


class Waypoints:
    """Rest-to-rest moves from ``position`` through each waypoint in turn.

    Each leg has a trapezoidal speed profile (accelerate at ``max_accel`` up to
    ``speed``, cruise, brake to rest at the waypoint); after the last waypoint the
    target stays there.  The input is piecewise constant, so sigma = max_accel.

    Parameters
    ----------
    position : sequence of float
        Start ``(x, y)`` (m), at rest at ``t = 0``.
    waypoints : sequence of (float, float)
        Visited in order; a waypoint equal to the previous one adds no leg.
    speed : float
        Cruise speed (m/s); a leg too short to reach it peaks lower.
    max_accel : float
        Acceleration and braking (m/s^2).

    Attributes
    ----------
    arrival_time : float
        When the target comes to rest at the last waypoint (s).

    Examples
    --------
    >>> w = Waypoints((0.0, 0.0), [(4.0, 0.0)], speed=1.0, max_accel=0.5)
    >>> w.arrival_time, w.sigma
    (6.0, 0.5)
    >>> w.state(3.0)  # halfway, cruising
    array([2., 1., 0., 0.])
    """

    def __init__(
        self, position: Sequence[float], waypoints: Sequence[Sequence[float]], speed: float, max_accel: float
    ) -> None:
        self.position = (float(position[0]), float(position[1]))
        self.waypoints = tuple((float(w[0]), float(w[1])) for w in waypoints)
        self.speed = float(speed)
        self.max_accel = float(max_accel)
        segs: list[_Segment] = []
        t = 0.0
        here = np.array(self.position)
        for w in self.waypoints:
            there = np.array(w)
            d = float(np.linalg.norm(there - here))
            if d > 0:
                a, v = self.max_accel, self.speed
                if d >= v * v / a:
                    ta, tc, vp = v / a, (d - v * v / a) / v, v
                else:
                    vp = float(np.sqrt(d * a))
                    ta, tc = vp / a, 0.0
                seg = _Segment(t, here.copy(), (there - here) / d, ta, tc, vp, a)
                segs.append(seg)
                t += seg.duration
            here = there
        self._segments = tuple(segs)
        self._end = here
        self.arrival_time = t

    @property
    def sigma(self) -> float:
        """``max_accel``, or 0 when there is no leg to drive."""
        return self.max_accel if self._segments else 0.0

    def _find(self, t: float) -> tuple[Array, Array, Array]:
        for seg in self._segments:
            if t < seg.t0 + seg.duration:
                s, v, a = seg.s_v_a(max(t - seg.t0, 0.0))
                return seg.start + s * seg.direction, v * seg.direction, a * seg.direction
        return self._end, np.zeros(2), np.zeros(2)

    def state(self, t: float) -> Array:
        """``[x, vx, y, vy]`` at ``t``, (4,); at rest at the last waypoint after arrival."""
        p, v, _ = self._find(t)
        return np.array([p[0], v[0], p[1], v[1]])

    def accel(self, t: float) -> Array:
        """The piecewise constant input at ``t``, (2,)."""
        return self._find(t)[2]


@dataclass(frozen=True)
class TargetSet:
    """All targets, in file order.

    Parameters
    ----------
    motions : tuple of TargetMotion
        One motion per target.
    """

    motions: tuple[TargetMotion, ...]

    @property
    def sigma(self) -> float:
        """The largest of the targets' bounds (0 without targets)."""
        return max((m.sigma for m in self.motions), default=0.0)

    def states(self, t: float) -> Array:
        """Linear states of every target at time ``t``, (T, 4)."""
        if not self.motions:
            return np.zeros((0, 4))
        return np.stack([m.state(t) for m in self.motions])

    def accels(self, t: float) -> Array:
        """Inputs of every target at time ``t``, (T, 2)."""
        if not self.motions:
            return np.zeros((0, 2))
        return np.stack([m.accel(t) for m in self.motions])
