"""The control law of :mod:`corral.law` as compiled row kernels (numba), one robot at a time.

These are the functions the compiled engine (:mod:`corral.sim.compiled`) calls for
every follower at every control instant, and the ones a single robot's controller
(a per-robot agent) calls on its own row: numba dispatchers are callable from
Python on plain NumPy arrays, so there is one transcription of the law, not two.
A test proves they equal :func:`corral.law.robot_step` and
:class:`corral.law.ControlLaw` on random inputs.

Conventions: plain float64 arrays, results written into ``out`` arrays (no
allocation in the hot loop); a follower's state and formation are ``(4,)``
``[hx, hx', hy, hy']``, its input and feed-forward ``(2,)``.  The gains are
passed flat: ``K`` (2, 4), ``btp`` = B'P (2, 4), ``c``, ``mu``, ``kappa`` and
``continuous`` (True for the boundary-layer law (22), False for the
discontinuous (10)); :func:`gains` takes them from a :class:`corral.law.ControlLaw`.

The kernels are cached on disk by :func:`corral._kernel_cache.kernel_jit`, whose
key covers every file a kernel compiles in: an edit here also recompiles the
compiled engine's loop, which inlines these kernels.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Protocol

import numpy as np

from ._arrays import Array
from ._kernel_cache import kernel_jit


class _LawLike(Protocol):
    @property
    def K(self) -> Array: ...
    @property
    def BtP(self) -> Array: ...
    @property
    def c(self) -> float: ...
    @property
    def mu(self) -> float: ...
    @property
    def kappa(self) -> float: ...
    @property
    def law(self) -> str: ...


class Gains(NamedTuple):
    """The law's numbers in the order the kernels take them.

    Attributes
    ----------
    K : (2, 4) ndarray
        Feedback gain.
    btp : (2, 4) ndarray
        ``B'P``.
    c, mu, kappa : float
        Coupling gain, switching gain and boundary-layer width.
    continuous : bool
        True for the boundary-layer law (22), False for the discontinuous (10).
    """

    K: Array
    btp: Array
    c: float
    mu: float
    kappa: float
    continuous: bool


def gains(law: _LawLike) -> Gains:
    """The flat gains of a :class:`corral.law.ControlLaw`.

    Parameters
    ----------
    law : ControlLaw
        Anything with its attributes ``K``, ``BtP``, ``c``, ``mu``, ``kappa``, ``law``.

    Returns
    -------
    Gains
        Contiguous, writable float64 copies of the arrays.
    """
    return Gains(
        np.array(law.K, dtype=np.float64, order="C"),
        np.array(law.BtP, dtype=np.float64, order="C"),
        float(law.c),
        float(law.mu),
        float(law.kappa),
        law.law == "continuous",
    )


@kernel_jit(cache=True, inline="always")
def local_error(
    i: int,
    z: Any,
    ptr: Any,
    index: Any,
    weight: Any,
    x_targets: Any,
    t_ptr: Any,
    t_index: Any,
    t_weight: Any,
    out: Any,
) -> None:
    """Follower i's eq. (11) into ``out[i]`` (4,), from its row of the graph in CSR form.

    ``xi_i = sum_e weight[e] (z[i] - z[index[e]]) + sum_e t_weight[e] (z[i] - x_targets[t_index[e]])``
    over ``e`` in ``ptr[i] .. ptr[i + 1]`` (and ``t_ptr[i] .. t_ptr[i + 1]``).

    Parameters
    ----------
    i : int
        The follower's row.
    z : (n, 4) ndarray
        The published ``z_j = x_j - h_j`` (the team's, or one robot's own row and
        its neighbours' messages).
    ptr, index : int64 ndarray
        CSR row pointers (n + 1,) and column indices into ``z`` of the in-neighbours.
    weight : float64 ndarray
        The edge weights ``w_ij``, aligned with ``index``.
    x_targets : (k, 4) ndarray
        Target states.
    t_ptr, t_index : int64 ndarray
        CSR rows and target indices of the informed targets.
    t_weight : float64 ndarray
        The weights ``w_ik``, aligned with ``t_index``.
    out : (n, 4) ndarray
        Row ``i`` is written; nothing else is touched.
    """
    s0, s1, s2, s3 = z[i, 0], z[i, 1], z[i, 2], z[i, 3]
    o0 = o1 = o2 = o3 = 0.0
    for e in range(ptr[i], ptr[i + 1]):
        j = index[e]
        w = weight[e]
        o0 += w * (s0 - z[j, 0])
        o1 += w * (s1 - z[j, 1])
        o2 += w * (s2 - z[j, 2])
        o3 += w * (s3 - z[j, 3])
    for e in range(t_ptr[i], t_ptr[i + 1]):
        k = t_index[e]
        w = t_weight[e]
        o0 += w * (s0 - x_targets[k, 0])
        o1 += w * (s1 - x_targets[k, 1])
        o2 += w * (s2 - x_targets[k, 2])
        o3 += w * (s3 - x_targets[k, 3])
    out[i, 0] = o0
    out[i, 1] = o1
    out[i, 2] = o2
    out[i, 3] = o3


@kernel_jit(cache=True, inline="always")
def _switch(s0: float, s1: float, kappa: float, continuous: bool) -> tuple[float, float]:
    n2 = s0 * s0 + s1 * s1
    # |s|: the square root when nothing under- or overflows, else hypot (as numpy's)
    n = math.sqrt(n2) if 1e-290 < n2 < 1e290 else math.hypot(s0, s1)
    if continuous:
        d = n if n > kappa or math.isnan(n) else kappa
    elif n > 0.0:
        d = n
    else:
        return 0.0, 0.0
    inv = 1.0 / d  # one division (the quotients to an ulp)
    return s0 * inv, s1 * inv


@kernel_jit(cache=True, inline="always")
def switching(i: int, xi: Any, btp: Any, kappa: float, continuous: bool, out: Any) -> None:
    """The switching function ``f(xi_i)`` into ``out[i]`` (2,).

    With ``s = B'P xi_i``: eq. (22) ``s / max(|s|, kappa)`` when ``continuous``,
    else eq. (10) ``s / |s|`` (0 at s = 0).  Finite for finite xi.

    Parameters
    ----------
    i : int
        The row of ``xi`` (n, 4) and ``out`` (n, 2).
    xi : (n, 4) ndarray
        Local errors.
    btp : (2, 4) ndarray
        ``B'P``.
    kappa : float
        Boundary-layer width.
    continuous : bool
        Which law.
    out : (n, 2) ndarray
        Row ``i`` is written.
    """
    x0, x1, x2, x3 = xi[i, 0], xi[i, 1], xi[i, 2], xi[i, 3]
    s0 = btp[0, 0] * x0 + btp[0, 1] * x1 + btp[0, 2] * x2 + btp[0, 3] * x3
    s1 = btp[1, 0] * x0 + btp[1, 1] * x1 + btp[1, 2] * x2 + btp[1, 3] * x3
    out[i, 0], out[i, 1] = _switch(s0, s1, kappa, continuous)


@kernel_jit(cache=True, inline="always")
def control(
    i: int, xi: Any, gamma: Any, K: Any, btp: Any, c: float, mu: float, kappa: float, continuous: bool, out: Any
) -> None:
    """The input ``u_i = c K xi_i + gamma_i - mu f(xi_i)`` (eq. 8 / 21) into ``out[i]`` (2,).

    Parameters
    ----------
    i : int
        The row of ``xi`` (n, 4), ``gamma`` (n, 2) and ``out`` (n, 2).
    xi : (n, 4) ndarray
        Local errors.
    gamma : (n, 2) ndarray
        Formation feed-forward.
    K, btp : (2, 4) ndarray
        Feedback gain and ``B'P``.
    c, mu, kappa : float
        Coupling gain, switching gain (0: no switching term) and boundary-layer width.
    continuous : bool
        Which law.
    out : (n, 2) ndarray
        Row ``i`` is written.
    """
    x0, x1, x2, x3 = xi[i, 0], xi[i, 1], xi[i, 2], xi[i, 3]
    u0 = c * (K[0, 0] * x0 + K[0, 1] * x1 + K[0, 2] * x2 + K[0, 3] * x3) + gamma[i, 0]
    u1 = c * (K[1, 0] * x0 + K[1, 1] * x1 + K[1, 2] * x2 + K[1, 3] * x3) + gamma[i, 1]
    if mu != 0.0:
        s0 = btp[0, 0] * x0 + btp[0, 1] * x1 + btp[0, 2] * x2 + btp[0, 3] * x3
        s1 = btp[1, 0] * x0 + btp[1, 1] * x1 + btp[1, 2] * x2 + btp[1, 3] * x3
        f0, f1 = _switch(s0, s1, kappa, continuous)
        u0 = u0 - mu * f0
        u1 = u1 - mu * f1
    out[i, 0] = u0
    out[i, 1] = u1


@kernel_jit(cache=True)
def robot_step(
    x_self: Any,
    h_self: Any,
    gamma_self: Any,
    z_neighbours: Any,
    w_neighbours: Any,
    x_targets: Any,
    w_targets: Any,
    K: Any,
    btp: Any,
    c: float,
    mu: float,
    kappa: float,
    continuous: bool,
) -> tuple[Any, Any]:
    """One robot from its own state and what it hears: ``(xi_i, u_i)``.

    As :func:`corral.law.robot_step`: its row as a one-row graph, through
    :func:`local_error` and :func:`control`.

    Parameters
    ----------
    x_self, h_self : (4,) ndarray
        The robot's head-point state and formation vector.
    gamma_self : (2,) ndarray
        Its formation feed-forward.
    z_neighbours : (n, 4) ndarray
        The in-neighbours' published ``z_j``, with weights ``w_neighbours`` (n,).
    w_neighbours : (n,) ndarray
        Their weights.
    x_targets : (k, 4) ndarray
        The targets it sees, with weights ``w_targets`` (k,).
    w_targets : (k,) ndarray
        Their weights.
    K, btp, c, mu, kappa, continuous
        The gains (:func:`gains`).

    Returns
    -------
    xi_i : (4,) ndarray
        Its local error.
    u_i : (2,) ndarray
        Its input.
    """
    n, k = z_neighbours.shape[0], x_targets.shape[0]
    z = np.empty((n + 1, 4))
    for a in range(4):
        z[0, a] = x_self[a] - h_self[a]
    z[1:] = z_neighbours
    xi = np.empty((1, 4))
    u = np.empty((1, 2))
    gam = np.empty((1, 2))
    gam[0, 0], gam[0, 1] = gamma_self[0], gamma_self[1]
    local_error(
        0,
        z,
        np.array([0, n]),
        np.arange(1, n + 1),
        np.ascontiguousarray(w_neighbours),
        np.ascontiguousarray(x_targets),
        np.array([0, k]),
        np.arange(k),
        np.ascontiguousarray(w_targets),
        xi,
    )
    control(0, xi, gam, K, btp, c, mu, kappa, continuous, u)
    return xi[0], u[0]
