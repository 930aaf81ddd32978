"""The dense reference: corral.design as it was before sparse assembly (commit c39ba47),
frozen, so that the sparse implementation can be tested (and benchmarked)
against it.  Not maintained: do not edit (one change since: the SDP solve below is
corral's, see _sdp_phi).

Gain design: Riccati gains, the Lyapunov weight Phi, bounds on the coupling
gain c, the exact linear threshold c*, beta, the Theorem 2 ball and the choice of
c at the scenario's control rate.  Pure functions returning frozen results.

Maths: gcc-math.md sections 3 and 4, and README "Signed inter-subgroup weights:
why the cascade converges".  No system classes: matrices in, results out.

Which lower bound on c is *proven* depends on the weights:

- all weights non-negative: the paper's Theorem 1/2 bound
  ``lambda_max(Phi) / lambda_min(Phi L1 + L1' Phi)`` for the best diagonal Phi
  found (``theorem1``);
- signed inter-subgroup weights: the paper's inequalities (15)/(26) fail, and
  what corral proves is the cascade over the subgroup order, which needs the
  Theorem 1 bound of every subgroup's own block ``L_kk`` (``cascade``, the
  largest of ``subgroups``).  ``theorem1`` is still reported (it is sufficient
  too: it is never below ``cascade``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from decimal import ROUND_CEILING, Decimal
from functools import lru_cache

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from corral._arrays import Array, frozen
from corral.model import A as A_HEAD
from corral.model import B as B_HEAD

#: Factor applied to the proven c bound when ``c = "auto"``.
DEFAULT_C_SAFETY = 1.5
#: Largest Phi L1 + L1' Phi for which the SDP is solved.  Clarabel's time grows
#: about as M^6 on this problem (measured: 0.09 s at M = 40, 0.2 s at 50, 0.7 s
#: at 60, 2 s at 80, 50 s at 200); beyond this the Schur-complement block
#: scaling is used instead.
SDP_MAX_FOLLOWERS = 50
#: Up to this size the SDP is compiled once with L as a parameter and re-solved
#: (1-10 ms instead of 10-40 ms); beyond it compiling costs more than it saves.
SDP_DPP_MAX = 16
#: Two candidate Phi whose bounds agree to this relative tolerance are a tie;
#: the closed form (m-matrix, then block-scaled) is preferred to the SDP.
TIE_RTOL = 1e-6
#: Significant figures of an automatic c (rounded upward, never below the bound).
C_AUTO_DIGITS = 4
#: Points of the descending sequence from ``c_safety * bound`` to the bound
#: tried by ``c = "auto"`` at the control rate.
C_AUTO_STEPS = 16
#: Highest control rate (Hz) considered when proposing a faster loop.
RATE_CEILING = 1e6

PHI_METHODS = ("m-matrix", "block-scaled", "sdp")


# --------------------------------------------------------------------------- Riccati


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


# --------------------------------------------------------------------------- Phi


@dataclass(frozen=True)
class PhiChoice:
    """Positive diagonal Phi with ``Phi L1 + L1' Phi`` positive definite.

    phi : (M,) diagonal, rows in the caller's (file) order, largest entry 1.
    method : the candidate kept, one of :data:`PHI_METHODS`:
    ``"m-matrix"`` (``q_i / p_i``, non-negative weights only), ``"block-scaled"``
    (each subgroup's own best Phi, every level of the subgroup order scaled by a
    factor from a Schur-complement bound) or ``"sdp"`` (the optimal diagonal Phi).
    bound : ``lambda_max(Phi) / min_eig``, the Theorem 1 bound it gives.
    compared : every candidate tried and its bound (inf when it failed).
    level_scales : the factor of each level for ``"block-scaled"`` (else empty).
    note : why a candidate was not tried (e.g. the SDP for a large team).
    """

    phi: Array = field(repr=False)
    method: str
    min_eig: float
    bound: float
    compared: tuple[tuple[str, float], ...] = ()
    level_scales: tuple[float, ...] = ()
    note: str = ""


def _sym(phi: Array, L: Array) -> Array:
    PL = phi[:, None] * L
    return np.asarray(PL + PL.T)


def _sym_min_eig(phi: Array, L: Array) -> float:
    return float(np.linalg.eigvalsh(_sym(phi, L))[0])


def _theorem1(phi: Array, L: Array) -> float:
    if not np.all(phi > 0):
        return math.inf
    lam = _sym_min_eig(phi, L)
    return float(phi.max() / lam) if lam > 0 else math.inf


def _mmatrix_phi(L: Array) -> Array:
    one = np.ones(L.shape[0])
    p = np.linalg.solve(L, one)
    q = np.linalg.solve(L.T, one)
    return np.asarray(q / p)


def _normalised(phi: Array) -> Array:
    return np.asarray(phi / phi.max())


# The SDP solve is corral's own (corral.design._sdp_phi, Clarabel called directly
# since cvxpy's import cost half a second on every command); its formulation is
# tested against cvxpy's in tests/test_design.py.  The assembly around it is
# what this reference checks.
from corral.design import _sdp_phi  # noqa: E402


@dataclass(frozen=True)
class _Best:
    name: str
    phi: Array  # largest entry 1
    min_eig: float
    bound: float
    compared: dict[str, float]


def _best(cands: dict[str, Array | None], L: Array) -> _Best:
    """The candidate with the lowest Theorem 1 bound (ties to the earlier one)."""
    found: dict[str, tuple[Array, float]] = {}
    bounds: dict[str, float] = {}
    for k, v in cands.items():
        bounds[k] = math.inf
        if v is not None and np.all(v > 0):
            ph = _normalised(v)
            lam = _sym_min_eig(ph, L)
            if lam > 0:
                found[k] = (ph, lam)
                bounds[k] = 1.0 / lam
    best: str | None = None
    for k in found:
        if best is None or bounds[k] < bounds[best] * (1.0 - TIE_RTOL):
            best = k
    if best is None:
        raise ValueError("no diagonal Phi makes Phi L1 + L1' Phi positive definite")
    return _Best(best, found[best][0], found[best][1], bounds[best], bounds)


def _block_best(L: Array, use_sdp: bool) -> _Best:
    """Best Phi of one subgroup's block (non-negative weights: an M-matrix)."""
    cands: dict[str, Array | None] = {"m-matrix": _mmatrix_phi(L)}
    if use_sdp and L.shape[0] > 1:
        cands["sdp"] = _sdp_phi(L)
    return _best(cands, L)


