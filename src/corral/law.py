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
from .errors import ScenarioError
from .model import B

if TYPE_CHECKING:
    from .design import Design

#: The laws a scenario may name: the discontinuous eq. (10) and the boundary-layer eq. (22).
LAWS = ("continuous", "discontinuous")


def formation_state(x: Array, h: Array) -> Array:
    """``z = x - h``: what a follower publishes to its neighbours.

    Parameters
    ----------
    x, h : (..., 4) ndarray
        Head-point states and formation vectors ``[hx, hx', hy, hy']``.

    Returns
    -------
    (..., 4) ndarray
        ``z``.
    """
    return np.asarray(np.asarray(x, dtype=float) - np.asarray(h, dtype=float))


def _shaped(fn: str, name: str, a: Any, tail: tuple[int | None, ...]) -> Array:
    """``a`` as a float array whose last axes are ``tail`` (None: any length), or a one-line error.

    A few comparisons per call, so the hot paths keep them: a wrong shape is a
    :class:`~corral.errors.ScenarioError` naming the function and the argument,
    not numpy's broadcast error.
    """
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(fn, name, f"must be an array of numbers, got {type(a).__name__}") from None
    k = len(tail)
    if arr.ndim < k or any(
        want is not None and got != want for got, want in zip(arr.shape[arr.ndim - k :], tail, strict=True)
    ):
        want = ", ".join("n" if t is None else str(t) for t in tail)
        raise ScenarioError(fn, name, f"must have shape (..., {want}), got {arr.shape}")
    return arr


def _matrix_shape(fn: str, name: str, L: Any, rows: int | None, cols: int) -> None:
    """Check a Laplacian block's shape (dense or sparse) against the states it multiplies."""
    shape = getattr(L, "shape", None)
    if shape is None or len(shape) != 2 or shape[1] != cols or (rows is not None and shape[0] != rows):
        want = f"({'M' if rows is None else rows}, {cols})"
        raise ScenarioError(fn, name, f"must be a {want} matrix for the states given, got shape {shape}")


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
    """The local errors of the whole team, ``xi_F = (L1 (x) I4) z_F + (L2 (x) I4) x_E`` (eq. 11).

    Parameters
    ----------
    L1 : (M, M) ndarray or scipy sparse matrix
        The follower block of the Laplacian (:attr:`corral.graph.Network.L1`).
    L2 : (M, T) ndarray or scipy sparse matrix
        The follower-to-target block.
    z_F : (..., M, 4) ndarray
        The followers' ``z_i = x_i - h_i`` (:func:`formation_state`).
    x_E : (..., T, 4) ndarray
        Target states.

    Returns
    -------
    (..., M, 4) ndarray
        ``xi_F``; row i equals :func:`local_error` of follower i.

    Examples
    --------
    Two followers in a chain behind one target (R1 hears the target with weight 1,
    R2 hears R1 with weight 2):

    >>> L1 = np.array([[1.0, 0.0], [-2.0, 2.0]])
    >>> L2 = np.array([[-1.0], [0.0]])
    >>> z = np.array([[1.0, 0.0, 0.0, 0.0], [3.0, 0.0, 1.0, 0.0]])
    >>> local_errors(L1, L2, z, np.zeros((1, 4)))
    array([[1., 0., 0., 0.],
           [4., 0., 2., 0.]])
    """
    z = _shaped("local_errors", "z_F", z_F, (None, 4))
    x = _shaped("local_errors", "x_E", x_E, (None, 4))
    _matrix_shape("local_errors", "L1", L1, z.shape[-2], z.shape[-2])
    _matrix_shape("local_errors", "L2", L2, z.shape[-2], x.shape[-2])
    return _nodes_apply(L1, z) + _nodes_apply(L2, x)


