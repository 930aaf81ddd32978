"""The safety filter's compiled form: its row kernels against corral.safety, and the compiled engine
against the reference one with the filter on (built-ins and random cases, both dynamics, both methods)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from corral import assemble, simulate
from corral import safety_kernels as sk
from corral.obstacles import Circle, Polygon, Wall, distance
from corral.safety import SafetySettings, _obstacle_geometry
from corral.scenario import load, loads
from corral.sim.safety_filter import Others, filter_one
from corral.view import Body
from test_avoidance_cases import escort_text, swap_text

OBSTACLES = (
    Circle("c", [0.3, 0.1], 0.2),
    Polygon("p", [[1.0, 0.0], [1.5, 0.2], [1.2, 0.6]]),
    Polygon("q", [[-0.6, 0.9], [-0.9, 0.6], [-0.6, 0.3], [-0.3, 0.6]]),  # given clockwise
    Wall("w", [[-1.0, -1.0], [-0.5, 0.3]]),
)


def test_obstacle_kernels_equal_the_geometry():
    pk = sk.pack_obstacles(OBSTACLES)
    rng = np.random.default_rng(0)
    P = np.vstack([rng.uniform(-1.5, 2.0, (400, 2)), OBSTACLES[1].vertices, OBSTACLES[3].points, [[1.2, 0.25]]])
    for k, ob in enumerate(OBSTACLES):
        ker = np.array([sk.obstacle_distance(pk.kind, pk.ptr, pk.xy, pk.radius, k, x, y) for x, y in P])
        assert np.abs(ker - distance(ob, P)).max() <= 1e-15, ob.id
        for p in P:
            d, n, rho = _obstacle_geometry(ob, p)
            got = sk.obstacle_geometry(pk.kind, pk.ptr, pk.xy, pk.radius, k, p[0], p[1])
            assert got[0] == pytest.approx(d, abs=1e-15) and np.allclose(got[1:3], n, atol=1e-15), (ob.id, p)
            assert (math.isinf(got[3]) and math.isinf(rho)) or got[3] == pytest.approx(rho, abs=1e-15)


def _random_robot_case(rng, M, headings):
    c = rng.uniform(-1.2, 1.8, (M, 2))
    heads = np.stack([c[:, 0], rng.normal(scale=0.2, size=M), c[:, 1], rng.normal(scale=0.2, size=M)], axis=-1)
    radius = rng.uniform(0.03, 0.06, M)
    offset = rng.uniform(0.0, 0.04, M) if headings else np.zeros(M)
    return c, heads, radius, offset


@pytest.mark.parametrize("method", ["cbf", "apf"])
@pytest.mark.parametrize("headings", [True, False])
def test_filter_row_equals_filter_one(method, headings):
    """One robot's kernel row against the reference function, on crowded random scenes (some infeasible)."""
    st = SafetySettings(method=method, range=0.6)
    params = sk.pack_settings(st)
    pk = sk.pack_obstacles(OBSTACLES)
    rng = np.random.default_rng(7 + headings)
    M = 40
    rows = sk.work_rows(M + len(OBSTACLES))
    seen = {"active": 0, "infeasible": 0, "stuck": 0}
    for _ in range(15):
        c, heads, radius, offset = _random_robot_case(rng, M, headings)
        for i in range(M):
            amax = float(rng.choice([np.inf, 3.0]))
            vmax = float(rng.choice([np.inf, 0.25]))
            body = Body(radius[i], offset[i], 0.2, 1e-3, vmax, np.inf, amax * 0.2, np.inf)
            u0 = rng.normal(scale=2.0, size=2)
            if rng.uniform() < 0.2:  # nearly at rest: the deadlock rule
                heads[i, [1, 3]] = rng.normal(scale=0.01, size=2)
                seen["stuck"] += 1
            j = np.array([k for k in range(M) if k != i])
            relaxed = rng.uniform(size=M) < 0.3  # neighbours whose QP was relaxed at the step before
            ref = filter_one(
                body,
                heads[i],
                c[i],
                Others(heads[j], c[j], radius[j], offset[j], relaxed[j]),
                OBSTACLES,
                u0,
                st,
                headings=headings,
            )
            cand = j.astype(np.int64).copy()
            got = sk.filter_row(
                heads[i], c[i, 0], c[i, 1], radius[i], offset[i], amax, vmax, u0[0], u0[1], params, heads,
                c[:, 0].copy(), c[:, 1].copy(), radius, offset, cand, len(cand), pk.kind, pk.ptr, pk.xy,
                pk.radius, np.zeros(len(OBSTACLES), np.int64), rows, relaxed.astype(float),
            )  # fmt: skip
            assert np.abs(np.array(got[:2]) - ref.u).max() <= 1e-9 * (1.0 + np.abs(ref.u).max()), (i, got, ref)
            assert (got[2], got[3]) == (ref.active, ref.infeasible), i
            seen["active"] += ref.active
            seen["infeasible"] += ref.infeasible
    assert seen["active"] > 25  # the scenes exercise the filter
    if method == "cbf":
        assert seen["infeasible"] > 2  # and its relaxation


def _compare(sc, name: str) -> tuple[object, object]:  # type: ignore[no-untyped-def]
    pb = assemble(sc)
    ref = simulate(pb, engine="reference")
    com = simulate(pb, engine="compiled")
    assert ref.engine == "reference" and com.engine == "compiled"
    for k in ("x", "u", "u_nominal", "xi"):
        a, b = np.asarray(com.arrays[k]), np.asarray(ref.arrays[k])
        assert a.shape == b.shape, k
        assert np.abs(a - b).max() <= 1e-9, (name, k, np.abs(a - b).max())
    for k in ("filter_active", "infeasible"):
        assert np.array_equal(com.arrays[k], ref.arrays[k]), (name, k)
    s_ref, s_com = ref.summary(), com.summary()
    for k in ("collisions", "filter_active_steps", "infeasible_steps"):
        assert s_ref[k] == s_com[k], (name, k)
    for k in ("min_gap", "min_obstacle_gap", "min_distance"):
        if s_ref[k] is not None:
            assert s_com[k] == pytest.approx(s_ref[k], abs=1e-9), (name, k)
    return ref, com


@pytest.mark.parametrize("name", ["swap", "obstacles"])
@pytest.mark.parametrize("method", ["cbf", "apf"])
def test_compiled_equals_reference_on_the_builtins(name, method):
    duration = {"swap": 2.0, "obstacles": 8.0}[name]  # until the filter has acted
    ref, _ = _compare(load(name, [f"safety.method={method}", f"duration={duration}"]), name)
    assert np.asarray(ref.arrays["filter_active"]).any()


@pytest.mark.parametrize("seed", [1, 104, *(pytest.param(s, marks=pytest.mark.slow) for s in (2, 3, 105))])
@pytest.mark.parametrize("method", ["cbf", "apf"])
def test_compiled_equals_reference_on_random_cases(seed, method):
    """Campaign cases (test_avoidance_cases), cut to 1.5 s: swaps and escorts, both dynamics."""
    make = swap_text if seed < 100 else escort_text
    text = make(seed, method)
    text = "\n".join("duration = 1.5" if line.startswith("duration = ") else line for line in text.splitlines())
    ref, _ = _compare(loads(text, f"case-{seed}.toml"), f"case-{seed}")
    if method == "cbf" or seed < 100:  # (the potential fields reach 0.1 m only: not yet on an escort)
        assert np.asarray(ref.arrays["filter_active"]).any()
