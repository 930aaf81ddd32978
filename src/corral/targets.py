"""Target motion models.

Each gives the target's linear state ``[x, vx, y, vy]`` and its input ``u_k``
(acceleration) in closed form at any time, and the bound ``sigma >= |u_k(t)|``
for all t (Assumption 4), computed, never asked for (but for a
:class:`CallableTarget`, whose bound is the user's and is checked by sampling).

Each built-in motion also declares its compiled form (:meth:`compiled`, a
:class:`CompiledMotion` the compiled engine evaluates with the same formula, or
None without one) and its states over many times at once (:meth:`paths`), so
that no caller switches on a motion's type.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from fractions import Fraction
from functools import lru_cache
from typing import Any, Protocol

import numpy as np

from ._arrays import Array
from .errors import CorralError


class TargetMotion(Protocol):
    """What a target motion must provide: its state, its input and their bound.

    A motion may also give ``paths(ts)`` (its states over many times at once),
    ``compiled()`` (its :class:`CompiledMotion`, or None), ``extent(horizon)``
    and ``max_speed``; :func:`motion_paths`, :func:`compiled_motion`,
    :func:`extent` and :func:`max_speed` use them, or fall back on ``state``
    and ``accel`` (and no compiled form: the reference engine) without them.
    """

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


#: The kinds of :class:`CompiledMotion`, each one formula of the compiled engine.
COMPILED_KINDS = ("line", "legs", "sinusoid", "spline", "loop")


@dataclass(frozen=True)
class CompiledMotion:
    """A motion's compiled form: one row of numbers and a table of pieces.

    Attributes
    ----------
    kind : str
        One of :data:`COMPILED_KINDS`: ``"line"`` (``x + vx t``, ``y + vy t``),
        ``"legs"`` (:class:`Waypoints`' legs, then at rest at ``(x, y)``),
        ``"sinusoid"`` (``x + ax sin(wx t + px)``, ``y + ay sin(wy t + py)``, one
        piece ``[ax, wx, px, ay, wy, py]``), ``"spline"`` (cubic pieces, then at
        rest at ``(x, y)``) or ``"loop"`` (cubic pieces repeated with the period
        the last piece ends at).
    row : (float, float, float, float)
        ``(x, y, vx, vy)``.
    pieces : (n, k) ndarray
        ``"legs"``: (n, 9) legs ``[t0, x, y, dx, dy, t_acc, t_cruise, v_peak,
        accel]``; ``"sinusoid"``: (1, 6); ``"spline"``, ``"loop"``: (n, 10) pieces
        ``[t0, t1, cx3, cx2, cx1, cx0, cy3, cy2, cy1, cy0]`` (``x = cx0 + s (cx1 +
        s (cx2 + s cx3))`` at ``s = t - t0``); ``"line"``: (0, 0).
    """

    kind: str
    row: tuple[float, float, float, float]
    pieces: Array = field(default_factory=lambda: np.zeros((0, 0)))


def motion_paths(m: TargetMotion, ts: Array) -> tuple[Array, Array, Array]:
    """(N, 2) position, velocity and acceleration of one motion at the times ts (N,).

    The motion's own :meth:`paths` when it has one, else one call of ``state``
    and ``accel`` a time.
    """
    paths = getattr(m, "paths", None)
    if paths is not None:
        out: tuple[Array, Array, Array] = paths(ts)
        return out
    xs = np.stack([np.asarray(m.state(float(t)), dtype=float) for t in ts]).reshape(-1, 4)
    us = np.stack([np.asarray(m.accel(float(t)), dtype=float) for t in ts]).reshape(-1, 2)
    return xs[:, [0, 2]], xs[:, [1, 3]], us


def compiled_motion(m: TargetMotion) -> CompiledMotion | None:
    """The motion's compiled form (its :meth:`compiled`), or None without one."""
    form = getattr(m, "compiled", None)
    return None if form is None else form()


def max_speed(m: TargetMotion, horizon: float) -> float:
    """The largest speed the motion reaches (m/s): its ``max_speed`` or, without one, sampled over ``[0, horizon]``."""
    v = getattr(m, "max_speed", None)
    if v is not None:
        return float(v)
    _, vel, _ = motion_paths(m, np.linspace(0.0, max(horizon, 0.0), 1001))
    return float(np.hypot(vel[:, 0], vel[:, 1]).max(initial=0.0))


def extent(m: TargetMotion, horizon: float) -> Array:
    """(K, 2) points whose box holds the motion's path over ``[0, horizon]``.

    The motion's ``extent`` when it has one, else samples of its path.
    """
    own = getattr(m, "extent", None)
    if own is not None:
        out: Array = own(horizon)
        return out
    return motion_paths(m, np.linspace(0.0, max(horizon, 0.0), 1001))[0]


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

    @property
    def max_speed(self) -> float:
        """``|velocity|`` (m/s)."""
        return math.hypot(*self.velocity)

    def state(self, t: float) -> Array:
        """``[x, vx, y, vy]`` at ``t``, (4,)."""
        (x, y), (vx, vy) = self.position, self.velocity
        return np.array([x + vx * t, vx, y + vy * t, vy])

    def accel(self, t: float) -> Array:
        """Zeros, (2,)."""
        return np.zeros(2)

    def paths(self, ts: Array) -> tuple[Array, Array, Array]:
        """(N, 2) position, velocity and acceleration at the times ts (N,)."""
        N = len(ts)
        p0, v0 = np.asarray(self.position, dtype=float), np.asarray(self.velocity, dtype=float)
        return p0 + ts[:, None] * v0, np.broadcast_to(v0, (N, 2)), np.zeros((N, 2))

    def extent(self, horizon: float) -> Array:
        """Its positions at 0 and ``horizon``, (2, 2)."""
        return np.stack([self.state(0.0), self.state(float(horizon))])[:, [0, 2]]

    def compiled(self) -> CompiledMotion:
        """A ``"line"``."""
        (x, y), (vx, vy) = self.position, self.velocity
        return CompiledMotion("line", (float(x), float(y), float(vx), float(vy)))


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
    target stays there (the waypoints do not loop).  The input is piecewise
    constant, so sigma = max_accel.

    Parameters
    ----------
    position : sequence of float
        Start ``(x, y)`` (m), at rest at ``t = 0``; not one of the waypoints.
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

    @property
    def max_speed(self) -> float:
        """``speed`` (m/s; a bound: a short leg peaks lower), 0 without waypoints."""
        return self.speed if self.waypoints else 0.0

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

    def paths(self, ts: Array) -> tuple[Array, Array, Array]:
        """(N, 2) position, velocity and acceleration at the times ts (N,)."""
        N = len(ts)
        pos = np.broadcast_to(np.asarray(self._end, dtype=float), (N, 2)).copy()
        vel, acc = np.zeros((N, 2)), np.zeros((N, 2))
        done = np.zeros(N, dtype=bool)
        for seg in self._segments:
            inside = ~done & (ts < seg.t0 + seg.duration)
            tau = np.maximum(ts[inside] - seg.t0, 0.0)
            a, ta, tc, vp = seg.accel, seg.t_acc, seg.t_cruise, seg.v_peak
            s1 = 0.5 * a * ta * ta
            r = np.clip(tau - ta - tc, 0.0, ta)
            braking = s1 + vp * tc + vp * r - 0.5 * a * r * r
            s = np.where(tau <= ta, 0.5 * a * tau * tau, np.where(tau <= ta + tc, s1 + vp * (tau - ta), braking))
            v = np.where(tau <= ta, a * tau, np.where(tau <= ta + tc, vp, vp - a * r))
            u = np.where(tau <= ta, a, np.where(tau <= ta + tc, 0.0, -a))
            pos[inside] = seg.start + s[:, None] * seg.direction
            vel[inside] = v[:, None] * seg.direction
            acc[inside] = u[:, None] * seg.direction
            done |= inside
        return pos, vel, acc

    def extent(self, horizon: float) -> Array:
        """Its start and waypoints, (n + 1, 2): the legs are straight."""
        return np.asarray([self.position, *self.waypoints], dtype=float)

    def compiled(self) -> CompiledMotion:
        """``"legs"``: a leg a row, then at rest at the last waypoint."""
        legs = [[s.t0, *s.start, *s.direction, s.t_acc, s.t_cruise, s.v_peak, s.accel] for s in self._segments]
        end = self._end
        return CompiledMotion("legs", (float(end[0]), float(end[1]), 0.0, 0.0), np.array(legs).reshape(-1, 9))


# ----------------------------------------------------------------------------- sinusoids


class _Sinusoidal:
    """``x = x0 + ax sin(wx t + px)``, ``y = y0 + ay sin(wy t + py)``: the formula of a circle and a Lissajous curve.

    Subclasses give :meth:`terms`; both engines evaluate it the same way.
    """

    def terms(self) -> tuple[float, float, float, float, float, float, float, float]:
        """``(x0, y0, ax, wx, px, ay, wy, py)``."""
        raise NotImplementedError

    def state(self, t: float) -> Array:
        """``[x, vx, y, vy]`` at ``t``, (4,)."""
        x0, y0, ax, wx, px, ay, wy, py = self.terms()
        a, b = wx * t + px, wy * t + py
        return np.array([x0 + ax * math.sin(a), ax * wx * math.cos(a), y0 + ay * math.sin(b), ay * wy * math.cos(b)])

    def accel(self, t: float) -> Array:
        """``[-ax wx^2 sin(wx t + px), -ay wy^2 sin(wy t + py)]``, (2,)."""
        _, _, ax, wx, px, ay, wy, py = self.terms()
        return np.array([-(ax * wx * wx) * math.sin(wx * t + px), -(ay * wy * wy) * math.sin(wy * t + py)])

    def paths(self, ts: Array) -> tuple[Array, Array, Array]:
        """(N, 2) position, velocity and acceleration at the times ts (N,)."""
        x0, y0, ax, wx, px, ay, wy, py = self.terms()
        a, b = wx * ts + px, wy * ts + py
        sa, ca, sb, cb = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
        pos = np.stack([x0 + ax * sa, y0 + ay * sb], axis=-1)
        vel = np.stack([ax * wx * ca, ay * wy * cb], axis=-1)
        acc = np.stack([-(ax * wx * wx) * sa, -(ay * wy * wy) * sb], axis=-1)
        return pos, vel, acc

    @property
    def max_speed(self) -> float:
        """``sqrt(ax^2 wx^2 + ay^2 wy^2)`` (m/s; a bound, reached when both cosines are +-1 at once)."""
        _, _, ax, wx, _, ay, wy, _ = self.terms()
        return math.hypot(ax * wx, ay * wy)

    def extent(self, horizon: float) -> Array:
        """The corners of its box ``[x0 +- ax] x [y0 +- ay]``, (2, 2)."""
        x0, y0, ax, _, _, ay, _, _ = self.terms()
        return np.array([[x0 - abs(ax), y0 - abs(ay)], [x0 + abs(ax), y0 + abs(ay)]])

    def compiled(self) -> CompiledMotion:
        """``"sinusoid"``: ``(x0, y0)`` and the piece ``[ax, wx, px, ay, wy, py]``."""
        x0, y0, ax, wx, px, ay, wy, py = self.terms()
        return CompiledMotion("sinusoid", (x0, y0, 0.0, 0.0), np.array([[ax, wx, px, ay, wy, py]]))


@dataclass(frozen=True)
class CircularMotion(_Sinusoidal):
    """Round ``center`` at ``radius``, at ``angular_speed`` from ``phase``: sigma = ``radius angular_speed^2``.

    ``x = cx + r cos(w t + phase)``, ``y = cy + r sin(w t + phase)``, evaluated as
    the sinusoid ``x = cx + r sin(w t + phase + pi/2)`` (the compiled engine's
    formula); ``angular_speed = 0`` is a point at rest.

    Parameters
    ----------
    center : (float, float)
        Centre (m).
    radius : float
        Radius (m), > 0.
    angular_speed : float
        Rate (rad/s; > 0 anticlockwise).
    phase : float, optional
        Angle at ``t = 0`` (rad), from the x axis.

    Examples
    --------
    >>> c = CircularMotion((1.0, 0.0), 2.0, 0.5)
    >>> c.position, c.sigma
    ((3.0, 0.0), 0.5)
    >>> c.state(0.0).round(12)
    array([3., 0., 0., 1.])
    """

    center: tuple[float, float]
    radius: float
    angular_speed: float
    phase: float = 0.0

    @property
    def position(self) -> tuple[float, float]:
        """Where it starts, ``center + radius (cos phase, sin phase)`` (m)."""
        r, p = self.radius, self.phase
        return (self.center[0] + r * math.cos(p), self.center[1] + r * math.sin(p))

    @property
    def sigma(self) -> float:
        """``radius angular_speed^2``, exactly (m/s^2)."""
        return abs(self.radius) * self.angular_speed**2

    def terms(self) -> tuple[float, float, float, float, float, float, float, float]:
        """``(cx, cy, r, w, phase + pi/2, r, w, phase)``."""
        r, w, p = float(self.radius), float(self.angular_speed), float(self.phase)
        return (float(self.center[0]), float(self.center[1]), r, w, p + 0.5 * math.pi, r, w, p)


#: A frequency ratio ``wx / wy`` within this relative distance of ``p / q`` is taken as ``p / q``.
RATIO_TOLERANCE = 1e-12
#: The largest denominator ``q`` of a frequency ratio taken as rational.
RATIO_MAX_DENOMINATOR = 64


def lissajous_sigma(amplitude: Sequence[float], frequency: Sequence[float], phase: Sequence[float]) -> float:
    """A bound on ``|u(t)|`` over all t of a Lissajous motion, never below the sup.

    ``|u|^2 = A sin^2(wx t + px) + B sin^2(wy t + py)`` with ``A = ax^2 wx^4``,
    ``B = ay^2 wy^4``.  With a frequency at zero, the other axis's ``a w^2``
    (exact).  When ``wx / wy`` is a ratio ``p / q`` of whole numbers (``q`` at most
    :data:`RATIO_MAX_DENOMINATOR`, within :data:`RATIO_TOLERANCE`, so that
    ``[0.1, 0.3]`` counts as 1:3), ``|u|^2`` repeats with the common period
    ``2 pi q / |wy|``: it is sampled densely over one period and the samples'
    maximum raised by the smaller of two margins, each a true bound: the
    Lipschitz margin ``(A |wx| + B |wy|) h / 2`` (h the spacing;
    ``|d/dt sin^2(w t + p)| <= |w|``) and, the derivative being 0 at the
    maximum, the curvature margin ``max|f''| h^2 / 8`` with
    ``max|f''| = 2 (A wx^2 + B wy^2)``.  Otherwise (incommensurate
    frequencies: the curve comes arbitrarily close to every phase pair) the sup
    over all time, ``sqrt(A + B)``.  Never above ``sqrt(A + B)``.

    Parameters
    ----------
    amplitude, frequency, phase : (float, float)
        ``[ax, ay]`` (m), ``[wx, wy]`` (rad/s), ``[px, py]`` (rad).

    Returns
    -------
    float
        The bound (m/s^2).

    Examples
    --------
    A figure-eight, whose sup is ``sqrt(65^2 / 256) = 4.0625``:

    >>> round(lissajous_sigma((1.0, 1.0), (1.0, 2.0), (0.0, 0.0)), 4)
    4.0625
    >>> round(lissajous_sigma((1.0, 1.0), (1.0, 2.0**0.5), (0.0, 0.0)), 12)  # incommensurate: sqrt(1 + 4)
    2.2360679775
    """
    (ax, ay), (wx, wy), (px, py) = amplitude, frequency, phase
    A, B = (ax * wx * wx) ** 2, (ay * wy * wy) ** 2
    full = math.sqrt(A + B)
    if wx == 0.0 or wy == 0.0 or A == 0.0 or B == 0.0:
        return full  # one axis does not accelerate: the other's sine reaches 1
    r = wx / wy
    f = Fraction(r).limit_denominator(RATIO_MAX_DENOMINATOR)
    if f == 0 or abs(float(f) - r) > RATIO_TOLERANCE * abs(r):
        return full
    p, q = abs(f.numerator), f.denominator
    period = 2.0 * math.pi * q / abs(wy)
    n = 4096 * (p + q) + 1
    ts = np.linspace(0.0, period, n)
    # the frequencies as the exact ratio (so that the samples repeat with the period)
    wy0 = wy
    wx0 = math.copysign(abs(wy) * p / q, wx)
    vals = A * np.sin(wx0 * ts + px) ** 2 + B * np.sin(wy0 * ts + py) ** 2
    h = period / (n - 1)
    lipschitz = (A * abs(wx0) + B * abs(wy0)) * h / 2.0
    # at the maximum f' = 0, and the nearest sample is within h / 2: f(t*) - f(t_j) <= max|f''| (h / 2)^2 / 2
    curvature = 2.0 * (A * wx0 * wx0 + B * wy0 * wy0) * h * h / 8.0
    bound = float(vals.max()) + min(lipschitz, curvature)
    return min(math.sqrt(bound), full)


@dataclass(frozen=True)
class Lissajous(_Sinusoidal):
    """``x = x0 + ax sin(wx t + px)``, ``y = y0 + ay sin(wy t + py)`` about ``position = (x0, y0)``.

    A figure-eight is ``frequency = (w, 2 w)``.  sigma is :func:`lissajous_sigma`:
    sampled over the common period with a Lipschitz margin when ``wx / wy`` is a
    ratio of small whole numbers, else ``sqrt(ax^2 wx^4 + ay^2 wy^4)``.

    Parameters
    ----------
    position : (float, float)
        The centre ``(x0, y0)`` (m); the target starts at
        ``(x0 + ax sin px, y0 + ay sin py)``.
    amplitude : (float, float)
        ``(ax, ay)`` (m).
    frequency : (float, float)
        ``(wx, wy)`` (rad/s).
    phase : (float, float), optional
        ``(px, py)`` (rad).

    Examples
    --------
    >>> eight = Lissajous((0.0, 0.0), (2.0, 1.0), (0.5, 1.0))
    >>> eight.state(0.0)
    array([0., 1., 0., 1.])
    >>> round(eight.sigma, 4)
    1.0625
    """

    position: tuple[float, float]
    amplitude: tuple[float, float]
    frequency: tuple[float, float]
    phase: tuple[float, float] = (0.0, 0.0)

    @property
    def sigma(self) -> float:
        """:func:`lissajous_sigma` of its amplitude, frequency and phase (m/s^2)."""
        return _lissajous_sigma_cached(tuple(self.amplitude), tuple(self.frequency), tuple(self.phase))

    def terms(self) -> tuple[float, float, float, float, float, float, float, float]:
        """``(x0, y0, ax, wx, px, ay, wy, py)``."""
        (x0, y0), (ax, ay), (wx, wy), (px, py) = self.position, self.amplitude, self.frequency, self.phase
        return (float(x0), float(y0), float(ax), float(wx), float(px), float(ay), float(wy), float(py))


@lru_cache(maxsize=1024)
def _lissajous_sigma_cached(amplitude: Any, frequency: Any, phase: Any) -> float:
    """:func:`lissajous_sigma`, once for each (hashable) tuple of arguments."""
    return lissajous_sigma(amplitude, frequency, phase)


# ----------------------------------------------------------------------------- cubic splines


def _distinct(waypoints: Sequence[Sequence[float]], closed: bool) -> list[tuple[float, float]]:
    """The waypoints without repeats in a row (nor, closed, a last equal to the first)."""
    pts: list[tuple[float, float]] = []
    for w in waypoints:
        p = (float(w[0]), float(w[1]))
        if not pts or p != pts[-1]:
            pts.append(p)
    if closed and len(pts) > 1 and pts[-1] == pts[0]:
        pts.pop()
    return pts


#: Gauss-Legendre nodes and weights on [0, 1] for the arc length of a cubic piece.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)
_GL_X, _GL_W = 0.5 * (_GL_X + 1.0), 0.5 * _GL_W


class Spline:
    """A cubic spline through ``waypoints`` (scipy's ``CubicSpline``), traversed at the mean ``speed``.

    Parametrised by time: the knots at the cumulative chord lengths / ``speed``,
    then the times rescaled once so that the arc length (Gauss-Legendre
    quadrature, 16 nodes a piece) over the duration is ``speed`` exactly.
    ``closed``: periodic (``bc_type="periodic"``, the first waypoint appended at
    the end unless it is there already), looping forever; open: clamped (at rest
    at the first and the last waypoint), then at rest at the last waypoint.  The
    target starts at the first waypoint.  On each piece the acceleration is
    linear in t, so sigma (its largest norm) is exactly the largest over the
    pieces' ends.

    Parameters
    ----------
    waypoints : sequence of (float, float)
        The points (m); repeats in a row count once; at least 2 distinct points
        (3 when closed).
    speed : float
        Mean speed along the path (m/s), > 0.
    closed : bool, optional
        Loop through the first waypoint again (periodic).

    Attributes
    ----------
    period : float
        The duration of one pass (s): when an open spline arrives, or a closed
        one's period.
    length : float
        The path's arc length (m).

    Raises
    ------
    CorralError
        Too few distinct waypoints, or a speed that is not finite and > 0.

    Examples
    --------
    >>> s = Spline([(0.0, 0.0), (4.0, 0.0)], speed=1.0)
    >>> round(s.period, 9), s.state(0.0).tolist(), s.state(4.0).round(9).tolist()
    (4.0, [0.0, 0.0, 0.0, 0.0], [4.0, 0.0, 0.0, 0.0])
    >>> round(s.sigma, 9)  # a clamped straight segment: x = 0.75 t^2 - 0.125 t^3
    1.5
    """

    def __init__(self, waypoints: Sequence[Sequence[float]], speed: float, closed: bool = False) -> None:
        from scipy.interpolate import CubicSpline

        self.waypoints = tuple((float(w[0]), float(w[1])) for w in waypoints)
        self.speed = float(speed)
        self.closed = bool(closed)
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise CorralError(f"Spline: speed must be a finite speed > 0 (m/s), got {speed!r}")
        pts = _distinct(self.waypoints, self.closed)
        need = 3 if self.closed else 2
        if len(pts) < need:
            raise CorralError(
                f"Spline: a{' closed' if self.closed else 'n open'} spline needs at least {need} distinct waypoints,"
                f" got {len(pts)}"
            )
        if self.closed:
            pts.append(pts[0])
        P = np.asarray(pts, dtype=float)
        chords = np.hypot(*np.diff(P, axis=0).T)
        if not np.isfinite(P).all() or chords.min() < 1e-9:
            raise CorralError("Spline: waypoints must be finite, distinct points at least 1e-9 m apart")
        bc = "periodic" if self.closed else "clamped"
        knots = np.concatenate([[0.0], np.cumsum(chords)]) / self.speed
        first = CubicSpline(knots, P, bc_type=bc)
        length = self._arc_length(first)
        duration = length / self.speed
        spline = CubicSpline(knots * (duration / knots[-1]), P, bc_type=bc)
        self.length = self._arc_length(spline)
        if not (np.isfinite(spline.c).all() and math.isfinite(self.length)):
            raise CorralError(f"Spline: the spline through {len(P)} waypoints at {self.speed:g} m/s is not finite")
        c = spline.c  # (4, n, 2), highest power first, in s = t - t_i
        x = spline.x
        self._pieces = np.column_stack([x[:-1], x[1:], c[:, :, 0].T, c[:, :, 1].T])
        self.period = float(x[-1])
        self._t1 = self._pieces[:, 1].copy()
        self._end = (float(P[-1, 0]), float(P[-1, 1]))
        self.position = (float(P[0, 0]), float(P[0, 1]))

    @staticmethod
    def _arc_length(spline: Any) -> float:
        x = spline.x
        h = np.diff(x)
        ts = x[:-1, None] + h[:, None] * _GL_X[None, :]
        v = spline(ts.ravel(), 1)
        return float((np.hypot(v[:, 0], v[:, 1]).reshape(ts.shape) * _GL_W).sum(axis=1) @ h)

    @property
    def sigma(self) -> float:
        """The largest ``|u|`` over the pieces' ends: exact, ``u`` being linear on each piece (m/s^2)."""
        pc = self._pieces
        h = pc[:, 1] - pc[:, 0]
        a0 = np.hypot(2.0 * pc[:, 3], 2.0 * pc[:, 7])
        a1 = np.hypot(6.0 * pc[:, 2] * h + 2.0 * pc[:, 3], 6.0 * pc[:, 6] * h + 2.0 * pc[:, 7])
        return float(max(a0.max(), a1.max()))

    @property
    def max_speed(self) -> float:
        """The largest speed (m/s): on each piece at its ends or where ``d|v|^2/dt = 0`` (a cubic's real roots)."""
        best = 0.0
        for t0, t1, *c in self._pieces:
            h = t1 - t0
            cands = [0.0, h]
            vx = np.array([3.0 * c[0], 2.0 * c[1], c[2]])
            vy = np.array([3.0 * c[4], 2.0 * c[5], c[6]])
            g = np.polyadd(np.polymul(vx, np.polyder(vx)), np.polymul(vy, np.polyder(vy)))
            g = np.trim_zeros(g, "f")
            if g.size > 1:
                cands += [float(r.real) for r in np.roots(g) if abs(r.imag) < 1e-9 and 0.0 < r.real < h]
            for s in cands:
                best = max(best, math.hypot(float(np.polyval(vx, s)), float(np.polyval(vy, s))))
        return best

    def _local(self, t: float) -> tuple[int, float] | None:
        """The piece and ``s = tau - t0`` at t, or None at rest after an open spline's end."""
        if self.closed:
            P = self.period
            tau = t - P * math.floor(t / P)
        elif t < self.period:
            tau = t
        else:
            return None
        g = min(int(np.searchsorted(self._t1, tau, side="right")), len(self._t1) - 1)
        return g, tau - float(self._pieces[g, 0])

    def state(self, t: float) -> Array:
        """``[x, vx, y, vy]`` at ``t``, (4,)."""
        at = self._local(t)
        if at is None:
            return np.array([self._end[0], 0.0, self._end[1], 0.0])
        g, s = at
        _, _, a3, a2, a1, a0, b3, b2, b1, b0 = (float(v) for v in self._pieces[g])
        return np.array(
            [
                ((a3 * s + a2) * s + a1) * s + a0,
                (3.0 * a3 * s + 2.0 * a2) * s + a1,
                ((b3 * s + b2) * s + b1) * s + b0,
                (3.0 * b3 * s + 2.0 * b2) * s + b1,
            ]
        )

    def accel(self, t: float) -> Array:
        """``u`` at ``t``, (2,): linear on each piece, zero at rest after an open spline's end."""
        at = self._local(t)
        if at is None:
            return np.zeros(2)
        g, s = at
        pc = self._pieces[g]
        return np.array([6.0 * pc[2] * s + 2.0 * pc[3], 6.0 * pc[6] * s + 2.0 * pc[7]])

    def paths(self, ts: Array) -> tuple[Array, Array, Array]:
        """(N, 2) position, velocity and acceleration at the times ts (N,)."""
        ts = np.asarray(ts, dtype=float)
        P = self.period
        tau = ts - P * np.floor(ts / P) if self.closed else ts
        g = np.minimum(np.searchsorted(self._t1, tau, side="right"), len(self._t1) - 1)
        pc = self._pieces[g]
        s = tau - pc[:, 0]
        pos = np.stack(
            [((pc[:, 2 + 4 * k] * s + pc[:, 3 + 4 * k]) * s + pc[:, 4 + 4 * k]) * s + pc[:, 5 + 4 * k] for k in (0, 1)],
            axis=-1,
        )
        vel = np.stack(
            [(3.0 * pc[:, 2 + 4 * k] * s + 2.0 * pc[:, 3 + 4 * k]) * s + pc[:, 4 + 4 * k] for k in (0, 1)], axis=-1
        )
        acc = np.stack([6.0 * pc[:, 2 + 4 * k] * s + 2.0 * pc[:, 3 + 4 * k] for k in (0, 1)], axis=-1)
        if not self.closed:
            rest = ts >= P
            pos[rest], vel[rest], acc[rest] = self._end, 0.0, 0.0
        return pos, vel, acc

    def extent(self, horizon: float) -> Array:
        """Samples of the path (17 a piece) and the waypoints, (K, 2)."""
        pc = self._pieces
        ts = (pc[:, :1] + (pc[:, 1:2] - pc[:, :1]) * np.linspace(0.0, 1.0, 17)[None, :]).ravel()
        return np.concatenate([self.paths(ts)[0], np.asarray(self.waypoints, dtype=float)])

    def compiled(self) -> CompiledMotion:
        """``"loop"`` (closed) or ``"spline"`` (open: at rest at the last waypoint after the pieces)."""
        return CompiledMotion("loop" if self.closed else "spline", (*self._end, 0.0, 0.0), self._pieces.copy())


# ----------------------------------------------------------------------------- Python callables


def _number(v: Any) -> bool:
    return isinstance(v, int | float | np.number) and not isinstance(v, bool)


@dataclass(frozen=True)
class CallableTarget:
    """A target motion from Python: ``fn(t) -> (state, accel)`` with the user's bound ``sigma``.

    Runs on the reference engine only (it has no compiled form, as a
    :class:`~corral.formation.CallableFormation`).  :func:`corral.problem.assemble`
    checks it (:meth:`checked`): ``fn`` is called at t = 0 and sampled over the
    run; a sampled ``|accel|`` above ``sigma`` is a warning of the problem naming
    the target.

    Parameters
    ----------
    fn : callable
        ``fn(t)`` returns ``(state, accel)``: the state ``[x, vx, y, vy]`` (4,)
        and the acceleration ``[ax, ay]`` (2,) at time t (s).
    sigma : float
        A bound on ``|accel(t)|`` over all t (m/s^2), finite and >= 0: what the
        design uses (Assumption 4).
    label : str, optional
        What it moves, for messages; :func:`~corral.problem.assemble` sets
        ``"target T"``.
    warning : str or None, optional
        Set by :meth:`checked` when a sample exceeds ``sigma``.
    max_speed : float or None, optional
        The largest sampled speed (m/s), set by :meth:`checked`.

    Raises
    ------
    CorralError
        An ``fn`` that is not callable, or a ``sigma`` that is not a finite number >= 0.

    Examples
    --------
    >>> import math
    >>> spin = CallableTarget(
    ...     lambda t: ([math.cos(t), -math.sin(t), math.sin(t), math.cos(t)], [-math.cos(t), -math.sin(t)]),
    ...     sigma=1.0,
    ... )
    >>> spin.state(0.0)[[0, 3]], spin.accel(0.0)[0]
    (array([1., 1.]), np.float64(-1.0))
    >>> spin.checked("target T", 10.0).warning is None
    True
    """

    fn: Callable[[float], Any]
    sigma: float
    label: str = ""
    warning: str | None = None
    max_speed: float | None = None

    def __post_init__(self) -> None:
        """Refuse arguments no motion can have, naming the argument."""
        if not callable(self.fn):
            raise CorralError(f"CallableTarget: fn must be a callable of t, got {type(self.fn).__name__}")
        if not _number(self.sigma) or not (math.isfinite(self.sigma) and self.sigma >= 0):
            raise CorralError(f"CallableTarget: sigma must be a finite bound >= 0 (m/s^2), got {self.sigma!r}")

    @property
    def _who(self) -> str:
        return self.label or "CallableTarget"

    def _call(self, t: float) -> tuple[Array, Array]:
        """``fn(t)`` as ``(state (4,), accel (2,))`` float arrays, or a CorralError saying what it returned."""
        try:
            out = self.fn(t)
        except Exception as e:  # the user's code: its failure, said in one line
            raise CorralError(f"{self._who}: fn(t = {t:g}) raised {type(e).__name__}: {e}") from e
        shape = "a pair (state [x, vx, y, vy], acceleration [ax, ay])"
        if not isinstance(out, tuple | list) or len(out) != 2:
            raise CorralError(f"{self._who}: fn(t = {t:g}) must return {shape}, got {type(out).__name__}")
        try:
            x, u = np.asarray(out[0], dtype=float), np.asarray(out[1], dtype=float)
        except (TypeError, ValueError):
            raise CorralError(f"{self._who}: fn(t = {t:g}) must return {shape} of numbers") from None
        if x.size != 4 or u.size != 2:
            raise CorralError(f"{self._who}: fn(t = {t:g}) must return {shape}, got shapes {x.shape} and {u.shape}")
        return x.reshape(4), u.reshape(2)

    def state(self, t: float) -> Array:
        """``[x, vx, y, vy]`` at ``t``, (4,)."""
        return self._call(t)[0]

    def accel(self, t: float) -> Array:
        """The acceleration at ``t``, (2,)."""
        return self._call(t)[1]

    def paths(self, ts: Array) -> tuple[Array, Array, Array]:
        """(N, 2) position, velocity and acceleration at the times ts (N,): one call of ``fn`` a time."""
        got = [self._call(float(t)) for t in ts]
        xs = np.stack([g[0] for g in got]).reshape(-1, 4)
        us = np.stack([g[1] for g in got]).reshape(-1, 2)
        return xs[:, [0, 2]], xs[:, [1, 3]], us

    def compiled(self) -> None:
        """None: a Python callable has no compiled form (it runs on the reference engine)."""
        return None

    def checked(self, label: str, horizon: float, samples: int = 2001) -> CallableTarget:
        """The motion named ``label``, checked at t = 0 and sampled over ``[0, horizon]``.

        Parameters
        ----------
        label : str
            What it moves (``"target T"``), for messages.
        horizon : float
            The run's duration (s).
        samples : int, optional
            How many evenly spaced times are sampled.

        Returns
        -------
        CallableTarget
            With :attr:`warning` (a sampled ``|accel|`` above ``sigma``: where and by
            how much) and :attr:`max_speed` set.

        Raises
        ------
        CorralError
            ``fn`` raises, returns the wrong shapes, or something not finite at t = 0.
        """
        named = replace(self, label=self.label or label)
        x, u = named._call(0.0)
        for what, v in (("state", x), ("acceleration", u)):
            bad = np.flatnonzero(~np.isfinite(v))
            if bad.size:
                raise CorralError(
                    f"{named._who}: fn(t = 0) gives a {what} that is not finite at entry {int(bad[0])}: "
                    f"got {float(v[bad[0]])!r}"
                )
        ts = np.linspace(0.0, max(float(horizon), 0.0), samples)
        _, vel, acc = named.paths(ts)
        norms = np.hypot(acc[:, 0], acc[:, 1])
        k = int(np.nanargmax(norms)) if np.isfinite(norms).any() else 0
        warning = None
        if not np.isfinite(norms).all():
            j = int(np.flatnonzero(~np.isfinite(norms))[0])
            warning = f"{named._who}: its acceleration is not finite at t = {ts[j]:g} s"
        elif norms[k] > self.sigma * (1.0 + 1e-9):
            warning = (
                f"{named._who}: its acceleration reaches {norms[k]:.4g} m/s^2 at t = {ts[k]:g} s, above its "
                f"sigma = {self.sigma:g} m/s^2 (CallableTarget(sigma=...)): the design's bound on the targets' "
                "inputs does not hold"
            )
        speeds = np.hypot(vel[:, 0], vel[:, 1])
        top = float(np.nanmax(speeds)) if np.isfinite(speeds).any() else math.inf
        return replace(named, warning=warning, max_speed=top)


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

    @property
    def warnings(self) -> tuple[str, ...]:
        """The motions' own warnings (a :class:`CallableTarget` above its sigma), one line each."""
        return tuple(w for m in self.motions if (w := getattr(m, "warning", None)))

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
