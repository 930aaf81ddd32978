"""The distributed control law, eqs. (8)/(10) and (21)/(22).

One implementation, vectorised over rows: the simulator calls it with all M
followers at once, a per-robot agent with its own single row.  Nothing here knows
about plants, engines or transports.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._arrays import Array
from .design import Design
from .model import B

LAWS = ("continuous", "discontinuous")


def local_errors(L1: Any, L2: Any, z_F: Array, x_E: Array) -> Array:
    """``xi_F = (L1 (x) I4) z_F + (L2 (x) I4) x_E`` (eq. 11) as (M, 4).

    L1 : (M, M), L2 : (M, T), dense or scipy sparse; z_F : (M, 4) ``x_i - h_i``;
    x_E : (T, 4) target states.
    """
    return np.asarray(L1 @ z_F + L2 @ x_E)


def local_error(
    z_self: Array,
    z_neighbours: Array,
    w_neighbours: Array,
    x_targets: Array,
    w_targets: Array,
) -> Array:
    """One follower's ``xi_i`` from what it hears (gcc-math.md section 3).

    ``sum_j w_ij (z_i - z_j) + sum_k w_ik (z_i - x_k)``; z_self : (4,);
    z_neighbours : (n, 4) with weights (n,); x_targets : (k, 4) with weights (k,).
    """
    zs = np.asarray(z_self, dtype=float)
    out = np.zeros(4)
    if len(w_neighbours):
        out += np.asarray(w_neighbours) @ (zs - np.asarray(z_neighbours))
    if len(w_targets):
        out += np.asarray(w_targets) @ (zs - np.asarray(x_targets))
    return out


@dataclass(frozen=True)
class ControlLaw:
    """``u_i = c K xi_i + gamma_i - mu f(xi_i)``.

    K : (2, 4); BtP : (2, 4) = B'P.  ``law = "discontinuous"``: ``f = s / |s|``
    (0 at s = 0); ``"continuous"``: ``f = s / max(|s|, kappa)``, which is eq. (22).
    """

    K: Array = field(repr=False)
    BtP: Array = field(repr=False)
    c: float
    mu: float
    kappa: float
    law: str

    @classmethod
    def from_design(cls, d: Design, law: str | None = None) -> ControlLaw:
        law = d.law if law is None else law
        if law not in LAWS:
            raise ValueError(f"unknown law {law!r}; expected one of {LAWS}")
        if law == "continuous" and not d.kappa > 0:
            raise ValueError(f"the continuous law needs kappa > 0, got {d.kappa:g}")
        return cls(K=d.K, BtP=np.asarray(B.T @ d.P), c=d.c, mu=d.mu, kappa=d.kappa, law=law)

    def switching(self, xi: Array) -> Array:
        """f(xi) for stacked xi (M, 4); returns (M, 2), finite everywhere."""
        s = np.asarray(xi) @ self.BtP.T
        n = np.hypot(s[:, 0], s[:, 1])[:, None]  # no underflow for tiny s
        if self.law == "continuous":
            return np.asarray(s / np.maximum(n, self.kappa))
        return np.asarray(np.divide(s, n, out=np.zeros_like(s), where=n > 0))

    def __call__(self, xi: Array, gamma: Array) -> Array:
        """u : (M, 2) from xi : (M, 4) and gamma : (M, 2)."""
        xi = np.asarray(xi, dtype=float)
        u = self.c * (xi @ self.K.T) + gamma
        if self.mu != 0.0:
            u = u - self.mu * self.switching(xi)
        return np.asarray(u)
