"""Run metrics against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist

import corral
from corral.sim.gcc import GroupController
from corral.sim.metrics import convergence_time, formation_error, min_pairwise_distance
from corral.sim.stages import Observation


def test_formation_error_is_head_point_distance() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, 3, 4))
    ref = rng.normal(size=(5, 3, 4))
    expect = np.hypot(x[..., 0] - ref[..., 0], x[..., 2] - ref[..., 2])
    np.testing.assert_allclose(formation_error(x, ref), expect)


@pytest.mark.parametrize(
    ("errors", "expect"),
    [
        ([0.5, 0.2, 0.005, 0.001, 0.0005], 2.0),  # below from t = 2 on
        ([0.5, 0.005, 0.02, 0.001, 0.0005], 3.0),  # dips, comes back, then stays
        ([0.001, 0.002, 0.003, 0.001, 0.0], 0.0),  # below from the start
        ([0.5, 0.2, 0.1, 0.05, 0.02], None),  # never
        ([0.001, 0.001, 0.001, 0.001, 0.5], None),  # leaves at the last sample
    ],
)
def test_convergence_time_edge_cases(errors: list[float], expect: float | None) -> None:
    t = np.arange(5.0)
    assert convergence_time(t, np.array(errors), 0.01) == expect


@pytest.mark.parametrize("n", [1, 2, 7, 33, 400])
def test_min_pairwise_distance_against_scipy(n: int) -> None:
    """Both branches (brute force up to 32 points, k-d tree above) agree with pdist."""
    p = np.random.default_rng(n).uniform(-1, 1, size=(n, 2))
    got = min_pairwise_distance(p)
    assert got == (float("inf") if n < 2 else pytest.approx(float(pdist(p).min()), rel=1e-12))


class _Recording:
    """Wraps the real controller and keeps every input it returns."""

    def __init__(self, inner: GroupController) -> None:
        self.inner, self.inputs = inner, []  # type: list[np.ndarray]
        self.law = inner.law

    def __call__(self, obs: Observation) -> np.ndarray:
        u = self.inner(obs)
        self.inputs.append(u[0].copy())  # the engine runs a batch of one copy
        return u


def test_effort_chattering_and_min_distance_from_the_applied_inputs() -> None:
    """Effort = sum |u|^2 dt over every plant step; chattering = total variation of
    u over control updates per second; min distance over every plant step."""
    pb = corral.assemble(corral.load("enclosing", ["duration=10", "log_every=1"]))
    rec = _Recording(GroupController.for_problem(pb))
    res = corral.simulate(pb, controller=rec)
    sc = pb.scenario
    U = np.array(rec.inputs)  # one per control update
    assert len(U) == sc.steps // sc.hold
    effort = sum(float((u * u).sum()) * sc.dt * sc.hold for u in U)
    tv = float(np.linalg.norm(np.diff(U, axis=0), axis=2).sum())
    m = res.metrics()
    assert m["control_effort"] == pytest.approx(effort, rel=1e-12)
    assert m["chattering"] == pytest.approx(tv / sc.duration, rel=1e-12)
    # log_every = 1: the logged centres are every plant state, so the minimum agrees
    assert res.pose is not None
    logged = min(float(pdist(res.pose[k, :, :2]).min()) for k in range(len(res.t)))
    assert m["min_distance"] == pytest.approx(logged, rel=1e-12)
    # max error after convergence is the largest logged error from then on
    tc = m["convergence_time"]
    assert tc is not None
    assert m["max_error_after_convergence"] == pytest.approx(float(res.max_error[res.t >= tc].max()))
    assert m["max_error_after_convergence"] < sc.tolerance


def _hull(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain: the convex hull's vertices in order (an independent algorithm)."""
    p = sorted(map(tuple, points))

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for q in seq:
            while (
                len(out) >= 2
                and (out[-1][0] - out[-2][0]) * (q[1] - out[-2][1]) - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])
                <= 0
            ):
                out.pop()
            out.append(q)
        return out[:-1]

    return np.array(half(p) + half(p[::-1]))


def test_inside_hull_against_an_independent_hull() -> None:
    """The triangle test agrees with a monotone-chain hull and matplotlib's
    point-in-polygon on random point sets (n = 3..12), and with scipy's Delaunay on a few."""
    from matplotlib.path import Path as MplPath
    from scipy.spatial import Delaunay

    from corral.sim.metrics import inside_hull

    rng = np.random.default_rng(5)
    for n in (3, 4, 6, 12):
        pts = rng.uniform(-1, 1, size=(300, n, 2))
        q = rng.uniform(-1, 1, size=(300, 2))
        expect = np.array([MplPath(_hull(p)).contains_point(x) for p, x in zip(pts, q, strict=True)])
        np.testing.assert_array_equal(inside_hull(pts, q), expect)
        assert expect.any() and not expect.all()  # not vacuous
        few = [bool(Delaunay(p).find_simplex(x) >= 0) for p, x in zip(pts[:5], q[:5], strict=True)]
        assert few == list(expect[:5])


def test_enclosing_encloses_every_target() -> None:
    """Experiment 1's targets are inside their subgroup's robots' triangle for the
    whole run after convergence (issue: T1 and T2 used to be outside ~60 % of the time)."""
    res = corral.simulate(corral.assemble(corral.load("enclosing")))
    m = res.metrics()
    assert m["convergence_time"] is not None
    assert m["enclosed_fraction"] == {"T1": 1.0, "T2": 1.0, "T3": 1.0}


def test_enclosed_fraction_sees_a_target_outside() -> None:
    """Moving T2 out of G1's circle gives a fraction below 1 (the metric can fail)."""
    res = corral.simulate(corral.assemble(corral.load("enclosing", ["duration=20", "targets.T2.position=[1.2, 0.5]"])))
    frac = res.metrics()["enclosed_fraction"]
    assert frac["T2"] is not None and frac["T2"] < 0.5
    assert frac["T3"] == 1.0
