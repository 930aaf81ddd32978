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


# ----------------------------------------------------------------------------- the compiled pass


def _random_logs(sc: corral.Scenario, B: int, T: int, seed: int, unicycle: bool) -> dict[str, np.ndarray]:
    """Logs of B copies shaped like sc's: errors that decay at per-copy rates (some
    copies never converge), robots scattered around their targets (some targets
    inside their subgroup's hull, some outside)."""
    rng = np.random.default_rng(seed)
    M, N = len(sc.followers), len(sc.followers) + len(sc.targets)
    t = np.tile(np.arange(T) * 0.1, (B, 1))
    x = rng.normal(scale=0.3, size=(B, T, N, 4))
    rate = rng.uniform(0.0, 2.0, size=(B, 1, 1, 1))
    ref = x[:, :, :M] + rng.normal(scale=0.5, size=(B, T, M, 4)) * np.exp(-rate * t[:, :, None, None])
    xi = rng.normal(scale=0.5, size=(B, T, M, 4)) * np.exp(-rate * t[:, :, None, None])
    out = {"t": t, "x": x, "ref": ref, "xi": xi}
    if unicycle:
        pose = np.concatenate([x[:, :, :M, 0:3:2], rng.uniform(-3, 3, size=(B, T, M, 1))], axis=-1)
        out["pose"] = pose + rng.normal(scale=0.01, size=pose.shape)
    return out


