"""Target motion models.  Each gives the target's linear state ``[x, vx, y, vy]``
and its input ``u_k`` (acceleration) in closed form at any time, and the bound
``sigma >= |u_k(t)|`` for all t (Assumption 4), computed, never asked for.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ._arrays import Array


class TargetMotion(Protocol):
    @property
    def sigma(self) -> float: ...

    def state(self, t: float) -> Array:
        """(4,) ``[x, vx, y, vy]`` at time t."""
        ...

    def accel(self, t: float) -> Array:
        """(2,) the target's input u_k at time t."""
        ...


@dataclass(frozen=True)
class ConstantVelocity:
    """``x(t) = position + velocity t``; ``velocity = 0`` is a static target.  sigma = 0."""

    position: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)

    @property
    def sigma(self) -> float:
        return 0.0

    def state(self, t: float) -> Array:
        (x, y), (vx, vy) = self.position, self.velocity
        return np.array([x + vx * t, vx, y + vy * t, vy])

    def accel(self, t: float) -> Array:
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
        return self.max_accel if self._segments else 0.0

    def _find(self, t: float) -> tuple[Array, Array, Array]:
        for seg in self._segments:
            if t < seg.t0 + seg.duration:
                s, v, a = seg.s_v_a(max(t - seg.t0, 0.0))
                return seg.start + s * seg.direction, v * seg.direction, a * seg.direction
        return self._end, np.zeros(2), np.zeros(2)

    def state(self, t: float) -> Array:
        p, v, _ = self._find(t)
        return np.array([p[0], v[0], p[1], v[1]])

    def accel(self, t: float) -> Array:
        return self._find(t)[2]


@dataclass(frozen=True)
class TargetSet:
    """All targets, in file order."""

    motions: tuple[TargetMotion, ...]

    @property
    def sigma(self) -> float:
        return max((m.sigma for m in self.motions), default=0.0)

    def states(self, t: float) -> Array:
        """(T, 4) linear states of every target at time t."""
        if not self.motions:
            return np.zeros((0, 4))
        return np.stack([m.state(t) for m in self.motions])

    def accels(self, t: float) -> Array:
        if not self.motions:
            return np.zeros((0, 2))
        return np.stack([m.accel(t) for m in self.motions])
