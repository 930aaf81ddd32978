"""Gain design: Riccati gains, the Lyapunov weight Phi, bounds on the coupling
gain c, beta and the Theorem 2 ball.  Pure functions returning frozen results.

Maths: gcc-math.md section 3 and 4.  No system classes: matrices in, results out.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from ._arrays import Array, frozen
from .model import A as A_HEAD
from .model import B as B_HEAD

#: Factor applied to the larger c bound when ``c = "auto"``.
DEFAULT_C_SAFETY = 1.5


@dataclass(frozen=True)
class Riccati:
    """Solution of ``PA + A'P - P B R^-1 B' P + Q = 0`` and ``K = -R^-1 B' P``.

    P : (n, n) symmetric positive definite; K : (m, n); residual : max |ARE|.
    """

    P: Array = field(repr=False)
    K: Array = field(repr=False)
    Q: Array = field(repr=False)
    R: Array = field(repr=False)
    residual: float


def riccati_gain(Q: Array, R: Array, A: Array = A_HEAD, B: Array = B_HEAD) -> Riccati:
    """Solve the continuous ARE (eq. 9) with :func:`scipy.linalg.solve_continuous_are`."""
    Q = np.asarray(Q, dtype=float)
    R = np.asarray(R, dtype=float)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    P = 0.5 * (P + P.T)
    K = -np.linalg.solve(R, B.T @ P)
    res = P @ A + A.T @ P - P @ B @ np.linalg.solve(R, B.T @ P) + Q
    return Riccati(P=frozen(P), K=frozen(K), Q=frozen(Q), R=frozen(R), residual=float(np.abs(res).max()))


@dataclass(frozen=True)
class PhiChoice:
    """Positive diagonal Phi with ``Phi L1 + L1' Phi`` positive definite.

    phi : (M,) diagonal; method : ``"m-matrix"`` (``q_i / p_i``) or ``"block-scaled"``
    (per-block formula, block i scaled by ``eps**i`` in subgroup order); eps : the scale used.
    """

    phi: Array = field(repr=False)
    method: str
    eps: float
    min_eig: float


def _sym_min_eig(phi: Array, L1: Array) -> float:
    Phi = np.diag(phi)
    return float(np.linalg.eigvalsh(Phi @ L1 + L1.T @ Phi).min())


def _theorem1(phi: Array, L1: Array) -> float:
    lam = _sym_min_eig(phi, L1)
    return float(phi.max() / lam) if lam > 0 else float("inf")


def _mmatrix_phi(L: Array) -> Array:
    one = np.ones(L.shape[0])
    p = np.linalg.solve(L, one)
    q = np.linalg.solve(L.T, one)
    return np.asarray(q / p)


def lyapunov_phi(L1: Array, blocks: tuple[tuple[int, ...], ...]) -> PhiChoice:
    """Choose Phi for Theorem 1.

    L1 : (M, M).  blocks : follower indices of each subgroup, in subgroup order
    (upstream first), so that ``L1`` restricted to that order is block lower-triangular.
    With all weights non-negative the M-matrix formula ``Phi = diag(q / p)``,
    ``p = L1^-1 1``, ``q = L1'^-1 1`` is used.  Otherwise (signed inter-subgroup
    weights) the formula is applied per diagonal block and block i is scaled by
    ``eps**i``; ``eps`` is scanned on a geometric grid and the value giving the
    smallest Theorem 1 bound is kept (a Schur-complement argument shows small
    enough ``eps`` always works).
    """
    L1 = np.asarray(L1, dtype=float)
    M = L1.shape[0]
    off = L1 - np.diag(np.diag(L1))
    if np.all(off <= 0):
        phi = _mmatrix_phi(L1)
        if np.all(phi > 0) and (lam := _sym_min_eig(phi, L1)) > 0:
            return PhiChoice(phi=frozen(phi), method="m-matrix", eps=1.0, min_eig=lam)
    base = np.empty(M)
    level = np.empty(M)
    for b, idx in enumerate(blocks):
        sub = L1[np.ix_(idx, idx)]
        base[list(idx)] = _mmatrix_phi(sub)
        level[list(idx)] = b
    best: tuple[float, float, Array] | None = None
    for eps in np.geomspace(1.0, 1e-8, 81):
        phi = base * eps**level
        bound = _theorem1(phi, L1)
        if np.isfinite(bound) and (best is None or bound < best[0]):
            best = (bound, float(eps), phi)
    if best is None:
        raise ValueError("no block-scaled Phi makes Phi L1 + L1' Phi positive definite")
    _, eps_best, phi = best
    return PhiChoice(phi=frozen(phi), method="block-scaled", eps=eps_best, min_eig=_sym_min_eig(phi, L1))


@dataclass(frozen=True)
class CouplingBounds:
    """Lower bounds on c: ``theorem1 = lambda_max(Phi) / lambda_min(Phi L1 + L1' Phi)``,
    ``margin = 1 / (2 min Re lambda(L1))`` (LQR gain margin)."""

    theorem1: float
    margin: float

    def auto(self, safety: float = DEFAULT_C_SAFETY) -> float:
        return safety * max(self.theorem1, self.margin)


def coupling_bounds(L1: Array, phi: PhiChoice, eigs: Array | None = None) -> CouplingBounds:
    """Both lower bounds on c; ``eigs`` are the eigenvalues of L1 if already known."""
    L1 = np.asarray(L1, dtype=float)
    lam = np.linalg.eigvals(L1) if eigs is None else np.asarray(eigs)
    min_re = float(lam.real.min())
    margin = 1.0 / (2.0 * min_re) if min_re > 0 else float("inf")
    return CouplingBounds(theorem1=_theorem1(np.asarray(phi.phi), L1), margin=margin)


def beta(ric: Riccati) -> float:
    """``beta = lambda_min(Q) / lambda_max(P)`` (Theorem 2, using ``PA + A'P - PBR^-1B'P = -Q``)."""
    return float(np.linalg.eigvalsh(ric.Q).min() / np.linalg.eigvalsh(ric.P).max())


def theorem2_bound(ric: Riccati, phi: PhiChoice, target_weights: Array, sigma: float, kappa: float) -> float:
    """Radius squared of the ball D of Theorem 2 (eq. 23), corrected per gcc-math.md:
    ``2 sigma kappa sum_i phi_i sum_k w_ik / (beta lambda_min(Phi) lambda_min(P))``.

    target_weights : (M,) ``sum_k w_ik`` per follower.
    """
    ph = np.asarray(phi.phi)
    num = 2.0 * sigma * kappa * float(ph @ np.asarray(target_weights, dtype=float))
    den = beta(ric) * float(ph.min()) * float(np.linalg.eigvalsh(ric.P).min())
    return num / den


def sampled_spectral_radius(
    L1: Array, K_eff: Array, period: float, A: Array = A_HEAD, B: Array = B_HEAD, eigs: Array | None = None
) -> float:
    """Spectral radius of the sampled-data loop of the linear part of the law.

    With zero-order hold over ``period`` the local errors obey
    ``xi_{k+1} = (I (x) Ad + L1 (x) Bd K_eff) xi_k``; its eigenvalues are those of
    ``Ad + lambda Bd K_eff`` for the eigenvalues lambda of L1.  Below 1 the
    sampled loop is stable; the continuous-time theorems say nothing about it.
    """
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    E = scipy.linalg.expm(aug * period)
    Ad, Bd = E[:n, :n], E[:n, n:]
    rho = 0.0
    lam_all = np.linalg.eigvals(np.asarray(L1, dtype=float)) if eigs is None else np.asarray(eigs)
    for lam in np.unique(np.round(lam_all, 12)):  # repeated eigenvalues give the same modes
        rho = max(rho, float(np.abs(np.linalg.eigvals(Ad + lam * (Bd @ K_eff))).max()))
    return rho


@dataclass(frozen=True)
class Design:
    """Every gain the controller uses, and what the theory promises.

    c : the coupling gain used; c_auto : whether it was chosen automatically;
    sigma : bound on every target input; theorem2 : radius squared of the
    Theorem 2 ball (None for the discontinuous law, which drives xi to zero).
    """

    riccati: Riccati
    phi: PhiChoice
    bounds: CouplingBounds
    c: float
    c_auto: bool
    c_safety: float
    mu: float
    kappa: float
    law: str
    sigma: float
    beta: float
    theorem2: float | None
    period: float
    sampled_radius: float

    @property
    def K(self) -> Array:
        return self.riccati.K

    @property
    def P(self) -> Array:
        return self.riccati.P

    @property
    def c_satisfies_theorem1(self) -> bool:
        return self.c >= self.bounds.theorem1 * (1 - 1e-12)

    @property
    def mu_exceeds_sigma(self) -> bool:
        """Theorem 1 asks mu > sigma; with static targets (sigma = 0) mu = 0 suffices."""
        return self.mu > self.sigma or (self.sigma == 0.0 and self.mu >= 0.0)


def design(
    Q: Array,
    R: Array,
    L1: Array,
    blocks: tuple[tuple[int, ...], ...],
    target_weights: Array,
    *,
    c: float | None,
    mu: float,
    kappa: float,
    law: str,
    sigma: float,
    c_safety: float = DEFAULT_C_SAFETY,
    period: float = 0.0,
) -> Design:
    """Full design.  ``c=None`` means "auto": ``c_safety * max(theorem1, margin)``.

    ``period`` is the control period (s) of a sampled implementation; when positive
    the spectral radius of the sampled linear loop is computed (for the continuous
    law inside the boundary layer, where the gain is largest: ``cK - (mu/kappa) B'P``).
    """
    ric = riccati_gain(Q, R)
    phi = lyapunov_phi(L1, blocks)
    eigs = np.linalg.eigvals(np.asarray(L1, dtype=float))
    bounds = coupling_bounds(L1, phi, eigs)
    c_used = bounds.auto(c_safety) if c is None else float(c)
    t2 = theorem2_bound(ric, phi, target_weights, sigma, kappa) if law == "continuous" else None
    K_eff = c_used * ric.K
    if law == "continuous" and kappa > 0:
        K_eff = K_eff - (mu / kappa) * (B_HEAD.T @ ric.P)
    rho = sampled_spectral_radius(L1, K_eff, period, eigs=eigs) if period > 0 else 0.0
    return Design(
        riccati=ric,
        phi=phi,
        bounds=bounds,
        c=c_used,
        c_auto=c is None,
        c_safety=c_safety,
        mu=float(mu),
        kappa=float(kappa),
        law=law,
        sigma=float(sigma),
        beta=beta(ric),
        theorem2=t2,
        period=float(period),
        sampled_radius=rho,
    )
