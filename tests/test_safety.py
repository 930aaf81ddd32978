"""The safety maths: the exact 2-D QP against clarabel, the barrier rows against finite differences,
and one robot's double integrator kept off a circle."""

from __future__ import annotations

import clarabel
import numpy as np
import pytest
import scipy.sparse

from corral.obstacles import Circle, Polygon, Wall, distance
from corral.safety import SafetySettings, apf_push, constraints, safe_input, solve_qp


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


def _run(method, *, dt=1e-3, T=10.0, goal=(1.5, 0.0), start=(-1.5, 0.02), bias=0.5):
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
    gaps, x = _run("cbf")
    assert gaps.min() >= 0.0
    assert np.hypot(x[0] - 1.5, x[2]) < 0.05  # and it got round (deadlock resolution)
    gaps, _ = _run("none")
    assert gaps.min() < -0.1
    gaps, _ = _run("cbf", start=(-1.5, 0.0), bias=0.0)  # dead on, no bias: stops short
    assert gaps.min() >= 0.0 and gaps[-1] < 0.05


def test_apf_pushes_away_and_is_bounded():
    st = SafetySettings(method="apf")
    ob = Circle("c", [0.0, 0.0], 0.3)
    for d in (0.0001, 0.01, 0.1, 0.4, 0.6):
        c = constraints([0.3 + 0.04 + st.margin + d, 0.0, 0.0, 0.0], 0.04, 0.0, np.zeros((0, 4)), [], [], [ob], st)
        push = apf_push(c, st)
        assert 0.0 <= push[0] <= st.apf_gain and push[1] == 0.0
        assert (push[0] == 0.0) == (d >= st.range)
        assert (push[0] == st.apf_gain) == (d <= st.apf_distance)


def test_settings_validation_is_one_line():
    with pytest.raises(ValueError, match=r"safety\.method"):
        SafetySettings(method="orca")
    with pytest.raises(ValueError, match=r"safety\.range"):
        SafetySettings(range=0.0)
    with pytest.raises(ValueError, match=r"safety\.k0"):
        SafetySettings(k0=-1.0)
