"""Plane geometry for the load-time checks of a world.

Discs (robots) and rotated rectangles (boxes) against each other and against
the arena.

Pure Python (``math`` only), like the rest of the scenario package: no numpy
and none of corral's mathematics.  Touching is allowed; overlapping by more
than :data:`TOUCH` (m) is not.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

#: Overlaps up to this depth (m) count as touching.
TOUCH = 1e-9

Point = tuple[float, float]


def box_corners(centre: Sequence[float], size: Sequence[float], heading: float) -> list[Point]:
    """The four corners of a w x h box centred at ``centre``, turned by ``heading``.

    Parameters
    ----------
    centre : (float, float)
        Centre (m).
    size : (float, float)
        Width and height ``(w, h)`` (m) before turning.
    heading : float
        Rotation (rad), counter-clockwise.

    Returns
    -------
    list of (float, float)
        The corners, counter-clockwise from ``(+w/2, +h/2)``.
    """
    c, s = math.cos(heading), math.sin(heading)
    hw, hh = 0.5 * size[0], 0.5 * size[1]
    return [
        (centre[0] + c * dx - s * dy, centre[1] + s * dx + c * dy)
        for dx, dy in ((hw, hh), (-hw, hh), (-hw, -hh), (hw, -hh))
    ]


def point_box_distance(p: Sequence[float], centre: Sequence[float], size: Sequence[float], heading: float) -> float:
    """Signed distance from point p to the box (negative inside)."""
    c, s = math.cos(heading), math.sin(heading)
    dx, dy = p[0] - centre[0], p[1] - centre[1]
    qx = abs(c * dx + s * dy) - 0.5 * size[0]
    qy = abs(-s * dx + c * dy) - 0.5 * size[1]
    return math.hypot(max(qx, 0.0), max(qy, 0.0)) + min(max(qx, qy), 0.0)


def disc_overlaps_box(
    p: Sequence[float], radius: float, centre: Sequence[float], size: Sequence[float], heading: float
) -> bool:
    """Whether a disc at ``p`` overlaps the box by more than :data:`TOUCH`."""
    return point_box_distance(p, centre, size, heading) < radius - TOUCH


def discs_overlap(p: Sequence[float], r: float, q: Sequence[float], s: float) -> bool:
    """Whether discs of radii ``r`` at ``p`` and ``s`` at ``q`` overlap by more than :data:`TOUCH`."""
    return math.hypot(p[0] - q[0], p[1] - q[1]) < r + s - TOUCH


def boxes_overlap(a: Sequence[Point], b: Sequence[Point]) -> bool:
    """Whether two convex polygons (corner lists) overlap (separating axis test)."""
    for poly in (a, b):
        for i in range(len(poly)):
            (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % len(poly)]
            nx, ny = y1 - y0, x0 - x1
            norm = math.hypot(nx, ny)
            if norm == 0.0:
                continue
            pa = [(x * nx + y * ny) / norm for x, y in a]
            pb = [(x * nx + y * ny) / norm for x, y in b]
            if min(max(pa), max(pb)) - max(min(pa), min(pb)) <= TOUCH:
                return False
    return True


def outside_arena(points: Sequence[Point], size: Sequence[float], margin: float = 0.0) -> str | None:
    """The first arena edge that a point (grown by ``margin``) crosses.

    Parameters
    ----------
    points : sequence of (float, float)
        The points (m).
    size : (float, float)
        The arena ``(w, h)`` (m), its corner at the origin.
    margin : float, optional
        How far each point reaches (a radius).

    Returns
    -------
    str or None
        ``"x = 0"``, ``"x = w"``, ``"y = 0"`` or ``"y = h"`` (w and h as numbers);
        None when every point is inside.
    """
    w, h = size
    for x, y in points:
        for crossed, edge in (
            (x - margin < -TOUCH, "x = 0"),
            (x + margin > w + TOUCH, f"x = {w:g}"),
            (y - margin < -TOUCH, "y = 0"),
            (y + margin > h + TOUCH, f"y = {h:g}"),
        ):
            if crossed:
                return edge
    return None


def inside_arena(p: Sequence[float], size: Sequence[float]) -> bool:
    """Whether ``p`` lies in the arena ``[0, w] x [0, h]`` (edges included)."""
    return 0.0 <= p[0] <= size[0] and 0.0 <= p[1] <= size[1]


# ----------------------------------------------------------------------------- obstacles


def point_segment_distance(p: Sequence[float], a: Sequence[float], b: Sequence[float]) -> float:
    """Distance from ``p`` to the segment from ``a`` to ``b``."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    den = dx * dx + dy * dy
    s = 0.0 if den == 0.0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / den))
    return math.hypot(p[0] - a[0] - s * dx, p[1] - a[1] - s * dy)


