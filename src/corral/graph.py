"""Communication graph, subgroup partition and the paper's Assumptions 1-3.

Nodes are followers (robots we control, file order) then targets (file order).
``W[i, j]`` is the weight of edge j -> i (i listens to j); ``L = D - W``;
``L1 = L[:M, :M]``, ``L2 = L[:M, M:]`` (gcc-math.md section 1).

W and L are stored sparse (``scipy.sparse.csr_array``: a team of 10^5 followers
holds a few hundred thousand weights, where the dense matrices would take 80 GB);
every check here works on the sparse form, in time about linear in the number of
edges and subgroups.  The dense forms (``Network.W``, ``L``, ``L1``, ``L2``,
``SteadyState.S``) are there for small teams and refuse to densify beyond
:data:`DENSE_MAX_ENTRIES` entries.

Everything here is pure: :func:`build_network` returns a frozen :class:`Network`,
:func:`check_assumptions` returns the typed errors it finds (empty when all hold).
"""

from __future__ import annotations

import heapq
import itertools
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.csgraph
import scipy.sparse.linalg
from numpy.typing import NDArray

from ._arrays import Array, frozen
from .errors import AssumptionError

#: Relative tolerance for "zero row sum" and "rows of S agree".
ZERO_TOL = 1e-9
#: Largest matrix (entries) the dense accessors build: 2^25 entries, 268 MB.
DENSE_MAX_ENTRIES = 1 << 25
#: Up to this many followers a singular L1 is explained from its dense SVD, and the
#: steady state of a network whose subgroups form a cycle is a dense solve.
DENSE_SOLVE_MAX = 2000
#: Entries of S below this, relative to the largest entry of their subgroup's rows
#: (at least 1), are round-off and dropped: in exact arithmetic they are zero (an
#: upstream subgroup whose followers agree cancels through the zero row sums of
#: Assumption 3), and keeping them would make S dense below every chain of subgroups.
S_DROP_TOL = 1e-13
#: Diagonal blocks of at least this many followers have their LU factors kept and
#: shared by identical blocks; smaller ones are solved afresh (cheaper).
LU_CACHE_FROM = 64

Sparse = Any  #: a ``scipy.sparse`` array (scipy ships no type annotations)
Index = NDArray[np.intp]


def dense(m: Sparse, name: str) -> Array:
    """``m`` as a read-only dense array, refused beyond :data:`DENSE_MAX_ENTRIES` entries.

    Parameters
    ----------
    m : scipy sparse array
        The matrix.
    name : str
        Its name, for the error (``W``, ``L1``, ``S``, ...).

    Returns
    -------
    ndarray
        ``m.toarray()``, read-only.

    Raises
    ------
    ValueError
        ``m`` has more than :data:`DENSE_MAX_ENTRIES` entries; the message points
        to the sparse form ``{name}_csr``.
    """
    r, c = m.shape
    if r * c > DENSE_MAX_ENTRIES:
        raise ValueError(
            f"{name} is {r} x {c} ({8 * r * c / 1e9:.3g} GB dense); use its sparse form {name}_csr "
            f"(dense forms are built up to {DENSE_MAX_ENTRIES} entries)"
        )
    return frozen(m.toarray())


def _csr(rows: Any, cols: Any, vals: Any, shape: tuple[int, int]) -> Sparse:
    m = scipy.sparse.csr_array(
        (np.asarray(vals, dtype=float), (np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp))),
        shape=shape,
    )
    m.sum_duplicates()
    m.eliminate_zeros()
    m.sort_indices()
    return m


@dataclass(frozen=True)
class Edge:
    """Directed edge ``source -> sink``: ``sink`` listens to ``source`` with ``weight``.

    Parameters
    ----------
    source : str
        The node heard: a follower or a target.
    sink : str
        The follower that listens.
    weight : float
        ``w_ij``; negative only on follower edges between subgroups.
    """

    source: str
    sink: str
    weight: float


