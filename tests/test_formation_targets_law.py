"""Formations (h, h', feasibility eq. 7), target motion (state, input, sigma) and
the control law (8)/(10), (21)/(22), checked by finite differences, closed forms
and the law's defining cases."""

from __future__ import annotations

import numpy as np
import pytest

from corral.design import design
from corral.errors import FeasibilityError
from corral.formation import (
    CallableFormation,
    Offsets,
    Ring,
    TeamFormation,
    check_feasible,
    feasibility_residual,
)
from corral.law import ControlLaw, local_error, local_errors
from corral.model import BBAR, POS, VEL, A, B
from corral.targets import ConstantVelocity, TargetSet, Waypoints


def fd(fn, t: float, e: float = 1e-6) -> np.ndarray:
    return (np.asarray(fn(t + e)) - np.asarray(fn(t - e))) / (2 * e)


# --------------------------------------------------------------------------- formations

FORMATIONS = [
    Ring(3, 0.25, 0.15),
    Ring(5, 0.18, -0.7, 0.4),
    Ring(1, 1.0, 2.0),
    Ring(4, 0.3),  # static polygon
    Offsets(((0.1, 0.0), (-0.2, 0.3))),
    Offsets.zeros(3),
]


@pytest.mark.parametrize("f", FORMATIONS, ids=repr)
def test_formation_h_and_hdot_consistent(f) -> None:
    for t in (0.0, 0.7, 12.5):
        h = f.h(t)
        assert h.shape == (f.size, 4)
        np.testing.assert_allclose(f.hdot(t), fd(f.h, t), atol=1e-7)
        # velocity entries of h are the time derivative of its position entries
        np.testing.assert_allclose(h[:, list(VEL)], fd(f.h, t)[:, list(POS)], atol=1e-7)
        np.testing.assert_allclose(feasibility_residual(h, f.hdot(t)), 0.0, atol=1e-12)
    check_feasible(f, [f"R{i}" for i in range(f.size)], horizon=30.0)


def test_ring_geometry() -> None:
    r, w, rot, n = 0.2, 0.3, 0.5, 4
    ring = Ring(n, r, w, rot)
    t = 2.0
    h = ring.h(t)
    a = rot + 2 * np.pi * np.arange(n) / n + w * t
    np.testing.assert_allclose(h[:, 0], r * np.cos(a), atol=1e-14)
    np.testing.assert_allclose(h[:, 2], r * np.sin(a), atol=1e-14)
    np.testing.assert_allclose(np.hypot(h[:, 0], h[:, 2]), r)


def test_offsets_are_constant() -> None:
    f = Offsets(((0.1, 0.2), (-0.3, 0.4)))
    np.testing.assert_array_equal(f.h(0.0), f.h(9.0))
    np.testing.assert_array_equal(f.h(3.0), [[0.1, 0, 0.2, 0], [-0.3, 0, 0.4, 0]])
    np.testing.assert_array_equal(f.hdot(3.0), np.zeros((2, 4)))


def test_team_formation_places_parts() -> None:
    ring, off = Ring(2, 0.5, 0.1), Offsets(((1.0, 2.0),))
    team = TeamFormation(3, (((0, 2), ring), ((1,), off)))
    t = 1.0
    h = team.h(t)
    np.testing.assert_allclose(h[[0, 2]], ring.h(t))
    np.testing.assert_allclose(h[[1]], off.h(t))
    np.testing.assert_allclose(team.hdot(t)[[0, 2]], ring.hdot(t))


def _late_mover(t: float) -> np.ndarray:
    """Follower 0: feasible circle; follower 1: standing still, but from t = 1 on its
    velocity entries claim it moves at [1, 0] (infeasible)."""
    r, w = 0.3, 0.5
    a = w * t
    good = [r * np.cos(a), -r * w * np.sin(a), r * np.sin(a), r * w * np.cos(a)]
    bad = [0.2, 1.0 if t >= 1.0 else 0.0, 0.1, 0.0]
    return np.array([good, bad])


def test_check_feasible_rejects_infeasible_callable() -> None:
    f = CallableFormation(2, _late_mover)
    horizon, samples = 4.0, 257  # t = 1 is a sample
    with pytest.raises(FeasibilityError) as ei:
        check_feasible(f, ["A", "B"], horizon, samples=samples)
    err = ei.value
    assert err.follower == "B"
    assert err.time == pytest.approx(1.0)
    assert err.residual == pytest.approx(1.0, rel=1e-6)
    msg = str(err)
    assert "B" in msg and "eq. 7" in msg and "t = 1 s" in msg
    # before t = 1 the formation is feasible
    check_feasible(f, ["A", "B"], 0.99)