def _levels(L: Array, blocks: Sequence[Sequence[int]]) -> list[int] | None:
    """Depth of every block in the information flow (0 for blocks that hear no other
    subgroup, else one more than the deepest block they hear).  Independent of how
    ties in the subgroup order were broken.  None when ``L`` is not block
    lower-triangular in the given order (Assumption 2 fails)."""
    depth: list[int] = []
    for b, rows in enumerate(blocks):
        r = list(rows)
        hears = [a for a, cols in enumerate(blocks) if a != b and np.any(L[np.ix_(r, list(cols))] != 0)]
        if any(a > b for a in hears):
            return None
        depth.append(1 + max((depth[a] for a in hears), default=-1))
    return depth


def _block_scaled(
    L: Array, blocks: Sequence[Sequence[int]], block_best: Sequence[_Best], levels: Sequence[int]
) -> tuple[Array, tuple[float, ...]]:
    """Each subgroup's own Phi, level by level, scaled from a Schur-complement bound.

    Within a level the subgroups do not hear each other; subgroup k is scaled by
    ``t_min / t_k`` (``t_k = lambda_min(Phi_k L_kk + L_kk' Phi_k)``) so that all have
    the same smallest eigenvalue.  Level l is then scaled by ``eps_l``: with the
    upstream part ``S_up >= m I``, the level's own ``S_l >= a I`` and its coupling
    ``C = Phi_l L_(l,up)`` of norm y, the quadratic form of
    ``[[S_up, eps C'], [eps C, eps S_l]]`` is at least that of
    ``[[m, eps y], [eps y, eps a]]``, whose smaller eigenvalue ``g(eps)`` is positive
    for ``eps < a m / y^2`` and largest at ``eps = 2 a m / (a^2 + 4 y^2)``; that
    value (capped at the largest upstream entry) is used and ``m`` becomes
    ``g(eps)``.  A well-founded choice, not a grid; the bound reported is computed
    from the resulting Phi exactly.
    """
    M = L.shape[0]
    phi = np.zeros(M)
    t = [b.min_eig for b in block_best]  # each block's Phi has largest entry 1
    scales: list[float] = []
    up: list[int] = []
    m = 0.0
    phi_max = 0.0
    for lev in range(max(levels) + 1):
        members = [k for k, d in enumerate(levels) if d == lev]
        t_min = min(t[k] for k in members)
        idx: list[int] = []
        for k in members:
            ph = block_best[k].phi * (t_min / t[k])
            phi[list(blocks[k])] = ph
            idx += list(blocks[k])
        idx.sort()
        if not up:
            eps = 1.0
            m = t_min
        else:
            y = float(np.linalg.norm(phi[idx][:, None] * L[np.ix_(idx, up)], 2))
            a = t_min
            eps = min(2.0 * a * m / (a * a + 4.0 * y * y), phi_max)
            m = 0.5 * ((m + eps * a) - math.sqrt((m - eps * a) ** 2 + 4.0 * (eps * y) ** 2))
        phi[idx] *= eps
        phi_max = max(phi_max, float(phi[idx].max()))
        scales.append(eps)
        up = sorted(up + idx)
    return phi, tuple(scales)