@dataclass(frozen=True, eq=False)
class Network:
    """Weighted digraph over followers and targets with a subgroup partition.

    Built by :func:`build_network`, which checks the structural rules.  ``W``,
    ``L``, ``L1`` and ``L2`` are the sparse matrices as dense arrays, for small
    teams only (see :func:`dense`).

    Attributes
    ----------
    followers : tuple of str
        Follower ids, file order (M).
    targets : tuple of str
        Target ids, file order (N - M).
    groups : tuple of str
        Subgroup ids, file order.
    follower_group, target_group : tuple of str
        The subgroup id of each follower, of each target (a shared target's
        first subgroup).
    target_groups : tuple of tuple of str
        Every subgroup of each target: one, or several for a target shared by
        subgroups (as if each had its own copy of it, with the same motion).
    edges : tuple of Edge
        The edges as given.
    W_csr, L_csr : (N, N) scipy sparse array
        Weights and Laplacian ``L = D - W`` (CSR, no stored zeros); nodes are the
        followers then the targets.
    """

    followers: tuple[str, ...]
    targets: tuple[str, ...]
    groups: tuple[str, ...]
    follower_group: tuple[str, ...]
    target_group: tuple[str, ...]
    target_groups: tuple[tuple[str, ...], ...]
    edges: tuple[Edge, ...]
    W_csr: Sparse = field(repr=False)
    L_csr: Sparse = field(repr=False)

    @property
    def M(self) -> int:
        """The number of followers."""
        return len(self.followers)

    @property
    def n_targets(self) -> int:
        """The number of targets, N - M."""
        return len(self.targets)

    @property
    def nodes(self) -> tuple[str, ...]:
        """All node ids: the followers, then the targets."""
        return self.followers + self.targets

    @cached_property
    def L1_csr(self) -> Sparse:
        """(M, M) the follower block ``L[:M, :M]`` of the Laplacian, sparse."""
        return self.L_csr[: self.M, : self.M]

    @cached_property
    def L2_csr(self) -> Sparse:
        """(M, N - M) the follower-to-target block ``L[:M, M:]``, sparse."""
        return self.L_csr[: self.M, self.M :]

    @cached_property
    def WF_csr(self) -> Sparse:
        """(M, M) the follower-to-follower weights."""
        return self.W_csr[: self.M, : self.M]

    @cached_property
    def WT_csr(self) -> Sparse:
        """(M, N - M) the target-to-follower weights."""
        return self.W_csr[: self.M, self.M :]

    @cached_property
    def W(self) -> Array:
        """(N, N) the weights, dense (small teams only, see :func:`dense`)."""
        return dense(self.W_csr, "W")

    @cached_property
    def L(self) -> Array:
        """(N, N) the Laplacian, dense."""
        return dense(self.L_csr, "L")

    @cached_property
    def L1(self) -> Array:
        """(M, M) the follower block of the Laplacian, dense."""
        return dense(self.L1_csr, "L1")

    @cached_property
    def L2(self) -> Array:
        """(M, N - M) the follower-to-target block, dense."""
        return dense(self.L2_csr, "L2")

    @cached_property
    def group_index(self) -> Index:
        """(M,) the index into ``groups`` of each follower's subgroup."""
        pos = {g: k for k, g in enumerate(self.groups)}
        return np.fromiter((pos[g] for g in self.follower_group), dtype=np.intp, count=self.M)

    @cached_property
    def target_group_index(self) -> Index:
        """(N - M,) the index into ``groups`` of each target's (first) subgroup."""
        pos = {g: k for k, g in enumerate(self.groups)}
        return np.fromiter((pos[g] for g in self.target_group), dtype=np.intp, count=self.n_targets)

    @cached_property
    def _owned(self) -> NDArray[np.int64]:
        """The sorted keys ``k * len(groups) + g`` of every (target k, subgroup g of it)."""
        pos = {g: k for k, g in enumerate(self.groups)}
        G = len(self.groups)
        keys = [k * G + pos[g] for k, gs in enumerate(self.target_groups) for g in gs]
        return np.unique(np.asarray(keys, dtype=np.int64))

    def owns(self, group: Index, target: Index) -> NDArray[np.bool_]:
        """Whether subgroup ``group[j]`` (an index into ``groups``) has target ``target[j]``, elementwise."""
        keys = np.asarray(target, dtype=np.int64) * len(self.groups) + np.asarray(group, dtype=np.int64)
        return np.isin(keys, self._owned)

    @cached_property
    def group_target_count(self) -> Index:
        """(len(groups),) how many targets each subgroup has."""
        return np.bincount(self._owned % max(1, len(self.groups)), minlength=len(self.groups))

    @cached_property
    def _members(self) -> dict[str, tuple[int, ...]]:
        out: dict[str, list[int]] = {g: [] for g in self.groups}
        for i, g in enumerate(self.follower_group):
            out.setdefault(g, []).append(i)
        return {g: tuple(v) for g, v in out.items()}

    def members(self, group: str) -> tuple[int, ...]:
        """Follower indices (into ``followers``) of ``group``."""
        return self._members.get(group, ())

    def target_weights(self) -> Array:
        """``sum_k w_ik`` for every follower: (M,)."""
        return np.asarray(self.WT_csr.sum(axis=1), dtype=float).reshape(self.M)

    @cached_property
    def _quotient_pairs(self) -> NDArray[np.intp]:
        """(q, 2) the distinct pairs (a, b) of subgroup indices, a != b, sorted.

        A pair is there when a follower of a listens to one of b.
        """
        W = self.WF_csr.tocoo()
        gi = self.group_index
        a, b = gi[W.row], gi[W.col]
        keep = a != b
        if not keep.any():
            return np.zeros((0, 2), dtype=np.intp)
        return np.unique(np.stack([a[keep], b[keep]], axis=1), axis=0)