def local_error(
    z_self: Array,
    z_neighbours: Array,
    w_neighbours: Array,
    x_targets: Array,
    w_targets: Array,
) -> Array:
    """One follower's ``xi_i`` from what it hears (gcc-math.md section 3).

    ``xi_i = sum_j w_ij (z_i - z_j) + sum_k w_ik (z_i - x_k)``.

    Parameters
    ----------
    z_self : (..., 4) ndarray
        The follower's own ``z_i = x_i - h_i``.
    z_neighbours : (..., n, 4) ndarray
        Its in-neighbours' published ``z_j``.
    w_neighbours : (n,) ndarray
        Their weights ``w_ij`` (negative for an antagonistic edge between subgroups).
    x_targets : (..., k, 4) ndarray
        The states of the targets it sees.
    w_targets : (k,) ndarray
        Their weights ``w_ik``.

    Returns
    -------
    (..., 4) ndarray
        ``xi_i``; zero when it hears nothing.

    Examples
    --------
    R2 of the chain in :func:`local_errors`, from R1's message alone:

    >>> local_error(np.array([3.0, 0.0, 1.0, 0.0]), np.array([[1.0, 0.0, 0.0, 0.0]]),
    ...             np.array([2.0]), np.zeros((0, 4)), np.zeros(0))
    array([4., 0., 2., 0.])
    """
    zs = _shaped("local_error", "z_self", z_self, (4,))
    w_n = _shaped("local_error", "w_neighbours", w_neighbours, (None,))
    w_t = _shaped("local_error", "w_targets", w_targets, (None,))
    z_n = _shaped("local_error", "z_neighbours", z_neighbours, (w_n.shape[-1], 4))
    x_t = _shaped("local_error", "x_targets", x_targets, (w_t.shape[-1], 4))
    out = np.zeros(zs.shape)
    if w_n.size:
        out = out + np.einsum("n,...nk->...k", w_n, zs[..., None, :] - z_n)
    if w_t.size:
        out = out + np.einsum("n,...nk->...k", w_t, zs[..., None, :] - x_t)
    return out


@dataclass(frozen=True)
class ControlLaw:
    """The input ``u_i = c K xi_i + gamma_i - mu f(xi_i)`` (eq. 8 / 21).

    ``law = "discontinuous"``: ``f = s / |s|`` (0 at s = 0), eq. (10);
    ``"continuous"``: ``f = s / max(|s|, kappa)``, which is eq. (22); in both
    ``s = B'P xi``.  Pure: the same object serves one robot, a team and a batch.
    Usually built by :meth:`from_design`.

    Parameters
    ----------
    K : (2, 4) ndarray
        The feedback gain of the design.
    BtP : (2, 4) ndarray
        ``B'P``, with ``P`` the design's Riccati solution.
    c : float
        The coupling gain.
    mu : float
        The gain of the switching term (0 switches it off).
    kappa : float
        The boundary-layer width of the continuous law (unused by the discontinuous one).
    law : {"continuous", "discontinuous"}
        Which switching function.

    Examples
    --------
    >>> K = np.array([[-1.0, -2.0, 0.0, 0.0], [0.0, 0.0, -1.0, -2.0]])
    >>> BtP = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    >>> law = ControlLaw(K=K, BtP=BtP, c=1.0, mu=0.5, kappa=0.1, law="continuous")
    >>> xi = np.array([1.0, 0.2, 0.0, 0.0])
    >>> law.switching(xi)  # s = [0.2, 0], outside the boundary layer
    array([1., 0.])
    >>> law(xi, gamma=np.zeros(2))  # c K xi - mu f = [-1.4, 0] - [0.5, 0]
    array([-1.9,  0. ])
    """

    K: Array = field(repr=False)
    BtP: Array = field(repr=False)
    c: float
    mu: float
    kappa: float
    law: str

    @classmethod
    def from_design(cls, d: Design, law: str | None = None) -> ControlLaw:
        """The law of a design.

        Parameters
        ----------
        d : Design
            The gains (:func:`corral.design.design`).
        law : str or None, optional
            Overrides the design's law name.

        Returns
        -------
        ControlLaw

        Raises
        ------
        ValueError
            The law is not one of :data:`LAWS`, or the continuous law gets ``kappa <= 0``.
        """
        law = d.law if law is None else law
        if law not in LAWS:
            raise ValueError(f"unknown law {law!r}; expected one of {LAWS}")
        if law == "continuous" and not d.kappa > 0:
            raise ValueError(f"the continuous law needs kappa > 0, got {d.kappa:g}")
        return cls(K=d.K, BtP=np.asarray(B.T @ d.P), c=d.c, mu=d.mu, kappa=d.kappa, law=law)

    def switching(self, xi: Array) -> Array:
        """The switching function ``f(xi)``.

        Parameters
        ----------
        xi : (..., 4) ndarray
            Local errors.

        Returns
        -------
        (..., 2) ndarray
            ``f(xi)``, finite everywhere (0 at ``s = 0`` for the discontinuous law).
        """
        s = np.asarray(xi) @ self.BtP.T
        n = np.hypot(s[..., 0], s[..., 1])[..., None]  # no underflow for tiny s
        if self.law == "continuous":
            return np.asarray(s / np.maximum(n, self.kappa))
        return np.asarray(np.divide(s, n, out=np.zeros_like(s), where=n > 0))

    def __call__(self, xi: Array, gamma: Array) -> Array:
        """The input ``u`` (..., 2) from ``xi`` (..., 4) and the feed-forward ``gamma`` (..., 2)."""
        xi = _shaped("ControlLaw", "xi", xi, (4,))
        g = np.asarray(gamma, dtype=float)
        u = self.c * (xi @ self.K.T) + (g if g.ndim == 0 else _shaped("ControlLaw", "gamma", g, (2,)))
        if self.mu != 0.0:
            u = u - self.mu * self.switching(xi)
        return np.asarray(u)