def point_polygon_distance(p: Sequence[float], vertices: Sequence[Point]) -> float:
    """Signed distance from ``p`` to a convex polygon's boundary (negative inside)."""
    n = len(vertices)
    d = min(point_segment_distance(p, vertices[i], vertices[(i + 1) % n]) for i in range(n))
    return -d if _inside_convex(p, vertices) else d


def _inside_convex(p: Sequence[float], vertices: Sequence[Point]) -> bool:
    n = len(vertices)
    signs = set()
    for i in range(n):
        (x0, y0), (x1, y1) = vertices[i], vertices[(i + 1) % n]
        c = (x1 - x0) * (p[1] - y0) - (y1 - y0) * (p[0] - x0)
        if c != 0.0:
            signs.add(c > 0)
    return len(signs) <= 1


def convexity_problem(vertices: Sequence[Point]) -> str | None:
    """What makes ``vertices`` not a convex polygon (either orientation), or None.

    Refused: fewer than 3 vertices, a repeated vertex, a vertex on the line
    through its neighbours (degenerate), a turn the other way (non-convex), or a
    boundary that winds more than once around (a star).

    Examples
    --------
    >>> convexity_problem([(0, 0), (1, 0), (1, 1), (0, 1)]) is None
    True
    >>> convexity_problem([(0, 0), (2, 0), (1, 0.5), (2, 2), (0, 2)])
    'is not convex: it turns the other way at vertex 3 [1, 0.5]'
    """
    n = len(vertices)
    if n < 3:
        return f"must hold at least 3 [x, y] vertices, got {n}"
    scale = max(max(abs(x), abs(y)) for x, y in vertices) or 1.0
    turns = []
    for i in range(n):
        (xa, ya), (xb, yb), (xc, yc) = vertices[i - 1], vertices[i], vertices[(i + 1) % n]
        ux, uy, vx, vy = xb - xa, yb - ya, xc - xb, yc - yb
        if math.hypot(vx, vy) <= 1e-12 * scale:
            return f"repeats vertex {i + 1} [{xb:g}, {yb:g}] (degenerate)"
        cross = ux * vy - uy * vx
        if abs(cross) <= 1e-12 * max(scale * scale, 1e-300):
            return f"is degenerate: vertex {i + 1} [{xb:g}, {yb:g}] lies on the line through its neighbours"
        turns.append((cross, math.atan2(cross, ux * vx + uy * vy)))
    sign = turns[0][0] > 0
    for i, (cross, _) in enumerate(turns):
        if (cross > 0) != sign:
            x, y = vertices[i]
            return f"is not convex: it turns the other way at vertex {i + 1} [{x:g}, {y:g}]"
    total = abs(sum(a for _, a in turns))
    if abs(total - 2 * math.pi) > 1e-6:
        return f"is not convex: its boundary winds {total / (2 * math.pi):.0f} times around (a star)"
    return None


def close_pairs(centres: Sequence[Sequence[float]], reach: float) -> list[tuple[int, int]]:
    """Index pairs ``(i, j)``, ``j < i``, of centres at most ``reach`` apart (a uniform grid: O(n + pairs))."""
    cell = max(reach, 1e-12)
    grid: dict[tuple[int, int], list[int]] = {}
    out = []
    for i, p in enumerate(centres):
        cx, cy = math.floor(p[0] / cell), math.floor(p[1] / cell)
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                for j in grid.get((gx, gy), ()):
                    q = centres[j]
                    if math.hypot(p[0] - q[0], p[1] - q[1]) <= reach:
                        out.append((i, j))
        grid.setdefault((cx, cy), []).append(i)
    return out
