"""The safety maths: the exact 2-D QP against clarabel, the barrier rows against finite differences,
and one robot's double integrator kept off a circle."""

from __future__ import annotations

import clarabel
import numpy as np
import pytest
import scipy.sparse

from corral.obstacles import Circle, Polygon, Wall, distance
from corral.safety import (
    SafetySettings,
    apf_push,
    constraints,
    relax_weights,
    relaxed_qp,
    safe_input,
    solve_qp,
)


def _clarabel(u0, A, b, a_max):
    """The same QP by a general interior-point solver: (u, status)."""
    rows, rhs = [np.asarray(A, float).reshape(-1, 2)], [np.asarray(b, float).reshape(-1)]
    if np.isfinite(a_max):
        rows.append(np.vstack([np.eye(2), -np.eye(2)]))
        rhs.append(np.full(4, a_max))
    G, h = np.vstack(rows), np.concatenate(rhs)
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-12
    P = scipy.sparse.csc_matrix(2.0 * np.eye(2))
    s = clarabel.DefaultSolver(
        P, -2.0 * np.asarray(u0, float), scipy.sparse.csc_matrix(G), h, [clarabel.NonnegativeConeT(len(h))], st
    ).solve()
    return np.asarray(s.x), str(s.status)


def _case(rng, kind):
    m = int(rng.integers(1, 9))
    A = rng.normal(size=(m, 2))
    u0 = rng.normal(scale=3.0, size=2)
    a_max = float(rng.choice([np.inf, 2.0, 5.0]))
    z = rng.uniform(-1.0, 1.0, 2)  # inside any box
    if kind == "feasible":
        b = A @ z + rng.choice([0.0, 0.3, 1.0], size=m)
    elif kind == "degenerate":
        A = np.vstack([A, A[:1], 2.5 * A[:1], -A[:1], A[:1]])  # duplicate, parallel, opposite, redundant
        b = A @ z
        b[-1] += 1.0  # a redundant copy
        b[-3] *= 1.0  # parallel, through z
    else:
        A = np.vstack([A, -A[:1]])
        b = np.concatenate([A[:-1] @ z, [-(A[0] @ z) - 0.5]])  # a_0.u <= a_0.z and a_0.u >= a_0.z + 0.5
    return u0, A, b, a_max


@pytest.mark.parametrize("kind", ["feasible", "degenerate", "infeasible"])
def test_qp_matches_clarabel(kind):
    rng = np.random.default_rng({"feasible": 1, "degenerate": 2, "infeasible": 3}[kind])
    for case in range(200):
        u0, A, b, a_max = _case(rng, kind)
        u, ok = solve_qp(u0, A, b, a_max)
        ref, status = _clarabel(u0, A, b, a_max)
        if kind == "infeasible":
            assert not ok and status == "PrimalInfeasible", case
            continue
        assert ok and status == "Solved", (case, status)
        assert np.all(A @ u <= b + 1e-9) and np.all(np.abs(u) <= a_max + 1e-12), case
        assert np.abs(u - ref).max() < 1e-7, (case, u, ref)


def test_qp_closed_form_single_constraint_and_box():
    u, ok = solve_qp([1.0, 1.0], [[1.0, 0.0]], [0.25])
    assert ok and np.allclose(u, [0.25, 1.0])
    u, ok = solve_qp([3.0, -4.0], np.zeros((0, 2)), np.zeros(0), 1.0)
    assert ok and u.tolist() == [1.0, -1.0]
    u, ok = solve_qp([0.0, 0.0], [[1.0, 0.0]], [-2.0], 1.0)  # u_x <= -2 and u_x >= -1
    assert not ok


def _h_along(ob_or_other, p, v, u, reach, other=None):
    def H(t):
        q = p + v * t + 0.5 * u * t * t
        if other is None:
            return float(distance(ob_or_other, q)) - reach
        po, vo, uo = other
        return float(np.linalg.norm(q - (po + vo * t + 0.5 * uo * t * t))) - reach

    return H