def build_network(
    followers: Sequence[str],
    follower_group: Sequence[str],
    targets: Sequence[str],
    target_group: Sequence[str | tuple[str, ...]],
    groups: Sequence[str],
    edges: Sequence[Edge],
) -> Network:
    """Assemble W and L.

    Parallel edges add up, in exactly rounded sums: W and L are the same, bit for
    bit, whatever the order of the nodes and edges.

    Parameters
    ----------
    followers : sequence of str
        Follower ids, file order (M).
    follower_group : sequence of str
        The subgroup of each follower.
    targets : sequence of str
        Target ids, file order.
    target_group : sequence of str or of tuple of str
        The subgroup of each target, or a tuple of the subgroups that share it.
    groups : sequence of str
        Subgroup ids, file order.
    edges : sequence of Edge
        Who listens to whom, with which weight.

    Returns
    -------
    Network

    Raises
    ------
    AssumptionError
        With ``assumption="structure"``, when a structural rule fails: unknown
        nodes, self-loops, edges into a target, a follower listening to another
        subgroup's target, and negative weights anywhere but on follower edges
        between subgroups.

    Examples
    --------
    Two followers in a chain behind one target, all in subgroup ``g``:

    >>> net = build_network(["R1", "R2"], ["g", "g"], ["T"], ["g"], ["g"],
    ...                     [Edge("T", "R1", 1.0), Edge("R1", "R2", 2.0)])
    >>> net.L1
    array([[ 1.,  0.],
           [-2.,  2.]])
    >>> net.L2
    array([[-1.],
           [ 0.]])
    >>> build_network(["R1"], ["g"], ["T"], ["g"], ["g"], [Edge("R1", "T", 1.0)])
    Traceback (most recent call last):
    ...
    corral.errors.AssumptionError: graph: edge R1 -> T points into target T; targets receive nothing
    """
    nodes = tuple(followers) + tuple(targets)
    idx = {n: i for i, n in enumerate(nodes)}
    M = len(followers)
    shared = tuple((g,) if isinstance(g, str) else tuple(g) for g in target_group)
    if len(shared) != len(targets) or not all(shared):
        raise ValueError("target_group must give each target one subgroup or a non-empty tuple of them")
    groups_of = dict(zip(targets, shared, strict=True))
    group_of = dict(zip(followers, follower_group, strict=True)) | {t: gs[0] for t, gs in groups_of.items()}
    parts: dict[tuple[int, int], list[float]] = {}
    for e in edges:
        for end in (e.source, e.sink):
            if end not in idx:
                raise AssumptionError("structure", f"edge {e.source} -> {e.sink}: unknown node {end}", (end,))
        if e.source == e.sink:
            raise AssumptionError("structure", f"self-loop on {e.sink}", (e.sink,))
        i, j = idx[e.sink], idx[e.source]
        if i >= M:
            raise AssumptionError(
                "structure",
                f"edge {e.source} -> {e.sink} points into target {e.sink}; targets receive nothing",
                (e.sink,),
            )
        inter = group_of[e.sink] not in groups_of[e.source] if j >= M else group_of[e.source] != group_of[e.sink]
        if j >= M and inter:
            raise AssumptionError(
                "structure",
                f"follower {e.sink} (subgroup {group_of[e.sink]}) listens to target {e.source} "
                f"of subgroup {', '.join(groups_of[e.source])}",
                (e.sink, e.source),
            )
        if e.weight < 0 and not inter:
            raise AssumptionError(
                "structure",
                f"edge {e.source} -> {e.sink} has negative weight {e.weight:g}; negative weights are "
                "allowed only on follower edges between subgroups",
                (e.source, e.sink),
            )
        parts.setdefault((i, j), []).append(e.weight)
    # exactly rounded sums (math.fsum): W and L are the same, bit for bit, whatever
    # the order of the nodes and edges in the file, so the design is too
    N = len(nodes)
    ij = np.array(list(parts), dtype=np.intp).reshape(-1, 2)
    w = np.fromiter((math.fsum(ws) for ws in parts.values()), dtype=float, count=len(parts))
    rows: dict[int, list[float]] = {}
    for (i, _), ws in parts.items():
        rows.setdefault(i, []).extend(ws)
    d_idx = np.fromiter(rows, dtype=np.intp, count=len(rows))
    d_val = np.fromiter((math.fsum(ws) for ws in rows.values()), dtype=float, count=len(rows))
    W = _csr(ij[:, 0], ij[:, 1], w, (N, N))
    L = _csr(np.concatenate([d_idx, ij[:, 0]]), np.concatenate([d_idx, ij[:, 1]]), np.concatenate([d_val, -w]), (N, N))
    return Network(
        followers=tuple(followers),
        targets=tuple(targets),
        groups=tuple(groups),
        follower_group=tuple(follower_group),
        target_group=tuple(gs[0] for gs in shared),
        target_groups=shared,
        edges=tuple(edges),
        W_csr=W,
        L_csr=L,
    )


# --------------------------------------------------------------------------- assumptions


def _quotient(net: Network) -> dict[str, set[str]]:
    """Subgroup quotient graph: ``q[a]`` holds every b != a that some follower of a listens to."""
    q: dict[str, set[str]] = {g: set() for g in net.groups}
    for a, b in net._quotient_pairs:
        q[net.groups[int(a)]].add(net.groups[int(b)])
    return q