@dataclass(frozen=True)
class _PhiResult:
    phi: PhiChoice
    subgroups: tuple[float, ...]  # each block's own best Theorem 1 bound, block order
    subgroup_methods: tuple[str, ...]
    triangular: bool


def _canonical(M: int, labels: Sequence[str] | None) -> NDArray[np.intp]:
    if labels is None:
        return np.arange(M)
    if len(labels) != M or len(set(labels)) != M:
        raise ValueError("labels must name every follower once")
    return np.asarray(sorted(range(M), key=lambda i: labels[i]))


def _phi_design(L1: Array, blocks: Sequence[Sequence[int]], labels: Sequence[str] | None) -> _PhiResult:
    L1 = np.asarray(L1, dtype=float)
    M = L1.shape[0]
    perm = _canonical(M, labels)
    pos = np.empty(M, dtype=int)
    pos[perm] = np.arange(M)
    Lc = np.ascontiguousarray(L1[np.ix_(perm, perm)])
    cblocks = [sorted(int(pos[i]) for i in b) for b in blocks]
    off = Lc - np.diag(np.diag(Lc))
    nonneg = bool(np.all(off <= 0))
    use_sdp = M <= SDP_MAX_FOLLOWERS
    note = "" if use_sdp else f"SDP not solved for M = {M} > {SDP_MAX_FOLLOWERS} followers (too slow)"

    sub = [_block_best(Lc[np.ix_(b, b)], use_sdp=len(b) <= SDP_MAX_FOLLOWERS) for b in cblocks]
    levels = _levels(Lc, cblocks)
    scales: tuple[float, ...] = ()
    if len(cblocks) == 1:  # one subgroup: its block is L1
        best = sub[0]
    else:
        cands: dict[str, Array | None] = {}
        if nonneg:
            cands["m-matrix"] = _mmatrix_phi(Lc)
        if levels is not None:
            cands["block-scaled"], scales = _block_scaled(Lc, cblocks, sub, levels)
        if use_sdp:
            cands["sdp"] = _sdp_phi(Lc)
        if not cands:  # signed weights around a cycle, too many followers for the SDP
            raise ValueError("no candidate Phi: the subgroup order does not make L1 block-triangular")
        best = _best(cands, Lc)
    choice = PhiChoice(
        phi=frozen(best.phi[pos]),
        method=best.name,
        min_eig=best.min_eig,
        bound=best.bound,
        compared=tuple(best.compared.items()),
        level_scales=scales if best.name == "block-scaled" else (),
        note=note,
    )
    return _PhiResult(
        phi=choice,
        subgroups=tuple(s.bound for s in sub),
        subgroup_methods=tuple(s.name for s in sub),
        triangular=levels is not None,
    )


def lyapunov_phi(L1: Array, blocks: Sequence[Sequence[int]] = (), labels: Sequence[str] | None = None) -> PhiChoice:
    """Choose Phi for Theorem 1: the candidate with the lowest bound among the
    M-matrix formula ``Phi = diag(q / p)``, ``p = L1^-1 1``, ``q = L1'^-1 1`` (all
    weights non-negative), the block-scaled Phi (more than one subgroup, see
    :func:`_block_scaled`) and the SDP optimum (up to :data:`SDP_MAX_FOLLOWERS`
    followers): maximise t with ``Phi L1 + L1' Phi >= t I``, ``0 < phi_i <= 1``.

    L1 : (M, M).  blocks : follower indices of each subgroup in subgroup order
    (upstream first).  labels : follower ids; when given the work is done with the
    followers sorted by id, so that the result does not depend on the file's order.
    """
    L1 = np.asarray(L1, dtype=float)
    return _phi_design(L1, tuple(blocks) or (tuple(range(L1.shape[0])),), labels).phi


# --------------------------------------------------------------------------- c bounds