@pytest.mark.parametrize(
    "ob",
    [
        Circle("c", [0.0, 0.0], 0.3),
        Polygon("sq", [[-0.3, -0.3], [0.3, -0.3], [0.3, 0.3], [-0.3, 0.3]]),
        Wall("w", [[-0.4, 0.1], [0.4, -0.2]]),
    ],
    ids=lambda o: o.id,
)
def test_barrier_rows_against_finite_differences(ob):
    st = SafetySettings(method="cbf", k1=3.0, k0=2.0)
    rng = np.random.default_rng(7)
    for _ in range(40):
        p = rng.uniform(-1.0, 1.0, 2)
        if float(distance(ob, p)) < 0.05:
            continue
        v, u = rng.normal(size=2), rng.normal(size=2)
        radius, offset = 0.04, 0.03
        c = constraints([p[0], v[0], p[1], v[1]], radius, offset, np.zeros((0, 4)), [], [], [ob], st)
        H = _h_along(ob, p, v, u, radius + offset + st.margin)
        e = 1e-4
        h0, hdd = H(0.0), (H(e) - 2 * H(0.0) + H(-e)) / e**2
        hd = (H(1e-6) - H(-1e-6)) / 2e-6
        assert c.h[0] == pytest.approx(h0, abs=1e-12)
        assert float(c.n[0] @ v) == pytest.approx(hd, abs=1e-6)
        assert c.b[0] - c.a[0] @ u == pytest.approx(hdd + st.k1 * hd + st.k0 * h0, abs=1e-4)


def test_robot_rows_shared_half_half_against_finite_differences():
    st = SafetySettings(method="cbf")
    rng = np.random.default_rng(8)
    for _ in range(30):
        pi, pj = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        vi, vj, ui, uj = (rng.normal(size=2) for _ in range(4))
        xi, xj = np.array([pi[0], vi[0], pi[1], vi[1]]), np.array([pj[0], vj[0], pj[1], vj[1]])
        ci = constraints(xi, 0.04, 0.03, xj[None], [0.05], [0.02], [], st)
        cj = constraints(xj, 0.05, 0.02, xi[None], [0.04], [0.03], [], st)
        H = _h_along(None, pi, vi, ui, 0.04 + 0.03 + 0.05 + 0.02 + st.margin, (pj, vj, uj))
        e = 1e-4
        h0, hd, hdd = H(0.0), (H(e) - H(-e)) / (2 * e), (H(e) - 2 * H(0.0) + H(-e)) / e**2
        assert ci.h[0] == pytest.approx(h0) and cj.h[0] == pytest.approx(h0)
        total = ci.b[0] - ci.a[0] @ ui + cj.b[0] - cj.a[0] @ uj
        assert total == pytest.approx(hdd + st.k1 * hd + st.k0 * h0, abs=1e-4)


def _single(method, *, dt=2e-3, T=10.0, goal=(1.5, 0.0), start=(-1.5, 0.02), bias=0.5):
    """A double integrator driven at a goal behind a circle; the body gap at every step."""
    st = SafetySettings(method=method, deadlock_bias=bias)
    ob = Circle("c", [0.0, 0.0], 0.3)
    radius = 0.04
    x = np.array([start[0], 0.0, start[1], 0.0])
    gaps = []
    for _ in range(int(T / dt)):
        p, v = x[[0, 2]], x[[1, 3]]
        u_nom = 2.0 * (np.asarray(goal) - p) - 2.0 * v
        u_nom = u_nom / max(1.0, float(np.hypot(*u_nom)))
        c = constraints(x, radius, 0.0, np.zeros((0, 4)), [], [], [ob], st)
        u = safe_input(c, v, u_nom, 3.0, st).u
        x = x + dt * np.array([x[1] + 0.5 * dt * u[0], u[0], x[3] + 0.5 * dt * u[1], u[1]])
        gaps.append(float(distance(ob, x[[0, 2]])) - radius)
    return np.array(gaps), x