def find_cycle(net: Network) -> tuple[str, ...] | None:
    """A cycle of subgroups in the quotient graph (information flow order), or None.

    Whether there is one is decided by the strongly connected components of the
    quotient graph (scipy.sparse.csgraph); the cycle reported is the first one a
    depth-first search in file order meets (iterative: a chain of 10^4 subgroups
    is no deeper for it than one of two).
    """
    pairs = net._quotient_pairs
    p = len(net.groups)
    if len(pairs) == 0:
        return None
    q = scipy.sparse.csr_array((np.ones(len(pairs)), (pairs[:, 1], pairs[:, 0])), shape=(p, p))  # flow b -> a
    n_comp, _ = scipy.sparse.csgraph.connected_components(q, directed=True, connection="strong")
    if n_comp == p:
        return None
    flow: list[list[int]] = [[] for _ in range(p)]
    for a, b in pairs:  # sorted by a: each flow list is in file order
        flow[int(b)].append(int(a))
    colour = [0] * p
    for start in range(p):
        if colour[start]:
            continue
        stack = [start]
        its = [iter(flow[start])]
        colour[start] = 1
        while stack:
            nxt = next(its[-1], None)
            if nxt is None:
                colour[stack.pop()] = 2
                its.pop()
            elif colour[nxt] == 1:
                cyc = [*stack[stack.index(nxt) :], nxt]
                return tuple(net.groups[k] for k in cyc)
            elif colour[nxt] == 0:
                colour[nxt] = 1
                stack.append(nxt)
                its.append(iter(flow[nxt]))
    return None  # pragma: no cover - a strong component of two or more holds a cycle


def subgroup_order(net: Network) -> tuple[str, ...]:
    """Topological order of the subgroups (upstream first; ties in file order).

    Derived from the graph, never demanded from the file.

    Parameters
    ----------
    net : Network
        The network.

    Returns
    -------
    tuple of str
        Every subgroup id, each after the subgroups it listens to.

    Raises
    ------
    AssumptionError
        Assumption 2, with the cycle (:func:`find_cycle`) as culprits, when the
        subgroups form a cycle and there is no such order.
    """
    cycle = find_cycle(net)
    if cycle is not None:
        raise AssumptionError(
            "2",
            "the subgroup partition is not acyclic: information flows around the cycle " + " -> ".join(cycle),
            cycle,
        )
    p = len(net.groups)
    waiting = [0] * p  # how many subgroups each one listens to are not placed yet
    flow: list[list[int]] = [[] for _ in range(p)]
    for a, b in net._quotient_pairs:
        waiting[int(a)] += 1
        flow[int(b)].append(int(a))
    ready = [k for k in range(p) if waiting[k] == 0]
    heapq.heapify(ready)
    done: list[str] = []
    while ready:  # always the first subgroup in file order whose sources are placed
        k = heapq.heappop(ready)
        done.append(net.groups[k])
        for a in flow[k]:
            waiting[a] -= 1
            if waiting[a] == 0:
                heapq.heappush(ready, a)
    return tuple(done)


def block_permutation(net: Network) -> tuple[int, ...]:
    """Follower indices ordered by subgroup order: ``L1[p][:, p]`` is block lower-triangular."""
    order = subgroup_order(net)
    return tuple(i for g in order for i in net.members(g))


def check_assumption1(net: Network) -> list[AssumptionError]:
    """Assumption 1 as corral reads it: every follower is reached by a target.

    Every subgroup has a target, some follower of it listens to one, and every
    follower of it has a directed path of positive weights, inside the subgroup,
    from an informed follower (one that hears a target).  A partially informed
    follower is accepted (see :func:`check_assumption1_paper` for the literal
    reading).

    Parameters
    ----------
    net : Network
        The network.

    Returns
    -------
    list of AssumptionError
        One per failing subgroup (``assumption="1"``); empty when it holds.
    """
    errs: list[AssumptionError] = []
    M = net.M
    informed = np.diff(net.WT_csr.indptr) > 0
    # who is reached: a breadth-first search over the positive weights inside each
    # subgroup (edge j -> i when i listens to j), from a virtual node feeding the informed
    W = net.WF_csr.tocoo()
    gi = net.group_index
    inside = (gi[W.row] == gi[W.col]) & (W.data > 0)
    src = np.concatenate([W.col[inside], np.full(int(informed.sum()), M)])
    dst = np.concatenate([W.row[inside], np.flatnonzero(informed)])
    graph = scipy.sparse.csr_array((np.ones(len(src)), (src, dst)), shape=(M + 1, M + 1))
    order = scipy.sparse.csgraph.breadth_first_order(graph, M, directed=True, return_predecessors=False)
    reached = np.zeros(M + 1, dtype=bool)
    reached[order] = True
    has_target = net.group_target_count > 0
    for k, g in enumerate(net.groups):
        if not has_target[k]:
            errs.append(AssumptionError("1", f"subgroup {g} has no target", (g,)))
            continue
        mem = net.members(g)
        if not any(informed[i] for i in mem):
            errs.append(AssumptionError("1", f"no follower of subgroup {g} listens to a target", (g,)))
            continue
        lost = [net.followers[i] for i in mem if not reached[i]]
        if lost:
            errs.append(
                AssumptionError(
                    "1",
                    f"follower(s) {', '.join(lost)} of subgroup {g} see no target and have no directed "
                    "path from a follower that does, inside the subgroup",
                    tuple(lost),
                )
            )
    return errs


