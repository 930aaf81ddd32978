"""Obstacle geometry against closed forms and against dense boundary sampling."""

from __future__ import annotations

import numpy as np
import pytest

from corral.obstacles import Circle, Polygon, Wall, closest_point, distance


def _boundary(ob, n=20000):
    """Dense samples of the obstacle's surface (independent of the module's formulas)."""
    if isinstance(ob, Circle):
        a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        return ob.center + ob.radius * np.stack([np.cos(a), np.sin(a)], axis=-1)
    pts = ob.vertices if isinstance(ob, Polygon) else ob.points
    closed = isinstance(ob, Polygon)
    segs = list(zip(pts, np.roll(pts, -1, axis=0), strict=True)) if closed else [(pts[0], pts[1])]
    t = np.linspace(0.0, 1.0, n // len(segs))[:, None]
    return np.concatenate([a + t * (b - a) for a, b in segs])


def _inside(ob, p):
    """Whether p is inside, by the winding of the samples around it (not the module's test)."""
    if isinstance(ob, Wall):
        return np.zeros(len(p), dtype=bool)
    s = _boundary(ob, 4000)
    ang = np.arctan2(s[None, :, 1] - p[:, None, 1], s[None, :, 0] - p[:, None, 0])
    turn = np.diff(np.concatenate([ang, ang[:, :1]], axis=1), axis=1)
    turn = (turn + np.pi) % (2 * np.pi) - np.pi
    return np.abs(turn.sum(axis=1)) > np.pi


SHAPES = [
    Circle("c", [0.3, -0.2], 0.25),
    Polygon("tri", [[0.0, 0.0], [1.0, 0.1], [0.4, 0.8]]),
    Polygon("hex-cw", [[np.cos(a), -np.sin(a)] for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)]),
    Wall("w", [[-0.5, 0.2], [0.7, -0.4]]),
]


@pytest.mark.parametrize("ob", SHAPES, ids=lambda o: o.id)
def test_distance_and_closest_point_match_dense_sampling(ob):
    rng = np.random.default_rng(3)
    p = rng.uniform(-1.5, 1.5, size=(300, 2))
    s = _boundary(ob)
    dd = np.linalg.norm(p[:, None, :] - s[None, :, :], axis=-1)
    brute = dd.min(axis=1)
    sign = np.where(_inside(ob, p), -1.0, 1.0)
    d = distance(ob, p)
    assert np.allclose(d, sign * brute, atol=2e-3)
    cp = closest_point(ob, p)
    assert np.allclose(np.linalg.norm(cp - p, axis=-1), brute, atol=2e-3)
    assert np.allclose(cp, s[dd.argmin(axis=1)], atol=5e-3)
    # closest points are on the surface
    assert np.allclose(distance(ob, cp), 0.0, atol=1e-12)


def test_closed_forms():
    c = Circle("c", [1.0, 2.0], 0.5)
    assert distance(c, [1.0, 3.0]) == pytest.approx(0.5)
    assert distance(c, [1.0, 2.0]) == pytest.approx(-0.5)
    sq = Polygon("sq", [[0, 0], [0, 1], [1, 1], [1, 0]])  # clockwise in
    assert distance(sq, [0.5, 0.5]) == pytest.approx(-0.5)
    assert distance(sq, [0.5, 0.9]) == pytest.approx(-0.1)
    assert distance(sq, [2.0, 2.0]) == pytest.approx(np.sqrt(2.0))
    assert distance(sq, [0.5, -0.3]) == pytest.approx(0.3)
    assert closest_point(sq, [2.0, 2.0]).tolist() == [1.0, 1.0]
    w = Wall("w", [[0, 0], [2, 0]])
    assert distance(w, [1.0, -0.5]) == pytest.approx(0.5)
    assert distance(w, [3.0, 0.0]) == pytest.approx(1.0)
    assert distance(w, [1.0, 0.0]) == 0.0


def test_polygon_stored_counter_clockwise_either_way():
    ccw = [[0, 0], [1, 0], [1, 1], [0, 1]]
    a, b = Polygon("a", ccw), Polygon("b", ccw[::-1])
    for v in (a.vertices, b.vertices):
        x, y = v[:, 0], v[:, 1]
        assert np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    p = np.random.default_rng(0).uniform(-1, 2, (50, 2))
    assert np.array_equal(distance(a, p), distance(b, p))


def test_vectorised_over_leading_axes():
    p = np.random.default_rng(1).uniform(-1, 1, (3, 4, 5, 2))
    for ob in SHAPES:
        d, cp = distance(ob, p), closest_point(ob, p)
        assert d.shape == (3, 4, 5) and cp.shape == (3, 4, 5, 2)
        assert np.array_equal(d[1, 2], distance(ob, p[1, 2]))
        assert np.array_equal(cp[2], closest_point(ob, p[2]))


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: Circle("c", [0, 0], 0.0), "radius must be > 0"),
        (lambda: Circle("c", [0, 0, 1], 1.0), "center must have shape (2)"),
        (lambda: Circle("c", [0, np.nan], 1.0), "center must be finite"),
        (lambda: Polygon("p", [[0, 0], [1, 0]]), "at least 3 vertices"),
        (lambda: Polygon("p", [[0, 0], [1, 0], [2, 0], [1, 1]]), "strictly convex"),
        (lambda: Polygon("p", [[0, 0], [2, 0], [0, 2], [2, 2]]), "convex"),
        (lambda: Polygon("p", [[0, 0], [0, 0], [1, 1]]), "distinct"),
        (
            lambda: Polygon("p", [[np.cos(a), np.sin(a)] for a in np.arange(5) * 4 * np.pi / 5]),
            "simple convex",
        ),
        (lambda: Wall("w", [[1, 1], [1, 1]]), "must differ"),
        (lambda: Wall("w", [[1, 1]]), "points must have shape (2 x 2)"),
        (lambda: Wall("w", "ab"), "points must be numbers"),
    ],
)
def test_validation_is_one_line_naming_the_obstacle(make, words):
    with pytest.raises(ValueError) as e:
        make()
    msg = str(e.value)
    assert words in msg and "\n" not in msg and ("'c'" in msg or "'p'" in msg or "'w'" in msg)
