"""Obstacle geometry: circles, convex polygons and walls, and distances to them.

A maths module (imports numpy only).  Every function takes points ``p`` of
shape ``(..., 2)`` and treats all leading axes alike, so ``distance(ob, P)[b] ==
distance(ob, P[b])``.

* :class:`Circle` and :class:`Polygon` are solid: :func:`distance` is the signed
  distance to the surface, negative inside.
* :class:`Wall` is a segment with no inside: :func:`distance` is the (unsigned)
  distance to the segment.
* :func:`closest_point` is the surface point nearest ``p`` (for a point inside a
  polygon, the nearest point of its boundary).

Constructors validate their data and raise :class:`ValueError` with a one-line
message naming the obstacle; a polygon given clockwise is stored
counter-clockwise.

Examples
--------
>>> import numpy as np
>>> c = Circle("c", np.array([0.0, 0.0]), 1.0)
>>> distance(c, np.array([[2.0, 0.0], [0.5, 0.0]])).tolist()
[1.0, -0.5]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._arrays import Array

#: Relative tolerance on collinear polygon vertices and degenerate segments.
_EPS = 1e-12


def _point(ident: str, what: str, a: Any, shape: tuple[int, ...]) -> Array:
    try:
        x = np.array(a, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"obstacle {ident!r}: {what} must be numbers") from None
    if x.shape != shape and not (shape[0] == -1 and x.ndim == 2 and x.shape[1] == shape[1]):
        want = " x ".join("n" if s == -1 else str(s) for s in shape)
        raise ValueError(f"obstacle {ident!r}: {what} must have shape ({want}), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"obstacle {ident!r}: {what} must be finite")
    x.flags.writeable = False
    return x


@dataclass(frozen=True)
class Circle:
    """A solid disc.

    Attributes
    ----------
    id : str
        Its name (in messages).
    center : (2,) ndarray
        Centre (m).
    radius : float
        Radius (m), > 0.
    """

    id: str
    center: Array
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _point(self.id, "center", self.center, (2,)))
        r = float(self.radius)
        if not (np.isfinite(r) and r > 0.0):
            raise ValueError(f"obstacle {self.id!r}: radius must be > 0, got {self.radius}")
        object.__setattr__(self, "radius", r)


@dataclass(frozen=True)
class Polygon:
    """A solid convex polygon, its vertices stored counter-clockwise.

    Attributes
    ----------
    id : str
        Its name (in messages).
    vertices : (n, 2) ndarray
        ``n >= 3`` vertices of a strictly convex polygon, in either orientation on
        input (no repeated or collinear vertices); stored counter-clockwise.
    """

    id: str
    vertices: Array

    def __post_init__(self) -> None:
        v = np.array(_point(self.id, "vertices", self.vertices, (-1, 2)))
        n = len(v)
        if n < 3:
            raise ValueError(f"obstacle {self.id!r}: a polygon needs at least 3 vertices, got {n}")
        e = np.roll(v, -1, axis=0) - v
        cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
        scale = float(np.max(np.abs(v))) + 1.0
        tol = _EPS * scale * scale
        if np.any(np.hypot(e[:, 0], e[:, 1]) <= _EPS * scale):
            raise ValueError(f"obstacle {self.id!r}: polygon vertices must be distinct")
        if not (np.all(cross > tol) or np.all(cross < -tol)):
            raise ValueError(
                f"obstacle {self.id!r}: polygon vertices must form a strictly convex polygon "
                "(no collinear vertices, no self-crossing)"
            )
        area2 = float(np.sum(v[:, 0] * np.roll(v, -1, axis=0)[:, 1] - np.roll(v, -1, axis=0)[:, 0] * v[:, 1]))
        turns = float(np.sum(np.arctan2(cross, np.sum(e * np.roll(e, -1, axis=0), axis=1))))
        if abs(abs(turns) - 2.0 * np.pi) > 1e-6:  # convex turns that wind more than once
            raise ValueError(f"obstacle {self.id!r}: polygon vertices must form a simple convex polygon")
        if area2 < 0.0:
            v = v[::-1].copy()
        v.flags.writeable = False
        object.__setattr__(self, "vertices", v)


@dataclass(frozen=True)
class Wall:
    """A thin wall: a segment with no inside.

    Attributes
    ----------
    id : str
        Its name (in messages).
    points : (2, 2) ndarray
        Its end points (m), distinct.
    """

    id: str
    points: Array

    def __post_init__(self) -> None:
        p = _point(self.id, "points", self.points, (2, 2))
        if np.hypot(*(p[1] - p[0])) <= _EPS * (float(np.max(np.abs(p))) + 1.0):
            raise ValueError(f"obstacle {self.id!r}: a wall's two points must differ")
        object.__setattr__(self, "points", p)


#: Any obstacle.
Obstacle = Circle | Polygon | Wall


def _segments_closest(a: Array, b: Array, p: Array) -> tuple[Array, Array]:
    """Closest points on segments ``a[k]-b[k]`` to points p: (..., K, 2) and squared distances (..., K)."""
    d = b - a  # (K, 2)
    w = p[..., None, :] - a  # (..., K, 2)
    t = np.clip(np.sum(w * d, axis=-1) / np.sum(d * d, axis=-1), 0.0, 1.0)
    q = a + t[..., None] * d
    r = p[..., None, :] - q
    return q, np.sum(r * r, axis=-1)


def _polygon(ob: Polygon, p: Array) -> tuple[Array, Array]:
    v = ob.vertices
    q, d2 = _segments_closest(v, np.roll(v, -1, axis=0), p)
    k = np.argmin(d2, axis=-1)
    cp = np.take_along_axis(q, k[..., None, None], axis=-2)[..., 0, :]
    d = np.sqrt(np.take_along_axis(d2, k[..., None], axis=-1)[..., 0])
    e = np.roll(v, -1, axis=0) - v
    w = p[..., None, :] - v
    inside = np.all(e[:, 0] * w[..., 1] - e[:, 1] * w[..., 0] > 0.0, axis=-1)  # left of every CCW edge
    return np.where(inside, -d, d), cp


def distance(ob: Obstacle, p: Array) -> Array:
    """Signed distance from points to the obstacle's surface (negative inside).

    Parameters
    ----------
    ob : Circle, Polygon or Wall
        The obstacle; a wall has no inside (the distance to the segment).
    p : (..., 2) array_like
        Points (m).

    Returns
    -------
    (...,) ndarray
        Distances (m).
    """
    x = np.asarray(p, dtype=float)
    if isinstance(ob, Circle):
        return np.asarray(np.hypot(x[..., 0] - ob.center[0], x[..., 1] - ob.center[1]) - ob.radius)
    if isinstance(ob, Polygon):
        return _polygon(ob, x)[0]
    if isinstance(ob, Wall):
        return np.sqrt(_segments_closest(ob.points[:1], ob.points[1:], x)[1][..., 0])
    raise TypeError(f"not an obstacle: {type(ob).__name__}")


def closest_point(ob: Obstacle, p: Array) -> Array:
    """The obstacle's surface point nearest each point.

    Parameters
    ----------
    ob : Circle, Polygon or Wall
        The obstacle.
    p : (..., 2) array_like
        Points (m).  For a point at a circle's centre, the surface point in +x.

    Returns
    -------
    (..., 2) ndarray
        The nearest surface points (m).
    """
    x = np.asarray(p, dtype=float)
    if isinstance(ob, Circle):
        r = x - ob.center
        n = np.hypot(r[..., 0], r[..., 1])[..., None]
        unit = np.where(n > 0.0, r / np.where(n > 0.0, n, 1.0), np.array([1.0, 0.0]))
        return np.asarray(ob.center + ob.radius * unit)
    if isinstance(ob, Polygon):
        return _polygon(ob, x)[1]
    if isinstance(ob, Wall):
        return _segments_closest(ob.points[:1], ob.points[1:], x)[0][..., 0, :]
    raise TypeError(f"not an obstacle: {type(ob).__name__}")