def informed_targets(net: Network) -> dict[str, tuple[tuple[str, ...], tuple[str, ...]]]:
    """The partially informed followers: ``{follower: (hears, misses)}``.

    ``hears`` and ``misses`` are the targets of its own subgroup it hears and
    those it does not, for every follower that hears some but not all of them
    (file order throughout).
    """
    WT = net.WT_csr
    gi = net.group_index
    n_own = net.group_target_count
    rows = np.repeat(np.arange(net.M), np.diff(WT.indptr))
    own = net.owns(gi[rows], WT.indices)
    heard = np.bincount(rows[own], minlength=net.M)
    out: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {}
    every = np.arange(net.n_targets)
    for i in np.flatnonzero((heard > 0) & (heard < n_own[gi])):
        cols = set(WT.indices[WT.indptr[i] : WT.indptr[i + 1]].tolist())
        mine = [k for k in np.flatnonzero(net.owns(np.full(net.n_targets, gi[i]), every))]
        hears = tuple(net.targets[k] for k in mine if k in cols)
        misses = tuple(net.targets[k] for k in mine if k not in cols)
        out[net.followers[i]] = (hears, misses)
    return out


def check_assumption1_paper(net: Network) -> list[str]:
    """The paper's Assumption 1, literally.

    Every follower is well-informed (hears every target of its subgroup) or
    uninformed (hears none), and every uninformed one has a directed path from a
    well-informed one.  One message per partially informed follower (corral's
    weaker reading, :func:`check_assumption1`, accepts them; the steady state S
    then says what each follower tracks).

    Parameters
    ----------
    net : Network
        The network.

    Returns
    -------
    list of str
        The messages, then those of :func:`check_assumption1`; empty when it holds.
    """
    msgs = [
        f"follower {f} hears {', '.join(h)} but not {', '.join(m)} of its subgroup's targets: it is neither "
        "well-informed nor uninformed"
        for f, (h, m) in informed_targets(net).items()
    ]
    return msgs + [str(e) for e in check_assumption1(net)]


def check_assumption2(net: Network) -> list[AssumptionError]:
    """Assumption 2: the subgroups are acyclic (see :func:`subgroup_order`).

    Parameters
    ----------
    net : Network
        The network.

    Returns
    -------
    list of AssumptionError
        The cycle found, or empty when it holds.
    """
    try:
        subgroup_order(net)
    except AssumptionError as e:
        return [e]
    return []


def check_assumption3(net: Network) -> list[AssumptionError]:
    """Assumption 3: each follower's weights towards another subgroup sum to zero.

    The block of L1 between two different subgroups has zero row sums (relative
    tolerance :data:`ZERO_TOL` of the largest weight), which signed weights such
    as +1 and -1 give.

    Parameters
    ----------
    net : Network
        The network.

    Returns
    -------
    list of AssumptionError
        One per (follower, subgroup heard) whose weights do not sum to zero; empty
        when it holds.
    """
    errs: list[AssumptionError] = []
    W = net.WF_csr.tocoo()
    scale = max(1.0, float(np.abs(net.W_csr.data).max(initial=0.0)))
    gi = net.group_index
    inter = gi[W.row] != gi[W.col]
    i, j, w = W.row[inter], W.col[inter], W.data[inter]
    g = gi[j]
    order = np.lexsort((j, g, i))  # by follower, then subgroup heard (file order), then member
    i, g, w = i[order], g[order], w[order]
    if len(i) == 0:
        return errs
    start = np.flatnonzero(np.r_[True, (i[1:] != i[:-1]) | (g[1:] != g[:-1])])
    sums = np.add.reduceat(w, start)
    for k in np.flatnonzero(np.abs(sums) > ZERO_TOL * scale):
        f, grp, s = net.followers[i[start[k]]], net.groups[g[start[k]]], float(sums[k])
        errs.append(
            AssumptionError(
                "3",
                f"follower {f} (subgroup {net.follower_group[i[start[k]]]}) listens to subgroup {grp} with weights "
                f"summing to {s:g}; the block must have zero row sums (use signed weights, e.g. +1 and -1)",
                (f, grp),
            )
        )
    return errs


def _check_network(fn: str, net: object) -> None:
    """Refuse a ``net`` argument that is not a :class:`Network` (:func:`build_network`), naming it."""
    if not isinstance(net, Network):
        from .errors import CorralError

        raise CorralError(f"{fn}: net: must be a Network (corral.build_network), got {type(net).__name__}")


