"""Time-varying formations h_i(t) and the formation feed-forward gamma_i.

A formation of n followers provides ``h(t) -> (n, 4)`` and ``hdot(t) -> (n, 4)``
in the linear-state layout ``[hx, hx', hy, hy']``.  ``gamma_i = B~ (h_i' - A h_i)``
with ``B~ = (B'B)^-1 B'`` (gcc-math.md section 3; the paper prints the annihilator
``B-bar`` there, which would make gamma identically zero): the formation's own
acceleration ``[hx'', hy'']``.

Sampled control (``[controller] feedforward``): the law is computed at ``t_k = k T``
and held over the period T.  ``"continuous"`` feeds ``gamma_i(t_k)`` forward and
leaves an O(T) residual on a moving formation; ``"sampled"`` (the default, see
:func:`sampled_reference`) feeds forward what is exact for the zero-order hold of
the double integrator: a ring is tracked exactly at the samples.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from ._arrays import Array
from .errors import CorralError, FeasibilityError
from .model import BBAR, BTILDE, A


class Formation(Protocol):
    """What a formation must provide (shapes for n followers).

    Attributes
    ----------
    size : int
        The number n of followers it places.
    exact : bool, optional
        A class attribute: true when ``hdot`` is the analytic derivative of ``h``,
        so :func:`check_feasible` evaluates eq. (7) from the closed forms.
    """

    @property
    def size(self) -> int:
        """The number n of followers the formation places."""
        ...

    def h(self, t: float) -> Array:
        """The formation vector at time ``t`` (s), (n, 4) ``[hx, hx', hy, hy']``."""
        ...

    def hdot(self, t: float) -> Array:
        """Its time derivative at ``t``, (n, 4)."""
        ...


def gamma(h: Array, hdot: Array) -> Array:
    """The formation feed-forward ``gamma = B~ (h' - A h)``.

    Parameters
    ----------
    h, hdot : (n, 4) ndarray
        Formation vectors and their time derivatives, stacked per follower.

    Returns
    -------
    (n, 2) ndarray
        ``[hx'', hy'']``, the formation's own acceleration.
    """
    return np.asarray((hdot - h @ A.T) @ BTILDE.T)


def feasibility_residual(h: Array, hdot: Array) -> Array:
    """The residual ``B-bar (A h - h')`` of eq. (7) per follower.

    Parameters
    ----------
    h, hdot : (n, 4) ndarray
        Formation vectors and (claimed or estimated) time derivatives.

    Returns
    -------
    (n, 2) ndarray
        Zero for a feasible formation: the velocity entries of ``h`` minus the
        time derivative of its position entries.
    """
    return np.asarray((h @ A.T - hdot) @ BBAR.T)


@dataclass(frozen=True)
class Ring:
    """Followers on a circle of ``radius`` turning at ``angular_speed`` (rad/s).

    Follower j of n (file order) has phase ``rotation + 2 pi j / n``.  Serves the
    ``circle`` and ``polygon`` shapes (a regular n-gon is its vertices).

    Parameters
    ----------
    size : int
        The number n of followers.
    radius : float
        Circle radius (m).
    angular_speed : float, optional
        Turning rate (rad/s), counter-clockwise when positive; 0 by default.
    rotation : float, optional
        Phase of follower 0 at ``t = 0`` (rad).

    Examples
    --------
    >>> ring = Ring(size=4, radius=2.0, angular_speed=0.5)
    >>> ring.h(0.0).round(12) + 0.0  # rows [hx, hx', hy, hy'] of followers 0..3
    array([[ 2.,  0.,  0.,  1.],
           [ 0., -1.,  2.,  0.],
           [-2.,  0.,  0., -1.],
           [ 0.,  1., -2.,  0.]])
    >>> check_feasible(ring, ["R1", "R2", "R3", "R4"], horizon=10.0)  # exact: passes
    """

    size: int
    radius: float
    angular_speed: float = 0.0
    rotation: float = 0.0
    #: ``hdot`` is the analytic derivative of ``h``: feasible by construction.
    exact: ClassVar[bool] = True

    def __post_init__(self) -> None:
        """Refuse a size below 1 or a non-finite radius, speed or rotation, naming it."""
        if isinstance(self.size, bool) or not isinstance(self.size, int | np.integer) or self.size < 1:
            raise CorralError(f"Ring: size must be a whole number of followers >= 1, got {self.size!r}")
        for name in ("radius", "angular_speed", "rotation"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.number) or not math.isfinite(v):
                raise CorralError(f"Ring: {name} must be a finite number, got {v!r}")

    def _phase(self, t: float) -> Array:
        j = np.arange(self.size)
        return np.asarray(self.rotation + 2.0 * np.pi * j / self.size + self.angular_speed * t)

    def h(self, t: float) -> Array:
        """The followers' places on the circle at ``t``, (n, 4)."""
        a = self._phase(t)
        r, w = self.radius, self.angular_speed
        return np.stack([r * np.cos(a), -r * w * np.sin(a), r * np.sin(a), r * w * np.cos(a)], axis=1)

    def hdot(self, t: float) -> Array:
        """The analytic time derivative of :meth:`h`, (n, 4)."""
        a = self._phase(t)
        r, w = self.radius, self.angular_speed
        return np.stack([-r * w * np.sin(a), -r * w * w * np.cos(a), r * w * np.cos(a), -r * w * w * np.sin(a)], axis=1)


@dataclass(frozen=True)
class Offsets:
    """Constant offsets ``[dx, dy]`` per follower; ``Offsets.zeros(n)`` is the ``none`` shape.

    Parameters
    ----------
    offsets : tuple of (float, float)
        One ``(dx, dy)`` (m) per follower, in file order.

    Examples
    --------
    >>> line = Offsets(((0.0, 0.0), (1.0, 0.0), (2.0, 0.0)))
    >>> line.size
    3
    >>> line.h(5.0)
    array([[0., 0., 0., 0.],
           [1., 0., 0., 0.],
           [2., 0., 0., 0.]])
    >>> float(abs(gamma(line.h(0.0), line.hdot(0.0))).max())
    0.0
    """

    offsets: tuple[tuple[float, float], ...]
    #: Constant: feasible by construction.
    exact: ClassVar[bool] = True

    def __post_init__(self) -> None:
        """Refuse offsets that are not finite ``(dx, dy)`` pairs, naming the first bad one."""
        try:
            o = np.asarray(self.offsets, dtype=float)
        except (TypeError, ValueError):
            raise CorralError(f"Offsets: offsets must be (dx, dy) pairs of numbers, got {self.offsets!r:.80}") from None
        if o.size and (o.ndim != 2 or o.shape[1] != 2):
            raise CorralError(f"Offsets: offsets must be (dx, dy) pairs, got shape {o.shape}")
        bad = ~np.isfinite(o)
        if bad.any():
            i = int(np.argwhere(bad)[0][0])
            raise CorralError(f"Offsets: offsets[{i}] is not finite: {tuple(map(float, o[i]))}")

    @classmethod
    def zeros(cls, n: int) -> Offsets:
        """No formation for ``n`` followers: every offset zero (rendezvous)."""
        return cls(tuple((0.0, 0.0) for _ in range(n)))

    @property
    def size(self) -> int:
        """The number of followers."""
        return len(self.offsets)

    def h(self, t: float) -> Array:
        """The offsets as linear states ``[dx, 0, dy, 0]``, (n, 4), at any ``t``."""
        o = np.asarray(self.offsets, dtype=float).reshape(-1, 2)
        z = np.zeros(len(o))
        return np.stack([o[:, 0], z, o[:, 1], z], axis=1)

    def hdot(self, t: float) -> Array:
        """Zeros, (n, 4): the offsets do not move."""
        return np.zeros((self.size, 4))


@dataclass(frozen=True)
class CallableFormation:
    """A user formation from Python: ``fn(t) -> (n, 4)`` and optionally ``dfn(t) -> (n, 4)``.

    Without ``dfn`` the derivative is a central difference with step ``step``.
    Not ``exact``: :func:`check_feasible` checks it numerically, whatever ``dfn``
    claims.

    Parameters
    ----------
    size : int
        The number n of followers.
    fn : callable
        ``fn(t)`` returns the formation vector, anything reshapeable to (n, 4).
    dfn : callable or None, optional
        ``dfn(t)``, its time derivative; a central difference when None.
    step : float, optional
        The central difference's step (s).
    label : str, optional
        What it places, for messages; :func:`corral.problem.assemble` sets
        ``"subgroup G"``.

    Raises
    ------
    CorralError
        For a ``size`` below 1, an ``fn`` or ``dfn`` that is not callable, or a
        ``step`` that is not a finite time > 0.

    Examples
    --------
    A line of two followers sliding along x at 1 m/s (the velocity entries match
    the motion of the position entries, so eq. (7) holds):

    >>> slide = CallableFormation(2, lambda t: [[t, 1.0, 0.0, 0.0], [t + 1.0, 1.0, 0.0, 0.0]])
    >>> slide.hdot(3.0).round(6)
    array([[1., 0., 0., 0.],
           [1., 0., 0., 0.]])
    >>> check_feasible(slide, ["R1", "R2"], horizon=5.0)

    A velocity entry that disagrees with the motion is infeasible:

    >>> bad = CallableFormation(1, lambda t: [[t, 0.0, 0.0, 0.0]])
    >>> check_feasible(bad, ["R1"], horizon=5.0)
    Traceback (most recent call last):
    ...
    corral.errors.FeasibilityError: formation of follower R1 is infeasible (eq. 7) at t = 0 s: ...
    """

    size: int
    fn: Callable[[float], Array]
    dfn: Callable[[float], Array] | None = None
    step: float = 1e-5
    label: str = ""

    def __post_init__(self) -> None:
        """Refuse arguments no formation can have, naming the argument."""
        if isinstance(self.size, bool) or not isinstance(self.size, int | np.integer) or self.size < 1:
            raise CorralError(f"CallableFormation: size must be a whole number of followers >= 1, got {self.size!r}")
        for name, f in (("fn", self.fn), ("dfn", self.dfn)):
            if not callable(f) and not (name == "dfn" and f is None):
                raise CorralError(f"CallableFormation: {name} must be a callable of t, got {type(f).__name__}")
        ok = isinstance(self.step, int | float | np.number) and not isinstance(self.step, bool)
        if not ok or not (math.isfinite(self.step) and self.step > 0):
            raise CorralError(f"CallableFormation: step must be a finite time > 0 (s), got {self.step!r}")

    def _call(self, name: str, f: Callable[[float], Array], t: float) -> Array:
        """``f(t)`` as an (n, 4) float array, or a CorralError saying what it returned."""
        who = f"the formation of {self.label}" if self.label else "CallableFormation"
        try:
            out = f(t)
        except Exception as e:  # the user's code: its failure, said in one line
            raise CorralError(f"{who}: {name}(t = {t:g}) raised {type(e).__name__}: {e}") from e
        try:
            a = np.asarray(out, dtype=float)
        except (TypeError, ValueError):
            raise CorralError(
                f"{who}: {name}(t = {t:g}) must return numbers of shape ({self.size}, 4), got {type(out).__name__}"
            ) from None
        if a.size != 4 * self.size:
            raise CorralError(
                f"{who}: {name}(t = {t:g}) must return shape ({self.size}, 4) (a row [hx, hx', hy, hy'] per "
                f"follower), got shape {a.shape}"
            )
        return a.reshape(self.size, 4)

    def h(self, t: float) -> Array:
        """``fn(t)`` as an (n, 4) float array.

        Raises
        ------
        CorralError
            If ``fn`` raises, or returns something that is not ``n * 4`` numbers.
        """
        return self._call("fn", self.fn, t)

    def hdot(self, t: float) -> Array:
        """``dfn(t)``, or the central difference of :meth:`h` at ``t``, (n, 4)."""
        if self.dfn is not None:
            return self._call("dfn", self.dfn, t)
        e = self.step
        return (self.h(t + e) - self.h(t - e)) / (2.0 * e)

    def validate(self) -> None:
        """Call ``fn`` (and ``dfn``) at t = 0: each must give (n, 4) finite numbers.

        Raises
        ------
        CorralError
            Naming :attr:`label`, the function and what it returned.
        """
        who = f"the formation of {self.label}" if self.label else "CallableFormation"
        for name, value in (("fn", self.h(0.0)), ("dfn" if self.dfn is not None else "its derivative", self.hdot(0.0))):
            bad = ~np.isfinite(value)
            if bad.any():
                i, j = (int(v) for v in np.argwhere(bad)[0])
                raise CorralError(
                    f"{who}: {name}(t = 0) is not finite at row {i}, column {j}: got {float(value[i, j])!r}"
                )


@dataclass(frozen=True)
class TeamFormation:
    """All followers' formations: ``parts`` pairs follower indices with a formation.

    Parameters
    ----------
    M : int
        The number of followers of the team.
    parts : tuple of (tuple of int, Formation)
        Each subgroup's follower indices (rows of the team arrays) and the
        formation that places them; followers in no part get zeros.
    """

    M: int
    parts: tuple[tuple[tuple[int, ...], Formation], ...] = field(default=())

    def h(self, t: float) -> Array:
        """The team's formation vector at ``t``, (M, 4)."""
        out = np.zeros((self.M, 4))
        for idx, f in self.parts:
            out[list(idx)] = f.h(t)
        return out

    def hdot(self, t: float) -> Array:
        """Its time derivative, (M, 4)."""
        out = np.zeros((self.M, 4))
        for idx, f in self.parts:
            out[list(idx)] = f.hdot(t)
        return out

    def gamma(self, t: float) -> Array:
        """The feed-forward :func:`gamma` of the whole team at ``t``, (M, 2)."""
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
    of the difference to ``rtol * (1 + max |h|)``.

    Parameters
    ----------
    formation : Formation
        The formation of n followers.
    names : sequence of str
        The n followers' names, for the error.
    horizon : float
        End of the checked interval (s); negative counts as 0.
    samples : int, optional
        Number of equally spaced times checked, both ends included.
    rtol : float, optional
        Relative tolerance of the numerical check.

    Raises
    ------
    FeasibilityError
        Naming the first follower and time where eq. (7) fails (a NaN residual
        fails too).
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


def ring_velocity_scale(angular_speed: float, period: float) -> float:
    """``alpha = tan(wT/2) / (wT/2)``: a ring's velocity scale exact for the zero-order hold.

    The double integrator with ``u`` held over ``[t_k, t_k + T]`` moves as
    ``p_{k+1} = p_k + T v_k + T^2/2 u_k``, ``v_{k+1} = v_k + T u_k``.  With
    ``p_k = r e^{i w k T}`` (a ring turning at w) this is consistent, with
    ``u_k = (v_{k+1} - v_k) / T``, iff ``v_k = alpha i w p_k``: then
    ``1 + alpha i w T (1 + e^{iwT}) / 2 = e^{iwT}``, i.e.
    ``alpha = 2 (e^{iwT} - 1) / (i w T (e^{iwT} + 1)) = tan(wT/2) / (wT/2)``.

    Examples
    --------
    >>> ring_velocity_scale(0.0, 0.05), round(ring_velocity_scale(1.0, 0.05), 9)
    (1.0, 1.000208385)
    """
    x = 0.5 * angular_speed * period
    if x == 0.0:
        return 1.0
    return math.tan(x) / x


def ring_coefficients(radius: float, angular_speed: float, period: float | None) -> tuple[float, float, float]:
    """``(vs, g1, g2)``: a ring's velocity amplitude and feed-forward coefficients.

    At phase ``a`` the reference's velocity is ``vs (-sin a, cos a)`` and the
    feed-forward ``(g1 sin a - g2 cos a, -g1 cos a - g2 sin a)``.

    ``period`` None is the continuous feed-forward (``vs = r w``, ``g1 = 0``,
    ``g2 = r w^2``: ``gamma = h''``); a period T the one exact for the zero-order
    hold: ``vs = alpha r w`` (:func:`ring_velocity_scale`) and ``gamma_k = (v(a_k +
    wT) - v(a_k)) / T``, i.e. ``g1 = vs (1 - cos wT) / T`` (as ``2 sin^2(wT/2)``)
    and ``g2 = vs sin(wT) / T``.
    """
    r, w = float(radius), float(angular_speed)
    if period is None or period <= 0.0:
        return r * w, 0.0, r * w * w
    vs = ring_velocity_scale(w, period) * r * w
    half = math.sin(0.5 * w * period)
    return vs, vs * 2.0 * half * half / period, vs * math.sin(w * period) / period


def sampled_reference(f: Formation, t: float, period: float | None) -> tuple[Array, Array]:
    """The reference the sampled law tracks at ``t`` and the feed-forward held from ``t``.

    Parameters
    ----------
    f : Formation
        A subgroup's formation.
    t : float
        A sampling instant (s).
    period : float or None
        The control period T (s) for the feed-forward exact for the zero-order
        hold; None for the continuous one, ``(f.h(t), gamma(f.h(t), f.hdot(t)))``.

    Returns
    -------
    h : (n, 4) ndarray
        A :class:`Ring`'s places with velocity entries scaled by
        :func:`ring_velocity_scale` (the velocity the held input realises at the
        samples); any other formation's own ``h(t)``.
    gamma : (n, 2) ndarray
        A ring's ``(v(t + T) - v(t)) / T`` of that velocity (its position is then
        tracked exactly at the samples); zero for :class:`Offsets`; for any other
        formation ``(h'(t + T) - h'(t)) / T`` of its velocity entries (velocity
        exact at the samples, position within O(T^3)).

    Examples
    --------
    >>> ring = Ring(3, 0.2, 0.5)
    >>> h, g = sampled_reference(ring, 0.0, None)
    >>> bool(np.allclose(g, gamma(ring.h(0.0), ring.hdot(0.0))))
    True
    >>> h, g = sampled_reference(ring, 0.0, 0.1)  # the held input lands on the ring at t = T
    >>> p = h[:, [0, 2]] + 0.1 * h[:, [1, 3]] + 0.005 * g
    >>> bool(np.allclose(p, ring.h(0.1)[:, [0, 2]], rtol=0, atol=1e-15))
    True
    """
    if period is None or period <= 0.0:
        h = f.h(t)
        return h, gamma(h, f.hdot(t))
    if type(f) is Ring:
        vs, g1, g2 = ring_coefficients(f.radius, f.angular_speed, period)
        a = f._phase(t)
        ca, sa = np.cos(a), np.sin(a)
        r = f.radius
        h = np.stack([r * ca, -vs * sa, r * sa, vs * ca], axis=1)
        return h, np.stack([g1 * sa - g2 * ca, -g1 * ca - g2 * sa], axis=1)
    h = f.h(t)
    if type(f) is Offsets:
        return h, np.zeros((f.size, 2))
    ahead = np.asarray(f.h(t + period))
    return h, np.asarray((ahead[:, [1, 3]] - h[:, [1, 3]]) / period)


def team_reference(team: TeamFormation, t: float, period: float | None) -> tuple[Array, Array]:
    """:func:`sampled_reference` of every part of a team: ``(h (M, 4), gamma (M, 2))``."""
    if period is None or period <= 0.0:
        h = team.h(t)
        return h, gamma(h, team.hdot(t))
    h, g = np.zeros((team.M, 4)), np.zeros((team.M, 2))
    for idx, f in team.parts:
        h[list(idx)], g[list(idx)] = sampled_reference(f, t, period)
    return h, g
