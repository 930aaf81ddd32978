"""Time-varying formations h_i(t) and the formation feed-forward gamma_i.

A formation of n followers provides ``h(t) -> (n, 4)`` and ``hdot(t) -> (n, 4)``
in the linear-state layout ``[hx, hx', hy, hy']``.  ``gamma_i = B~ (h_i' - A h_i)``
with ``B~ = (B'B)^-1 B'`` (gcc-math.md section 3; the paper prints the annihilator
``B-bar`` there, which would make gamma identically zero): the formation's own
acceleration ``[hx'', hy'']``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from ._arrays import Array
from .errors import FeasibilityError
from .model import BBAR, BTILDE, A


class Formation(Protocol):
    """What a formation must provide (shapes for n followers)."""

    @property
    def size(self) -> int: ...

    def h(self, t: float) -> Array:
        """(n, 4) formation vector at time t."""
        ...

    def hdot(self, t: float) -> Array:
        """(n, 4) its time derivative."""
        ...


def gamma(h: Array, hdot: Array) -> Array:
    """``gamma = B~ (h' - A h)`` for stacked (n, 4) arrays; returns (n, 2)."""
    return np.asarray((hdot - h @ A.T) @ BTILDE.T)


def feasibility_residual(h: Array, hdot: Array) -> Array:
    """``B-bar (A h - h')`` per follower, (n, 2); zero for a feasible formation (eq. 7)."""
    return np.asarray((h @ A.T - hdot) @ BBAR.T)


@dataclass(frozen=True)
class Ring:
    """Followers on a circle of ``radius`` turning at ``angular_speed`` (rad/s).

    Follower j of n (file order) has phase ``rotation + 2 pi j / n``.  Serves the
    ``circle`` and ``polygon`` shapes (a regular n-gon is its vertices).
    """

    size: int
    radius: float
    angular_speed: float = 0.0
    rotation: float = 0.0
    #: ``hdot`` is the analytic derivative of ``h``: feasible by construction.
    exact: ClassVar[bool] = True

    def _phase(self, t: float) -> Array:
        j = np.arange(self.size)
        return np.asarray(self.rotation + 2.0 * np.pi * j / self.size + self.angular_speed * t)

    def h(self, t: float) -> Array:
        a = self._phase(t)
        r, w = self.radius, self.angular_speed
        return np.stack([r * np.cos(a), -r * w * np.sin(a), r * np.sin(a), r * w * np.cos(a)], axis=1)

    def hdot(self, t: float) -> Array:
        a = self._phase(t)
        r, w = self.radius, self.angular_speed
        return np.stack([-r * w * np.sin(a), -r * w * w * np.cos(a), r * w * np.cos(a), -r * w * w * np.sin(a)], axis=1)


@dataclass(frozen=True)
class Offsets:
    """Constant offsets ``[dx, dy]`` per follower; ``Offsets.zeros(n)`` is the ``none`` shape."""

    offsets: tuple[tuple[float, float], ...]
    #: Constant: feasible by construction.
    exact: ClassVar[bool] = True

    @classmethod
    def zeros(cls, n: int) -> Offsets:
        return cls(tuple((0.0, 0.0) for _ in range(n)))

    @property
    def size(self) -> int:
        return len(self.offsets)

    def h(self, t: float) -> Array:
        o = np.asarray(self.offsets, dtype=float).reshape(-1, 2)
        z = np.zeros(len(o))
        return np.stack([o[:, 0], z, o[:, 1], z], axis=1)

    def hdot(self, t: float) -> Array:
        return np.zeros((self.size, 4))


@dataclass(frozen=True)
class CallableFormation:
    """A user formation from Python: ``fn(t) -> (n, 4)`` and optionally ``dfn(t) -> (n, 4)``.

    Without ``dfn`` the derivative is a central difference with step ``step``.
    """

    size: int
    fn: Callable[[float], Array]
    dfn: Callable[[float], Array] | None = None
    step: float = 1e-5

    def h(self, t: float) -> Array:
        return np.asarray(self.fn(t), dtype=float).reshape(self.size, 4)

    def hdot(self, t: float) -> Array:
        if self.dfn is not None:
            return np.asarray(self.dfn(t), dtype=float).reshape(self.size, 4)
        e = self.step
        return (self.h(t + e) - self.h(t - e)) / (2.0 * e)


@dataclass(frozen=True)
class TeamFormation:
    """All followers' formations: ``parts`` pairs follower indices with a formation."""

    M: int
    parts: tuple[tuple[tuple[int, ...], Formation], ...] = field(default=())

    def h(self, t: float) -> Array:
        out = np.zeros((self.M, 4))
        for idx, f in self.parts:
            out[list(idx)] = f.h(t)
        return out

    def hdot(self, t: float) -> Array:
        out = np.zeros((self.M, 4))
        for idx, f in self.parts:
            out[list(idx)] = f.hdot(t)
        return out

    def gamma(self, t: float) -> Array:
        return gamma(self.h(t), self.hdot(t))


def check_feasible(
    formation: Formation,
    names: Sequence[str],
    horizon: float,
    samples: int = 257,
    rtol: float = 1e-6,
) -> None:
    """Check eq. (7) over ``[0, horizon]``.

    A formation whose ``hdot`` is the analytic derivative of its ``h`` (the
    built-in :class:`Ring` and :class:`Offsets`, marked ``exact``) is feasible by
    construction: its residual ``B-bar (A h - h')`` is evaluated from the two
    closed forms, at any time, rotation or speed.  Anything else (a Python
    callable) is checked numerically, whatever its ``hdot`` claims: the velocity
    entries of h must equal the time derivative of its position entries,
    estimated by a Richardson-extrapolated central difference (error O(step^4))
    with a step scaled to the time and a tolerance that adds the rounding error
    of the difference to ``rtol * (1 + max |h|)``.  Raises
    :class:`FeasibilityError` naming the first follower and time where they differ.
    """
    ts = np.linspace(0.0, max(horizon, 0.0), samples)
    exact = getattr(formation, "exact", False)
    for t in ts:
        t = float(t)
        h = formation.h(t)
        if exact:
            res = np.abs(feasibility_residual(h, formation.hdot(t))).max(axis=1)
            tol = 1e-12 * (1.0 + np.abs(h).max())
        else:
            e = 1e-4 * max(1.0, abs(t) * 1e-6)  # a step the time's own rounding cannot swamp
            pos = [0, 2]

            def central(step: float, t: float = t, pos: list[int] = pos) -> Array:
                return (formation.h(t + step)[:, pos] - formation.h(t - step)[:, pos]) / (2 * step)

            numeric = np.zeros_like(h)  # only the position entries of h' enter eq. (7)
            numeric[:, pos] = (4.0 * central(e) - central(2 * e)) / 3.0
            res = np.abs(feasibility_residual(h, numeric)).max(axis=1)
            rounding = (np.spacing(max(abs(t), 1.0)) * np.abs(h).max() + np.spacing(np.abs(h).max())) / e
            tol = rtol * (1.0 + np.abs(h).max()) + 100.0 * rounding
        bad = np.flatnonzero(~(res <= tol))  # a NaN residual is infeasible too
        if bad.size:
            i = int(bad[0])
            raise FeasibilityError(names[i], t, float(res[i]))