@dataclass(frozen=True)
class CouplingBounds:
    """Lower bounds on c and the exact threshold of the linear part.

    theorem1 : ``lambda_max(Phi) / lambda_min(Phi L1 + L1' Phi)`` for the chosen Phi
    (the paper's condition, in Theorems 1 and 2).
    margin : ``1 / (2 min Re lambda(L1))``, the LQR gain margin: makes the linear
    part Hurwitz, says nothing about the nonlinear term.
    c_star : the exact threshold of the linear part: for every c >= c_star,
    ``A + c lambda B K`` is Hurwitz for every eigenvalue lambda of L1.
    c_star_windows : bounded intervals of c below c_star where every mode is
    Hurwitz as well (usually none).
    subgroups : each subgroup's own Theorem 1 bound (its block L_kk), block order.
    signed : some inter-subgroup weight is negative.
    triangular : L1 is block lower-triangular in the subgroup order (Assumption 2).
    """

    theorem1: float
    margin: float
    c_star: float = 0.0
    c_star_windows: tuple[tuple[float, float], ...] = ()
    subgroups: tuple[float, ...] = ()
    signed: bool = False
    triangular: bool = True

    @property
    def cascade(self) -> float:
        """The largest subgroup bound: what corral's cascade proof asks of c."""
        return max(self.subgroups) if self.subgroups and self.triangular else math.inf

    @property
    def proven(self) -> float:
        """The bound some proof covers: Theorem 1/2 for non-negative weights, the
        cascade for signed weights (never above ``theorem1`` but for the SDP's
        round-off).  Without Assumption 2 nothing is proven; ``theorem1`` is used."""
        return self.cascade if self.proof == "cascade" else self.theorem1

    @property
    def proof(self) -> str:
        """Which proof ``proven`` comes from: ``"theorem"``, ``"cascade"`` or ``"none"``
        (signed weights around a cycle of subgroups)."""
        if not self.signed:
            return "theorem"
        return "cascade" if self.triangular and self.subgroups else "none"

    def auto(self, safety: float = DEFAULT_C_SAFETY) -> float:
        """``safety`` times the proven bound, rounded upward (continuous time only;
        :func:`design` may step down toward the bound for the control rate)."""
        return ceil_sig(safety * max(self.proven, self.margin))


def ceil_sig(x: float, digits: int = C_AUTO_DIGITS) -> float:
    """``x`` rounded upward to ``digits`` significant figures (never below ``x``)."""
    if not math.isfinite(x) or x <= 0:
        return x
    near = float(f"{x:.{digits - 1}e}")  # the nearest; a float prints as itself when it has <= digits
    if near >= x:
        return near
    d = Decimal(x)
    q = Decimal(1).scaleb(d.adjusted() - digits + 1)
    up = float(d.quantize(q, rounding=ROUND_CEILING))
    return up if up >= x else math.nextafter(up, math.inf)


def _distinct(eigs: ArrayLike) -> NDArray[np.complex128]:
    """Distinct eigenvalues up to conjugation (the modes of a conjugate pair are
    conjugate, so have the same stability and spectral radius)."""
    lam = np.asarray(eigs, dtype=complex)
    lam = np.where(lam.imag < 0, lam.conj(), lam)
    scale = max(1.0, float(np.abs(lam).max(initial=0.0)))
    key = np.round(lam / scale, 10)
    _, idx = np.unique(key, return_index=True)
    return np.asarray(lam[np.sort(idx)])


def _abscissa(A: Array, G: NDArray[np.complex128], c: float) -> float:
    return float(np.linalg.eigvals(A + c * G).real.max())


