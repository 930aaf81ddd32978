"""Gain design (gcc-math.md sections 3 and 4): the Riccati solution, gamma, Phi,
the c bounds, beta and the Theorem 2 ball, each against closed forms, scipy or
the defining inequality."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg

import corral.design as design_mod
from conftest import is_hurwitz, is_pd
from corral.design import (
    DEFAULT_C_SAFETY,
    PHI_METHODS,
    beta,
    ceil_sig,
    coupling_bounds,
    design,
    lyapunov_phi,
    riccati_gain,
    theorem2_bound,
)
from corral.formation import Ring, TeamFormation, gamma
from corral.model import BBAR, A, B

SQ3 = np.sqrt(3.0)


def random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    g = rng.normal(size=(n, n))
    return g @ g.T + 0.1 * np.eye(n)


def are_residual(P: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    return P @ A + A.T @ P - P @ B @ np.linalg.inv(R) @ B.T @ P + Q


def mmatrix_phi(L: np.ndarray) -> np.ndarray:
    one = np.ones(len(L))
    return np.linalg.solve(L.T, one) / np.linalg.solve(L, one)


def sym(phi: np.ndarray, L1: np.ndarray) -> np.ndarray:
    Phi = np.diag(phi)
    return Phi @ L1 + L1.T @ Phi


# Two subgroups: G1 = {0, 1, 2} (0 hears two targets, weight 2 in total), G2 = {3, 4, 5}
# (3 hears one target); follower 3 listens to 0 and 1 with +0.5 and -0.5 (zero row sum).
W_FF_SIGNED = np.zeros((6, 6))
for i, j, w in [(1, 0, 1), (2, 0, 1), (2, 1, 1), (4, 3, 1), (5, 3, 1), (5, 4, 1), (3, 0, 0.5), (3, 1, -0.5)]:
    W_FF_SIGNED[i, j] = w
TARGET_W = np.array([2.0, 0, 0, 1.0, 0, 0])


def laplacian_block(W_ff: np.ndarray, target_w: np.ndarray) -> np.ndarray:
    """L1 = diag(row sums of W incl. targets) - W_ff."""
    return np.diag(W_ff.sum(axis=1) + target_w) - W_ff


L1_SIGNED = laplacian_block(W_FF_SIGNED, TARGET_W)
L1_UNSIGNED = laplacian_block(np.where(W_FF_SIGNED > 0, W_FF_SIGNED, 0) * (np.arange(6)[:, None] != 3), TARGET_W)
BLOCKS = ((0, 1, 2), (3, 4, 5))


# --------------------------------------------------------------------------- Riccati


def test_riccati_identity_weights_closed_form() -> None:
    ric = riccati_gain(np.eye(4), np.eye(2))
    p_axis = np.array([[SQ3, 1.0], [1.0, SQ3]])
    k_axis = -np.array([[1.0, SQ3]])
    # state layout [hx, hx', hy, hy']: one block per axis
    np.testing.assert_allclose(ric.P, np.kron(np.eye(2), p_axis), atol=1e-10)
    np.testing.assert_allclose(ric.K, np.kron(np.eye(2), k_axis), atol=1e-10)
    assert ric.K.shape == (2, 4)


@pytest.mark.parametrize("seed", range(8))
def test_riccati_properties(seed: int) -> None:
    rng = np.random.default_rng(seed)
    Q, R = random_spd(rng, 4), random_spd(rng, 2)
    ric = riccati_gain(Q, R)
    P = ric.P
    np.testing.assert_allclose(P, P.T, atol=0)  # exactly symmetric
    assert is_pd(P)
    res = are_residual(P, Q, R)
    assert np.abs(res).max() < 1e-8 * max(1.0, np.abs(P).max()) ** 2
    assert ric.residual == pytest.approx(np.abs(res).max(), abs=1e-9)
    np.testing.assert_allclose(P, scipy.linalg.solve_continuous_are(A, B, Q, R), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(ric.K, -np.linalg.solve(R, B.T @ P), atol=1e-12)
    assert is_hurwitz(A + B @ ric.K)


def test_riccati_result_is_frozen() -> None:
    ric = riccati_gain(np.eye(4), np.eye(2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        ric.residual = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        ric.P[0, 0] = 5.0


# --------------------------------------------------------------------------- gamma


@pytest.mark.parametrize(("n", "r", "w", "rot"), [(3, 0.25, 0.15, 0.0), (5, 0.18, -0.4, 0.7), (1, 1.0, 2.0, 0.1)])
def test_typo_gamma_uses_left_inverse(n: int, r: float, w: float, rot: float) -> None:
    """gamma_i = B~ (h_i' - A h_i) is the formation's own acceleration [hx'', hy''];
    the paper prints B-bar in its place, which gives identically zero."""
    ring = Ring(n, r, w, rot)
    for t in (0.0, 1.3, 17.0):
        h, hdot = ring.h(t), ring.hdot(t)
        a = rot + 2 * np.pi * np.arange(n) / n + w * t
        expected = -(w**2) * r * np.column_stack([np.cos(a), np.sin(a)])
        np.testing.assert_allclose(gamma(h, hdot), expected, atol=1e-12)
        assert np.abs(expected).max() > 1e-3  # not a vacuous check
        # the paper's version: B-bar (h' - A h) vanishes for every feasible formation
        paper = (hdot - h @ A.T) @ BBAR.T
        np.testing.assert_allclose(paper, 0.0, atol=1e-12)
        team = TeamFormation(n, ((tuple(range(n)), ring),))
        np.testing.assert_allclose(team.gamma(t), expected, atol=1e-12)


# --------------------------------------------------------------------------- Phi


def bound_of(phi: np.ndarray, L1: np.ndarray) -> float:
    return float(phi.max() / np.linalg.eigvalsh(sym(phi, L1)).min())


def test_phi_mmatrix_formula() -> None:
    """The M-matrix formula is always a candidate with non-negative weights; the
    Phi kept is never worse than it (the SDP wins here: the formula is not optimal)."""
    L1 = L1_UNSIGNED
    choice = lyapunov_phi(L1, BLOCKS)
    compared = dict(choice.compared)
    assert compared["m-matrix"] == pytest.approx(bound_of(mmatrix_phi(L1), L1), rel=1e-12)
    assert choice.bound <= compared["m-matrix"] * (1 + 1e-9)
    assert choice.method in PHI_METHODS
    phi = np.asarray(choice.phi)
    assert np.all(phi > 0) and phi.max() == pytest.approx(1.0)
    assert is_pd(sym(phi, L1))
    assert choice.min_eig == pytest.approx(np.linalg.eigvalsh(sym(phi, L1)).min())
    assert choice.bound == pytest.approx(bound_of(phi, L1), rel=1e-9)


def test_phi_mmatrix_kept_when_it_is_optimal() -> None:
    """One follower per subgroup (L1 diagonal): the formula is optimal and, as a
    tie with the SDP, the closed form is kept."""
    L1 = np.diag([1.0, 2.0, 0.5])
    choice = lyapunov_phi(L1, ((0,), (1,), (2,)))
    assert choice.method == "m-matrix"
    np.testing.assert_allclose(choice.phi, mmatrix_phi(L1) / mmatrix_phi(L1).max(), rtol=1e-12)
    assert choice.bound == pytest.approx(1.0 / (2 * 0.5))


@pytest.mark.parametrize("seed", range(10))
def test_phi_mmatrix_random(seed: int) -> None:
    """Random nonsingular M-matrices (a spanning tree from a target plus random extras)."""
    rng = np.random.default_rng(seed)
    M = int(rng.integers(2, 8))
    W = np.zeros((M, M))
    for i in range(1, M):
        W[i, rng.integers(0, i)] = rng.uniform(0.2, 2)
    extra = rng.random((M, M)) < 0.3
    W += np.where(extra & ~np.eye(M, dtype=bool), rng.uniform(0.1, 1, (M, M)), 0)
    perm = rng.permutation(M)
    W = W[np.ix_(perm, perm)]
    tw = np.zeros(M)
    tw[int(np.argsort(perm)[0])] = rng.uniform(0.5, 2)  # the tree root, node 0 before permuting
    L1 = laplacian_block(W, tw)
    choice = lyapunov_phi(L1, (tuple(range(M)),))
    assert np.all(choice.phi > 0)
    assert is_pd(sym(np.asarray(choice.phi), L1))
    assert choice.bound <= bound_of(mmatrix_phi(L1), L1) * (1 + 1e-9)
    assert choice.method in ("m-matrix", "sdp")


def test_typo_gain_condition_signed_weights() -> None:
    """With signed inter-subgroup weights the plain formula fails (here it gives a
    zero entry and an indefinite Phi L1 + L1' Phi); the optimised Phi works."""
    L1 = L1_SIGNED
    naive = mmatrix_phi(L1)
    assert naive.min() <= 1e-12 or np.linalg.eigvalsh(sym(naive, L1)).min() <= 0
    choice = lyapunov_phi(L1, BLOCKS)
    assert "m-matrix" not in dict(choice.compared)  # never tried with signed weights
    assert choice.method in ("sdp", "block-scaled")
    phi = np.asarray(choice.phi)
    assert np.all(phi > 0)
    assert is_pd(sym(phi, L1))
    assert choice.bound <= dict(choice.compared)["block-scaled"] * (1 + 1e-9)


def test_block_scaled_phi_is_the_schur_complement_choice(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without the SDP (a large team) Phi is each subgroup's formula, the downstream
    level scaled by eps = 2 a m / (a^2 + 4 y^2) (a, m the smallest eigenvalues of
    the blocks' Phi_k L_kk + L_kk' Phi_k, y the norm of the coupling Phi_2 L_21)."""
    monkeypatch.setattr(design_mod, "SDP_MAX_FOLLOWERS", 0)
    L1 = L1_SIGNED
    choice = lyapunov_phi(L1, BLOCKS)
    assert choice.method == "block-scaled"
    assert "SDP not solved" in choice.note
    phi = np.asarray(choice.phi)
    b0, b1 = list(BLOCKS[0]), list(BLOCKS[1])
    p0 = mmatrix_phi(L1[np.ix_(b0, b0)])
    p1 = mmatrix_phi(L1[np.ix_(b1, b1)])
    p0, p1 = p0 / p0.max(), p1 / p1.max()
    m = np.linalg.eigvalsh(sym(p0, L1[np.ix_(b0, b0)])).min()
    a = np.linalg.eigvalsh(sym(p1, L1[np.ix_(b1, b1)])).min()
    y = np.linalg.norm(p1[:, None] * L1[np.ix_(b1, b0)], 2)
    eps = min(2 * a * m / (a * a + 4 * y * y), 1.0)
    np.testing.assert_allclose(phi[b0], p0, rtol=1e-10)
    np.testing.assert_allclose(phi[b1], eps * p1, rtol=1e-10)
    assert choice.level_scales == pytest.approx((1.0, eps))
    assert is_pd(sym(phi, L1))
    # the Schur-complement bound it rests on: lambda_min >= the smaller eigenvalue of [[m, eps y], [eps y, eps a]]
    g = np.linalg.eigvalsh([[m, eps * y], [eps * y, eps * a]]).min()
    assert np.linalg.eigvalsh(sym(phi, L1)).min() >= g * (1 - 1e-9) > 0


def test_phi_signed_three_subgroups_needs_small_eps(monkeypatch: pytest.MonkeyPatch) -> None:
    """A strong downstream coupling forces the level scales below 1; the result is
    still PD, and the SDP does better still."""
    W = np.zeros((6, 6))
    # G1 = {0, 1}, G2 = {2, 3}, G3 = {4, 5}; chains inside; strong signed pairs downstream
    for i, j, w in [(1, 0, 1), (3, 2, 1), (5, 4, 1), (2, 0, 20), (2, 1, -20), (4, 2, 20), (4, 3, -20)]:
        W[i, j] = w
    tw = np.array([1.0, 0, 1.0, 0, 1.0, 0])
    L1 = laplacian_block(W, tw)
    blocks = ((0, 1), (2, 3), (4, 5))
    optimal = lyapunov_phi(L1, blocks)
    monkeypatch.setattr(design_mod, "SDP_MAX_FOLLOWERS", 0)
    choice = lyapunov_phi(L1, blocks)
    phi = np.asarray(choice.phi)
    assert choice.method == "block-scaled"
    assert np.all(phi > 0)
    assert is_pd(sym(phi, L1))
    # unscaled per-block formula is not enough here
    base = np.concatenate([mmatrix_phi(L1[np.ix_(b, b)]) for b in map(list, blocks)])
    assert np.linalg.eigvalsh(sym(base, L1)).min() <= 0
    assert choice.level_scales[0] == 1.0 and all(e < 1 for e in choice.level_scales[1:])
    assert optimal.method == "sdp" and optimal.bound < choice.bound


# --------------------------------------------------------------------------- c bounds, beta, Theorem 2


def test_coupling_bounds_formulas() -> None:
    for L1 in (L1_UNSIGNED, L1_SIGNED):
        choice = lyapunov_phi(L1, BLOCKS)
        phi = np.asarray(choice.phi)
        b = coupling_bounds(L1, choice)
        assert b.theorem1 == pytest.approx(phi.max() / np.linalg.eigvalsh(sym(phi, L1)).min(), rel=1e-10)
        assert b.margin == pytest.approx(1.0 / (2.0 * np.linalg.eigvals(L1).real.min()), rel=1e-10)
        assert b.margin <= b.theorem1  # v*(Phi L1 + L1' Phi)v = 2 Re(lambda) v*Phi v for an eigenvector v
        # auto: the factor times the proven bound, rounded up to 4 significant figures
        assert b.auto() == ceil_sig(DEFAULT_C_SAFETY * b.proven)
        assert b.auto(2.0) == ceil_sig(2.0 * b.proven)
        assert b.proven == b.theorem1  # without subgroup bounds, the cascade is not available


def test_ceil_sig() -> None:
    assert ceil_sig(3.797) == 3.797
    assert ceil_sig(3.79701) == 3.798
    assert ceil_sig(0.000123456) == 0.0001235
    assert ceil_sig(123456.0) == 123500.0
    for x in np.random.default_rng(3).uniform(1e-3, 1e3, 200):
        assert x <= ceil_sig(x) <= x * (1 + 1e-3)
        assert len(f"{ceil_sig(x):.6e}".split("e")[0].rstrip("0").replace(".", "")) <= 4


def test_beta_identity_weights() -> None:
    ric = riccati_gain(np.eye(4), np.eye(2))
    # eigenvalues of [[sqrt3, 1], [1, sqrt3]] are sqrt3 +- 1
    assert beta(ric) == pytest.approx(1.0 / (SQ3 + 1.0), rel=1e-10)


@pytest.mark.parametrize("seed", range(5))
def test_beta_is_paper_definition(seed: int) -> None:
    """Paper: beta = -lambda_max(PA + A'P - PBR^-1B'P) / lambda_max(P) = lambda_min(Q)/lambda_max(P)."""
    rng = np.random.default_rng(100 + seed)
    Q, R = random_spd(rng, 4), random_spd(rng, 2)
    ric = riccati_gain(Q, R)
    P = np.asarray(ric.P)
    gam = P @ B @ np.linalg.inv(R) @ B.T @ P
    paper = -np.linalg.eigvalsh(P @ A + A.T @ P - gam).max() / np.linalg.eigvalsh(P).max()
    assert beta(ric) == pytest.approx(paper, rel=1e-7)
    assert beta(ric) == pytest.approx(np.linalg.eigvalsh(Q).min() / np.linalg.eigvalsh(P).max(), rel=1e-10)


def test_theorem2_bound_by_hand() -> None:
    ric = riccati_gain(np.eye(4), np.eye(2))
    choice = lyapunov_phi(L1_UNSIGNED, BLOCKS)
    phi = np.asarray(choice.phi)
    sigma, kappa = 0.3, 0.01
    # lambda(P) = sqrt3 +- 1, beta = 1 / (sqrt3 + 1)
    hand = 2 * sigma * kappa * float(phi @ TARGET_W) / ((1 / (SQ3 + 1)) * phi.min() * (SQ3 - 1))
    assert theorem2_bound(ric, choice, TARGET_W, sigma, kappa) == pytest.approx(hand, rel=1e-10)
    assert theorem2_bound(ric, choice, TARGET_W, 0.0, kappa) == 0.0


def test_design_auto_and_given_c() -> None:
    """Signed weights: auto c is c_safety times the cascade bound (the largest
    subgroup bound), rounded up; no Theorem 2 ball (its proof needs non-negative
    weights).  A given c below the bounds is warned about."""
    kw = {"mu": 0.2, "kappa": 0.01, "sigma": 0.1}
    d = design(np.eye(4), np.eye(2), L1_SIGNED, BLOCKS, TARGET_W, c=None, law="continuous", **kw)
    b = d.bounds
    assert d.c_auto and b.signed and b.proof == "cascade"
    per = [bound_of(mmatrix_phi(L1_SIGNED[np.ix_(k, k)]), L1_SIGNED[np.ix_(k, k)]) for k in map(list, BLOCKS)]
    assert len(b.subgroups) == 2
    for got, formula in zip(b.subgroups, per, strict=True):
        assert got <= formula * (1 + 1e-9)
    assert b.cascade == max(b.subgroups) <= b.theorem1
    assert d.c == ceil_sig(DEFAULT_C_SAFETY * b.cascade) == d.c_proposed
    assert d.c >= b.cascade and d.c >= b.margin >= b.c_star
    assert d.c_proven and d.mu_exceeds_sigma
    assert d.theorem2 is None and d.warnings == () and d.refusal is None
    assert d.beta == pytest.approx(1 / (SQ3 + 1))
    # the stacked closed loop I (x) A + c L1 (x) BK is Hurwitz
    assert is_hurwitz(np.kron(np.eye(6), A) + d.c * np.kron(L1_SIGNED, B @ np.asarray(d.K)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.c = 1.0  # type: ignore[misc]

    d2 = design(np.eye(4), np.eye(2), L1_SIGNED, BLOCKS, TARGET_W, c=0.01, law="discontinuous", **kw)
    assert not d2.c_auto
    assert d2.c == 0.01
    assert not d2.c_satisfies_theorem1 and not d2.c_proven
    assert d2.theorem2 is None
    (w,) = d2.warnings
    assert "below the proven per-subgroup (cascade) bound" in w and "gain-margin bound" in w

    # non-negative weights: Theorem 1 is the proven bound, and the Theorem 2 ball is given
    d3 = design(np.eye(4), np.eye(2), L1_UNSIGNED, BLOCKS, TARGET_W, c=None, law="continuous", **kw)
    assert not d3.bounds.signed and d3.bounds.proof == "theorem"
    assert d3.c == ceil_sig(DEFAULT_C_SAFETY * d3.bounds.theorem1)
    assert d3.theorem2 is not None and d3.theorem2 > 0
    # ... but not when c is below the Theorem 1 bound
    d4 = design(np.eye(4), np.eye(2), L1_UNSIGNED, BLOCKS, TARGET_W, c=d3.bounds.theorem1 * 0.9, law="continuous", **kw)
    assert d4.theorem2 is None


def test_design_mu_sigma() -> None:
    kw = {"kappa": 0.01, "law": "continuous", "c": None}
    assert not design(np.eye(4), np.eye(2), L1_UNSIGNED, BLOCKS, TARGET_W, mu=0.1, sigma=0.1, **kw).mu_exceeds_sigma
    assert design(np.eye(4), np.eye(2), L1_UNSIGNED, BLOCKS, TARGET_W, mu=0.0, sigma=0.0, **kw).mu_exceeds_sigma


# --------------------------------------------------------------------------- sampled-data loop


def zoh_closed_form(T: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold of the two double integrators over T, by hand."""
    ad = np.array([[1.0, T], [0.0, 1.0]])
    bd = np.array([[T * T / 2], [T]])
    return np.kron(np.eye(2), ad), np.kron(np.eye(2), bd)


#: A directed ring of four followers (one hears the target): L1 has complex eigenvalues.
L1_RING = np.array([[3.2, 0, 0, -3.0], [-3.0, 3.0, 0, 0], [0, -3.0, 3.0, 0], [0, 0, -3.0, 3.0]])


@pytest.mark.parametrize("law", ["continuous", "discontinuous"])
@pytest.mark.parametrize("period", [0.01, 0.05, 0.2])
@pytest.mark.parametrize(
    ("L1", "blocks", "tw"),
    [(L1_SIGNED, BLOCKS, TARGET_W), (L1_UNSIGNED, BLOCKS, TARGET_W), (L1_RING, ((0, 1, 2, 3),), np.eye(4)[0] * 0.2)],
    ids=["signed", "unsigned", "ring"],
)
def test_sampled_radius_is_that_of_the_stacked_sampled_loop(
    L1: np.ndarray, blocks, tw: np.ndarray, period: float, law: str
) -> None:
    """Under a zero-order hold of period T the linear part of the law gives
    ``z+ = (I (x) Ad + L1 (x) Bd K_eff) z``; the reported radius is its spectral
    radius, with ``K_eff = c K - (mu / kappa) B'P`` for the continuous law (inside
    the boundary layer) and ``c K`` for the discontinuous one."""
    mu, kappa = 0.05, 0.01
    d = design(np.eye(4), np.eye(2), L1, blocks, tw, c=None, mu=mu, kappa=kappa, law=law, sigma=0.0, period=period)
    P = np.kron(np.eye(2), [[SQ3, 1.0], [1.0, SQ3]])
    K = np.kron(np.eye(2), [[-1.0, -SQ3]])
    K_eff = d.c * K - ((mu / kappa) * (B.T @ P) if law == "continuous" else 0.0)
    Ad, Bd = zoh_closed_form(period)
    M = len(L1)
    F = np.kron(np.eye(M), Ad) + np.kron(L1, Bd @ K_eff)
    rho = float(np.abs(np.linalg.eigvals(F)).max())
    assert d.sampled_radius == pytest.approx(rho, rel=1e-9)
    assert d.period == period


def test_sampled_radius_crosses_one_where_the_sampled_loop_goes_unstable() -> None:
    """A slow loop with a large c is unstable (radius > 1), a fast one is not;
    without a period the radius is not computed (0)."""
    kw = {"c": 20.0, "mu": 0.0, "kappa": 0.01, "law": "continuous", "sigma": 0.0}
    slow = design(np.eye(4), np.eye(2), L1_UNSIGNED, BLOCKS, TARGET_W, period=0.5, **kw)
    fast = design(np.eye(4), np.eye(2), L1_UNSIGNED, BLOCKS, TARGET_W, period=0.001, **kw)
    assert slow.sampled_radius > 1.0 > fast.sampled_radius
    assert design(np.eye(4), np.eye(2), L1_UNSIGNED, BLOCKS, TARGET_W, period=0.0, **kw).sampled_radius == 0.0


# ----------------------------------------------------------------------------- the SDP for Phi


def _cvxpy_sdp(L: np.ndarray) -> tuple[float, np.ndarray]:
    """The same SDP written in cvxpy (an independent modelling layer over Clarabel):
    max t s.t. Phi L + L' Phi >= t I, 0 <= phi <= 1; returns (t, phi)."""
    import cvxpy as cp

    M = L.shape[0]
    phi, t = cp.Variable(M, nonneg=True), cp.Variable()
    PL = cp.diag(phi) @ L
    prob = cp.Problem(cp.Maximize(t), [PL + PL.T >> t * np.eye(M), phi <= 1])
    prob.solve(solver="CLARABEL")
    assert prob.status == "optimal"
    return float(t.value), np.asarray(phi.value)


@pytest.mark.parametrize("seed", range(6))
def test_corral_sdp_solves_the_problem_cvxpy_states(seed: int) -> None:
    """corral writes the SDP for Clarabel by hand (cvxpy's import cost half a second
    on every command): its optimum equals cvxpy's, and its Phi is feasible, on random
    M-matrices and signed blocks (PSD-cone layout, sqrt 2 scaling and signs pinned)."""
    rng = np.random.default_rng(seed)
    M = int(rng.integers(2, 12))
    W = rng.uniform(0, 1, (M, M)) * (rng.uniform(size=(M, M)) < 0.5)
    np.fill_diagonal(W, 0.0)
    if seed % 2:  # some negative weights, still a Hurwitz-stable -L
        W = W * np.where(rng.uniform(size=(M, M)) < 0.2, -0.3, 1.0)
    L = np.diag(np.abs(W).sum(axis=1) + rng.uniform(0.05, 1.0, M)) - W
    Ln = L / np.abs(np.diag(L)).max()
    want_t, _ = _cvxpy_sdp(Ln)
    phi = design_mod._sdp_phi(L)
    assert phi is not None and np.all(phi > 0) and phi.max() <= 1 + 1e-7
    got_t = float(np.linalg.eigvalsh(design_mod._sym(phi, Ln))[0])
    assert got_t == pytest.approx(want_t, rel=1e-6, abs=1e-9)