def test_check_feasible_rejects_lying_hdot_free_velocity() -> None:
    """Velocity entries 0 while the position moves, with the derivative supplied."""

    def fn(t: float) -> np.ndarray:
        return np.array([[np.cos(t), 0.0, np.sin(t), 0.0]])

    def dfn(t: float) -> np.ndarray:
        return np.array([[-np.sin(t), 0.0, np.cos(t), 0.0]])

    f = CallableFormation(1, fn, dfn)
    with pytest.raises(FeasibilityError) as ei:
        check_feasible(f, ["Z"], 5.0)
    assert ei.value.follower == "Z"
    assert ei.value.time == pytest.approx(0.0)


def test_check_feasible_catches_slow_infeasible_formation() -> None:
    """A slowly turning circle (r = 0.2 m, 0.004 rad/s) whose velocity entries were
    left at zero violates eq. (7) by r w = 8e-4 m/s, i.e. by 100 % of its speed; the
    stated rtol (1e-6) must catch it."""
    r, w = 0.2, 0.004

    def fn(t: float) -> np.ndarray:
        a = w * t + np.array([0.0, np.pi])
        return np.column_stack([r * np.cos(a), 0 * a, r * np.sin(a), 0 * a])

    f = CallableFormation(2, fn)
    assert np.abs(feasibility_residual(f.h(1.0), f.hdot(1.0))).max() == pytest.approx(r * w, rel=1e-3)
    with pytest.raises(FeasibilityError) as ei:
        check_feasible(f, ["A", "B"], 60.0)
    assert ei.value.follower == "A"
    assert ei.value.time == pytest.approx(0.0)
    # the same circle with its velocity entries is accepted
    check_feasible(Ring(2, r, w), ["A", "B"], 60.0)
    # and so is a fast one (the finite-difference error must not trip the check)
    check_feasible(Ring(3, 1.0, 5.0), ["A", "B", "C"], 60.0)


def test_check_feasible_accepts_feasible_callable() -> None:
    def fn(t: float) -> np.ndarray:
        # a figure-eight with consistent velocity entries
        return np.array([[np.sin(t), np.cos(t), np.sin(2 * t) / 2, np.cos(2 * t)], [t, 1.0, -(t**2), -2 * t]])

    f = CallableFormation(2, fn)
    check_feasible(f, ["A", "B"], 10.0)
    np.testing.assert_allclose(f.hdot(1.0), fd(fn, 1.0), atol=1e-6)