def stable_gains(lam: complex, BK: Array, A: Array = A_HEAD) -> tuple[tuple[float, float], ...]:
    """The set of c > 0 making ``A + c lambda B K`` Hurwitz, as disjoint intervals
    ``(lo, hi)`` (hi may be inf), exact up to round-off.

    An eigenvalue can cross the imaginary axis only where ``A + c G`` (``G = lambda BK``)
    and ``-(A + c G)^*`` share an eigenvalue, i.e. where the Kronecker sum
    ``(A + cG) (x) I + I (x) conj(A + cG)`` is singular: at the real generalised
    eigenvalues c of the pencil ``(A (+) A, -(G (+) conj G))``.  Between consecutive
    candidates stability cannot change; one evaluation per interval decides it.
    """
    n = A.shape[0]
    eye = np.eye(n)
    G = complex(lam) * np.asarray(BK, dtype=complex)
    E = np.kron(A, eye) + np.kron(eye, A)
    F = np.kron(G, eye) + np.kron(eye, G.conj())
    with np.errstate(all="ignore"):
        vals = scipy.linalg.eigvals(E, -F)
    vals = vals[np.isfinite(vals)]
    gscale = abs(complex(lam)) * max(float(np.abs(BK).max()), 1e-300)
    real = vals.real[(np.abs(vals.imag) <= 1e-7 * np.maximum(1.0, np.abs(vals))) & (vals.real * gscale > 1e-9)]
    cands: list[float] = []
    for c in np.sort(real):
        if not cands or c > cands[-1] * (1 + 1e-9):
            cands.append(float(c))
    pts = [0.0, *cands, math.inf]
    out: list[tuple[float, float]] = []
    for lo, hi in itertools.pairwise(pts):
        mid = 2.0 * lo if math.isinf(hi) else (0.5 * hi if lo == 0.0 else math.sqrt(lo * hi))
        if mid == 0.0:
            mid = 1.0 / gscale
        if _abscissa(A, G, mid) < 0:
            if out and out[-1][1] == lo:
                out[-1] = (out[-1][0], hi)
            else:
                out.append((lo, hi))
    return tuple(_refine(A, G, iv) for iv in out)


def _refine(A: Array, G: NDArray[np.complex128], iv: tuple[float, float]) -> tuple[float, float]:
    """Tighten the ends of a stable interval by bisection on the spectral abscissa."""

    def edge(x: float, inside_up: bool) -> float:
        if x == 0.0 or math.isinf(x):
            return x
        lo, hi = x * (1 - 1e-6), x * (1 + 1e-6)
        if (_abscissa(A, G, lo) < 0) == (_abscissa(A, G, hi) < 0):
            return x
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if (_abscissa(A, G, mid) < 0) == inside_up:
                hi = mid
            else:
                lo = mid
        return hi if inside_up else lo

    return (edge(iv[0], True), edge(iv[1], False))


