"""The distributed control law, eqs. (8)/(10), (11) and (21)/(22), as pure functions.

Every function works on the last axes and treats every leading axis as a batch
axis (copies of a run), so ``f(X)[b] == f(X[b])``: one robot's row, the whole
team and a batch of teams go through the same code.  Nothing here knows about
plants, engines or transports.

The law, in the order the robots compute it:

1. what a robot publishes: ``z_i = x_i - h_i`` (:func:`formation_state`);
2. its local error from what it hears, eq. (11): :func:`local_error` for one
   robot from neighbour messages, :func:`local_errors` for the team at once
   through ``L1`` and ``L2`` (the same sum);
3. its input ``u_i = c K xi_i + gamma_i - mu f(xi_i)``: :meth:`ControlLaw.__call__`.

:func:`robot_step` and :func:`team_step` are the two compositions of these steps
(the per-robot agent's and the simulator's); a test proves they agree row by row.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ._arrays import Array
from .model import B

if TYPE_CHECKING:
    from .design import Design

#: The laws a scenario may name: the discontinuous eq. (10) and the boundary-layer eq. (22).
LAWS = ("continuous", "discontinuous")


def formation_state(x: Array, h: Array) -> Array:
    """``z = x - h``: what a follower publishes to its neighbours; (..., 4)."""
    return np.asarray(np.asarray(x, dtype=float) - np.asarray(h, dtype=float))


def _nodes_apply(L: Any, z: Array) -> Array:
    """``L @ z`` over the node axis (-2) of z : (..., n, 4) for L (m, n) dense or sparse."""
    if z.ndim == 2:
        return np.asarray(L @ z)
    if isinstance(L, np.ndarray):
        return np.asarray(np.matmul(L, z))
    lead, (n, k) = z.shape[:-2], z.shape[-2:]
    flat = np.moveaxis(z, -2, 0).reshape(n, -1)
    out = np.asarray(L @ flat).reshape((L.shape[0], *lead, k))
    return np.moveaxis(out, 0, -2)


def local_errors(L1: Any, L2: Any, z_F: Array, x_E: Array) -> Array:
    """``xi_F = (L1 (x) I4) z_F + (L2 (x) I4) x_E`` (eq. 11) as (..., M, 4).

    L1 : (M, M), L2 : (M, T), dense or scipy sparse; z_F : (..., M, 4) ``x_i - h_i``;
    x_E : (..., T, 4) target states.
    """
    return _nodes_apply(L1, np.asarray(z_F, dtype=float)) + _nodes_apply(L2, np.asarray(x_E, dtype=float))


def local_error(
    z_self: Array,
    z_neighbours: Array,
    w_neighbours: Array,
    x_targets: Array,
    w_targets: Array,
) -> Array:
    """One follower's ``xi_i`` from what it hears (gcc-math.md section 3).

    ``sum_j w_ij (z_i - z_j) + sum_k w_ik (z_i - x_k)``; z_self : (..., 4);
    z_neighbours : (..., n, 4) with weights (n,); x_targets : (..., k, 4) with weights (k,).
    """
    zs = np.asarray(z_self, dtype=float)
    out = np.zeros(zs.shape)
    w_n = np.asarray(w_neighbours, dtype=float)
    w_t = np.asarray(w_targets, dtype=float)
    if w_n.size:
        out = out + np.einsum("n,...nk->...k", w_n, zs[..., None, :] - np.asarray(z_neighbours, dtype=float))
    if w_t.size:
        out = out + np.einsum("n,...nk->...k", w_t, zs[..., None, :] - np.asarray(x_targets, dtype=float))
    return out


@dataclass(frozen=True)
class ControlLaw:
    """``u_i = c K xi_i + gamma_i - mu f(xi_i)`` (eq. 8 / 21).

    K : (2, 4); BtP : (2, 4) = B'P.  ``law = "discontinuous"``: ``f = s / |s|``
    (0 at s = 0), eq. (10); ``"continuous"``: ``f = s / max(|s|, kappa)``, which
    is eq. (22).  Pure: the same object serves one robot, a team and a batch.
    """

    K: Array = field(repr=False)
    BtP: Array = field(repr=False)
    c: float
    mu: float
    kappa: float
    law: str

    @classmethod
    def from_design(cls, d: Design, law: str | None = None) -> ControlLaw:
        """The law of a design (``law`` overrides the design's law name)."""
        law = d.law if law is None else law
        if law not in LAWS:
            raise ValueError(f"unknown law {law!r}; expected one of {LAWS}")
        if law == "continuous" and not d.kappa > 0:
            raise ValueError(f"the continuous law needs kappa > 0, got {d.kappa:g}")
        return cls(K=d.K, BtP=np.asarray(B.T @ d.P), c=d.c, mu=d.mu, kappa=d.kappa, law=law)

    def switching(self, xi: Array) -> Array:
        """f(xi) for xi (..., 4); returns (..., 2), finite everywhere."""
        s = np.asarray(xi) @ self.BtP.T
        n = np.hypot(s[..., 0], s[..., 1])[..., None]  # no underflow for tiny s
        if self.law == "continuous":
            return np.asarray(s / np.maximum(n, self.kappa))
        return np.asarray(np.divide(s, n, out=np.zeros_like(s), where=n > 0))

    def __call__(self, xi: Array, gamma: Array) -> Array:
        """u : (..., 2) from xi : (..., 4) and gamma : (..., 2)."""
        xi = np.asarray(xi, dtype=float)
        u = self.c * (xi @ self.K.T) + gamma
        if self.mu != 0.0:
            u = u - self.mu * self.switching(xi)
        return np.asarray(u)


def team_step(law: ControlLaw, L1: Any, L2: Any, x_F: Array, h: Array, gamma: Array, x_E: Array) -> tuple[Array, Array]:
    """The whole team (or a batch of teams) at once: ``(xi, u)``.

    x_F, h : (..., M, 4); gamma : (..., M, 2) (or broadcastable); x_E : (..., T, 4).
    """
    xi = local_errors(L1, L2, formation_state(x_F, h), x_E)
    return xi, law(xi, gamma)


def robot_step(
    law: ControlLaw,
    x_self: Array,
    h_self: Array,
    gamma_self: Array,
    z_neighbours: Array,
    w_neighbours: Array,
    x_targets: Array,
    w_targets: Array,
) -> tuple[Array, Array]:
    """One robot from its own state and what it hears: ``(xi_i, u_i)``.

    x_self, h_self : (..., 4); gamma_self : (..., 2); z_neighbours : (..., n, 4) the
    neighbours' published ``z_j`` (:func:`formation_state`) with weights (n,);
    x_targets : (..., k, 4) the targets it sees with weights (k,).
    """
    xi = local_error(formation_state(x_self, h_self), z_neighbours, w_neighbours, x_targets, w_targets)
    return xi, law(xi, gamma_self)