def team_step(law: ControlLaw, L1: Any, L2: Any, x_F: Array, h: Array, gamma: Array, x_E: Array) -> tuple[Array, Array]:
    """The whole team (or a batch of teams) at once: ``(xi, u)``.

    The simulator's composition of :func:`formation_state`, :func:`local_errors`
    and the law.

    Parameters
    ----------
    law : ControlLaw
        The law.
    L1, L2 : ndarray or scipy sparse matrix
        The Laplacian blocks, (M, M) and (M, T) (see :func:`local_errors`).
    x_F, h : (..., M, 4) ndarray
        Followers' head-point states and formation vectors.
    gamma : (..., M, 2) ndarray
        Formation feed-forward (or broadcastable).
    x_E : (..., T, 4) ndarray
        Target states.

    Returns
    -------
    xi : (..., M, 4) ndarray
        Local errors.
    u : (..., M, 2) ndarray
        Inputs.

    Examples
    --------
    One follower at (1, 0), at rest, hearing a static target at the origin with
    weight 1, under a law without switching term:

    >>> law = ControlLaw(K=-np.array([[1.0, 2, 0, 0], [0, 0, 1, 2]]), BtP=np.zeros((2, 4)),
    ...                  c=1.0, mu=0.0, kappa=0.0, law="discontinuous")
    >>> xi, u = team_step(law, np.array([[1.0]]), np.array([[-1.0]]),
    ...                   x_F=np.array([[1.0, 0.0, 0.0, 0.0]]), h=np.zeros((1, 4)),
    ...                   gamma=np.zeros((1, 2)), x_E=np.zeros((1, 4)))
    >>> xi, u
    (array([[1., 0., 0., 0.]]), array([[-1.,  0.]]))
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

    The per-robot agent's composition; it equals row i of :func:`team_step`.

    Parameters
    ----------
    law : ControlLaw
        The law.
    x_self, h_self : (..., 4) ndarray
        The robot's head-point state and formation vector.
    gamma_self : (..., 2) ndarray
        Its formation feed-forward.
    z_neighbours : (..., n, 4) ndarray
        The in-neighbours' published ``z_j`` (:func:`formation_state`).
    w_neighbours : (n,) ndarray
        Their weights.
    x_targets : (..., k, 4) ndarray
        The states of the targets it sees.
    w_targets : (k,) ndarray
        Their weights.

    Returns
    -------
    xi_i : (..., 4) ndarray
        Its local error.
    u_i : (..., 2) ndarray
        Its input.

    Examples
    --------
    The follower of the :func:`team_step` example, on its own:

    >>> law = ControlLaw(K=-np.array([[1.0, 2, 0, 0], [0, 0, 1, 2]]), BtP=np.zeros((2, 4)),
    ...                  c=1.0, mu=0.0, kappa=0.0, law="discontinuous")
    >>> robot_step(law, np.array([1.0, 0, 0, 0]), np.zeros(4), np.zeros(2),
    ...            np.zeros((0, 4)), np.zeros(0), np.zeros((1, 4)), np.array([1.0]))
    (array([1., 0., 0., 0.]), array([-1.,  0.]))
    """
    xi = local_error(formation_state(x_self, h_self), z_neighbours, w_neighbours, x_targets, w_targets)
    return xi, law(xi, gamma_self)