def check_assumptions(net: Network) -> dict[str, list[AssumptionError]]:
    """All violations of Assumptions 1-3, keyed by assumption number.

    Parameters
    ----------
    net : Network
        The network (structurally valid: :func:`build_network` checked that).

    Returns
    -------
    dict of str to list of AssumptionError
        Keys ``"1"``, ``"2"``, ``"3"``; an empty list means it holds.  Nothing is
        raised: the caller decides (the scenario loader raises the first).

    Examples
    --------
    >>> ok = build_network(["R1", "R2"], ["g", "g"], ["T"], ["g"], ["g"],
    ...                    [Edge("T", "R1", 1.0), Edge("R1", "R2", 2.0)])
    >>> check_assumptions(ok)
    {'1': [], '2': [], '3': []}
    >>> lost = build_network(["R1", "R2"], ["g", "g"], ["T"], ["g"], ["g"], [Edge("T", "R1", 1.0)])
    >>> [e.culprits for e in check_assumptions(lost)["1"]]
    [('R2',)]
    """
    _check_network("check_assumptions", net)
    return {"1": check_assumption1(net), "2": check_assumption2(net), "3": check_assumption3(net)}


# --------------------------------------------------------------------------- steady state


@dataclass(frozen=True, eq=False)
class SteadyState:
    """``S = -L1^-1 L2`` (eq. 19): follower i tracks ``h_i + sum_k S[i, k] x_k``.

    Built by :func:`steady_state`.

    Attributes
    ----------
    S_csr : (M, N - M) scipy sparse array
        CSR; rows follower file order, columns target file order; entries below
        :data:`S_DROP_TOL` (relative) are round-off and not stored.
    warnings : tuple of str
        What the steady state tells about the formation (gcc-math.md section 4):
        a subgroup whose followers track different combinations of targets, a
        follower tracking another subgroup's targets.
    """

    S_csr: Sparse = field(repr=False)
    warnings: tuple[str, ...]

    @cached_property
    def S(self) -> Array:
        """(M, N - M) ``S`` as a dense array, for small teams (see :func:`dense`)."""
        return dense(self.S_csr, "S")

    def apply(self, x_E: Array) -> Array:
        """The followers' references ``(S (x) I) x_E`` over the node axis.

        Parameters
        ----------
        x_E : (..., N - M, k) ndarray
            Target states (any trailing width k, e.g. 4).

        Returns
        -------
        (..., M, k) ndarray
            What each follower tracks, before its formation offset.
        """
        x = np.asarray(x_E, dtype=float)
        if x.ndim == 2:
            return np.asarray(self.S_csr @ x)
        lead, (n, k) = x.shape[:-2], x.shape[-2:]
        flat = np.moveaxis(x, -2, 0).reshape(n, -1)
        out = np.asarray(self.S_csr @ flat).reshape((self.S_csr.shape[0], *lead, k))
        return np.asarray(np.moveaxis(out, 0, -2))


def singular_cause(net: Network) -> AssumptionError:
    """Why L1 is singular, as the assumption at fault.

    With Assumptions 1 and 2 L1 is block-triangular with nonsingular M-matrix blocks,
    so a singular L1 means a follower no target reaches (Assumption 1) or signed
    weights around a cycle of subgroups (Assumption 2), e.g. two followers whose
    rows of L1 coincide.

    Parameters
    ----------
    net : Network
        A network whose L1 is singular.

    Returns
    -------
    AssumptionError
        Assumption 1 or 2, naming the followers (or the subgroup cycle) at fault;
        returned, not raised.
    """
    a1 = check_assumption1(net)
    if a1:
        return AssumptionError("1", f"L1 is singular: {a1[0].problem}", a1[0].culprits)
    L1c = net.L1_csr
    scale = max(1.0, float(np.abs(L1c.data).max(initial=0.0)))
    cycle = find_cycle(net)
    around = f", around the subgroup cycle {' -> '.join(cycle)}," if cycle else ""
    reached = ", although every follower is reached by a target" if cycle else ""
    if net.M > DENSE_SOLVE_MAX:
        return AssumptionError(
            "2" if cycle else "1",
            f"L1 is singular: the rows of some followers are linearly dependent{around.rstrip(',')}{reached}",
            cycle or (),
        )
    L1 = np.asarray(net.L1)
    for i in range(net.M):
        for j in range(i + 1, net.M):
            if np.abs(L1[i] - L1[j]).max() <= ZERO_TOL * scale:
                a, b = net.followers[i], net.followers[j]
                return AssumptionError(
                    "2" if cycle else "1",
                    f"L1 is singular: followers {a} and {b} have the same row of L1 (their signed weights{around} "
                    f"combine the same follower errors){reached}",
                    (a, b),
                )
    u, sv, _ = np.linalg.svd(L1)
    null = u[:, -1]  # the combination of rows that vanishes
    names = tuple(net.followers[i] for i in np.flatnonzero(np.abs(null) > 1e-6 * np.abs(null).max()))
    return AssumptionError(
        "2" if cycle else "1",
        f"L1 is singular (smallest singular value {sv[-1]:.3g}): the rows of followers {', '.join(names)} "
        f"are linearly dependent{around.rstrip(',')}{reached}",
        names,
    )