def test_cbf_keeps_a_robot_off_a_circle_and_none_collides():
    gaps, x = _single("cbf")
    assert gaps.min() >= 0.0
    assert np.hypot(x[0] - 1.5, x[2]) < 0.05  # and it got round (deadlock resolution)
    gaps, _ = _single("none")
    assert gaps.min() < -0.1
    gaps, x = _single("cbf", start=(-1.5, 0.0))  # dead on: pinned without the bias
    assert gaps.min() >= 0.0 and np.hypot(x[0] - 1.5, x[2]) < 0.05
    gaps, _ = _single("cbf", start=(-1.5, 0.0), bias=0.0)  # dead on, no bias: stops short
    assert gaps.min() >= 0.0 and gaps[-1] < 0.05


def test_apf_pushes_away_and_is_bounded():
    st = SafetySettings(method="apf")
    ob = Circle("c", [0.0, 0.0], 0.3)
    for d in (0.0001, 0.01, 0.05, 0.2, 0.4):
        c = constraints([0.3 + 0.04 + st.margin + d, 0.0, 0.0, 0.0], 0.04, 0.0, np.zeros((0, 4)), [], [], [ob], st)
        push = apf_push(c, st)
        assert 0.0 <= push[0] <= st.apf_gain and push[1] == 0.0
        assert (push[0] == 0.0) == (d >= st.apf_range)
        assert (push[0] == st.apf_gain) == (d <= st.apf_distance)
        x = [0.3 + 0.04 + st.margin + d, -0.2, 0.0, 0.0]  # closing in at 0.2 m/s: damped within apf_range
        more = apf_push(constraints(x, 0.04, 0.0, np.zeros((0, 4)), [], [], [ob], st), st)[0] - push[0]
        assert more == pytest.approx(st.apf_damping * 0.2 if d < st.apf_range else 0.0)


def test_settings_validation_is_one_line():
    with pytest.raises(ValueError, match=r"safety\.method"):
        SafetySettings(method="orca")
    with pytest.raises(ValueError, match=r"safety\.range"):
        SafetySettings(range=0.0)
    with pytest.raises(ValueError, match=r"safety\.k0"):
        SafetySettings(k0=-1.0)


# --- the filter stage of the reference engine ----------------------------------------------------------------------

from corral.errors import CorralError  # noqa: E402
from corral.model import head_state  # noqa: E402
from corral.obstacles import Obstacle  # noqa: E402
from corral.problem import assemble  # noqa: E402
from corral.scenario import loads  # noqa: E402
from corral.sim.engine import simulate  # noqa: E402
from corral.sim.safety_filter import Others, SafetyFilter, filter_one  # noqa: E402
from corral.sim.stages import Observation  # noqa: E402

RADIUS = 0.04


def _header(name, dynamics, duration, extra=()):
    return [
        f'name = "{name}"',
        f"duration = {duration}",
        "dt = 0.01",
        "control_rate = 50.0",
        f'dynamics = "{dynamics}"',
        "log_every = 1",  # every plant step: the gaps are checked at each one
        "tolerance = 0.02",
        "",
        "[controller]",
        'law = "continuous"',
        'c = "auto"',
        "mu = 0.05",
        "kappa = 0.01",
        "",
        "[robot]",
        f"radius = {RADIUS}",
        "head_offset = 0.03",
        "mass = 0.2",
        "inertia = 1.6e-4",
        "max_speed = 0.3",
        "",
        *extra,
    ]


