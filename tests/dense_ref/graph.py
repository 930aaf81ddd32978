"""The dense reference: corral.graph as it was before sparse assembly (commit c39ba47),
frozen, so that the sparse implementation can be tested (and benchmarked)
against it.  Not maintained: do not edit.

Communication graph, subgroup partition and the paper's Assumptions 1-3.

Nodes are followers (robots we control, file order) then targets (file order).
``W[i, j]`` is the weight of edge j -> i (i listens to j); ``L = D - W``;
``L1 = L[:M, :M]``, ``L2 = L[:M, M:]`` (gcc-math.md section 1).

Everything here is pure: :func:`build_network` returns a frozen :class:`Network`,
:func:`check_assumptions` returns the typed errors it finds (empty when all hold).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from corral._arrays import Array, frozen
from corral.errors import AssumptionError

#: Relative tolerance for "zero row sum" and "rows of S agree".
ZERO_TOL = 1e-9


@dataclass(frozen=True)
class Edge:
    """Directed edge ``source -> sink``: ``sink`` listens to ``source`` with ``weight``."""

    source: str
    sink: str
    weight: float


@dataclass(frozen=True)
class Network:
    """Weighted digraph over followers and targets with a subgroup partition.

    followers : ids, file order (M); targets : ids, file order (N - M);
    follower_group : subgroup id of each follower; target_group : subgroup id of
    each target; groups : subgroup ids in file order.
    W : (N, N); L : (N, N); L1 : (M, M); L2 : (M, N - M).
    """

    followers: tuple[str, ...]
    targets: tuple[str, ...]
    groups: tuple[str, ...]
    follower_group: tuple[str, ...]
    target_group: tuple[str, ...]
    edges: tuple[Edge, ...]
    W: Array = field(repr=False)
    L: Array = field(repr=False)

    @property
    def M(self) -> int:
        return len(self.followers)

    @property
    def n_targets(self) -> int:
        return len(self.targets)

    @property
    def nodes(self) -> tuple[str, ...]:
        return self.followers + self.targets

    @property
    def L1(self) -> Array:
        return self.L[: self.M, : self.M]

    @property
    def L2(self) -> Array:
        return self.L[: self.M, self.M :]

    def members(self, group: str) -> tuple[int, ...]:
        """Follower indices (into ``followers``) of ``group``."""
        return tuple(i for i, g in enumerate(self.follower_group) if g == group)

    def target_weights(self) -> Array:
        """``sum_k w_ik`` for every follower: (M,)."""
        return np.asarray(self.W[: self.M, self.M :].sum(axis=1))


def build_network(
    followers: Sequence[str],
    follower_group: Sequence[str],
    targets: Sequence[str],
    target_group: Sequence[str],
    groups: Sequence[str],
    edges: Sequence[Edge],
) -> Network:
    """Assemble W and L.  Structural rules are checked here and raise
    :class:`AssumptionError` (``assumption="structure"``): unknown nodes, self-loops,
    edges into a target, a follower listening to another subgroup's target, and
    negative weights anywhere but on follower edges between subgroups."""
    nodes = tuple(followers) + tuple(targets)
    idx = {n: i for i, n in enumerate(nodes)}
    M = len(followers)
    group_of = dict(zip(followers, follower_group, strict=True)) | dict(zip(targets, target_group, strict=True))
    parts: dict[tuple[int, int], list[float]] = {}
    for e in edges:
        for end in (e.source, e.sink):
            if end not in idx:
                raise AssumptionError("structure", f"edge {e.source} -> {e.sink}: unknown node {end}", (end,))
        if e.source == e.sink:
            raise AssumptionError("structure", f"self-loop on {e.sink}", (e.sink,))
        if idx[e.sink] >= M:
            raise AssumptionError(
                "structure",
                f"edge {e.source} -> {e.sink} points into target {e.sink}; targets receive nothing",
                (e.sink,),
            )
        inter = group_of[e.source] != group_of[e.sink]
        if idx[e.source] >= M and inter:
            raise AssumptionError(
                "structure",
                f"follower {e.sink} (subgroup {group_of[e.sink]}) listens to target {e.source} "
                f"of subgroup {group_of[e.source]}",
                (e.sink, e.source),
            )
        if e.weight < 0 and not inter:
            raise AssumptionError(
                "structure",
                f"edge {e.source} -> {e.sink} has negative weight {e.weight:g}; negative weights are "
                "allowed only on follower edges between subgroups",
                (e.source, e.sink),
            )
        parts.setdefault((idx[e.sink], idx[e.source]), []).append(e.weight)
    # exactly rounded sums (math.fsum): W and L are the same, bit for bit, whatever
    # the order of the nodes and edges in the file, so the design is too
    W = np.zeros((len(nodes), len(nodes)))
    for (i, j), ws in parts.items():
        W[i, j] = math.fsum(ws)
    rows: dict[int, list[float]] = {}
    for (i, _), ws in parts.items():
        rows.setdefault(i, []).extend(ws)
    D = np.zeros(len(nodes))
    for i, ws in rows.items():
        D[i] = math.fsum(ws)
    L = np.diag(D) - W
    return Network(
        followers=tuple(followers),
        targets=tuple(targets),
        groups=tuple(groups),
        follower_group=tuple(follower_group),
        target_group=tuple(target_group),
        edges=tuple(edges),
        W=frozen(W),
        L=frozen(L),
    )


# --------------------------------------------------------------------------- assumptions


def _quotient(net: Network) -> dict[str, set[str]]:
    """Subgroup quotient graph: ``q[a]`` holds every b != a that some follower of a listens to."""
    q: dict[str, set[str]] = {g: set() for g in net.groups}
    grp = np.array([net.groups.index(g) for g in net.follower_group], dtype=int)
    rows, cols = np.nonzero(net.W[: net.M, : net.M])
    for a, b in {(int(grp[i]), int(grp[j])) for i, j in zip(rows, cols, strict=True) if grp[i] != grp[j]}:
        q[net.groups[a]].add(net.groups[b])
    return q


def find_cycle(net: Network) -> tuple[str, ...] | None:
    """A cycle of subgroups in the quotient graph (information flow order), or None."""
    listens = _quotient(net)
    # flow b -> a when a listens to b
    flow: dict[str, list[str]] = {g: [] for g in net.groups}
    for a, srcs in listens.items():
        for b in srcs:
            flow[b].append(a)
    colour = dict.fromkeys(net.groups, 0)
    stack: list[str] = []

    def visit(g: str) -> tuple[str, ...] | None:
        colour[g] = 1
        stack.append(g)
        for h in sorted(flow[g], key=net.groups.index):
            if colour[h] == 1:
                return (*tuple(stack[stack.index(h) :]), h)
            if colour[h] == 0 and (c := visit(h)) is not None:
                return c
        stack.pop()
        colour[g] = 2
        return None

    for g in net.groups:
        if colour[g] == 0 and (c := visit(g)) is not None:
            return c
    return None


def subgroup_order(net: Network) -> tuple[str, ...]:
    """Topological order of the subgroups (upstream first; ties in file order).

    Derived from the graph, never demanded from the file.  Raises
    :class:`AssumptionError` (Assumption 2) with the cycle when there is none.
    """
    cycle = find_cycle(net)
    if cycle is not None:
        raise AssumptionError(
            "2",
            "the subgroup partition is not acyclic: information flows around the cycle " + " -> ".join(cycle),
            cycle,
        )
    listens = _quotient(net)
    done: list[str] = []
    while len(done) < len(net.groups):
        for g in net.groups:
            if g not in done and listens[g] <= set(done):
                done.append(g)
                break
    return tuple(done)


def block_permutation(net: Network) -> tuple[int, ...]:
    """Follower indices ordered by subgroup order: ``L1[p][:, p]`` is block lower-triangular."""
    order = subgroup_order(net)
    return tuple(i for g in order for i in net.members(g))


def check_assumption1(net: Network) -> list[AssumptionError]:
    errs: list[AssumptionError] = []
    M = net.M
    for g in net.groups:
        tg = [k for k, tgrp in enumerate(net.target_group) if tgrp == g]
        if not tg:
            errs.append(AssumptionError("1", f"subgroup {g} has no target", (g,)))
            continue
        mem = net.members(g)
        informed = {i for i in mem if np.any(net.W[i, M:] != 0)}
        if not informed:
            errs.append(AssumptionError("1", f"no follower of subgroup {g} listens to a target", (g,)))
            continue
        reached = set(informed)
        frontier = list(informed)
        while frontier:
            j = frontier.pop()
            for i in mem:
                if i not in reached and net.W[i, j] > 0:
                    reached.add(i)
                    frontier.append(i)
        lost = [net.followers[i] for i in mem if i not in reached]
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
    """The partially informed followers: ``{follower: (hears, misses)}``, the targets
    of its own subgroup it hears and those it does not, for every follower that
    hears some but not all of them (file order throughout)."""
    M = net.M
    out: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {}
    for i, f in enumerate(net.followers):
        own = [k for k, g in enumerate(net.target_group) if g == net.follower_group[i]]
        hears = tuple(net.targets[k] for k in own if net.W[i, M + k] != 0)
        misses = tuple(net.targets[k] for k in own if net.W[i, M + k] == 0)
        if hears and misses:
            out[f] = (hears, misses)
    return out


def check_assumption1_paper(net: Network) -> list[str]:
    """The paper's Assumption 1, literally: every follower is well-informed (hears
    every target of its subgroup) or uninformed (hears none), and every uninformed
    one has a directed path from a well-informed one.  One message per partially
    informed follower (corral's weaker reading, :func:`check_assumption1`, accepts
    them; the steady state S then says what each follower tracks)."""
    msgs = [
        f"follower {f} hears {', '.join(h)} but not {', '.join(m)} of its subgroup's targets: it is neither "
        "well-informed nor uninformed"
        for f, (h, m) in informed_targets(net).items()
    ]
    return msgs + [str(e) for e in check_assumption1(net)]


def check_assumption2(net: Network) -> list[AssumptionError]:
    try:
        subgroup_order(net)
    except AssumptionError as e:
        return [e]
    return []


def check_assumption3(net: Network) -> list[AssumptionError]:
    errs: list[AssumptionError] = []
    M = net.M
    scale = max(1.0, float(np.abs(net.W).max(initial=0.0)))
    for i in range(M):
        gi = net.follower_group[i]
        for g in net.groups:
            if g == gi:
                continue
            cols = [j for j in net.members(g) if net.W[i, j] != 0]
            if not cols:
                continue
            s = float(net.W[i, cols].sum())
            if abs(s) > ZERO_TOL * scale:
                errs.append(
                    AssumptionError(
                        "3",
                        f"follower {net.followers[i]} (subgroup {gi}) listens to subgroup {g} with weights "
                        f"summing to {s:g}; the block must have zero row sums (use signed weights, e.g. +1 and -1)",
                        (net.followers[i], g),
                    )
                )
    return errs


def check_assumptions(net: Network) -> dict[str, list[AssumptionError]]:
    """All violations, keyed by assumption number; an empty list means it holds."""
    return {"1": check_assumption1(net), "2": check_assumption2(net), "3": check_assumption3(net)}


# --------------------------------------------------------------------------- steady state


@dataclass(frozen=True)
class SteadyState:
    """``S = -L1^-1 L2`` (eq. 19): follower i tracks ``h_i + sum_k S[i, k] x_k``.

    S : (M, N - M), rows follower file order, columns target file order.
    """

    S: Array = field(repr=False)
    warnings: tuple[str, ...]


def singular_cause(net: Network) -> AssumptionError:
    """Why L1 is singular, as the assumption at fault.

    With Assumptions 1 and 2 L1 is block-triangular with nonsingular M-matrix blocks,
    so a singular L1 means a follower no target reaches (Assumption 1) or signed
    weights around a cycle of subgroups (Assumption 2), e.g. two followers whose
    rows of L1 coincide.
    """
    a1 = check_assumption1(net)
    if a1:
        return AssumptionError("1", f"L1 is singular: {a1[0].problem}", a1[0].culprits)
    L1 = np.asarray(net.L1)
    scale = max(1.0, float(np.abs(L1).max(initial=0.0)))
    cycle = find_cycle(net)
    around = f", around the subgroup cycle {' -> '.join(cycle)}," if cycle else ""
    reached = ", although every follower is reached by a target" if cycle else ""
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


def steady_state(net: Network) -> SteadyState:
    """Compute S and the warnings of gcc-math.md section 4.  Needs L1 nonsingular;
    otherwise raises :func:`singular_cause`'s error."""
    try:
        S = -np.linalg.solve(net.L1, net.L2)
    except np.linalg.LinAlgError:
        raise singular_cause(net) from None
    if not np.isfinite(S).all():
        raise AssumptionError("1", "L1 is numerically singular (badly scaled weights)", ())
    warnings: list[str] = []
    for g in net.groups:
        mem = net.members(g)
        if len(mem) > 1:
            rows = S[list(mem)]
            if np.abs(rows - rows[0]).max() > ZERO_TOL:
                warnings.append(
                    f"edges: followers of subgroup {g} ({', '.join(net.followers[i] for i in mem)}) track different "
                    "combinations of targets (their rows of S differ): the formation is distorted"
                )
    for i in range(net.M):
        foreign = [
            (net.targets[k], S[i, k])
            for k in range(net.n_targets)
            if net.target_group[k] != net.follower_group[i] and abs(S[i, k]) > ZERO_TOL
        ]
        if foreign:
            desc = ", ".join(f"{t} ({w:+.3g})" for t, w in foreign)
            neg = " with negative weight" if any(w < 0 for _, w in foreign) else ""
            warnings.append(
                f"edges: follower {net.followers[i]} (subgroup {net.follower_group[i]}) tracks targets of another "
                f"subgroup{neg}: {desc}; the upstream followers do not agree on one reference"
            )
    return SteadyState(S=frozen(S), warnings=tuple(warnings))