class _Singular(Exception):
    pass


def _solve(D: Array, rhs: Array, cache: dict[bytes, Any]) -> Array:
    """``D^-1 rhs`` for a dense diagonal block.

    numpy's solve for small blocks (a fresh LU is cheaper than looking one up),
    else LU factors shared by identical blocks.  Raises :class:`_Singular` for an
    exactly singular block.
    """
    if D.shape[0] < LU_CACHE_FROM:
        try:
            return np.asarray(np.linalg.solve(D, rhs))
        except np.linalg.LinAlgError:
            raise _Singular from None
    key = D.tobytes() + bytes(str(D.shape), "ascii")
    if key not in cache:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
            lu, piv = scipy.linalg.lu_factor(D, check_finite=False)
        if not np.all(np.diag(lu) != 0):
            raise _Singular
        cache[key] = (lu, piv)
    return np.asarray(scipy.linalg.lu_solve(cache[key], rhs, check_finite=False))


def _by_block(m: Sparse, block_of: Index) -> tuple[Index, Index, Array, Index]:
    """The entries (row, col, value) of ``m`` sorted by the block of their row.

    Also returns where each block's entries start (len = blocks + 1).
    """
    C = m.tocoo()
    o = np.argsort(block_of[C.row], kind="stable")
    r, c, v = C.row[o].astype(np.intp), C.col[o].astype(np.intp), C.data[o]
    starts = np.searchsorted(block_of[r], np.arange(int(block_of.max(initial=-1)) + 2))
    return r, c, v, starts


def _triangular_solve(net: Network, order: Sequence[str]) -> tuple[list[tuple[Index, Index, Array]], Sparse]:
    """S by forward substitution over the subgroups, upstream first.

    In the subgroup order L1 is block lower-triangular, so the rows of subgroup k
    solve ``L_kk S_k = -L2_k - sum_(j<k) L_kj S_j``: one dense solve per block
    and, on the right, only the targets that reach the subgroup.  Returns, per
    subgroup in ``order``, its rows, the target columns it keeps and its (rows x
    columns) values, and S as CSR.
    """
    M, T = net.M, net.n_targets
    block_of = np.full(M, -1, dtype=np.intp)
    local = np.zeros(M, dtype=np.intp)
    members = [np.asarray(net.members(g), dtype=np.intp) for g in order]
    for b, rows in enumerate(members):
        block_of[rows] = b
        local[rows] = np.arange(len(rows))
    if np.any(block_of < 0):
        raise ValueError("the subgroup order must hold every follower's subgroup")
    r1, c1, v1, s1 = _by_block(net.L1_csr, block_of)
    r2, c2, v2, s2 = _by_block(net.L2_csr, block_of)
    if np.any(block_of[c1] > block_of[r1]):
        raise ValueError("L1 is not block lower-triangular in the subgroup order")
    blocks: list[tuple[Index, Index, Array]] = []
    cache: dict[bytes, Any] = {}
    pos = np.full(T, -1, dtype=np.intp)
    for b, rows in enumerate(members):
        n = len(rows)
        rr, cc, vv = r1[s1[b] : s1[b + 1]], c1[s1[b] : s1[b + 1]], v1[s1[b] : s1[b + 1]]
        own = block_of[cc] == b
        D = np.zeros((n, n))
        D[local[rr[own]], local[cc[own]]] = vv[own]
        up_r, up_c, up_w = local[rr[~own]], cc[~own], vv[~own]
        tr, tc, tv = local[r2[s2[b] : s2[b + 1]]], c2[s2[b] : s2[b + 1]], v2[s2[b] : s2[b + 1]]
        ub = np.unique(block_of[up_c])
        cols = np.unique(np.concatenate([tc, *(blocks[int(a)][1] for a in ub)]))
        pos[cols] = np.arange(len(cols))
        rhs = np.zeros((n, len(cols)))
        np.add.at(rhs, (tr, pos[tc]), -tv)
        for a in ub:
            sel = block_of[up_c] == a
            a_rows, a_cols, a_vals = blocks[int(a)]
            C = np.zeros((n, len(a_rows)))
            np.add.at(C, (up_r[sel], local[up_c[sel]]), up_w[sel])
            rhs[:, pos[a_cols]] -= C @ a_vals
        pos[cols] = -1
        X = _solve(D, rhs, cache) if len(cols) else rhs
        if not np.isfinite(X).all():
            raise AssumptionError("1", "L1 is numerically singular (badly scaled weights)", ())
        X[np.abs(X) <= S_DROP_TOL * max(1.0, float(np.abs(X).max(initial=0.0)))] = 0.0
        keep = np.flatnonzero(np.any(X != 0, axis=0))
        blocks.append((rows, cols[keep], X[:, keep]))
    r = np.concatenate([np.zeros(0, np.intp), *(np.repeat(rows, len(cols)) for rows, cols, _ in blocks)])
    c = np.concatenate([np.zeros(0, np.intp), *(np.tile(cols, len(rows)) for rows, cols, _ in blocks)])
    v = np.concatenate([np.zeros(0), *(vals.ravel() for _, _, vals in blocks)])
    return blocks, _csr(r, c, v, (M, T))