def _followers_and_ring(poses, offsets, target="T"):
    lines = [
        "[[subgroups]]",
        'id = "G"',
        f'targets = ["{target}"]',
        'formation = { shape = "offsets", offsets = [' + ", ".join(f"[{x:.6f}, {y:.6f}]" for x, y in offsets) + "] }",
        "",
    ]
    n = len(poses)
    for i, (x, y, th) in enumerate(poses):
        lines += ["[[followers]]", f'id = "R{i + 1}"', 'subgroup = "G"', f"pose = [{x:.6f}, {y:.6f}, {th:.6f}]", ""]
    edges = [(target, "R1")] + [(f"R{i}", f"R{i + 1}") for i in range(1, n)] + [(f"R{n}", "R1")]  # a directed ring
    for f, t in edges:
        lines += ["[[edges]]", f'from = "{f}"', f'to = "{t}"', "weight = 1.0", ""]
    return lines


def swap_problem(n=12, dynamics="unicycle", duration=30.0, R=0.5):
    """n robots on a circle around a target, each sent to its antipode (offsets formation, directed ring)."""
    a = 2 * np.pi * np.arange(n) / n
    poses = [(R * np.cos(x), R * np.sin(x), x + np.pi) for x in a]
    offsets = [(-R * np.cos(x), -R * np.sin(x)) for x in a]
    extra = ["[[targets]]", 'id = "T"', "position = [0.0, 0.0]", ""]
    return assemble(
        loads("\n".join(_header("swap-test", dynamics, duration, extra) + _followers_and_ring(poses, offsets)))
    )


ESCORT_OBSTACLES: tuple[Obstacle, ...] = (
    Circle("rock", [0.6, 0.2], 0.07),
    Polygon("crate", [[1.1, -0.28], [1.25, -0.28], [1.25, -0.14], [1.1, -0.14]]),
    Wall("fence", [[1.6, 0.12], [1.6, 0.3]]),
)


def escort_problem(dynamics="unicycle", duration=30.0):
    """Four robots hold a square around a target moving 2 m along x; obstacles lie on three robots' paths."""
    off = [(0.2, 0.0), (0.0, 0.2), (-0.2, 0.0), (0.0, -0.2)]
    extra = [
        "[[targets]]",
        'id = "T"',
        "position = [0.0, 0.0]",
        'motion = "waypoints"',
        "waypoints = [[2.0, 0.0]]",
        "speed = 0.1",
        "max_accel = 0.05",
        "",
    ]
    text = _header("escort-test", dynamics, duration, extra) + _followers_and_ring([(x, y, 0.0) for x, y in off], off)
    return assemble(loads("\n".join(text)))


def _centres(res):
    return res.pose[..., :2] if res.pose is not None else res.x_F[..., [0, 2]]


def _robot_gaps(res):
    """(T,) the smallest surface-to-surface gap between two robots at each logged (= plant) step."""
    c = _centres(res)
    d = np.linalg.norm(c[:, :, None] - c[:, None], axis=-1) + 1e9 * np.eye(c.shape[1])
    return d.min(axis=(1, 2)) - 2 * RADIUS


def _obstacle_gaps(res, obstacles):
    c = _centres(res)
    return np.min([distance(o, c).min(axis=-1) for o in obstacles], axis=0) - RADIUS


def _run(pb, method, obstacles=()):
    filters = [] if method == "none" else [SafetyFilter.for_problem(pb, SafetySettings(method=method), obstacles)]
    res = simulate(pb, filters=filters, engine="reference")
    assert res.status == "complete" and res.engine == "reference"
    assert len(res.t) == pb.scenario.duration / pb.scenario.dt + 1  # every plant step logged
    return res


def test_for_problem_and_kernel():
    pb = swap_problem(n=4, duration=0.1)
    assert SafetyFilter.for_problem(pb) is None  # the problem's default: no safety
    assert SafetyFilter.for_problem(pb, SafetySettings(method="none")) is None
    flt = SafetyFilter.for_problem(pb, SafetySettings(method="cbf"))
    assert flt is not None and len(flt.bodies) == 4
    spec = flt.kernel()
    assert spec.slot == "filter" and spec.code == "safety" and spec.why_not is None
    assert len(spec.arrays["radius"]) == 4 and spec.arrays["params"][0] == 2  # the method's code: cbf
    assert simulate(pb, filters=[flt]).engine == "compiled"  # auto: the compiled engine runs it
    with pytest.raises(CorralError, match="2 filters"):
        simulate(pb, filters=[flt, flt], engine="compiled")
    same = SafetyFilter.from_robots(flt.settings, (), pb.robots)
    assert same.bodies == flt.bodies  # the views' bodies are the problem's robots, row by row


