"""Gain design: Riccati gains, Phi, bounds on c, and c at the control rate.

The Riccati gains, the Lyapunov weight Phi, bounds on the coupling gain c, the
exact linear threshold c*, beta, the Theorem 2 ball and the choice of c at the
scenario's control rate.  Pure functions returning frozen results; the entry
point is :func:`design`.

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
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from decimal import ROUND_CEILING, Decimal
from functools import cached_property, lru_cache
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg
from numpy.typing import ArrayLike, NDArray

from ._arrays import Array, frozen
from .errors import CorralError
from .model import A as A_HEAD
from .model import B as B_HEAD

Sparse = Any  #: a ``scipy.sparse`` array (scipy ships no type annotations)
Index = NDArray[np.intp]

#: Factor applied to the proven c bound when ``c = "auto"``.
DEFAULT_C_SAFETY = 1.5
#: Largest Phi L1 + L1' Phi for which the SDP is solved.  Clarabel's time grows
#: about as M^6 on this problem (measured: 0.09 s at M = 40, 0.2 s at 50, 0.7 s
#: at 60, 2 s at 80, 50 s at 200); beyond this the Schur-complement block
#: scaling is used instead.
SDP_MAX_FOLLOWERS = 50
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

#: Largest subgroup (followers) the design handles: each subgroup's block of L1 is
#: dense (its eigenvalues and Phi, O(n^3): measured on one core, the general
#: eigenvalues of a ring of 1000 take 1.3 s, of 2000 8 s, of 4000 about 60 s (n^3), and
#: several times more when BLAS threads compete for the cores).  A scenario file is
#: refused over this size when it is read (``corral.scenario.SUBGROUP_MAX``, equal to
#: it: the maths imports no scenario module; a test checks that the two agree).
BLOCK_MAX = 4000
#: Largest team with links between subgroups whose global Theorem 1 bound
#: ``lambda_max(Phi) / lambda_min(Phi L1 + L1' Phi)`` is computed (dense eigvalsh of
#: the M x M matrix, about 1 s at 2000); beyond it only the per-subgroup bounds
#: (all the cascade proof needs) are computed.  Without links between subgroups
#: the global bound comes from the blocks at any size.
THEOREM1_MAX_FOLLOWERS = 2000
#: A coupling matrix up to this many entries (over its non-zero columns) has its
#: spectral norm computed densely.
GRAM_DENSE_MAX = 1 << 22

#: The Phi candidates; ``"per-subgroup"`` (each subgroup's own Phi, no global
#: Theorem 1 bound) is what is reported when none is computed or certified.
PHI_METHODS = ("m-matrix", "block-scaled", "sdp", "per-subgroup")


class DesignError(CorralError, ValueError):
    """The numerical design failed.

    :func:`corral.problem.assemble` turns it into a :class:`~corral.errors.ScenarioError`.

    Parameters
    ----------
    field : str
        The scenario field most likely at fault (``controller.Q``,
        ``controller.R``, ``edges``, ...).
    problem : str
        What is wrong and what would work, in corral's words.
    """

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


# --------------------------------------------------------------------------- Riccati


@dataclass(frozen=True)
class Riccati:
    """Solution of ``PA + A'P - P B R^-1 B' P + Q = 0`` and ``K = -R^-1 B' P``.

    Attributes
    ----------
    P : (n, n) ndarray
        Symmetric positive definite.
    K : (m, n) ndarray
        The feedback gain.
    Q : (n, n) ndarray
        The state weight it was solved for.
    R : (m, m) ndarray
        The input weight.
    residual : float
        ``max |PA + A'P - P B R^-1 B' P + Q|``.
    """

    P: Array = field(repr=False)
    K: Array = field(repr=False)
    Q: Array = field(repr=False)
    R: Array = field(repr=False)
    residual: float


def _weight(name: str, W: Any, n: int) -> Array:
    """A weight of :func:`riccati_gain` as an (n, n) finite float array, else a ValueError naming it."""
    from .errors import ScenarioError

    try:
        a = np.asarray(W, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(
            "riccati_gain", name, f"must be an ({n}, {n}) array of numbers, got {type(W).__name__}"
        ) from None
    if a.shape != (n, n):
        raise ScenarioError("riccati_gain", name, f"must have shape ({n}, {n}), got {a.shape}")
    if not np.isfinite(a).all():
        raise ScenarioError("riccati_gain", name, "must be finite")
    return a


def riccati_gain(Q: Array, R: Array, A: Array = A_HEAD, B: Array = B_HEAD) -> Riccati:
    """Solve the continuous ARE (eq. 9) with :func:`scipy.linalg.solve_continuous_are`.

    Parameters
    ----------
    Q : (n, n) ndarray
        State weight, symmetric positive (semi)definite.
    R : (m, m) ndarray
        Input weight, symmetric positive definite.
    A : (n, n) ndarray, optional
        Drift; the head-point model :data:`corral.model.A` by default.
    B : (n, m) ndarray, optional
        Input matrix; :data:`corral.model.B` by default.

    Returns
    -------
    Riccati
        ``P`` (symmetrised), ``K = -R^-1 B' P`` and the residual.

    Raises
    ------
    ValueError, numpy.linalg.LinAlgError
        From the solver, for weights it cannot handle (:func:`design` turns them
        into a :class:`DesignError` naming Q or R).

    Examples
    --------
    With ``Q = I`` and ``R = I`` each axis is the classic double-integrator LQR,
    gains ``1`` and ``sqrt 3``:

    >>> ric = riccati_gain(np.eye(4), np.eye(2))
    >>> ric.K.round(4) + 0.0
    array([[-1.    , -1.7321,  0.    ,  0.    ],
           [ 0.    ,  0.    , -1.    , -1.7321]])
    >>> ric.residual < 1e-12
    True
    """
    Q, R = _weight("Q", Q, np.shape(A)[0]), _weight("R", R, np.shape(B)[1])
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    P = 0.5 * (P + P.T)
    K = -np.linalg.solve(R, B.T @ P)
    res = P @ A + A.T @ P - P @ B @ np.linalg.solve(R, B.T @ P) + Q
    return Riccati(P=frozen(P), K=frozen(K), Q=frozen(Q), R=frozen(R), residual=float(np.abs(res).max()))


# --------------------------------------------------------------------------- Phi


@dataclass(frozen=True)
class PhiChoice:
    """Positive diagonal Phi with ``Phi L1 + L1' Phi`` positive definite.

    Attributes
    ----------
    phi : (M,) ndarray
        The diagonal, rows in the caller's (file) order, largest entry 1.
    method : str
        The candidate kept, one of :data:`PHI_METHODS`: ``"m-matrix"``
        (``q_i / p_i``, non-negative weights only), ``"block-scaled"`` (each
        subgroup's own best Phi, every level of the subgroup order scaled by a
        factor from a Schur-complement bound), ``"sdp"`` (the optimal diagonal
        Phi) or ``"per-subgroup"`` (no global bound computed or certified).
    min_eig : float
        ``lambda_min(Phi L1 + L1' Phi)`` (nan for ``"per-subgroup"``).
    bound : float
        ``lambda_max(Phi) / min_eig``, the Theorem 1 bound it gives.
    compared : tuple of (str, float)
        Every candidate tried and its bound (inf when it failed).
    level_scales : tuple of float
        The factor of each level for ``"block-scaled"`` (else empty).
    note : str
        Why a candidate was not tried (e.g. the SDP for a large team).
    """

    phi: Array = field(repr=False)
    method: str
    min_eig: float
    bound: float
    compared: tuple[tuple[str, float], ...] = ()
    level_scales: tuple[float, ...] = ()
    note: str = ""


def _dense_of(L: Any) -> Array:
    """A dense float copy of a dense or sparse matrix (for small teams)."""
    if scipy.sparse.issparse(L):
        return np.asarray(L.toarray(), dtype=float)
    return np.asarray(L, dtype=float)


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


def sdp_data(L: Array) -> tuple[Sparse, Array, Array]:
    """The SDP of the optimal diagonal Phi in Clarabel's form ``min q'x  s.t.  A x + s = b,  s in K``.

    x = [phi_1..phi_M, t]; minimise -t subject to ``S(x) = Phi L + L' Phi - t I`` in
    the PSD cone (Clarabel's ``PSDTriangleConeT(M)``: the upper triangle by
    columns, off-diagonal entries times sqrt 2; ``s = b - A x = svec S(x)``, so
    ``A = -svec dS/dx`` and b = 0 there), then ``phi >= 0`` and ``phi <= 1`` (two
    ``NonnegativeConeT(M)``).

    Parameters
    ----------
    L : (M, M) ndarray
        The matrix (L1 or a block of it), dense.

    Returns
    -------
    A : (M (M + 1) / 2 + 2 M, M + 1) scipy.sparse.csc_matrix
        The constraint matrix.
    b : ndarray
        The constraint right-hand side.
    q : (M + 1,) ndarray
        The linear cost.
    """
    M = L.shape[0]
    n = M + 1
    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    k = 0
    r2 = math.sqrt(2.0)
    for c in range(M):
        for r in range(c + 1):  # entry (r, c) of S = phi_r L_rc + phi_c L_cr - t [r == c]
            rows += [k, k]
            if r == c:
                cols += [r, M]
                vals += [-2.0 * L[r, r], 1.0]
            else:
                cols += [r, c]
                vals += [-r2 * L[r, c], -r2 * L[c, r]]
            k += 1
    for i in range(M):  # -phi + s = 0, s >= 0
        rows.append(k + i)
        cols.append(i)
        vals.append(-1.0)
    for i in range(M):  # phi + s = 1, s >= 0
        rows.append(k + M + i)
        cols.append(i)
        vals.append(1.0)
    A = scipy.sparse.csc_matrix((vals, (rows, cols)), shape=(k + 2 * M, n))
    bvec = np.concatenate([np.zeros(k + M), np.ones(M)])
    q = np.zeros(n)
    q[M] = -1.0
    return A, bvec, q


@lru_cache(maxsize=1024)
def _sdp_cached(data: bytes, M: int) -> tuple[float, ...] | None:
    """The SDP for the matrix of these bytes, by Clarabel (imported only here)."""
    import clarabel

    L = np.frombuffer(data, dtype=float).reshape(M, M)
    Ln = L / float(np.abs(np.diag(L)).max())
    A, bvec, q = sdp_data(Ln)
    n = M + 1
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    cones = [clarabel.PSDTriangleConeT(M), clarabel.NonnegativeConeT(M), clarabel.NonnegativeConeT(M)]
    try:
        solver = clarabel.DefaultSolver(scipy.sparse.csc_matrix((n, n)), q, A, bvec, cones, settings)
        sol = solver.solve()
    except (ArithmeticError, ValueError, RuntimeError):
        return None
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None
    x = np.asarray(sol.x, dtype=float)
    if not np.all(np.isfinite(x)):
        return None
    return tuple(float(v) for v in x[:M])


def _sdp_phi(L: Array) -> Array | None:
    """The diagonal Phi maximising ``lambda_min(Phi L + L' Phi)`` with ``0 < phi_i <= 1``.

    After scaling it minimises the Theorem 1 bound; solved by Clarabel.  None if
    the solver fails.  The same matrix (bit for bit) gives the same answer (cached).
    """
    L = np.ascontiguousarray(L, dtype=float)
    sol = _sdp_cached(L.tobytes(), L.shape[0])
    if sol is None:
        return None
    phi = np.asarray(sol, dtype=float)
    # the solver's point can touch 0 within its tolerance; phi_i >= t / (2 L_ii) at the optimum
    floor = 1e-12 * max(1.0, float(phi.max()))
    return np.asarray(np.maximum(phi, floor), dtype=float)


@dataclass(frozen=True)
class _Best:
    name: str
    phi: Array  # largest entry 1
    min_eig: float
    bound: float
    compared: dict[str, float]


def _best(cands: dict[str, Array | None], min_eig: Callable[[Array], float]) -> _Best | None:
    """The candidate with the lowest Theorem 1 bound (ties to the earlier one).

    ``min_eig(phi)`` is ``lambda_min(Phi L + L' Phi)``.  None when no candidate
    makes it positive definite.
    """
    found: dict[str, tuple[Array, float]] = {}
    bounds: dict[str, float] = {}
    for k, v in cands.items():
        bounds[k] = math.inf
        if v is not None and np.all(v > 0):
            ph = _normalised(v)
            lam = min_eig(ph)
            if lam > 0:
                found[k] = (ph, lam)
                bounds[k] = 1.0 / lam
    best: str | None = None
    for k in found:
        if best is None or bounds[k] < bounds[best] * (1.0 - TIE_RTOL):
            best = k
    if best is None:
        return None
    return _Best(best, found[best][0], found[best][1], bounds[best], bounds)


def _block_best(L: Array, use_sdp: bool) -> _Best:
    """Best Phi of one subgroup's block (non-negative weights: an M-matrix)."""
    cands: dict[str, Array | None] = {"m-matrix": _mmatrix_phi(L)}
    if use_sdp and L.shape[0] > 1:
        cands["sdp"] = _sdp_phi(L)
    best = _best(cands, lambda ph: _sym_min_eig(ph, L))
    if best is None:
        raise DesignError("edges", "no diagonal Phi makes Phi L_kk + L_kk' Phi positive definite for a subgroup")
    return best


def _as_csr(L: Any) -> Sparse:
    """L as a float CSR array with sorted indices and no stored zeros."""
    m = scipy.sparse.csr_array(L, dtype=float)
    m.eliminate_zeros()
    m.sort_indices()
    return m


@dataclass(frozen=True)
class _Cut:
    """L1 in the canonical order (followers sorted by label), cut into its subgroups' blocks.

    L : (M, M) CSR in the canonical order; pos : pos[i] is follower i's canonical
    position; rows : each block's canonical positions (sorted), block order;
    kind : each block's index into ``unique``, the distinct dense blocks (a
    swarm's subgroups share a few); hears : (q, 2) pairs (b, a), block b hears
    block a; nonneg : no off-diagonal entry of L is positive; signed : some is.
    """

    M: int
    L: Sparse
    pos: Index
    rows: tuple[Index, ...]
    kind: tuple[int, ...]
    unique: tuple[Array, ...]
    hears: Index
    nonneg: bool
    signed: bool

    @property
    def coupled(self) -> bool:
        """Some subgroup hears another."""
        return len(self.hears) > 0

    def levels(self) -> list[int] | None:
        """Depth of every block in the information flow.

        0 for blocks that hear no other subgroup, else one more than the deepest
        block they hear.  Independent of how ties in the subgroup order were
        broken.  None when L is not block lower-triangular in the given order
        (Assumption 2 fails).
        """
        if np.any(self.hears[:, 1] > self.hears[:, 0]):
            return None
        depth = [0] * len(self.rows)
        for b, a in self.hears:  # sorted by b, and every a < b is final when b is reached
            depth[int(b)] = max(depth[int(b)], depth[int(a)] + 1)
        return depth

    @cached_property
    def dense(self) -> Array:
        """The whole canonical L1, dense (only for teams of modest size)."""
        return np.asarray(self.L.toarray())


def _cut(L1: Any, blocks: Sequence[Sequence[int]], labels: Sequence[str] | None) -> _Cut:
    L = _as_csr(L1)
    M = L.shape[0]
    perm = _canonical(M, labels)
    pos = np.empty(M, dtype=np.intp)
    pos[perm] = np.arange(M)
    Lc = _as_csr(L[perm][:, perm]) if labels is not None else L
    rows = tuple(np.sort(pos[np.asarray(b, dtype=np.intp)]) for b in blocks)
    blk = np.full(M, -1, dtype=np.intp)
    local = np.zeros(M, dtype=np.intp)
    for b, r in enumerate(rows):
        blk[r] = b
        local[r] = np.arange(len(r))
    if np.any(blk < 0):
        raise ValueError("the blocks must hold every follower")
    C = Lc.tocoo()
    rb, cb = blk[C.row], blk[C.col]
    own = rb == cb
    off = C.row != C.col
    for r in rows:
        if len(r) > BLOCK_MAX:
            raise DesignError(
                "subgroups",
                f"a subgroup has {len(r)} followers; the design computes each subgroup's spectrum densely, "
                f"up to {BLOCK_MAX} followers per subgroup (split it into subgroups)",
            )
    order = np.argsort(rb[own], kind="stable")
    orow, ocol, odat = local[C.row[own]][order], local[C.col[own]][order], C.data[own][order]
    cuts = np.searchsorted(rb[own][order], np.arange(len(rows) + 1))
    unique: list[Array] = []
    seen: dict[bytes, int] = {}
    kind: list[int] = []
    for b, r in enumerate(rows):
        D = np.zeros((len(r), len(r)))
        sl = slice(cuts[b], cuts[b + 1])
        D[orow[sl], ocol[sl]] = odat[sl]
        key = D.tobytes() + str(D.shape).encode()
        if key not in seen:
            seen[key] = len(unique)
            unique.append(D)
        kind.append(seen[key])
    hears = np.unique(np.stack([rb[~own], cb[~own]], axis=1), axis=0) if np.any(~own) else np.zeros((0, 2), np.intp)
    return _Cut(
        M=M,
        L=Lc,
        pos=pos,
        rows=rows,
        kind=tuple(kind),
        unique=tuple(unique),
        hears=hears.astype(np.intp),
        nonneg=bool(np.all(C.data[off] <= 0)),
        signed=bool(np.any(C.data[off] > 0)),
    )


def _norm2(C: Sparse) -> float:
    """The spectral norm of a sparse matrix.

    Of its non-zero columns: densely when small, else from the smaller Gram matrix.
    """
    C = _as_csr(C)
    cols = np.unique(C.indices)
    if len(cols) == 0:
        return 0.0
    C = C[:, cols]
    r, c = C.shape
    if r * c <= GRAM_DENSE_MAX:
        return float(np.linalg.norm(C.toarray(), 2))
    G = (C.T @ C) if c <= r else (C @ C.T)
    if G.shape[0] <= BLOCK_MAX:
        return float(math.sqrt(max(float(np.linalg.eigvalsh(G.toarray())[-1]), 0.0)))
    val = scipy.sparse.linalg.eigsh(G, k=1, which="LA", v0=np.ones(G.shape[0]), return_eigenvectors=False)
    return float(math.sqrt(max(float(val[0]), 0.0)))


def _block_scaled(cut: _Cut, block_best: Sequence[_Best], levels: Sequence[int]) -> tuple[Array, tuple[float, ...]]:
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
    from the resulting Phi exactly.  The coupling of a level is read from the rows
    of L (sparse): every entry outside the level's own blocks is upstream.
    """
    phi = np.zeros(cut.M)
    t = [b.min_eig for b in block_best]  # each block's Phi has largest entry 1
    scales: list[float] = []
    m = 0.0
    phi_max = 0.0
    by_level: dict[int, list[int]] = {}
    for k, d in enumerate(levels):
        by_level.setdefault(d, []).append(k)
    in_level = np.zeros(cut.M, dtype=bool)
    for lev in range(max(levels) + 1):
        members = by_level[lev]
        t_min = min(t[k] for k in members)
        for k in members:
            phi[cut.rows[k]] = block_best[k].phi * (t_min / t[k])
        idx = np.sort(np.concatenate([cut.rows[k] for k in members]))
        if lev == 0:
            eps = 1.0
            m = t_min
        else:
            in_level[idx] = True
            R = cut.L[idx].tocoo()
            up = ~in_level[R.col]
            in_level[idx] = False
            C = scipy.sparse.coo_array((R.data[up] * phi[idx][R.row[up]], (R.row[up], R.col[up])), shape=R.shape)
            y = _norm2(C)
            a = t_min
            eps = min(2.0 * a * m / (a * a + 4.0 * y * y), phi_max)
            m = 0.5 * ((m + eps * a) - math.sqrt((m - eps * a) ** 2 + 4.0 * (eps * y) ** 2))
        phi[idx] *= eps
        phi_max = max(phi_max, float(phi[idx].max()))
        scales.append(eps)
    return phi, tuple(scales)


def _blockwise_min_eig(cut: _Cut, phi: Array) -> float:
    """``lambda_min(Phi L1 + L1' Phi)`` of a block-diagonal L1: the smallest over its blocks.

    Identical blocks with identical Phi are computed once.
    """
    seen: dict[bytes, float] = {}
    out = math.inf
    for r, k in zip(cut.rows, cut.kind, strict=True):
        ph = np.ascontiguousarray(phi[r])
        key = ph.tobytes() + k.to_bytes(8, "little")
        if key not in seen:
            seen[key] = _sym_min_eig(ph, cut.unique[k])
        out = min(out, seen[key])
    return out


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


def _per_subgroup(
    cut: _Cut, sub: Sequence[_Best], note: str, compared: tuple[tuple[str, float], ...] = ()
) -> PhiChoice:
    """Each subgroup's own Phi side by side.

    What the cascade proof uses, when no global Theorem 1 bound is computed.
    """
    phi = np.zeros(cut.M)
    for r, b in zip(cut.rows, sub, strict=True):
        phi[r] = b.phi
    return PhiChoice(
        phi=frozen(phi[cut.pos]), method="per-subgroup", min_eig=math.nan, bound=math.inf, compared=compared, note=note
    )


def _phi_from_cut(cut: _Cut) -> _PhiResult:
    M = cut.M
    use_sdp = M <= SDP_MAX_FOLLOWERS
    note = "" if use_sdp else f"SDP not solved for M = {M} > {SDP_MAX_FOLLOWERS} followers (too slow)"
    done: dict[int, _Best] = {}
    for k, D in enumerate(cut.unique):
        if k in cut.kind and k not in done:
            done[k] = _block_best(D, use_sdp=D.shape[0] <= SDP_MAX_FOLLOWERS)
    sub = [done[k] for k in cut.kind]
    levels = cut.levels()
    scales: tuple[float, ...] = ()
    choice: PhiChoice | None = None
    if len(cut.rows) == 1:  # one subgroup: its block is L1
        best: _Best | None = sub[0]
    elif cut.coupled and M > THEOREM1_MAX_FOLLOWERS:
        best = None
        choice = _per_subgroup(
            cut,
            sub,
            f"the global Theorem 1 bound is not computed for M = {M} > {THEOREM1_MAX_FOLLOWERS} followers with "
            "links between subgroups (lambda_min of the M x M matrix Phi L1 + L1' Phi); the per-subgroup bounds "
            "are exact",
        )
    else:
        cands: dict[str, Array | None] = {}
        if cut.coupled:

            def min_eig(ph: Array) -> float:
                return _sym_min_eig(ph, cut.dense)

            if cut.nonneg:
                cands["m-matrix"] = _mmatrix_phi(cut.dense)
        else:

            def min_eig(ph: Array) -> float:
                return _blockwise_min_eig(cut, ph)

            if cut.nonneg:
                mm = np.zeros(M)
                for r, k in zip(cut.rows, cut.kind, strict=True):
                    mm[r] = _mmatrix_phi(cut.unique[k])
                cands["m-matrix"] = mm
        if levels is not None:
            cands["block-scaled"], scales = _block_scaled(cut, sub, levels)
        if use_sdp:
            cands["sdp"] = _sdp_phi(cut.dense)
        if not cands:  # signed weights around a cycle, too many followers for the SDP
            raise DesignError("edges", "no candidate Phi: the subgroup order does not make L1 block-triangular")
        best = _best(cands, min_eig)
        if best is None:
            if levels is None or not cut.signed:
                raise DesignError("edges", "no diagonal Phi makes Phi L1 + L1' Phi positive definite")
            choice = _per_subgroup(
                cut,
                sub,
                "no diagonal Phi certifies the global Theorem 1 bound in floating point (the block-scaled Phi "
                "shrinks at every level of the information flow); the per-subgroup bounds are exact",
                compared=tuple((k, math.inf) for k in cands),
            )
    if choice is None:
        assert best is not None
        choice = PhiChoice(
            phi=frozen(best.phi[cut.pos]),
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


def _phi_design(L1: Any, blocks: Sequence[Sequence[int]], labels: Sequence[str] | None) -> _PhiResult:
    return _phi_from_cut(_cut(L1, blocks, labels))


def lyapunov_phi(L1: Any, blocks: Sequence[Sequence[int]] = (), labels: Sequence[str] | None = None) -> PhiChoice:
    """Choose Phi for Theorem 1: the candidate with the lowest bound.

    The candidates are the M-matrix formula ``Phi = diag(q / p)``,
    ``p = L1^-1 1``, ``q = L1'^-1 1`` (all weights non-negative), the block-scaled
    Phi (more than one subgroup, see :func:`_block_scaled`) and the SDP optimum (up
    to :data:`SDP_MAX_FOLLOWERS` followers): maximise t with
    ``Phi L1 + L1' Phi >= t I``, ``0 < phi_i <= 1``.

    Computed from the subgroups' diagonal blocks (each distinct block once); the
    global ``lambda_min(Phi L1 + L1' Phi)`` is exact from the blocks when no
    subgroup hears another, dense up to :data:`THEOREM1_MAX_FOLLOWERS` followers
    otherwise, and not computed beyond (method ``"per-subgroup"``, bound inf).

    Parameters
    ----------
    L1 : (M, M) ndarray or scipy sparse array
        The follower block of the Laplacian.
    blocks : sequence of sequence of int, optional
        Follower indices of each subgroup in subgroup order (upstream first); one
        subgroup of everyone by default.
    labels : sequence of str, optional
        Follower ids; when given the work is done with the followers sorted by id,
        so that the result does not depend on the file's order.

    Returns
    -------
    PhiChoice

    Raises
    ------
    DesignError
        No diagonal Phi makes ``Phi L1 + L1' Phi`` positive definite, or a
        subgroup exceeds :data:`BLOCK_MAX` followers.

    Examples
    --------
    The chain ``T -> R1 -> R2`` (weights 1 and 2): the SDP halves R2's weight and
    beats the M-matrix formula.

    >>> choice = lyapunov_phi(np.array([[1.0, 0.0], [-2.0, 2.0]]))
    >>> choice.method, choice.phi.round(4), round(choice.bound, 4)
    ('sdp', array([1. , 0.5]), 1.0)
    >>> [(name, round(b, 4)) for name, b in choice.compared]
    [('m-matrix', 1.7007), ('sdp', 1.0)]
    """
    M = _as_csr(L1).shape[0]
    return _phi_design(L1, tuple(blocks) or (tuple(range(M)),), labels).phi


# --------------------------------------------------------------------------- c bounds


@dataclass(frozen=True)
class CouplingBounds:
    """Lower bounds on c and the exact threshold of the linear part.

    Attributes
    ----------
    theorem1 : float
        ``lambda_max(Phi) / lambda_min(Phi L1 + L1' Phi)`` for the chosen Phi (the
        paper's condition, in Theorems 1 and 2).
    margin : float
        ``1 / (2 min Re lambda(L1))``, the LQR gain margin: makes the linear part
        Hurwitz, says nothing about the nonlinear term.
    c_star : float
        The exact threshold of the linear part: for every c >= c_star,
        ``A + c lambda B K`` is Hurwitz for every eigenvalue lambda of L1.
    c_star_windows : tuple of (float, float)
        Bounded intervals of c below c_star where every mode is Hurwitz as well
        (usually none).
    subgroups : tuple of float
        Each subgroup's own Theorem 1 bound (its block L_kk), block order.
    signed : bool
        Some inter-subgroup weight is negative.
    triangular : bool
        L1 is block lower-triangular in the subgroup order (Assumption 2).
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
        """The bound some proof covers.

        Theorem 1/2 for non-negative weights, the cascade for signed weights
        (never above ``theorem1`` but for the SDP's round-off).  Without
        Assumption 2 nothing is proven; ``theorem1`` is used.
        """
        return self.cascade if self.proof == "cascade" else self.theorem1

    @property
    def proof(self) -> str:
        """Which proof ``proven`` comes from: ``"theorem"``, ``"cascade"`` or ``"none"``.

        ``"none"``: signed weights around a cycle of subgroups.
        """
        if not self.signed:
            return "theorem"
        return "cascade" if self.triangular and self.subgroups else "none"

    def auto(self, safety: float = DEFAULT_C_SAFETY) -> float:
        """``safety`` times the proven bound (at least the margin), rounded upward.

        Continuous time only; :func:`design` may step down toward the bound for the
        control rate.

        Parameters
        ----------
        safety : float, optional
            The factor, :data:`DEFAULT_C_SAFETY` by default.

        Returns
        -------
        float
            Rounded upward to :data:`C_AUTO_DIGITS` significant figures.
        """
        return ceil_sig(safety * max(self.proven, self.margin))


def ceil_sig(x: float, digits: int = C_AUTO_DIGITS) -> float:
    """``x`` rounded upward to ``digits`` significant figures (never below ``x``).

    Parameters
    ----------
    x : float
        The value; non-finite or non-positive values are returned as they are.
    digits : int, optional
        Significant figures, :data:`C_AUTO_DIGITS` by default.

    Returns
    -------
    float

    Examples
    --------
    >>> ceil_sig(3.14159), ceil_sig(2.0000001), ceil_sig(0.75)
    (3.142, 2.001, 0.75)
    """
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
    """Distinct eigenvalues up to conjugation.

    The modes of a conjugate pair are conjugate, so have the same stability and
    spectral radius.
    """
    lam = np.asarray(eigs, dtype=complex)
    lam = np.where(lam.imag < 0, lam.conj(), lam)
    scale = max(1.0, float(np.abs(lam).max(initial=0.0)))
    key = np.round(lam / scale, 10)
    _, idx = np.unique(key, return_index=True)
    return np.asarray(lam[np.sort(idx)])


def _abscissa(A: Array, G: NDArray[np.complex128], c: float) -> float:
    return float(np.linalg.eigvals(A + c * G).real.max())


def _abscissas(A: Array, Gs: NDArray[np.complex128], cs: Array) -> Array:
    """The spectral abscissa of ``A + c_k G_k`` for each k, in one batched eigvals.

    Each matrix is computed as :func:`_abscissa` computes it, to the bit.
    """
    mats = A[None, :, :] + np.asarray(cs, dtype=float)[:, None, None] * Gs
    return np.asarray(np.linalg.eigvals(mats).real.max(axis=-1))


def _unrefined_sets(lams: Sequence[complex], BK: Array, A: Array) -> list[tuple[NDArray[np.complex128], list[Any]]]:
    """Each lambda's ``G = lambda BK`` and its stable intervals, before their ends are refined.

    See :func:`stable_gains`; the one stability test per interval is batched over
    every lambda.
    """
    n = A.shape[0]
    eye = np.eye(n)
    E = np.kron(A, eye) + np.kron(eye, A)
    per: list[tuple[NDArray[np.complex128], list[float], float]] = []
    for lam in lams:
        G = complex(lam) * np.asarray(BK, dtype=complex)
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
        per.append((G, [0.0, *cands, math.inf], gscale))
    mids: list[float] = []
    owner: list[int] = []
    for k, (_, pts, gscale) in enumerate(per):
        for lo, hi in itertools.pairwise(pts):
            mid = 2.0 * lo if math.isinf(hi) else (0.5 * hi if lo == 0.0 else math.sqrt(lo * hi))
            mids.append(mid if mid != 0.0 else 1.0 / gscale)
            owner.append(k)
    stable = iter(_abscissas(A, np.stack([per[k][0] for k in owner]), np.array(mids)) < 0) if mids else iter(())
    out: list[tuple[NDArray[np.complex128], list[Any]]] = []
    for G, pts, _ in per:
        ivs: list[tuple[float, float]] = []
        for lo, hi in itertools.pairwise(pts):
            if next(stable):
                if ivs and ivs[-1][1] == lo:
                    ivs[-1] = (ivs[-1][0], hi)
                else:
                    ivs.append((lo, hi))
        out.append((G, ivs))
    return out


def _refine_all(A: Array, sets: Sequence[tuple[NDArray[np.complex128], Sequence[tuple[float, float]]]]) -> list[Any]:
    """Tighten the ends of every stable interval by bisection on the spectral abscissa.

    All ends at once: an end whose two sides (1 -+ 1e-6 of it) differ in
    stability is bisected 60 times.
    """
    xs: list[float] = []
    ups: list[bool] = []
    gs: list[int] = []
    at: list[tuple[int, int, int]] = []
    res = [[list(iv) for iv in ivs] for _, ivs in sets]
    for p, (_, ivs) in enumerate(sets):
        for q, iv in enumerate(ivs):
            for side in (0, 1):
                x = iv[side]
                if x != 0.0 and not math.isinf(x):
                    xs.append(x)
                    ups.append(side == 0)
                    gs.append(p)
                    at.append((p, q, side))
    if xs:
        xa = np.array(xs)
        up = np.array(ups)
        Gs = np.stack([sets[p][0] for p in gs])
        lo, hi = xa * (1 - 1e-6), xa * (1 + 1e-6)
        act = (_abscissas(A, Gs, lo) < 0) != (_abscissas(A, Gs, hi) < 0)
        L, H, Ga, U = lo[act], hi[act], Gs[act], up[act]
        for _ in range(60):
            if not len(L):
                break
            mid = 0.5 * (L + H)
            inside = (_abscissas(A, Ga, mid) < 0) == U
            H, L = np.where(inside, mid, H), np.where(inside, L, mid)
        xa[act] = np.where(U, H, L)
        for (p, q, side), v in zip(at, xa, strict=True):
            res[p][q][side] = float(v)
    return [tuple((a, b) for a, b in r) for r in res]


def stable_gains(lam: complex, BK: Array, A: Array = A_HEAD) -> tuple[tuple[float, float], ...]:
    """The set of c > 0 making ``A + c lambda B K`` Hurwitz, exact up to round-off.

    An eigenvalue can cross the imaginary axis only where ``A + c G`` (``G = lambda BK``)
    and ``-(A + c G)^*`` share an eigenvalue, i.e. where the Kronecker sum
    ``(A + cG) (x) I + I (x) conj(A + cG)`` is singular: at the real generalised
    eigenvalues c of the pencil ``(A (+) A, -(G (+) conj G))``.  Between consecutive
    candidates stability cannot change; one evaluation per interval decides it.

    Parameters
    ----------
    lam : complex
        An eigenvalue of L1.
    BK : (n, n) ndarray
        ``B K``.
    A : (n, n) ndarray, optional
        Drift; the head-point model by default.

    Returns
    -------
    tuple of (float, float)
        Disjoint intervals ``(lo, hi)`` in increasing order; ``hi`` may be inf.
    """
    A = np.asarray(A, dtype=float)
    return tuple(_refine_all(A, _unrefined_sets([lam], np.asarray(BK), A))[0])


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
    """The exact threshold c* of the linear part, and the windows of c below it.

    Parameters
    ----------
    eigs : array_like of complex
        The eigenvalues of L1.
    K : (m, n) ndarray
        The feedback gain.
    A, B : ndarray, optional
        The model; the head-point model by default.

    Returns
    -------
    c_star : float
        Every c >= c_star makes ``A + c lambda B K`` Hurwitz for every eigenvalue
        lambda of L1, and c_star is the smallest such; inf when no c stabilises
        every mode.
    windows : tuple of (float, float)
        The bounded intervals below it where all modes are Hurwitz too.
    """
    BK = np.asarray(B @ K)
    A = np.asarray(A, dtype=float)
    common: list[tuple[float, float]] = [(0.0, math.inf)]
    for ivs in _refine_all(A, _unrefined_sets([complex(x) for x in _distinct(eigs)], BK, A)):
        common = _intersect(common, ivs)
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
    """The bounds on c, densely: for small teams.

    :func:`design` computes the same from the subgroups' blocks.

    Parameters
    ----------
    L1 : (M, M) ndarray or scipy sparse array
        The follower block of the Laplacian.
    phi : PhiChoice
        The Lyapunov weight (:func:`lyapunov_phi`).
    eigs : (M,) ndarray, optional
        The eigenvalues of L1, if already known.
    K : (m, n) ndarray, optional
        The feedback gain, for c*; without it c* is 0 (not computed).
    subgroups : tuple of float, optional
        Each subgroup's own bound, passed through.
    triangular : bool, optional
        Whether L1 is block-triangular in the subgroup order, passed through.

    Returns
    -------
    CouplingBounds
    """
    L1 = _dense_of(L1)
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

    V decays at least as exp(-beta t), so |xi_F| as exp(-beta t / 2).
    """
    return float(np.linalg.eigvalsh(ric.Q).min() / np.linalg.eigvalsh(ric.P).max())


def theorem2_bound(ric: Riccati, phi: PhiChoice, target_weights: Array, sigma: float, kappa: float) -> float:
    """Radius squared of the ball D of Theorem 2 (eq. 23), corrected per gcc-math.md.

    ``2 sigma kappa sum_i phi_i sum_k w_ik / (beta lambda_min(Phi) lambda_min(P))``.

    Parameters
    ----------
    ric : Riccati
        The Riccati solution.
    phi : PhiChoice
        The Lyapunov weight.
    target_weights : (M,) ndarray
        ``sum_k w_ik`` per follower.
    sigma : float
        Bound on the targets' inputs (m/s^2).
    kappa : float
        Boundary-layer width.

    Returns
    -------
    float
        The bound on ``|xi_F|^2`` as t grows.
    """
    ph = np.asarray(phi.phi)
    num = 2.0 * sigma * kappa * float(ph @ np.asarray(target_weights, dtype=float))
    den = beta(ric) * float(ph.min()) * float(np.linalg.eigvalsh(ric.P).min())
    return num / den


def decay_constant(ric: Riccati, phi: PhiChoice) -> float:
    """C in ``|xi_F(t)| <= C |xi_F(0)| exp(-beta t / 2)``.

    ``C = sqrt(lambda_max(Phi) lambda_max(P) / (lambda_min(Phi) lambda_min(P)))``.
    """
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
    """``(Ad, Bd)``: the zero-order-hold discretisation of ``x' = Ax + Bu`` over ``period``.

    Parameters
    ----------
    period : float
        The hold (s).
    A, B : ndarray, optional
        The model; the head-point model by default.

    Returns
    -------
    Ad : (n, n) ndarray
        ``exp(A period)``, read-only.
    Bd : (n, m) ndarray
        ``int_0^period exp(A s) ds B``, read-only.

    Examples
    --------
    >>> Ad, Bd = zoh(0.1)
    >>> Ad[0], Bd[:2, 0]
    (array([1. , 0.1, 0. , 0. ]), array([0.005, 0.1  ]))
    """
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

    Parameters
    ----------
    L1 : (M, M) ndarray
        The follower block of the Laplacian.
    K_eff : (m, n) ndarray
        The linear gain of the law: ``c K``, less ``(mu / kappa) B'P`` inside the
        boundary layer of the continuous law.
    period : float
        The control period (s).
    A, B : ndarray, optional
        The model; the head-point model by default.
    eigs : (M,) ndarray, optional
        The eigenvalues of L1, if already known.

    Returns
    -------
    float
    """
    Ad, Bd = zoh(period, A, B)
    lam_all = np.linalg.eigvals(_dense_of(L1)) if eigs is None else np.asarray(eigs)
    return _radius(_distinct(lam_all), Ad, np.asarray(Bd @ K_eff))


#: Longest delay (control periods) the delay margin is searched to: a loop that
#: tolerates this many is reported as tolerating "at least" that (50 periods is
#: 1 s at 50 Hz, far beyond any latency a camera-and-radio loop has).
DELAY_MAX_PERIODS = 50
#: Most distinct modes (eigenvalues of L1 up to conjugation) for which the delay
#: margin is computed; beyond it the margin is reported as not computed.  Each
#: mode costs one eigendecomposition of a (4 + 2 d) square matrix per delay d
#: tried (2 + d when the gain acts on the two axes alike).
DELAY_MODES_MAX = 256
#: Highest control rate (Hz) tried when proposing a rate for ``[runtime] max_delay``.
DELAY_RATE_CEILING = 1000.0


def _axis_split(Ad: Array, Bd: Array, K_eff: Array) -> tuple[Array, Array, Array] | None:
    """One axis's ``(Ad, Bd, K_eff)`` when the loop is two identical uncoupled axes, else None.

    The head-point model is ``[hx, hx', hy, hy']`` with one input per axis; with
    a gain that acts on the axes alike (Q and R per axis the same, as with
    ``Q = I``, ``R = I``) every block is ``I_2 (x)`` the one-axis block.
    """
    a, b, k = Ad[:2, :2], Bd[:2, :1], K_eff[:1, :2]
    same = (
        np.array_equal(Ad, np.kron(np.eye(2), a))
        and np.array_equal(Bd, np.kron(np.eye(2), b))
        and np.array_equal(K_eff, np.kron(np.eye(2), k))
    )
    return (a, b, k) if same else None


def _delayed_blocks(lams: NDArray[np.complex128], Ad: Array, Bd: Array, K_eff: Array, d: int) -> NDArray[Any]:
    """Each mode's transition matrix of the delayed sampled loop, stacked.

    ``x_{k+1} = Ad x_k + Bd lambda K_eff x_{k-d}``.  Its state is ``(x_k, y_{k-1},
    ..., y_{k-d})`` with ``y_j = lambda K_eff x_j`` (m = 2 inputs instead of the
    n = 4 states of ``(x_k, ..., x_{k-d})``): the same non-zero eigenvalues, the
    others are 0.

    Returns
    -------
    (len(lams), n + m d, n + m d) ndarray
        Real when every lambda is.
    """
    n, m = Bd.shape
    G = np.asarray(Bd @ K_eff)
    real = not np.any(lams.imag)
    lam = lams.real if real else lams  # real matrices where every mode is real (a quarter of the work)
    if d == 0:
        return np.asarray(Ad[None, :, :] + lam[:, None, None] * G[None, :, :])
    size = n + m * d
    mats = np.zeros((len(lams), size, size), dtype=float if real else complex)
    mats[:, :n, :n] = Ad
    mats[:, :n, size - m :] = Bd  # the oldest input y_{k-d} acts now
    mats[:, n : n + m, :n] = lam[:, None, None] * K_eff[None, :, :]  # y_k enters the first slot
    for j in range(1, d):  # every other slot moves one older
        mats[:, n + m * j : n + m * (j + 1), n + m * (j - 1) : n + m * j] = np.eye(m)
    return mats


def _delayed_radius(lams: NDArray[np.complex128], Ad: Array, Bd: Array, K_eff: Array, d: int) -> float:
    """Spectral radius of the sampled loop with every state ``d`` periods old (all modes)."""
    split = _axis_split(Ad, Bd, K_eff)
    if split is not None:
        Ad, Bd, K_eff = split
    if len(lams) == 0:
        return 0.0
    return float(np.abs(np.linalg.eigvals(_delayed_blocks(lams, Ad, Bd, K_eff, d))).max())


def _margin(lams: NDArray[np.complex128], Ad: Array, Bd: Array, K_eff: Array, d_max: int) -> int:
    """The largest d in 0..d_max with every delay 0..d stable, or -1 (see :func:`delay_margin`)."""
    for d in range(d_max + 1):
        if _delayed_radius(lams, Ad, Bd, K_eff, d) >= 1.0:
            return d - 1
    return d_max


def delayed_spectral_radius(
    eigs: ArrayLike, K_eff: Array, period: float, delay: int, A: Array = A_HEAD, B: Array = B_HEAD
) -> float:
    """Spectral radius of the sampled linear loop when every state the law uses is ``delay`` periods old.

    Per eigenvalue lambda of L1: ``x_{k+1} = Ad x_k + Bd lambda K_eff x_{k-delay}``
    (zero-order hold over ``period``), the robot's own state as old as its
    neighbours'.  Below 1 that delayed loop is stable.

    Parameters
    ----------
    eigs : (M,) array_like
        The eigenvalues of L1 (complex allowed).
    K_eff : (m, n) ndarray
        The linear gain of the law (see :func:`sampled_spectral_radius`).
    period : float
        The control period (s).
    delay : int
        The age of every state, in control periods (0: the undelayed loop).
    A, B : ndarray, optional
        The model; the head-point model by default.

    Returns
    -------
    float

    Examples
    --------
    One follower hearing its target at 50 Hz with ``c K``, c = 1 (no boundary layer):

    >>> K = riccati_gain(np.eye(4), np.eye(2)).K
    >>> [round(delayed_spectral_radius([1.0], K, 0.02, d), 4) for d in (0, 1, 40)]
    [0.9826, 0.9822, 1.0031]
    """
    Ad, Bd = zoh(period, A, B)
    lams = _distinct(np.asarray(eigs, dtype=complex))
    return _delayed_radius(lams, np.asarray(Ad), np.asarray(Bd), np.asarray(K_eff, dtype=float), int(delay))


def delay_margin(
    eigs: ArrayLike,
    K_eff: Array,
    period: float,
    d_max: int = DELAY_MAX_PERIODS,
    A: Array = A_HEAD,
    B: Array = B_HEAD,
) -> int:
    """The delay margin of the sampled linear loop, in whole control periods.

    The largest d in ``0..d_max`` such that the loop stays stable
    (:func:`delayed_spectral_radius` below 1) for every delay ``0..d``; ``d_max``
    means at least that many; -1 when even the undelayed loop is unstable.

    Parameters
    ----------
    eigs : (M,) array_like
        The eigenvalues of L1 (complex allowed).
    K_eff : (m, n) ndarray
        The linear gain of the law (see :func:`sampled_spectral_radius`).
    period : float
        The control period (s).
    d_max : int, optional
        The longest delay tried, :data:`DELAY_MAX_PERIODS` by default.
    A, B : ndarray, optional
        The model; the head-point model by default.

    Returns
    -------
    int

    Examples
    --------
    One follower hearing its target at 50 Hz: with ``c K``, c = 1, it tolerates 34
    periods (a cap of 5 gives 5); inside the boundary layer with
    ``mu / kappa = 5`` the gain ``K - 5 B'P`` tolerates 6, 14 at 100 Hz:

    >>> ric = riccati_gain(np.eye(4), np.eye(2))
    >>> delay_margin([1.0], ric.K, 0.02), delay_margin([1.0], ric.K, 0.02, d_max=5)
    (34, 5)
    >>> K_eff = ric.K - 5.0 * (B_HEAD.T @ ric.P)
    >>> delay_margin([1.0], K_eff, 0.02), delay_margin([1.0], K_eff, 0.01)
    (6, 14)
    """
    Ad, Bd = zoh(period, A, B)
    lams = _distinct(np.asarray(eigs, dtype=complex))
    return _margin(lams, np.asarray(Ad), np.asarray(Bd), np.asarray(K_eff, dtype=float), int(d_max))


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
        """The linear gain inside the boundary layer, ``c K - (mu / kappa) B'P``."""
        Ke = c * self.K
        if self.law == "continuous" and self.kappa > 0:
            Ke = Ke - (self.mu / self.kappa) * self.BtP
        return np.asarray(Ke)

    def radius(self, c: float, period: float) -> float:
        """The spectral radius of the sampled loop with this c and period."""
        Ad, Bd = zoh(period)
        return _radius(self.lams, Ad, np.asarray(Bd @ self.K_eff(c)))

    def stable(self, c: float, period: float) -> bool:
        """The sampled loop is stable (radius below 1)."""
        return self.radius(c, period) < 1.0

    def min_rate(self, c: float, rate: float) -> float | None:
        """The smallest control rate at which the loop with this c is stable.

        In Hz, 3 significant figures, rounded up; searched upward from ``rate``.
        None beyond :data:`RATE_CEILING`.
        """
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
        """The largest c < ``below`` whose sampled loop is stable.

        3 significant figures, rounded down; None when none down to
        ``below * 1e-6`` is.
        """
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

    def delay_margin(self, c: float, period: float, d_max: int = DELAY_MAX_PERIODS) -> int:
        """The largest d in ``0..d_max`` with every delay ``0..d`` stable, -1 if d = 0 is not.

        Every state the law uses, the robot's own and its neighbours', ``d``
        control periods old (:func:`delay_margin`).
        """
        Ad, Bd = zoh(period)
        return _margin(self.lams, np.asarray(Ad), np.asarray(Bd), self.K_eff(c), d_max)

    def covers(self, c: float, period: float, periods: int) -> bool:
        """Whether the loop with this c is stable for every delay ``0..periods``."""
        Ad, Bd = zoh(period)
        Ad, Bd, K_eff = np.asarray(Ad), np.asarray(Bd), self.K_eff(c)
        if periods > 0 and _delayed_radius(self.lams, Ad, Bd, K_eff, periods) >= 1.0:
            return False  # one matrix rejects most gains that cannot reach it
        return _margin(self.lams, Ad, Bd, K_eff, periods) >= periods

    def delay_rate(self, tries: Sequence[float], delay: float, rate: float) -> tuple[float, float] | None:
        """The smallest control rate at which some c of ``tries`` tolerates ``delay`` seconds, and that c.

        At rate r the delay is ``ceil(delay r)`` periods.  Searched upward from
        ``rate`` by doubling, then by bisection (3 significant figures, rounded
        up and checked); None when no rate up to :data:`DELAY_RATE_CEILING` (and
        at most :data:`DELAY_MAX_PERIODS` periods of delay) works.
        """
        top = min(DELAY_RATE_CEILING, DELAY_MAX_PERIODS / delay) if delay > 0 else DELAY_RATE_CEILING

        def good(r: float) -> float | None:
            need = max(0, math.ceil(delay * r - 1e-9))
            if need > DELAY_MAX_PERIODS:
                return None
            return next((x for x in tries if self.stable(x, 1.0 / r) and self.covers(x, 1.0 / r, need)), None)

        lo, hi = rate, rate
        while good(hi) is None:
            lo, hi = hi, hi * 2.0
            if hi > top:
                if lo >= top or good(top) is None:
                    return None
                hi = top
                break
        if hi == rate:
            found = good(rate)
            return None if found is None else (rate, found)
        for _ in range(40):
            mid = math.sqrt(lo * hi)
            if good(mid) is not None:
                hi = mid
            else:
                lo = mid
            if hi / lo < 1 + 1e-4:
                break
        r = ceil_sig(hi, 3)
        for _ in range(100):  # neither the radius nor the margin need be monotone in the rate
            found = good(r)
            if found is not None:
                return r, found
            r = ceil_sig(r * 1.001, 3)
        found = good(hi)
        return None if found is None else (hi, found)


# --------------------------------------------------------------------------- the design


@dataclass(frozen=True)
class Design:
    """Every gain the controller uses, and what the theory promises; built by :func:`design`.

    Attributes
    ----------
    riccati : Riccati
        ``P`` and ``K``.
    phi : PhiChoice
        The Lyapunov weight and its Theorem 1 bound.
    bounds : CouplingBounds
        The bounds on c.
    c : float
        The coupling gain used.  With ``c = "auto"`` it is ``c_safety`` times the
        proven bound (rounded up to 4 significant figures), or the largest value of
        a descending sequence from there down to the bound whose sampled loop at
        the control rate is stable.  When none is, ``refusal`` says why and what
        would work, and c is ``c_proposed`` (``c_safety`` times the bound), so that
        a forced run has a number.
    c_auto : bool
        Whether c was chosen automatically.
    c_safety : float
        The factor of ``c = "auto"``.
    mu, kappa : float
        Switching gain and boundary-layer width.
    law : str
        ``"continuous"`` or ``"discontinuous"``.
    sigma : float
        Bound on every target input (m/s^2).
    beta : float
        The decay rate of Theorem 2 (:func:`beta`).
    theorem2 : float or None
        Radius squared of the Theorem 2 ball, only when its conditions hold
        (continuous law, non-negative weights, c >= theorem1, mu > sigma).
    period : float
        Control period (s; 0: not sampled).
    sampled_radius : float
        Spectral radius of the sampled linear loop at c (0 when period is 0).
    c_proposed : float
        ``c_safety`` times the proven bound (what auto picks before looking at the
        control rate).
    subgroup_methods : tuple of str
        The Phi method of each subgroup's block.
    refusal : str or None
        Why this design must not be run (None when it may).
    required_rate : float or None
        The smallest control rate (Hz) at which c = the proven bound is
        sampled-stable (set with a refusal).
    max_sampled_c : float or None
        The largest c below the proven bound that is sampled-stable at the control
        rate (not covered by any proof; set with a refusal).
    warnings : tuple of str
        One line each: a given c outside what the theory or the sampled loop
        allows, mu not above sigma, a delay margin below ``max_delay_periods``.
    delay_margin : int or None
        The delay margin at c in control periods (:func:`delay_margin`): the
        largest d such that the sampled linear loop stays stable when every state
        the law uses is up to d periods old.  None when ``delay_status`` is
        ``"unstable"`` or ``"not computed"``.
    delay_status : str
        ``"computed"``; ``"at least"`` (the margin reached
        :data:`DELAY_MAX_PERIODS`, the longest delay tried); ``"unstable"`` (even
        the undelayed sampled loop is unstable); ``"not computed"`` (no sampling,
        or more than :data:`DELAY_MODES_MAX` distinct modes: ``delay_note`` says).
    delay_note : str
        Why the margin was not computed (else empty).
    max_delay : float or None
        ``[runtime] max_delay`` (s), the delay c = "auto" must tolerate (None: no demand).
    max_delay_periods : int or None
        The same in control periods, ``ceil(max_delay / period)``.
    max_tolerated_delay : int or None
        With a refusal for ``max_delay``: the largest delay (periods) any c that
        auto tried tolerates (-1: none is sampled-stable even undelayed).
    delay_required_rate : float or None
        With a refusal for ``max_delay``: the smallest control rate (Hz) at which
        some c that auto tries tolerates ``max_delay`` seconds (None: none up to
        :data:`DELAY_RATE_CEILING`).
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
    delay_margin: int | None = None
    delay_status: str = "not computed"
    delay_note: str = ""
    max_delay: float | None = None
    max_delay_periods: int | None = None
    max_tolerated_delay: int | None = None
    delay_required_rate: float | None = None

    @property
    def K(self) -> Array:
        """(2, 4) the feedback gain ``K = -R^-1 B'P``."""
        return self.riccati.K

    @property
    def P(self) -> Array:
        """(4, 4) the Riccati solution."""
        return self.riccati.P

    @property
    def c_satisfies_theorem1(self) -> bool:
        """Whether c is at or above the paper's Theorem 1 bound (with the chosen Phi)."""
        return self.c >= self.bounds.theorem1 * (1 - 1e-12)

    @property
    def c_proven(self) -> bool:
        """Whether c is at or above the bound some proof covers (``bounds.proven``)."""
        return self.c >= self.bounds.proven * (1 - 1e-12)

    @property
    def mu_exceeds_sigma(self) -> bool:
        """Theorem 1 asks mu > sigma; with static targets (sigma = 0) mu = 0 suffices."""
        return self.mu > self.sigma or (self.sigma == 0.0 and self.mu >= 0.0)

    @property
    def sampled_stable(self) -> bool:
        """The sampled linear loop is stable at the control rate (or there is no sampling)."""
        return self.period <= 0 or self.sampled_radius < 1.0

    @property
    def delay_margin_s(self) -> float | None:
        """The delay margin in seconds (``delay_margin`` x the period), or None."""
        return None if self.delay_margin is None else self.delay_margin * self.period

    @property
    def c_stepped(self) -> bool:
        """Auto c was stepped down from ``c_proposed`` for the control rate."""
        return self.c_auto and self.refusal is None and self.c < self.c_proposed

    @property
    def decay_constant(self) -> float:
        """C in ``|xi_F(t)| <= C |xi_F(0)| exp(-beta t / 2)`` (:func:`decay_constant`)."""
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
    max_delay_periods: int | None = None,
    max_delay: float | None = None,
) -> Design:
    """The full design: gains, Phi, the bounds on c, c itself and what the theory promises.

    L1 may be dense or sparse: everything is computed from the subgroups' diagonal
    blocks (each distinct block once), since in the subgroup order L1 is block
    lower-triangular and its spectrum is the union of theirs (see
    :func:`lyapunov_phi` for the global Theorem 1 bound).

    Parameters
    ----------
    Q : (4, 4) ndarray
        State weight of the Riccati equation.
    R : (2, 2) ndarray
        Input weight.
    L1 : (M, M) ndarray or scipy sparse array
        The follower block of the Laplacian.
    blocks : tuple of tuple of int
        Follower indices of each subgroup, upstream first (empty: one subgroup).
    target_weights : (M,) ndarray
        ``sum_k w_ik`` per follower (for the Theorem 2 ball).
    c : float or None
        The coupling gain; None means ``"auto"`` (see :class:`Design`).
    mu : float
        Switching gain.
    kappa : float
        Boundary-layer width of the continuous law.
    law : str
        ``"continuous"`` or ``"discontinuous"``.
    sigma : float
        Bound on every target input (m/s^2).
    c_safety : float, optional
        The factor of ``c = "auto"`` over the proven bound.
    period : float, optional
        The control period (s) of a sampled implementation; when positive the
        spectral radius of the sampled linear loop is computed (for the continuous
        law inside the boundary layer, where the gain is largest:
        ``cK - (mu/kappa) B'P``) and ``c = "auto"`` is chosen so that it is below 1.
    labels : sequence of str, optional
        Follower ids, which make the design independent of the file's order.
    max_delay_periods : int, optional
        ``[runtime] max_delay`` in control periods: with ``c = "auto"`` only a c
        whose delay margin (:func:`delay_margin`) is at least this is taken, and
        when none is the design is refused, naming the largest delay any tried c
        tolerates and a control rate that would help; with a given c a smaller
        margin is a warning.  None: no demand.
    max_delay : float, optional
        The same delay in seconds (for the rate search and the messages);
        ``max_delay_periods x period`` by default.

    Returns
    -------
    Design
        A given c outside what the theory or the sampled loop allows is a warning,
        not an error; an automatic c that no sampled loop accepts is a refusal.

    Raises
    ------
    DesignError
        Naming the field most likely at fault when the numbers fail: no accurate
        Riccati solution (``controller.Q`` / ``controller.R``), no finite bound on
        c or no certified Phi (``edges``), a subgroup too large (``subgroups``).

    Examples
    --------
    One follower hearing its target with weight 1, a 100 Hz loop:

    >>> d = design(np.eye(4), np.eye(2), np.array([[1.0]]), ((0,),), np.array([1.0]),
    ...            c=None, mu=0.05, kappa=0.01, law="continuous", sigma=0.0, period=0.01)
    >>> d.bounds.proven, d.c, d.refusal, d.sampled_stable
    (0.5, 0.75, None, True)

    At 1 Hz no c from the bound up to 1.5 times it is sampled-stable:

    >>> slow = design(np.eye(4), np.eye(2), np.array([[1.0]]), ((0,),), np.array([1.0]),
    ...               c=None, mu=0.05, kappa=0.01, law="continuous", sigma=0.0, period=1.0)
    >>> slow.required_rate
    4.77
    >>> print(slow.refusal)  # doctest: +ELLIPSIS
    c = "auto" found no c in [0.5, 0.75] ...: raise control_rate to at least 4.77 Hz ...
    """
    ric = _riccati_or_fail(Q, R)
    cut = _cut(L1, blocks or (tuple(range(_as_csr(L1).shape[0])),), None if labels is None else labels)
    pr = _phi_from_cut(cut)
    eigs = _spectrum(cut, pr.triangular)
    c_star, windows = linear_threshold(eigs, np.asarray(ric.K))
    min_re = float(eigs.real.min())
    bounds = CouplingBounds(
        theorem1=pr.phi.bound,  # computed in the canonical order: the same for any file order
        margin=1.0 / (2.0 * min_re) if min_re > 0 else math.inf,
        c_star=c_star,
        c_star_windows=windows,
        subgroups=pr.subgroups,
        signed=cut.signed,
        triangular=pr.triangular,
    )
    if not (math.isfinite(bounds.margin) and math.isfinite(bounds.proven)):
        raise DesignError(
            "edges",
            "no finite lower bound on c (L1 is numerically singular or no Phi is certified): keep every |weight| "
            "within [1e-6, 1e6] and the largest at most 1e6 times the smallest",
        )
    sampler = _Sampler(_distinct(eigs), np.asarray(ric.K), np.asarray(B_HEAD.T @ ric.P), float(mu), kappa, law)
    proven = max(bounds.proven, bounds.margin)
    c_proposed = bounds.auto(c_safety)
    refusal = None
    required_rate = max_c = None
    notes: list[str] = []
    need = None if max_delay_periods is None or period <= 0 else int(max_delay_periods)
    delay_s = (need * period if max_delay is None else float(max_delay)) if need is not None else None
    tolerated = delay_rate = None
    if c is None:
        c_used = c_proposed
        if period > 0 and math.isfinite(c_proposed):
            inner = np.geomspace(c_proposed, proven, C_AUTO_STEPS)[1:-1]
            tries = [c_proposed, *(ceil_sig(float(x)) for x in inner), ceil_sig(proven)]
            good = next((x for x in dict.fromkeys(tries) if sampler.stable(x, period)), None)
            if good is not None and need is not None:
                unique = list(dict.fromkeys(tries))
                delay_refusal = _delay_unchecked(need, len(sampler.lams), period)
                if delay_refusal is None:
                    good = next(
                        (x for x in unique if sampler.stable(x, period) and sampler.covers(x, period, need)), None
                    )
                if delay_refusal is None and good is None:
                    tolerated, delay_rate, delay_refusal = _delay_refusal(
                        sampler,
                        unique,
                        period,
                        need,
                        need * period if delay_s is None else delay_s,
                        (proven, c_proposed),
                        bounds,
                        c_safety,
                    )
                if delay_refusal is not None:
                    refusal, good = delay_refusal, None
            if good is not None:
                c_used = good
            elif refusal is not None:
                pass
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
                f"controller.c = {c_used:g} is below c* = {bounds.c_star:.4g}: the linear part of the closed "
                "loop is unstable even in continuous time"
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
    margin, status, why = None, "not computed", "not sampled" if period <= 0 else ""
    if period > 0 and len(sampler.lams) > DELAY_MODES_MAX:
        why = f"not computed for more than {DELAY_MODES_MAX} distinct eigenvalues of L1"
    elif period > 0:
        m = sampler.delay_margin(c_used, period)
        status = "unstable" if m < 0 else "at least" if m >= DELAY_MAX_PERIODS else "computed"
        margin = m if m >= 0 else None
        if need is not None and delay_s is not None and c is not None and m < need:
            notes.append(
                f"runtime.max_delay: the delay margin at c = {c_used:.4g} is {_periods(m, period)} at "
                f"{1 / period:g} Hz, below [runtime] max_delay = {delay_s:g} s ({_count(need)}): the sampled loop may "
                "be unstable with that delay; raise control_rate, lower c"
                + (" or mu/kappa" if law == "continuous" else "")
                + ", or reduce the delay"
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
        delay_margin=margin,
        delay_status=status,
        delay_note=why,
        max_delay=delay_s,
        max_delay_periods=need,
        max_tolerated_delay=tolerated,
        delay_required_rate=delay_rate,
    )


def _count(m: int) -> str:
    """``1 control period``, ``2 control periods``."""
    return f"{m} control period" + ("" if m == 1 else "s")


def _periods(m: int, period: float) -> str:
    """A delay margin in words: ``2 control periods (0.04 s)``; ``none`` for -1."""
    if m < 0:
        return "none (the sampled loop is unstable even without delay)"
    return f"{_count(m)} ({m * period:.3g} s)"


def _delay_unchecked(need: int, modes: int, period: float) -> str | None:
    """Why ``[runtime] max_delay`` cannot be checked (a refusal for c = "auto"), or None."""
    if need > DELAY_MAX_PERIODS:
        return (
            f"[runtime] max_delay is {need} control periods at {1 / period:g} Hz, more than the "
            f'{DELAY_MAX_PERIODS} the delay margin is computed to: c = "auto" cannot check it; lower '
            "control_rate or max_delay, or give c"
        )
    if modes > DELAY_MODES_MAX:
        return (
            f"the delay margin is not computed for more than {DELAY_MODES_MAX} distinct eigenvalues of L1 "
            f'({modes} here): c = "auto" cannot check [runtime] max_delay; remove it or give c'
        )
    return None


def _delay_refusal(
    sampler: _Sampler,
    tries: list[float],
    period: float,
    need: int,
    delay_s: float,
    span: tuple[float, float],
    bounds: CouplingBounds,
    c_safety: float,
) -> tuple[int, float | None, str]:
    """The refusal of c = "auto" when no tried c tolerates ``need`` periods of delay.

    Returns the largest delay (periods) any tried c tolerates (-1: none is
    sampled-stable), the smallest control rate at which one tolerates
    ``delay_s`` seconds (or None) and the message, on one line.
    """
    margins = [sampler.delay_margin(x, period) if sampler.stable(x, period) else -1 for x in tries]
    best = max(margins)
    at = tries[margins.index(best)]
    found = sampler.delay_rate(tries, delay_s, 1.0 / period)
    what = []
    if found is not None:
        r, x = found
        what.append(
            f"raise control_rate to at least {r:g} Hz (then c = {x:.4g} tolerates {delay_s:g} s, "
            f"{_count(max(0, math.ceil(delay_s * r - 1e-9)))})"
        )
    else:
        top = min(DELAY_RATE_CEILING, DELAY_MAX_PERIODS / delay_s) if delay_s > 0 else DELAY_RATE_CEILING
        what.append(
            f"no control_rate up to {top:.4g} Hz helps"
            + (f" (beyond it the delay is more than {DELAY_MAX_PERIODS} periods)" if top < DELAY_RATE_CEILING else "")
        )
    if sampler.law == "continuous" and sampler.kappa > 0:
        what.append("lower mu/kappa")
    what.append("reduce the delay")
    low, high = ceil_sig(span[0]), span[1]
    tol = f"{_periods(best, period)} at c = {at:.4g}" if best >= 0 else "none"
    msg = (
        f'c = "auto" found no c in [{low:.4g}, {high:.4g}] (the proven {_bound_name(bounds)} up to '
        f"{c_safety:g} x it) whose sampled loop at {1 / period:g} Hz tolerates [runtime] max_delay = "
        f"{delay_s:g} s ({_count(need)}): the largest delay any of them tolerates is {tol}; " + ", or ".join(what)
    )
    return best, None if found is None else found[0], msg


def _riccati_or_fail(Q: Array, R: Array) -> Riccati:
    """:func:`riccati_gain`, or a :class:`DesignError` naming Q or R.

    The error names the worse conditioned of the two, instead of the solver's words.
    """
    Q = np.asarray(Q, dtype=float)
    R = np.asarray(R, dtype=float)
    try:
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ric = riccati_gain(Q, R)
        ok = bool(np.isfinite(ric.P).all() and np.isfinite(ric.K).all())
        ok = ok and ric.residual <= 1e-6 * max(1.0, float(np.abs(ric.P).max()), float(np.abs(Q).max()))
    except (ValueError, np.linalg.LinAlgError):
        ok = False
    if ok:
        return ric

    def cond(m: Array) -> float:
        ev = np.linalg.eigvalsh(0.5 * (m + m.T))
        return float(ev.max() / ev.min()) if ev.min() > 0 else math.inf

    field = "controller.R" if cond(R) >= cond(Q) else "controller.Q"
    raise DesignError(
        field,
        "the Riccati equation (eq. 9) has no accurate solution for these Q and R (condition numbers "
        f"{cond(Q):.3g} and {cond(R):.3g}): keep the eigenvalues of Q and R within [1e-6, 1e6] and each "
        "condition number at most 1e8",
    )


def _spectrum(cut: _Cut, triangular: bool) -> NDArray[np.complex128]:
    """The eigenvalues of L1.

    The union of its distinct diagonal blocks' when it is block-triangular in the
    subgroup order (the spectrum of a block-triangular matrix), else of the whole
    matrix (dense, for modest teams only).
    """
    if triangular:
        used = sorted(set(cut.kind))
        return np.asarray(np.concatenate([np.linalg.eigvals(cut.unique[k]) for k in used]), dtype=complex)
    if cut.M > THEOREM1_MAX_FOLLOWERS:
        raise DesignError(
            "edges",
            f"the subgroups form a cycle (Assumption 2 fails); the spectrum of L1 is computed for such "
            f"networks only up to {THEOREM1_MAX_FOLLOWERS} followers",
        )
    return np.asarray(np.linalg.eigvals(cut.dense), dtype=complex)


def _zoh_eff(period: float, K_eff: Array) -> tuple[Array, Array]:
    Ad, Bd = zoh(period)
    return Ad, np.asarray(Bd @ K_eff)