def _intersect(a: Sequence[tuple[float, float]], b: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    out = []
    for lo1, hi1 in a:
        for lo2, hi2 in b:
            lo, hi = max(lo1, lo2), min(hi1, hi2)
            if lo < hi:
                out.append((lo, hi))
    return sorted(out)


def linear_threshold(
    eigs: ArrayLike, K: Array, A: Array = A_HEAD, B: Array = B_HEAD
) -> tuple[float, tuple[tuple[float, float], ...]]:
    """``(c_star, windows)``: every c >= c_star makes ``A + c lambda B K`` Hurwitz for
    every eigenvalue lambda of L1 (and c_star is the smallest such); ``windows`` are
    the bounded intervals below it where all modes are Hurwitz too.  inf when no c
    stabilises every mode."""
    BK = np.asarray(B @ K)
    common: list[tuple[float, float]] = [(0.0, math.inf)]
    for lam in _distinct(eigs):
        common = _intersect(common, stable_gains(complex(lam), BK, A))
    if not common or not math.isinf(common[-1][1]):
        return math.inf, tuple(common)
    return common[-1][0], tuple(common[:-1])


def coupling_bounds(
    L1: Array,
    phi: PhiChoice,
    eigs: Array | None = None,
    *,
    K: Array | None = None,
    subgroups: tuple[float, ...] = (),
    triangular: bool = True,
) -> CouplingBounds:
    """The bounds on c; ``eigs`` are the eigenvalues of L1 if already known, ``K``
    the feedback gain for c* (c* is 0, not computed, without it)."""
    L1 = np.asarray(L1, dtype=float)
    lam = np.linalg.eigvals(L1) if eigs is None else np.asarray(eigs)
    min_re = float(lam.real.min())
    margin = 1.0 / (2.0 * min_re) if min_re > 0 else math.inf
    c_star, windows = (0.0, ()) if K is None else linear_threshold(lam, np.asarray(K))
    off = L1 - np.diag(np.diag(L1))
    return CouplingBounds(
        theorem1=_theorem1(np.asarray(phi.phi), L1),
        margin=margin,
        c_star=c_star,
        c_star_windows=windows,
        subgroups=subgroups,
        signed=bool(np.any(off > 0)),
        triangular=triangular,
    )


# --------------------------------------------------------------------------- beta, Theorem 2


def beta(ric: Riccati) -> float:
    """``beta = lambda_min(Q) / lambda_max(P)`` (Theorem 2, using ``PA + A'P - PBR^-1B'P = -Q``).
    V decays at least as exp(-beta t), so |xi_F| as exp(-beta t / 2)."""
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


def decay_constant(ric: Riccati, phi: PhiChoice) -> float:
    """C in ``|xi_F(t)| <= C |xi_F(0)| exp(-beta t / 2)``:
    ``sqrt(lambda_max(Phi) lambda_max(P) / (lambda_min(Phi) lambda_min(P)))``."""
    ph = np.asarray(phi.phi)
    ev = np.linalg.eigvalsh(ric.P)
    return float(math.sqrt(ph.max() * ev.max() / (ph.min() * ev.min())))


# --------------------------------------------------------------------------- sampled data


@lru_cache(maxsize=64)
def _zoh(period: float, A_bytes: bytes, B_bytes: bytes, n: int, m: int) -> tuple[Array, Array]:
    A = np.frombuffer(A_bytes).reshape(n, n)
    B = np.frombuffer(B_bytes).reshape(n, m)
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    E = scipy.linalg.expm(aug * period)
    return frozen(E[:n, :n]), frozen(E[:n, n:])


def zoh(period: float, A: Array = A_HEAD, B: Array = B_HEAD) -> tuple[Array, Array]:
    """``(Ad, Bd)``: the zero-order-hold discretisation of ``x' = Ax + Bu`` over ``period``."""
    A = np.ascontiguousarray(A, dtype=float)
    B = np.ascontiguousarray(B, dtype=float)
    return _zoh(float(period), A.tobytes(), B.tobytes(), *B.shape)


def _radius(lams: NDArray[np.complex128], Ad: Array, BdK: Array) -> float:
    mats = Ad[None, :, :] + lams[:, None, None] * BdK[None, :, :]
    return float(np.abs(np.linalg.eigvals(mats)).max(initial=0.0))


def sampled_spectral_radius(
    L1: Array, K_eff: Array, period: float, A: Array = A_HEAD, B: Array = B_HEAD, eigs: Array | None = None
) -> float:
    """Spectral radius of the sampled-data loop of the linear part of the law.

    With zero-order hold over ``period`` the local errors obey
    ``xi_{k+1} = (I (x) Ad + L1 (x) Bd K_eff) xi_k``; its eigenvalues are those of
    ``Ad + lambda Bd K_eff`` for the eigenvalues lambda of L1.  Below 1 the
    sampled loop is stable; the continuous-time theorems say nothing about it.
    """
    Ad, Bd = zoh(period, A, B)
    lam_all = np.linalg.eigvals(np.asarray(L1, dtype=float)) if eigs is None else np.asarray(eigs)
    return _radius(_distinct(lam_all), Ad, np.asarray(Bd @ K_eff))


@dataclass(frozen=True)
class _Sampler:
    """The spectral radius of the sampled loop as a function of c and the period."""

    lams: NDArray[np.complex128]
    K: Array
    BtP: Array
    mu: float
    kappa: float
    law: str

    def K_eff(self, c: float) -> Array:
        Ke = c * self.K
        if self.law == "continuous" and self.kappa > 0:
            Ke = Ke - (self.mu / self.kappa) * self.BtP
        return np.asarray(Ke)

    def radius(self, c: float, period: float) -> float:
        Ad, Bd = zoh(period)
        return _radius(self.lams, Ad, np.asarray(Bd @ self.K_eff(c)))

    def stable(self, c: float, period: float) -> bool:
        return self.radius(c, period) < 1.0

    def min_rate(self, c: float, rate: float) -> float | None:
        """The smallest control rate (Hz, 3 significant figures, rounded up) at
        which the loop with this c is stable, searched upward from ``rate``."""
        hi = rate
        while not self.stable(c, 1.0 / hi):
            hi *= 2.0
            if hi > RATE_CEILING:
                return None
        lo = hi / 2.0 if hi > rate else rate
        if hi == rate:
            return rate
        for _ in range(50):
            mid = math.sqrt(lo * hi)
            if self.stable(c, 1.0 / mid):
                hi = mid
            else:
                lo = mid
            if hi / lo < 1 + 1e-6:
                break
        r = ceil_sig(hi, 3)
        for _ in range(100):  # the radius need not be monotone in the period
            if self.stable(c, 1.0 / r):
                return r
            r = ceil_sig(r * 1.001, 3)
        return hi

    def max_c(self, below: float, period: float) -> float | None:
        """The largest c < ``below`` (3 significant figures, rounded down) whose
        sampled loop is stable, or None when none down to ``below * 1e-6`` is."""
        prev = below
        for c in np.geomspace(below, below * 1e-6, 61)[1:]:
            if self.stable(float(c), period):
                lo, hi = float(c), prev
                for _ in range(50):
                    mid = math.sqrt(lo * hi)
                    if self.stable(mid, period):
                        lo = mid
                    else:
                        hi = mid
                    if hi / lo < 1 + 1e-6:
                        break
                q = 10.0 ** (math.floor(math.log10(lo)) - 2)
                down = math.floor(lo / q) * q
                return down if self.stable(down, period) else lo
            prev = float(c)
        return None


# --------------------------------------------------------------------------- the design


@dataclass(frozen=True)
class Design:
    """Every gain the controller uses, and what the theory promises.

    c : the coupling gain used.  With ``c = "auto"`` it is ``c_safety`` times the
    proven bound (rounded up to 4 significant figures), or the largest value of a
    descending sequence from there down to the bound whose sampled loop at the
    control rate is stable.  When none is, ``refusal`` says why and what would
    work, and c is ``c_proposed`` (``c_safety`` times the bound), so that a forced
    run has a number.
    c_auto : whether c was chosen automatically; c_proposed : ``c_safety`` times the
    proven bound (what auto picks before looking at the control rate).
    sigma : bound on every target input; theorem2 : radius squared of the Theorem 2
    ball, only when its conditions hold (continuous law, non-negative weights,
    c >= theorem1, mu > sigma), else None.
    period : control period (0: not sampled); sampled_radius : spectral radius of
    the sampled linear loop at c (0 when period is 0).
    refusal : why this design must not be run (None when it may); required_rate :
    the smallest control rate (Hz) at which c = the proven bound is sampled-stable;
    max_sampled_c : the largest c below the proven bound that is sampled-stable
    at the control rate (not covered by any proof).
    warnings : one line each: a given c outside what the theory or the sampled
    loop allows, mu not above sigma.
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
    c_proposed: float = 0.0
    subgroup_methods: tuple[str, ...] = ()
    refusal: str | None = None
    required_rate: float | None = None
    max_sampled_c: float | None = None
    warnings: tuple[str, ...] = ()

    @property
    def K(self) -> Array:
        return self.riccati.K

    @property
    def P(self) -> Array:
        return self.riccati.P

    @property
    def c_satisfies_theorem1(self) -> bool:
        """c at or above the paper's Theorem 1 bound (with the chosen Phi)."""
        return self.c >= self.bounds.theorem1 * (1 - 1e-12)

    @property
    def c_proven(self) -> bool:
        """c at or above the bound some proof covers (``bounds.proven``)."""
        return self.c >= self.bounds.proven * (1 - 1e-12)

    @property
    def mu_exceeds_sigma(self) -> bool:
        """Theorem 1 asks mu > sigma; with static targets (sigma = 0) mu = 0 suffices."""
        return self.mu > self.sigma or (self.sigma == 0.0 and self.mu >= 0.0)

    @property
    def sampled_stable(self) -> bool:
        return self.period <= 0 or self.sampled_radius < 1.0

    @property
    def c_stepped(self) -> bool:
        """Auto c was stepped down from ``c_proposed`` for the control rate."""
        return self.c_auto and self.refusal is None and self.c < self.c_proposed

    @property
    def decay_constant(self) -> float:
        return decay_constant(self.riccati, self.phi)


def _bound_name(b: CouplingBounds) -> str:
    return {"cascade": "per-subgroup (cascade) bound", "theorem": "Theorem 1 bound"}.get(b.proof, "Theorem 1 bound")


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
    labels: Sequence[str] | None = None,
) -> Design:
    """Full design.  ``c=None`` means "auto" (see :class:`Design`).

    ``blocks`` : follower indices of each subgroup, upstream first.  ``labels`` :
    follower ids, which make the design independent of the file's order.
    ``period`` is the control period (s) of a sampled implementation; when positive
    the spectral radius of the sampled linear loop is computed (for the continuous
    law inside the boundary layer, where the gain is largest: ``cK - (mu/kappa) B'P``)
    and ``c = "auto"`` is chosen so that it is below 1.
    """
    ric = riccati_gain(Q, R)
    L1 = np.asarray(L1, dtype=float)
    M = L1.shape[0]
    pr = _phi_design(L1, blocks or (tuple(range(M)),), labels)
    perm = _canonical(M, labels)
    eigs = np.linalg.eigvals(np.ascontiguousarray(L1[np.ix_(perm, perm)]))
    c_star, windows = linear_threshold(eigs, np.asarray(ric.K))
    min_re = float(eigs.real.min())
    bounds = CouplingBounds(
        theorem1=pr.phi.bound,  # computed in the canonical order: the same for any file order
        margin=1.0 / (2.0 * min_re) if min_re > 0 else math.inf,
        c_star=c_star,
        c_star_windows=windows,
        subgroups=pr.subgroups,
        signed=bool(np.any(L1 - np.diag(np.diag(L1)) > 0)),
        triangular=pr.triangular,
    )
    sampler = _Sampler(_distinct(eigs), np.asarray(ric.K), np.asarray(B_HEAD.T @ ric.P), float(mu), kappa, law)
    proven = max(bounds.proven, bounds.margin)
    c_proposed = bounds.auto(c_safety)
    refusal = None
    required_rate = max_c = None
    notes: list[str] = []
    if c is None:
        c_used = c_proposed
        if period > 0 and math.isfinite(c_proposed):
            inner = np.geomspace(c_proposed, proven, C_AUTO_STEPS)[1:-1]
            tries = [c_proposed, *(ceil_sig(float(x)) for x in inner), ceil_sig(proven)]
            good = next((x for x in dict.fromkeys(tries) if sampler.stable(x, period)), None)
            if good is not None:
                c_used = good
            else:
                low = ceil_sig(proven)
                required_rate = sampler.min_rate(low, 1.0 / period)
                max_c = sampler.max_c(low, period)
                what = []
                if required_rate is not None:
                    what.append(f"raise control_rate to at least {required_rate:g} Hz (then c = {low:.4g} is stable)")
                if max_c is not None:
                    what.append(
                        f"set c <= {max_c:.3g} (sampled-stable at {1 / period:g} Hz, but below the proven "
                        f"bound {proven:.4g}: no theorem covers it)"
                    )
                if law == "continuous" and kappa > 0:
                    what.append("lower mu/kappa")
                refusal = (
                    f'c = "auto" found no c in [{low:.4g}, {c_proposed:.4g}] (the proven {_bound_name(bounds)} '
                    f"up to {c_safety:g} x it) whose sampled loop at {1 / period:g} Hz is stable (spectral "
                    f"radius {sampler.radius(low, period):.4g} at c = {low:.4g}): " + ", or ".join(what)
                )
    else:
        c_used = float(c)
        if c_used < bounds.c_star * (1 - 1e-12):
            notes.append(
                f"controller.c = {c_used:g} is below c* = {bounds.c_star:.4g}: the linear part of the closed loop is "
                "unstable even in continuous time"
            )
        if c_used < bounds.proven * (1 - 1e-12):
            notes.append(
                f"controller.c = {c_used:g} is below the proven {_bound_name(bounds)} {bounds.proven:.4g}"
                + (f" and the gain-margin bound {bounds.margin:.4g}" if c_used < bounds.margin else "")
                + ": no theorem covers this c"
            )
    K_eff = sampler.K_eff(c_used)
    rho = _radius(sampler.lams, *_zoh_eff(period, K_eff)) if period > 0 else 0.0
    if period > 0 and rho >= 1.0 and refusal is None:
        notes.append(
            f"control_rate: the sampled loop is unstable at control_rate {1 / period:g} Hz (spectral radius "
            f"{rho:.3g} >= 1 for c = {c_used:.4g}): raise control_rate or lower c"
            + (" or mu/kappa" if law == "continuous" else "")
        )
    mu_ok = mu > sigma or (sigma == 0.0 and mu >= 0.0)
    if not mu_ok:
        notes.append(
            f"controller.mu = {mu:g} does not exceed sigma = {sigma:g} (the largest target acceleration): "
            "the theorems do not apply"
        )
    t2_holds = (
        law == "continuous" and not bounds.signed and c_used >= bounds.theorem1 * (1 - 1e-12) and mu_ok and kappa > 0
    )
    t2 = theorem2_bound(ric, pr.phi, target_weights, sigma, kappa) if t2_holds else None
    return Design(
        riccati=ric,
        phi=pr.phi,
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
        c_proposed=c_proposed,
        subgroup_methods=pr.subgroup_methods,
        refusal=refusal,
        required_rate=required_rate,
        max_sampled_c=max_c,
        warnings=tuple(notes),
    )


def _zoh_eff(period: float, K_eff: Array) -> tuple[Array, Array]:
    Ad, Bd = zoh(period)
    return Ad, np.asarray(Bd @ K_eff)