def _least_relaxation(u0, A, b, w, a_max):
    """min t s.t. A u - t w <= b, |u| <= a_max, t >= 0: an LP, by scipy's HiGHS; (t, its u)."""
    from scipy.optimize import linprog

    G = np.hstack([A, -w[:, None]])
    bounds = [(-a_max, a_max)] * 2 + [(0.0, None)] if np.isfinite(a_max) else [(None, None)] * 2 + [(0.0, None)]
    r = linprog([0.0, 0.0, 1.0], A_ub=G, b_ub=b, bounds=bounds, method="highs")
    assert r.status == 0
    return float(r.x[2]), np.asarray(r.x[:2])


@pytest.mark.parametrize("seed", range(3))
def test_infeasible_rows_are_relaxed_least_and_flagged(seed):
    """The relaxation's t is the LP's least one; u is then the QP's (clarabel) on the loosened rows."""
    rng = np.random.default_rng(40 + seed)
    for case in range(60):
        u0, A, b, a_max = _case(rng, "infeasible")
        w = rng.uniform(0.01, 0.5, len(b))
        u, t, ok = relaxed_qp(u0, A, b, w, a_max)
        assert ok and t > 0, case
        t_lp, v = _least_relaxation(u0, A, b, w, a_max)
        assert t == pytest.approx(t_lp, rel=1e-6, abs=1e-9), case
        # u is the loosened rows' point nearest u0: no farther than the LP's own point (also feasible there)
        assert np.linalg.norm(u - u0) <= np.linalg.norm(v - u0) + 1e-7, case
        assert np.all(A @ u <= b + t * w + 1e-8 * (1.0 + np.abs(b) + np.abs(u).max())), case  # QP_TOL scale
    st = SafetySettings(method="cbf")
    x = np.array([0.0, 0.3, 0.0, -0.1])
    others = np.array([[0.1, 0.0, 0.0, 0.0], [-0.1, 0.0, 0.0, 0.0]])  # squeezed between two robots, 1 cm off
    c = constraints(x, 0.04, 0.0, others, [0.04, 0.04], [0.0, 0.0], [], st)
    assert not solve_qp([1.0, 1.0], c.a, c.b, 0.5)[1]
    out = safe_input(c, x[[1, 3]], [1.0, 1.0], 0.5, st)
    assert out.infeasible and out.active
    u, t, ok = relaxed_qp([1.0, 1.0], c.a, c.b, relax_weights(c, st), 0.5)
    assert ok and np.array_equal(out.u, u)
    assert np.allclose(c.h, 0.01) and np.allclose(relax_weights(c, st), 0.02)  # max(h, 0) + margin