def _numpy_series(sc: corral.Scenario, a: dict[str, np.ndarray], tc: object = "logged") -> dict[str, object]:
    """The series metrics of one copy from the NumPy definitions in corral.sim.metrics,
    convergence judged at the logged samples (or at the convergence time ``tc`` given)."""
    from corral.sim.metrics import convergence_index, enclosed_fraction, local_error_max, velocity_error

    M = len(sc.followers)
    me = formation_error(a["x"][:, :M], a["ref"]).max(axis=1)
    xm = local_error_max(a["xi"])
    if tc == "logged":
        tc = convergence_time(a["t"], xm, sc.tolerance)
    assert tc is None or isinstance(tc, float)
    where = a["pose"][..., :2] if "pose" in a else a["x"][:, :M][..., [0, 2]]
    owner = {tid: g.id for g in sc.subgroups for tid in g.targets}
    fractions = {}
    for j, tg in enumerate(sc.targets):
        members = [i for i, f in enumerate(sc.followers) if f.subgroup == owner[tg.id]]
        r = max(sc.followers[i].robot.radius for i in members)
        fractions[tg.id] = enclosed_fraction(a["t"], where[:, members], a["x"][:, M + j][:, [0, 2]], tc, r)
    norm = np.sqrt((a["xi"] ** 2).sum(axis=(1, 2)))
    tail = a["t"] >= (sc.steps - sc.steps // 10) * sc.dt - 0.5 * sc.dt
    last = a["t"] >= (sc.steps - sc.steps // 20) * sc.dt - 0.5 * sc.dt
    amp = float(norm[tail].max()) if tail.any() else None
    end = float(norm[last].max()) if last.any() else None
    settled = int(convergence_index(me, sc.tolerance)) <= int(np.argmax(tail)) if tail.any() else False
    cycle = tc is None and settled and amp is not None and end is not None and end >= 0.9 * amp
    return {
        "final_error": float(me[-1]),
        "final_velocity_error": float(velocity_error(a["x"][-1, :M], a["ref"][-1]).max()),
        "convergence_time": tc,
        "converged": tc is not None,
        "max_error_after_convergence": None if tc is None else float(me[a["t"] >= tc].max()),
        "max_xi_after_convergence": None if tc is None else float(xm[a["t"] >= tc].max()),
        "xi_norm_final": float(np.sqrt((a["xi"][-1] ** 2).sum())),
        "xi_norm_last_tenth": amp,
        "xi_norm_last_twentieth": end,
        "limit_cycle_amplitude": amp if cycle else None,
        "enclosed_fraction": fractions,
    }


@pytest.mark.parametrize(
    ("name", "sets", "unicycle"),
    [
        ("enclosing", [], True),  # subgroups of 3: the compiled triangle test
        ("enclosing", [], False),  # head points as the robots' positions
        ("swarm", ["swarm.subgroups=2", "swarm.size=14"], True),  # 14 > 12 robots: Delaunay
    ],
)
def test_series_pass_equals_the_numpy_definitions(name: str, sets: list[str], unicycle: bool) -> None:
    """summary.json's series metrics (one compiled pass, corral.sim.series) equal the
    NumPy definitions copy by copy, and a batch gives each copy what it gets alone."""
    from corral.sim.result import series_metrics

    sc = corral.load(name, sets)
    B, T = 6, 40
    logs = _random_logs(sc, B, T, seed=len(sets) + unicycle, unicycle=unicycle)
    batch = series_metrics(sc, logs)
    converged = 0
    for b in range(B):
        one = {k: v[b] for k, v in logs.items()}
        alone = series_metrics(sc, {k: v[None] for k, v in one.items()})[0]
        assert alone == batch[b]
        want = _numpy_series(sc, one)
        got = batch[b]
        assert got["xi_norm_final"] == pytest.approx(want.pop("xi_norm_final"), rel=1e-14)
        assert {k: got[k] for k in want} == want
        assert got["simulated_time"] == logs["t"][b, -1] and got["tolerance"] == sc.tolerance
        converged += got["convergence_time"] is not None
    assert 0 < converged < B  # both cases occur
    fractions = [v for r in batch for v in r["enclosed_fraction"].values() if v is not None]
    assert any(0 < f < 1 for f in fractions)  # targets inside for part of the time: not vacuous


def test_series_pass_of_a_run_equals_the_numpy_definitions() -> None:
    """The same on a real run, and its summary is what the definitions give with the
    convergence time the engine tracked at every control step (or, without it, at the
    logged samples)."""
    from corral.sim.result import series_metrics

    res = corral.simulate(corral.assemble(corral.load("enclosing", ["duration=20"])))
    a = {k: v for k, v in res.arrays.items() if k in ("t", "x", "ref", "xi", "pose")}
    m = res.metrics()
    assert m["convergence_time"] is not None
    want = _numpy_series(res.scenario, a, m["convergence_time"])
    assert m["xi_norm_final"] == pytest.approx(want.pop("xi_norm_final"), rel=1e-14)
    for key in ("max_xi_after_convergence", "xi_norm_last_tenth", "xi_norm_last_twentieth"):  # it saw more instants
        assert m[key] >= want.pop(key) * (1 - 1e-14), key
    assert {k: m[k] for k in want} == want
    logged = series_metrics(res.scenario, {k: v[None] for k, v in a.items()})[0]
    want = _numpy_series(res.scenario, a)
    for key in ("xi_norm_final", "xi_norm_last_tenth", "xi_norm_last_twentieth"):  # sums in another order
        assert logged[key] == pytest.approx(want.pop(key), rel=1e-14)
    assert {k: logged[k] for k in want} == want


def test_series_pass_counts_an_error_equal_to_the_tolerance_as_not_converged() -> None:
    """|xi_i| == tolerance is not below it (``>=``, as convergence_time): the pass converges
    one sample later than an error just under it."""
    from corral.sim.result import series_metrics

    sc = corral.load("enclosing")
    T, M, N = 6, len(sc.followers), len(sc.followers) + len(sc.targets)
    logs = {"t": np.arange(T)[None] * 1.0, "x": np.zeros((1, T, N, 4)), "ref": np.zeros((1, T, M, 4))}
    logs["xi"] = np.zeros((1, T, M, 4))
    logs["xi"][0, 3, 2, 1] = sc.tolerance  # robot 2's velocity error exactly at the tolerance at t = 3
    assert series_metrics(sc, logs)[0]["convergence_time"] == 4.0
    logs["xi"][0, 3, 2, 1] = np.nextafter(sc.tolerance, 0.0)
    assert series_metrics(sc, logs)[0]["convergence_time"] == 0.0


def test_inside_hull_of_many_points_equals_delaunay_and_the_triples():
    """The angle-gap test (n > 12) against scipy's Delaunay and against the triples test on the same sets."""
    from scipy.spatial import Delaunay

    from corral.sim.metrics import _inside_by_angles, inside_hull

    rng = np.random.default_rng(3)
    p = rng.normal(size=(120, 14, 2))
    q = rng.normal(scale=1.3, size=(120, 2))
    q[:20] = p[:20, 0]  # at a vertex: inside (closed)
    q[20:40] = 0.5 * (p[20:40, 0] + p[20:40, 1])  # between two points: inside or not, as Delaunay says
    got = inside_hull(p, q)
    ref = np.array([Delaunay(p[k]).find_simplex(q[k], tol=1e-12) >= 0 for k in range(len(p))])
    assert np.array_equal(got, ref)
    assert 0.2 < got.mean() < 0.9  # both answers occur
    few = p[:, :10]
    assert np.array_equal(_inside_by_angles(few, q), inside_hull(few, q))  # the triples path, same sets
    line = np.stack([np.linspace(0, 1, 14), np.linspace(0, 2, 14)], axis=-1)[None]
    assert not inside_hull(line, np.array([[0.5, 1.0]]))[0]  # on a line: no inside