def test_typo_feasibility() -> None:
    """Eq. (7): B-bar (A h - h') = 0 with B-bar = [[1,0,0,0],[0,0,1,0]], the left
    annihilator of B: the velocity entries of h must be the time derivatives of its
    position entries.  The residual is exactly h_vel - d/dt h_pos."""
    np.testing.assert_array_equal(BBAR, [[1, 0, 0, 0], [0, 0, 1, 0]])
    rng = np.random.default_rng(7)
    h, hdot = rng.normal(size=(5, 4)), rng.normal(size=(5, 4))
    res = feasibility_residual(h, hdot)
    np.testing.assert_allclose(res, h[:, list(VEL)] - hdot[:, list(POS)], atol=1e-14)
    np.testing.assert_allclose(res, (h @ A.T - hdot) @ BBAR.T, atol=1e-14)
    # an infeasible formation (velocity 0, position moving) has a non-zero residual
    f = CallableFormation(1, lambda t: np.array([[t, 0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(feasibility_residual(f.h(1.0), f.hdot(1.0)), [[-1.0, 0.0]], atol=1e-8)
    with pytest.raises(FeasibilityError):
        check_feasible(f, ["X"], 1.0)


# --------------------------------------------------------------------------- targets


def test_constant_velocity_target() -> None:
    m = ConstantVelocity((1.0, 2.0), (0.3, -0.1))
    assert m.sigma == 0.0
    for t in (0.0, 1.5, 10.0):
        s = m.state(t)
        np.testing.assert_allclose(s, [1.0 + 0.3 * t, 0.3, 2.0 - 0.1 * t, -0.1])
        np.testing.assert_allclose(s[list(VEL)], fd(m.state, t)[list(POS)], atol=1e-8)
        np.testing.assert_array_equal(m.accel(t), [0.0, 0.0])
    assert ConstantVelocity((0.0, 0.0)).sigma == 0.0
    np.testing.assert_array_equal(ConstantVelocity((4.0, 5.0)).state(3.0), [4.0, 0.0, 5.0, 0.0])


WAYPOINT_CASES = [
    # (start, waypoints, speed, max_accel): long legs reach cruise, short ones do not
    ((0.0, 0.0), [(1.0, 0.0), (1.0, 1.0), (0.2, 0.3)], 0.2, 0.1),
    ((0.5, 0.5), [(0.55, 0.52)], 0.5, 0.05),
    ((0.0, 0.0), [(0.0, 0.0), (2.0, 0.0)], 0.3, 1.0),
]


@pytest.mark.parametrize(("start", "wps", "speed", "acc"), WAYPOINT_CASES)
def test_waypoint_target(start, wps, speed: float, acc: float) -> None:
    m = Waypoints(start, wps, speed, acc)
    assert m.sigma == acc  # computed from the motion, never asked
    T = m.arrival_time
    assert T > 0
    ts = np.linspace(0.0, T + 2.0, 4001)
    dt = ts[1] - ts[0]
    states = np.array([m.state(float(t)) for t in ts])
    pos, vel = states[:, list(POS)], states[:, list(VEL)]
    np.testing.assert_allclose(pos[0], start)
    np.testing.assert_allclose(vel[0], 0.0)
    # continuous position, bounded speed
    speeds = np.linalg.norm(vel, axis=1)
    assert speeds.max() <= speed * (1 + 1e-12)
    assert np.linalg.norm(np.diff(pos, axis=0), axis=1).max() <= speed * dt * (1 + 1e-9)
    # velocity is the derivative of position (central differences everywhere)
    e = 1e-6
    for t in ts[::40]:
        np.testing.assert_allclose(m.state(t)[list(VEL)], fd(m.state, t, e)[list(POS)], atol=acc * e * 2 + 1e-8)
    # velocity is Lipschitz with constant max_accel: |u| <= sigma
    assert np.linalg.norm(np.diff(vel, axis=0), axis=1).max() <= acc * dt * (1 + 1e-9)
    accs = np.array([m.accel(float(t)) for t in ts])
    assert np.linalg.norm(accs, axis=1).max() <= m.sigma * (1 + 1e-12)
    # accel is the derivative of velocity away from the switching instants
    dv = np.diff(vel, axis=0) / dt
    smooth = np.all(np.isclose(accs[:-1], accs[1:], atol=1e-12), axis=1)
    np.testing.assert_allclose(dv[smooth], accs[:-1][smooth], atol=1e-7)
    # passes through every waypoint, reaches the last one and stops there
    for w in wps:
        assert np.linalg.norm(pos - np.asarray(w), axis=1).min() <= speed * dt
    end = np.asarray(wps[-1])
    for t in (T, T + 0.5, T + 100.0):
        s = m.state(t)
        np.testing.assert_allclose(s[list(POS)], end, atol=1e-9)
        np.testing.assert_allclose(s[list(VEL)], 0.0, atol=1e-9)
        np.testing.assert_allclose(m.accel(t + 1e-9), 0.0)


def test_waypoint_trapezoid_timing() -> None:
    """One leg of length d >= v^2/a takes d/v + v/a; a short leg takes 2 sqrt(d/a)."""
    d, v, a = 2.0, 0.4, 0.2
    assert Waypoints((0, 0), [(d, 0)], v, a).arrival_time == pytest.approx(d / v + v / a)
    d = 0.1
    m = Waypoints((0, 0), [(0, d)], v, a)
    assert m.arrival_time == pytest.approx(2 * np.sqrt(d / a))
    peak = max(np.linalg.norm(m.state(float(t))[list(VEL)]) for t in np.linspace(0, m.arrival_time, 1001))
    assert peak == pytest.approx(np.sqrt(d * a), rel=1e-3)


def test_target_set_sigma_is_max() -> None:
    motions = (ConstantVelocity((0, 0), (1, 0)), Waypoints((0, 0), [(1, 1)], 0.2, 0.3), ConstantVelocity((1, 1)))
    ts = TargetSet(motions)
    assert ts.sigma == 0.3
    for t in (0.0, 1.0, 4.0):  # rows in file order, each the motion's own state and input
        np.testing.assert_array_equal(ts.states(t), np.stack([m.state(t) for m in motions]))
        np.testing.assert_array_equal(ts.accels(t), np.stack([m.accel(t) for m in motions]))
    np.testing.assert_allclose(ts.states(2.0)[0], [2.0, 1.0, 0.0, 0.0])
    assert TargetSet(()).sigma == 0.0
    assert TargetSet(()).states(0.0).shape == (0, 4)


def test_waypoints_that_never_move_have_zero_sigma() -> None:
    """Waypoints equal to the start: the target never accelerates, so the computed
    bound is 0 (tight), not max_accel."""
    m = Waypoints((0.3, 0.4), [(0.3, 0.4), (0.3, 0.4)], 0.2, 0.5)
    assert m.arrival_time == 0.0
    assert m.sigma == 0.0
    for t in (0.0, 1.0):
        np.testing.assert_array_equal(m.state(t), [0.3, 0.0, 0.4, 0.0])
        np.testing.assert_array_equal(m.accel(t), [0.0, 0.0])


# --------------------------------------------------------------------------- control law


def make_law(law: str, mu: float = 0.3, kappa: float = 0.05, c: float | None = None) -> ControlLaw:
    L1 = np.array([[2.0, 0.0], [-1.0, 1.0]])
    d = design(np.eye(4), np.eye(2), L1, ((0, 1),), np.array([2.0, 0.0]), c=c, mu=mu, kappa=kappa, law=law, sigma=0.1)
    return ControlLaw.from_design(d)


def s_of(law: ControlLaw, xi: np.ndarray) -> np.ndarray:
    """s = B'P xi, computed from the closed-form P for Q = I, R = I."""
    P = np.kron(np.eye(2), np.array([[np.sqrt(3), 1.0], [1.0, np.sqrt(3)]]))
    return xi @ (B.T @ P).T


@pytest.mark.parametrize("name", ["continuous", "discontinuous"])
def test_law_at_zero_is_finite(name: str) -> None:
    law = make_law(name)
    xi = np.zeros((3, 4))
    with np.errstate(all="raise"):
        f = law.switching(xi)
        u = law(xi, np.zeros((3, 2)))
    np.testing.assert_array_equal(f, 0.0)
    np.testing.assert_array_equal(u, 0.0)
    # mixed rows: zero and non-zero together
    xi[1] = [0.1, -0.2, 0.3, 0.0]
    with np.errstate(all="raise"):
        f = law.switching(xi)
    assert np.all(np.isfinite(f))
    np.testing.assert_array_equal(f[[0, 2]], 0.0)


def test_continuous_law_boundary_layer() -> None:
    kappa = 0.05
    law = make_law("continuous", kappa=kappa)
    rng = np.random.default_rng(3)
    xi = rng.normal(size=(200, 4)) * rng.choice([1e-3, 1e-2, 1e-1, 1.0], size=(200, 1))
    s = s_of(law, xi)
    n = np.linalg.norm(s, axis=1)
    assert (n <= kappa).any() and (n > kappa).any()
    f = law.switching(xi)
    inside = n <= kappa
    np.testing.assert_allclose(f[inside], s[inside] / kappa, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(f[~inside], s[~inside] / n[~inside, None], rtol=1e-10)
    # continuous across |s| = kappa
    xi1 = xi[~inside][:1]
    scale = kappa / np.linalg.norm(s_of(law, xi1))
    lo, hi = law.switching(xi1 * scale * (1 - 1e-9)), law.switching(xi1 * scale * (1 + 1e-9))
    np.testing.assert_allclose(lo, hi, atol=1e-8)


def test_discontinuous_law_unit_norm() -> None:
    law = make_law("discontinuous", kappa=0.0)
    rng = np.random.default_rng(4)
    xi = rng.normal(size=(100, 4)) * rng.choice([1e-8, 1e-3, 1.0, 1e3], size=(100, 1))
    s = s_of(law, xi)
    f = law.switching(xi)
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(f, s / np.linalg.norm(s, axis=1, keepdims=True), rtol=1e-10)


@pytest.mark.parametrize("name", ["continuous", "discontinuous"])
def test_law_formula(name: str) -> None:
    """u = c K xi + gamma - mu f(xi) with K = -[1, sqrt3] per axis."""
    law = make_law(name, mu=0.4, c=2.5)
    rng = np.random.default_rng(5)
    xi, gam = rng.normal(size=(6, 4)), rng.normal(size=(6, 2))
    K = np.kron(np.eye(2), -np.array([[1.0, np.sqrt(3)]]))
    s = s_of(law, xi)
    n = np.linalg.norm(s, axis=1, keepdims=True)
    f = s / n if name == "discontinuous" else s / np.maximum(n, law.kappa)
    np.testing.assert_allclose(law(xi, gam), 2.5 * xi @ K.T + gam - 0.4 * f, rtol=1e-10, atol=1e-12)


def test_continuous_law_requires_positive_kappa() -> None:
    """A discontinuous design (kappa = 0 is valid there) reused with the continuous
    law must not silently divide by zero: it is refused, naming kappa."""
    d = design(
        np.eye(4),
        np.eye(2),
        np.array([[1.0]]),
        ((0,),),
        np.array([1.0]),
        c=None,
        mu=0.2,
        kappa=0.0,
        law="discontinuous",
        sigma=0.0,
    )
    with pytest.raises(ValueError, match=r"continuous law needs kappa > 0, got 0"):
        ControlLaw.from_design(d, law="continuous")
    assert ControlLaw.from_design(d).law == "discontinuous"  # the design's own law is fine


def test_unknown_law_refused() -> None:
    d = design(
        np.eye(4), np.eye(2), np.eye(1), ((0,),), np.ones(1), c=None, mu=0.1, kappa=0.01, law="continuous", sigma=0
    )
    with pytest.raises(ValueError, match="unknown law"):
        ControlLaw.from_design(d, law="bang-bang")


@pytest.mark.parametrize("seed", range(5))
def test_local_error_matches_vectorised(seed: int) -> None:
    """The per-robot local error equals the row of the stacked eq. (11): the simulator
    and a per-robot agent share one law."""
    rng = np.random.default_rng(seed)
    M, T = 7, 3
    N = M + T
    mask = rng.random((M, N)) < 0.4
    W = np.where(mask, rng.uniform(-1, 2, (M, N)), 0.0)
    W[np.arange(M), np.arange(M)] = 0.0
    Wfull = np.vstack([W, np.zeros((T, N))])
    L = np.diag(Wfull.sum(axis=1)) - Wfull
    L1, L2 = L[:M, :M], L[:M, M:]
    z_F, x_E = rng.normal(size=(M, 4)), rng.normal(size=(T, 4))
    xi = local_errors(L1, L2, z_F, x_E)
    assert xi.shape == (M, 4)
    for i in range(M):
        nb = [j for j in range(M) if W[i, j] != 0]
        tg = [k for k in range(T) if W[i, M + k] != 0]
        row = local_error(z_F[i], z_F[nb], W[i, nb], x_E[tg], W[i, [M + k for k in tg]])
        np.testing.assert_allclose(row, xi[i], atol=1e-12)
        # and the definition written out
        by_hand = sum((W[i, j] * (z_F[i] - z_F[j]) for j in nb), np.zeros(4)) + sum(
            (W[i, M + k] * (z_F[i] - x_E[k]) for k in tg), np.zeros(4)
        )
        np.testing.assert_allclose(row, by_hand, atol=1e-12)
    # a follower that hears nobody has zero local error
    np.testing.assert_array_equal(local_error(z_F[0], np.zeros((0, 4)), [], np.zeros((0, 4)), []), 0.0)


@pytest.mark.parametrize(
    "ring",
    [Ring(3, 0.15, 0.1, 1e20), Ring(3, 0.15, 1000.0), Ring(6, 0.2, 0.2, 3.0), Ring(4, 1e-3, 1e4)],
    ids=["rotation 1e20", "1000 rad/s", "plain", "tiny and fast"],
)
def test_builtin_shapes_are_feasible_at_any_time_rotation_or_speed(ring: Ring) -> None:
    """Circles and polygons are feasible by construction: no finite-difference
    artefact may reject them at large rotation, angular speed or time."""
    names = [f"R{i}" for i in range(ring.size)]
    check_feasible(ring, names, horizon=1e8)
    check_feasible(Offsets(((1e5, -1e5),)), ["R0"], horizon=1e8)


def test_numerical_check_scales_with_time_and_still_catches_lies() -> None:
    """A callable circle is accepted far out in time (the step and tolerance scale
    with t), and the same circle with its velocity entries zeroed is still refused there."""
    r, w = 0.5, 0.3

    def good(t: float) -> np.ndarray:
        a = w * t
        return np.array([[r * np.cos(a), -r * w * np.sin(a), r * np.sin(a), r * w * np.cos(a)]])

    def lying(t: float) -> np.ndarray:
        return good(t) * np.array([1.0, 0.0, 1.0, 0.0])

    check_feasible(CallableFormation(1, good), ["A"], horizon=1e6)
    with pytest.raises(FeasibilityError):
        check_feasible(CallableFormation(1, lying), ["A"], horizon=1e6)