@pytest.mark.parametrize("dynamics", ["unicycle", "double-integrator"])
@pytest.mark.parametrize("method", ["cbf", "apf"])
def test_one_robot_alone_equals_its_row_in_the_stage(dynamics, method):
    pb = swap_problem(n=8, dynamics=dynamics, duration=0.1, R=0.3)
    flt = SafetyFilter.for_problem(pb, SafetySettings(method=method, range=0.3), ESCORT_OBSTACLES)
    rng = np.random.default_rng(5)
    B, M = 2, 8
    pose = np.concatenate([rng.uniform(0.3, 1.5, (B, M, 2)), rng.uniform(-np.pi, np.pi, (B, M, 1))], axis=-1)
    vel = rng.normal(scale=0.2, size=(B, M, 2))
    if dynamics == "unicycle":
        heads = head_state(np.concatenate([pose, vel], axis=-1), 0.03)
        centres, p = pose[..., :2], pose
    else:
        heads = np.stack([pose[..., 0], vel[..., 0], pose[..., 1], vel[..., 1]], axis=-1)
        centres, p = pose[..., :2], None
    obs = Observation(
        0.0,
        heads,
        np.zeros((B, 1, 4)),
        centres,
        np.full(M, RADIUS),
        p,
        np.zeros((M, 4)),
        np.zeros((M, 2)),
        np.zeros((B, M, 4)),
    )
    u_nom = rng.normal(size=(B, M, 2))
    u, ch = flt(obs, u_nom)
    assert set(ch) == {"u_nominal", "filter_active", "infeasible"}
    assert ch["u_nominal"].shape == (B, M, 2) and ch["filter_active"].shape == (B, M)
    assert np.array_equal(ch["u_nominal"], u_nom)
    assert ch["filter_active"].any()  # the case exercises the filter
    body = flt.bodies[0]
    for b in range(B):
        for i in range(M):
            j = [k for k in range(M) if k != i]  # everything, in index order: the filter keeps what it senses
            others = Others(heads[b, j], centres[b, j], np.full(M - 1, RADIUS), np.full(M - 1, 0.03))
            alone = filter_one(
                body,
                heads[b, i],
                centres[b, i],
                others,
                ESCORT_OBSTACLES,
                u_nom[b, i],
                flt.settings,
                headings=dynamics == "unicycle",
            )
            assert np.array_equal(alone.u, u[b, i]), (b, i)
            assert float(alone.active) == ch["filter_active"][b, i]
            assert float(alone.infeasible) == ch["infeasible"][b, i]


@pytest.mark.parametrize("dynamics", ["unicycle", "double-integrator"])
def test_swap_collides_without_filter_and_not_with_cbf_quick(dynamics):
    pb = swap_problem(dynamics=dynamics, duration=3.0)
    assert _robot_gaps(_run(pb, "none")).min() < 0.0
    res = _run(pb, "cbf")
    assert _robot_gaps(res).min() >= 0.0
    fa = res.arrays["filter_active"]  # held with u between control updates (hold = 2 plant steps)
    assert np.isfinite(fa).all() and fa.any() and np.array_equal(fa[1::2], fa[0:-1:2])


@pytest.mark.slow
@pytest.mark.parametrize("dynamics", ["unicycle", "double-integrator"])
@pytest.mark.parametrize("method", ["cbf", "apf"])
def test_swap_completes_collision_free_with_the_filter(dynamics, method):
    pb = swap_problem(dynamics=dynamics)
    res = _run(pb, method)
    assert _robot_gaps(res).min() >= 0.0
    assert res.error_norms[-1].max() < pb.scenario.tolerance  # the deadlock at the centre was resolved
    assert np.nansum(res.arrays["filter_active"]) > 0  # logged at control steps


@pytest.mark.slow
@pytest.mark.parametrize("dynamics", ["unicycle", "double-integrator"])
def test_escort_collides_without_filter(dynamics):
    assert _obstacle_gaps(_run(escort_problem(dynamics), "none"), ESCORT_OBSTACLES).min() < -0.05


@pytest.mark.slow
@pytest.mark.parametrize("dynamics", ["unicycle", "double-integrator"])
@pytest.mark.parametrize("method", ["cbf", "apf"])
def test_escort_through_obstacles_stays_clear_with_the_filter(dynamics, method):
    pb = escort_problem(dynamics)
    res = _run(pb, method, ESCORT_OBSTACLES)
    assert _obstacle_gaps(res, ESCORT_OBSTACLES).min() >= 0.0
    assert _robot_gaps(res).min() >= 0.0
    if method == "cbf":  # apf promises nothing more (with the default gains it is still settling at 30 s)
        assert res.error_norms[-1].max() < pb.scenario.tolerance  # it recovers its formation after the obstacles
