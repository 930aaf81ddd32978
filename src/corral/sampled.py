"""Bounds on the sampled, held closed loop: what ``check`` promises for the run itself.

The controller computes ``u_i = c K xi_i + gamma_i - mu f(xi_i)`` at the sample
instants ``t_k = k T`` and holds it (zero-order hold) for one control period T.
Between samples the head points obey ``x' = A x + B u`` (exactly, through the
inverse input map, while no input limit acts), so the stacked local errors obey,
for ``t = t_k + tau`` with ``tau`` in ``[0, T]``::

    xi(t) = Psi(tau) xi_k + E(tau) w_k + d_k(tau)
    Psi(tau) = I (x) (I + tau A) + L1 (x) (tau B + tau^2/2 A B) K_eff
    E(tau) = L1 (x) Bd(tau),   Bd(tau) = (tau I + tau^2/2 A) B

with ``K_eff`` the linear gain (``c K``, less ``(mu/kappa) B'P`` inside the
continuous law's boundary layer), ``w_k`` the held switching term (``-mu f``,
``|f_i| <= 1``, so ``|w_k| <= mu sqrt(M)``) when it is not part of ``K_eff``,
and ``d_k`` what the targets' inputs (``|u_k| <= sigma``) and the held
feed-forward (``|gamma_i(t_k) - gamma_i(t)| <= T sup |gamma_i'|``) add.  With
``Phi = Psi(T)`` the sampled loop, submultiplicativity gives, for any ``r``
below the sampled loop's own decay rate ``-ln(rho(Phi)) / T``::

    |xi(t)| <= C |xi(0)| exp(-r t) + D   at every t (not only at samples)

where ``C = max_tau |Psi(tau)| e^{r T} sup_k |Phi^k| e^{r k T}`` and ``D`` sums
the disturbances through ``sum_k |Phi^k E|`` and ``sum_k |Phi^k|``.  The sups
and sums are computed exactly from matrix powers: once ``|Phi^(mB)| e^{r m B T}
<= 1/2`` every later power is covered (``|Phi^(a+b)| <= |Phi^a| |Phi^b|``).
Matrix norms are spectral norms of dense ``4M x 4M`` matrices (beyond
:data:`EXACT_NORM_MAX` rows an upper bound on them, which keeps every bound
valid), so the bounds are computed up to :data:`DENSE_MAX` followers and
reported as not computed beyond.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._arrays import Array
from .model import A as A_HEAD
from .model import B as B_HEAD

#: Largest team (followers) for which the dense sampled-loop bounds are computed.
DENSE_MAX = 64
#: The promised rate is at most this fraction of the sampled loop's own rate, so
#: that ``sup_k |Phi^k| exp(r k T)`` is finite even for defective (Jordan) modes.
RATE_MARGIN = 0.95
#: Powers of Phi are taken in blocks of this many steps (see the module docstring).
BLOCK = 64
#: Give up (no bound) beyond this many blocks.
MAX_BLOCKS = 20000
#: Matrices up to this many rows get exact spectral norms (an SVD), larger ones a bound.
EXACT_NORM_MAX = 96
#: Grid points on ``[0, T]`` for the intersample maximum (plus a Lipschitz margin).
TAU_GRID = 33


def _norm(X: NDArray[np.floating[Any]]) -> float:
    """The spectral norm (exact up to :data:`EXACT_NORM_MAX` rows), else an upper bound on it.

    The bound is ``min(|X|_F, sqrt(|X|_1 |X|_inf))``: every use below needs only an
    upper bound, and an SVD per power is too slow for large teams.
    """
    if not X.size:
        return 0.0
    if max(X.shape) <= EXACT_NORM_MAX:
        return float(np.linalg.norm(X, 2))
    a = np.abs(X)
    return float(min(np.sqrt((a * a).sum()), math.sqrt(a.sum(axis=0).max() * a.sum(axis=1).max())))


@dataclass(frozen=True)
class Envelope:
    """``|xi_F(t)| <= C |xi_F(0)| exp(-rate t) + offset`` for all t >= 0, for a held linear loop.

    Attributes
    ----------
    radius : float
        Spectral radius of the sampled loop Phi.
    own_rate : float
        Its decay rate ``-ln(radius) / T`` (1/s; inf for radius 0, 0 when unstable).
    rate : float
        The rate r the envelope uses (1/s).
    C : float or None
        The constant (None: not computed, or the loop is unstable).
    offset : float or None
        D: what bounded disturbances add (0 without any).
    why : str
        Why there is no bound (empty when there is).
    """

    radius: float
    own_rate: float
    rate: float
    C: float | None
    offset: float | None
    why: str = ""

    @property
    def computed(self) -> bool:
        """Whether C and the offset exist."""
        return self.C is not None and self.offset is not None

    def bound(self, xi0: float, t: Array) -> Array:
        """The envelope at times ``t`` for ``|xi_F(0)| = xi0``."""
        assert self.C is not None and self.offset is not None
        return np.asarray(self.C * xi0 * np.exp(-self.rate * np.asarray(t, dtype=float)) + self.offset)

    def peak(self, xi0: float) -> float:
        """The envelope's largest value (at t = 0), or inf without one."""
        return math.inf if self.C is None or self.offset is None else self.C * xi0 + self.offset