def _general_solve(net: Network) -> Sparse:
    """S for a network whose subgroups form a cycle (Assumption 2 fails).

    A dense solve for small teams, a sparse LU (scipy's splu) beyond.
    """
    if net.M <= DENSE_SOLVE_MAX:
        try:
            S = -np.linalg.solve(net.L1, net.L2)
        except np.linalg.LinAlgError:
            raise _Singular from None
    else:
        if net.M * net.n_targets > DENSE_MAX_ENTRIES:
            raise AssumptionError(
                "2",
                f"the steady state is not computed for {net.M} followers whose subgroups form a cycle "
                f"(Assumption 2 fails; S would be a dense {net.M} x {net.n_targets} matrix)",
                (),
            )
        try:
            lu = scipy.sparse.linalg.splu(scipy.sparse.csc_array(net.L1_csr))
        except RuntimeError:  # "Factor is exactly singular"
            raise _Singular from None
        S = -lu.solve(dense(net.L2_csr, "L2"))
    if not np.isfinite(S).all():
        raise AssumptionError("1", "L1 is numerically singular (badly scaled weights)", ())
    S[np.abs(S) <= S_DROP_TOL * max(1.0, float(np.abs(S).max(initial=0.0)))] = 0.0
    return scipy.sparse.csr_array(S)


def steady_state(net: Network) -> SteadyState:
    """Compute S and the warnings of gcc-math.md section 4.

    With acyclic subgroups S is solved subgroup by subgroup (forward substitution
    over the block-triangular L1), in time linear in the number of subgroups;
    stored sparse, it holds one row of the subgroup's own targets per follower
    when the upstream followers agree.  With a cycle of subgroups it is a dense
    solve (small teams) or a sparse LU.

    Parameters
    ----------
    net : Network
        The network; L1 must be nonsingular.

    Returns
    -------
    SteadyState

    Raises
    ------
    AssumptionError
        L1 is singular (the error of :func:`singular_cause`, Assumption 1 or 2) or
        numerically singular (badly scaled weights), or the subgroups of a team
        too large for a dense S form a cycle.

    Examples
    --------
    Both followers of the chain in :func:`build_network` track the target:

    >>> net = build_network(["R1", "R2"], ["g", "g"], ["T"], ["g"], ["g"],
    ...                     [Edge("T", "R1", 1.0), Edge("R1", "R2", 2.0)])
    >>> ss = steady_state(net)
    >>> ss.S, ss.warnings
    (array([[1.],
           [1.]]), ())
    """
    _check_network("steady_state", net)
    try:
        order = subgroup_order(net)
    except AssumptionError:
        order = None
    try:
        if order is not None:
            blocks, S = _triangular_solve(net, order)
        else:
            S = _general_solve(net)
            blocks = [
                (np.asarray(net.members(g), dtype=np.intp), np.arange(net.n_targets), S[list(net.members(g))].toarray())
                for g in net.groups
            ]
    except _Singular:
        raise singular_cause(net) from None
    warnings_: list[str] = []
    by_group = {net.follower_group[int(rows[0])]: (rows, vals) for rows, _, vals in blocks if len(rows)}
    for g in net.groups:
        rows, vals = by_group.get(g, (np.zeros(0, dtype=np.intp), np.zeros((0, 0))))
        if len(rows) > 1 and np.abs(vals - vals[0]).max(initial=0.0) > ZERO_TOL:
            mem = net.members(g)
            warnings_.append(
                f"edges: followers of subgroup {g} ({', '.join(net.followers[i] for i in mem)}) track different "
                "combinations of targets (their rows of S differ): the formation is distorted"
            )
    C = S.tocoo()
    foreign = ~net.owns(net.group_index[C.row], C.col) & (np.abs(C.data) > ZERO_TOL)
    fr, fc, fv = C.row[foreign], C.col[foreign], C.data[foreign]
    o = np.lexsort((fc, fr))
    fr, fc, fv = fr[o], fc[o], fv[o]
    cuts = np.flatnonzero(np.r_[True, fr[1:] != fr[:-1], True]) if len(fr) else np.zeros(0, dtype=np.intp)
    for lo, hi in itertools.pairwise(cuts):
        i = int(fr[lo])
        pairs = [(net.targets[k], float(w)) for k, w in zip(fc[lo:hi], fv[lo:hi], strict=True)]
        desc = ", ".join(f"{t} ({w:+.3g})" for t, w in pairs)
        neg = " with negative weight" if any(w < 0 for _, w in pairs) else ""
        warnings_.append(
            f"edges: follower {net.followers[i]} (subgroup {net.follower_group[i]}) tracks targets of another "
            f"subgroup{neg}: {desc}; the upstream followers do not agree on one reference"
        )
    return SteadyState(S_csr=S, warnings=tuple(warnings_))