def own_rate(radius: float, period: float) -> float:
    """``-ln(radius) / period``: the sampled loop's decay rate (inf at radius 0, 0 when unstable)."""
    if radius <= 0.0:
        return math.inf
    return max(0.0, -math.log(radius) / period)


def envelope(
    L1: Array,
    K_eff: Array,
    period: float,
    rate_cap: float,
    *,
    switching: float = 0.0,
    disturbance: float = 0.0,
) -> Envelope:
    """The envelope of the held loop with gain ``K_eff`` (see the module docstring).

    Parameters
    ----------
    L1 : (M, M) ndarray
        The follower block of the Laplacian (dense).
    K_eff : (2, 4) ndarray
        The linear gain.
    period : float
        The control period T (s), > 0.
    rate_cap : float
        The rate is ``min(rate_cap, RATE_MARGIN * own rate)``.
    switching : float, optional
        Bound on the held switching input's norm ``|w_k|`` (``mu sqrt(M)``), entering
        through ``L1 (x) Bd``; 0 when the switching term is inside ``K_eff``.
    disturbance : float, optional
        Bound W on ``|d_k(tau)|`` for every k and tau (targets, held feed-forward).

    Returns
    -------
    Envelope
    """
    L1 = np.asarray(L1, dtype=float)
    M = L1.shape[0]
    T = float(period)
    BK = B_HEAD @ K_eff
    I4 = np.eye(4)
    Phi = np.kron(np.eye(M), I4 + T * A_HEAD) + np.kron(L1, (T * I4 + 0.5 * T * T * A_HEAD) @ BK)
    rho = float(np.abs(np.linalg.eigvals(Phi)).max(initial=0.0))
    rs = own_rate(rho, T)
    if rho >= 1.0:
        return Envelope(rho, rs, 0.0, None, None, f"the sampled loop is unstable (spectral radius {rho:.4g} >= 1)")
    r = min(rate_cap, RATE_MARGIN * rs)
    # intersample: max over tau of |Psi(tau)| e^{r tau}, on a grid plus the Lipschitz margin
    N1 = np.kron(np.eye(M), A_HEAD) + np.kron(L1, BK)
    N2 = np.kron(L1, A_HEAD @ BK)
    taus = np.linspace(0.0, T, TAU_GRID)
    psi = max(_norm(np.eye(4 * M) + tau * N1 + 0.5 * tau * tau * N2) for tau in taus)
    psi += 0.5 * (taus[1] - taus[0]) * (_norm(N1) + T * _norm(N2))
    psi *= math.exp(r * T)
    E = np.kron(L1, (T * I4 + 0.5 * T * T * A_HEAD) @ B_HEAD)  # L1 (x) Bd(T)
    e_max = _norm(L1) * _norm((T * I4 + 0.5 * T * T * A_HEAD) @ B_HEAD)  # = max over tau of |E(tau)|
    # the first block: Phi^j, j < BLOCK
    P = np.eye(4 * M)
    head_sup = head_sum = head_sum_e = 0.0
    for j in range(BLOCK):
        n = _norm(P)
        head_sup = max(head_sup, n * math.exp(r * j * T))
        head_sum += n
        if switching > 0:
            head_sum_e += _norm(P @ E)
        P = Phi @ P
    Q = P  # Phi^BLOCK
    R = np.eye(4 * M)  # Phi^(m BLOCK)
    outer_sup = outer_sum = 0.0
    for m in range(MAX_BLOCKS):
        n = _norm(R)
        g = n * math.exp(r * m * BLOCK * T)
        if m > 0 and g <= 0.5:
            tail = 1.0 / (1.0 - n)  # n <= 0.5 e^{-r m B T} < 1
            C = psi * head_sup * outer_sup
            S_phi = head_sum * outer_sum * tail
            S_e = head_sum_e * outer_sum * tail
            D = psi * (S_e * switching + S_phi * disturbance) + e_max * switching + disturbance
            return Envelope(rho, rs, r, C, D)
        outer_sup = max(outer_sup, g)
        outer_sum += n
        R = Q @ R
    return Envelope(rho, rs, r, None, None, f"the powers of the sampled loop decay too slowly (radius {rho:.6g})")


def not_computed(radius: float, period: float, why: str) -> Envelope:
    """An envelope that was not computed (a large team), with the reason."""
    return Envelope(radius, own_rate(radius, period), 0.0, None, None, why)
