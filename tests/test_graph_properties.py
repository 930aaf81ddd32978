"""Property-based tests (hypothesis) of the network model, the assumption checks,
the steady state and the gain design, over random valid and invalid graphs.

A random valid graph: p subgroups of 1-4 followers and 1-3 targets each; inside
every subgroup a random spanning structure rooted at a follower that hears a
target (so Assumption 1 holds), extra positive intra-subgroup edges; optionally
zero-sum signed pairs from an upstream subgroup into a downstream one, upstream
meaning earlier in a hidden information-flow order that differs from the file
order (so Assumptions 2 and 3 hold).  Node file orders are shuffled too.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import is_hurwitz, is_pd
from corral.design import Design, design
from corral.errors import AssumptionError
from corral.graph import (
    Edge,
    Network,
    block_permutation,
    build_network,
    check_assumptions,
    steady_state,
    subgroup_order,
)
from corral.model import A, B

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

#: Exact binary fractions, so that signed pairs sum to exactly zero.
EXACT = st.sampled_from([0.25, 0.5, 1.0, 1.5, 2.0, 3.0])
POSITIVE = st.floats(0.1, 3.0, allow_nan=False, allow_infinity=False)


@dataclass
class Graph:
    followers: list[str]
    follower_group: list[str]
    targets: list[str]
    target_group: list[str]
    groups: list[str]  # file order
    flow: list[str]  # information flow order: upstream first
    weights: dict[tuple[str, str], float]  # (source, sink) -> weight

    def members(self, g: str) -> list[str]:
        return [f for f, fg in zip(self.followers, self.follower_group, strict=True) if fg == g]

    def targets_of(self, g: str) -> list[str]:
        return [t for t, tg in zip(self.targets, self.target_group, strict=True) if tg == g]

    def group(self, node: str) -> str:
        if node in self.followers:
            return self.follower_group[self.followers.index(node)]
        return self.target_group[self.targets.index(node)]

    def edges(self) -> list[Edge]:
        return [Edge(a, b, w) for (a, b), w in self.weights.items() if w != 0]

    def network(self, extra: tuple[Edge, ...] = ()) -> Network:
        return build_network(
            self.followers,
            self.follower_group,
            self.targets,
            self.target_group,
            self.groups,
            [*self.edges(), *extra],
        )

    def laplacian(self) -> np.ndarray:
        """L = D - W built here, independently of corral.graph."""
        nodes = self.followers + self.targets
        W = np.zeros((len(nodes), len(nodes)))
        for (a, b), w in self.weights.items():
            W[nodes.index(b), nodes.index(a)] += w
        return np.diag(W.sum(axis=1)) - W

    @property
    def signed(self) -> bool:
        return any(w < 0 for w in self.weights.values())


@st.composite
def valid_graphs(draw: st.DrawFn, signed: bool = True, min_groups: int = 1, min_followers: int = 1) -> Graph:
    p = draw(st.integers(min_groups, 3))
    flow = [f"G{i}" for i in range(p)]
    files = draw(st.permutations(flow))
    fmembers = {g: [f"R{g[1:]}{i}" for i in range(draw(st.integers(min_followers, 4)))] for g in flow}
    tmembers = {g: [f"T{g[1:]}{k}" for k in range(draw(st.integers(1, 3)))] for g in flow}
    followers = draw(st.permutations([f for g in flow for f in fmembers[g]]))
    targets = draw(st.permutations([t for g in flow for t in tmembers[g]]))
    weights: dict[tuple[str, str], float] = {}
    for g in flow:
        mem = draw(st.permutations(fmembers[g]))
        tg = tmembers[g]
        for k in draw(st.lists(st.sampled_from(tg), min_size=1, unique=True)):
            weights[(k, mem[0])] = draw(POSITIVE)
        for n in range(1, len(mem)):
            src = draw(st.sampled_from(mem[:n] + tg))
            weights[(src, mem[n])] = draw(POSITIVE)
        for a, b in draw(st.lists(st.tuples(st.sampled_from(mem + tg), st.sampled_from(mem)), max_size=4)):
            if a != b:
                weights[(a, b)] = draw(POSITIVE)
    if signed and p > 1:
        inter: dict[tuple[str, str], float] = defaultdict(float)
        n_pairs = draw(st.integers(0, 4))
        for _ in range(n_pairs):
            down = draw(st.integers(1, p - 1))
            ups = [u for u in range(down) if len(fmembers[flow[u]]) >= 2]
            if not ups:
                continue
            up = flow[draw(st.sampled_from(ups))]
            sink = draw(st.sampled_from(fmembers[flow[down]]))
            j1, j2 = draw(st.lists(st.sampled_from(fmembers[up]), min_size=2, max_size=2, unique=True))
            w = draw(EXACT)
            inter[(j1, sink)] += w
            inter[(j2, sink)] -= w
        weights |= {k: v for k, v in inter.items() if v != 0}
    fgroup = {f: g for g in flow for f in fmembers[g]}
    tgroup = {t: g for g in flow for t in tmembers[g]}
    return Graph(
        followers=list(followers),
        follower_group=[fgroup[f] for f in followers],
        targets=list(targets),
        target_group=[tgroup[t] for t in targets],
        groups=list(files),
        flow=flow,
        weights=weights,
    )


def blocks_in_order(net: Network) -> tuple[tuple[int, ...], ...]:
    return tuple(net.members(g) for g in subgroup_order(net))


def auto_design(net: Network) -> Design:
    """The design with c = "auto", Q = I, R = I and the continuous law."""
    return design(
        np.eye(4),
        np.eye(2),
        np.asarray(net.L1),
        blocks_in_order(net),
        net.target_weights(),
        c=None,
        mu=0.1,
        kappa=0.01,
        law="continuous",
        sigma=0.0,
        labels=net.followers,
    )


def add_weight(g: Graph, src: str, sink: str, w: float) -> None:
    g.weights[(src, sink)] = g.weights.get((src, sink), 0.0) + w


# --------------------------------------------------------------------------- valid graphs


@SETTINGS
@given(valid_graphs())
def test_valid_graphs_satisfy_assumptions(g: Graph) -> None:
    net = g.network()
    np.testing.assert_allclose(net.L, g.laplacian(), atol=1e-12)
    assert all(not errs for errs in check_assumptions(net).values()), check_assumptions(net)


@SETTINGS
@given(valid_graphs())
def test_subgroup_order_respects_information_flow(g: Graph) -> None:
    net = g.network()
    order = subgroup_order(net)
    assert sorted(order) == sorted(g.groups)
    for (a, b), w in g.weights.items():
        if w != 0 and a in g.followers and g.group(a) != g.group(b):
            assert order.index(g.group(a)) < order.index(g.group(b))
    # L1 in that order is block lower-triangular
    perm = list(block_permutation(net))
    assert sorted(perm) == list(range(net.M))
    L1p = net.L1[np.ix_(perm, perm)]
    sizes = [len(net.members(x)) for x in order]
    ends = np.cumsum(sizes)
    for bi, end in enumerate(ends):
        assert np.all(L1p[end - sizes[bi] : end, end:] == 0)


@SETTINGS
@given(valid_graphs())
def test_steady_state_is_row_stochastic(g: Graph) -> None:
    net = g.network()
    L = g.laplacian()
    M = len(g.followers)
    S = np.asarray(steady_state(net).S)
    assert S.shape == (M, len(g.targets))
    np.testing.assert_allclose(S, -np.linalg.solve(L[:M, :M], L[:M, M:]), atol=1e-9)
    np.testing.assert_allclose(S.sum(axis=1), 1.0, atol=1e-9)


@SETTINGS
@given(valid_graphs(signed=False))
def test_steady_state_nonnegative_for_nonnegative_weights(g: Graph) -> None:
    assert not g.signed
    steady = steady_state(g.network())
    S = np.asarray(steady.S)
    assert S.min() >= -1e-12
    np.testing.assert_allclose(S.sum(axis=1), 1.0, atol=1e-9)
    # a follower tracks only its own subgroup's targets
    for i, fg in enumerate(g.follower_group):
        for k, tg in enumerate(g.target_group):
            if tg != fg:
                assert abs(S[i, k]) < 1e-12
    assert not any("another subgroup" in w for w in steady.warnings)


@SETTINGS
@given(valid_graphs())
def test_auto_c_stabilises_every_mode(g: Graph) -> None:
    net = g.network()
    L1 = np.asarray(net.L1)
    d = auto_design(net)
    K = np.asarray(d.K)
    lams = np.linalg.eigvals(L1)
    assert lams.real.min() > 0
    for lam in lams:
        assert is_hurwitz(A.astype(complex) + d.c * lam * (B @ K)), lam
    # the stacked closed loop of eq. (12) as well
    assert is_hurwitz(np.kron(np.eye(net.M), A) + d.c * np.kron(L1, B @ K))

    phi = np.asarray(d.phi.phi)
    assert np.all(phi > 0)
    Phi = np.diag(phi)
    sym = Phi @ L1 + L1.T @ Phi
    assert is_pd(sym)
    t1 = phi.max() / np.linalg.eigvalsh(sym).min()
    margin = 1.0 / (2.0 * lams.real.min())
    assert d.bounds.theorem1 == pytest.approx(t1, rel=1e-8)
    assert d.bounds.margin == pytest.approx(margin, rel=1e-8)
    # c covers the proven bound: Theorem 1 with non-negative weights, else the largest
    # subgroup bound (the cascade), which is never above Theorem 1's
    b = d.bounds
    assert b.signed == g.signed
    assert b.c_star <= margin * (1 + 1e-9) <= t1 * (1 + 1e-8)
    assert b.cascade <= t1 * (1 + 1e-6)
    assert b.proven == (b.cascade if g.signed else b.theorem1)
    assert b.proof == ("cascade" if g.signed else "theorem")
    assert d.c >= b.proven * (1 - 1e-12)
    assert d.c >= margin * (1 - 1e-12)
    # each subgroup bound is that subgroup's own Theorem 1 bound, no worse than its formula
    for grp, sb in zip(subgroup_order(net), b.subgroups, strict=True):
        idx = list(net.members(grp))
        Lkk = L1[np.ix_(idx, idx)]
        one = np.ones(len(idx))
        pk = np.linalg.solve(Lkk.T, one) / np.linalg.solve(Lkk, one)
        assert sb <= pk.max() / np.linalg.eigvalsh(np.diag(pk) @ Lkk + Lkk.T @ np.diag(pk)).min() * (1 + 1e-9)
    if not g.signed:  # never worse than the M-matrix formula
        one = np.ones(net.M)
        pm = np.linalg.solve(L1.T, one) / np.linalg.solve(L1, one)
        assert t1 <= pm.max() / np.linalg.eigvalsh(np.diag(pm) @ L1 + L1.T @ np.diag(pm)).min() * (1 + 1e-9)


# --------------------------------------------------------------------------- invalid graphs


def lost_followers(g: Graph) -> set[str]:
    """Followers with no directed path (positive intra edges) from one that hears a target."""
    lost: set[str] = set()
    for grp in g.groups:
        mem = g.members(grp)
        tg = set(g.targets_of(grp))
        reached = {f for f in mem if any(g.weights.get((t, f), 0) != 0 for t in tg)}
        frontier = list(reached)
        while frontier:
            j = frontier.pop()
            for i in mem:
                if i not in reached and g.weights.get((j, i), 0) > 0:
                    reached.add(i)
                    frontier.append(i)
        lost |= set(mem) - reached
    return lost


@SETTINGS
@given(valid_graphs(min_followers=2), st.data())
def test_follower_without_path_fails_assumption1(g: Graph, data: st.DataObject) -> None:
    grp = data.draw(st.sampled_from(g.groups))
    mem = g.members(grp)
    f = data.draw(st.sampled_from(mem))
    own = set(mem) | set(g.targets_of(grp))
    for key in [k for k in g.weights if k[1] == f and k[0] in own]:
        del g.weights[key]
    others = [x for x in mem if x != f]
    if not any(g.weights.get((t, x), 0) for t in g.targets_of(grp) for x in others):
        g.weights[(g.targets_of(grp)[0], others[0])] = 1.0  # keep the subgroup informed
    lost = lost_followers(g)
    assert f in lost
    res = check_assumptions(g.network())
    assert res["1"], "Assumption 1 should fail"
    named = {c for e in res["1"] for c in e.culprits}
    assert all(e.assumption == "1" for e in res["1"])
    assert named == lost
    assert any(f in str(e) for e in res["1"])
    assert not res["2"] and not res["3"]


def test_subgroup_without_target_fails_assumption1() -> None:
    net = build_network(
        ["R1", "R2"], ["G1", "G2"], ["T1"], ["G1"], ["G1", "G2"], [Edge("T1", "R1", 1.0), Edge("R1", "R2", 1.0)]
    )
    errs = check_assumptions(net)["1"]
    assert errs and errs[0].culprits == ("G2",)
    assert "G2" in str(errs[0])


@SETTINGS
@given(valid_graphs(min_groups=2, min_followers=2), st.data())
def test_back_edge_fails_assumption2(g: Graph, data: st.DataObject) -> None:
    up, down = sorted(data.draw(st.lists(st.integers(0, len(g.flow) - 1), min_size=2, max_size=2, unique=True)))
    ga, gb = g.flow[up], g.flow[down]

    def flows(a: str, b: str) -> bool:  # some follower of b listens to one of a
        return any(w != 0 and s in g.members(a) and t in g.members(b) for (s, t), w in g.weights.items())

    # forward zero-sum pair ga -> gb (unless information already flows there; adding
    # one then could cancel it), then a backward one gb -> ga: a cycle
    for src_grp, dst_grp in ((ga, gb), (gb, ga)):
        if src_grp == ga and flows(ga, gb):
            continue
        sink = data.draw(st.sampled_from(g.members(dst_grp)))
        j1, j2 = data.draw(st.lists(st.sampled_from(g.members(src_grp)), min_size=2, max_size=2, unique=True))
        w = data.draw(EXACT)
        add_weight(g, j1, sink, w)
        add_weight(g, j2, sink, -w)
    assert flows(ga, gb) and flows(gb, ga)
    net = g.network()
    res = check_assumptions(net)
    assert not res["1"] and not res["3"]
    assert len(res["2"]) == 1
    err = res["2"][0]
    assert err.assumption == "2"
    cycle = err.culprits
    assert cycle[0] == cycle[-1] and len(cycle) >= 3
    assert {ga, gb} <= set(cycle)
    for a, b in itertools.pairwise(cycle):  # information flows a -> b: b listens to a
        assert any(
            w != 0 and g.group(s) == a and g.group(t) == b and s in g.followers for (s, t), w in g.weights.items()
        )
    for grp in set(cycle):
        assert grp in str(err)
    with pytest.raises(AssumptionError) as ei:
        subgroup_order(net)
    assert ei.value.assumption == "2"


@SETTINGS
@given(valid_graphs(min_groups=2), st.data())
def test_nonzero_sum_inter_edge_fails_assumption3(g: Graph, data: st.DataObject) -> None:
    up, down = sorted(data.draw(st.lists(st.integers(0, len(g.flow) - 1), min_size=2, max_size=2, unique=True)))
    ga, gb = g.flow[up], g.flow[down]
    sink = data.draw(st.sampled_from(g.members(gb)))
    src = data.draw(st.sampled_from(g.members(ga)))
    w = data.draw(EXACT) * data.draw(st.sampled_from([1.0, -1.0]))
    add_weight(g, src, sink, w)
    # the sum of sink's weights from ga, computed here
    row_sum = sum(x for (s, t), x in g.weights.items() if t == sink and s in g.members(ga))
    assert row_sum == pytest.approx(w)
    res = check_assumptions(g.network())
    assert not res["1"] and not res["2"]
    assert res["3"]
    hits = [e for e in res["3"] if e.culprits == (sink, ga)]
    assert len(hits) == 1
    assert hits[0].assumption == "3"
    assert sink in str(hits[0]) and f"{row_sum:g}" in str(hits[0])


STRUCTURAL = ["self-loop", "into-target", "negative-intra", "foreign-target", "negative-target"]


@SETTINGS
@given(valid_graphs(min_groups=2, min_followers=2), st.sampled_from(STRUCTURAL), st.data())
def test_structural_errors(g: Graph, kind: str, data: st.DataObject) -> None:
    grp = data.draw(st.sampled_from(g.groups))
    other = data.draw(st.sampled_from([x for x in g.groups if x != grp]))
    f1, f2 = data.draw(st.lists(st.sampled_from(g.members(grp)), min_size=2, max_size=2, unique=True))
    t_own = data.draw(st.sampled_from(g.targets_of(grp)))
    t_other = data.draw(st.sampled_from(g.targets_of(other)))
    w = data.draw(EXACT)
    bad = {
        "self-loop": Edge(f1, f1, w),
        "into-target": Edge(data.draw(st.sampled_from([f1, t_other])), t_own, w),
        "negative-intra": Edge(f2, f1, -w),
        "foreign-target": Edge(t_other, f1, w),
        "negative-target": Edge(t_own, f1, -w),
    }[kind]
    with pytest.raises(AssumptionError) as ei:
        g.network(extra=(bad,))
    err = ei.value
    assert err.assumption == "structure"
    assert f1 in err.culprits or t_own in err.culprits
    assert str(err).startswith("graph: ")


def test_negative_inter_subgroup_follower_edge_is_structurally_allowed() -> None:
    net = build_network(
        ["R1", "R2", "R3"],
        ["G1", "G1", "G2"],
        ["T1", "T2"],
        ["G1", "G2"],
        ["G1", "G2"],
        [Edge("T1", "R1", 1), Edge("T1", "R2", 1), Edge("T2", "R3", 1), Edge("R1", "R3", 1), Edge("R2", "R3", -1)],
    )
    assert all(not v for v in check_assumptions(net).values())


def test_auto_c_stabilises_complex_modes() -> None:
    """A directed ring inside a subgroup gives L1 complex eigenvalues; the chosen c
    must stabilise A + c lambda B K for each of them (complex arithmetic)."""
    fs = ["R1", "R2", "R3", "R4"]
    edges = [Edge("T1", "R1", 0.2), Edge("R1", "R2", 3), Edge("R2", "R3", 3), Edge("R3", "R4", 3), Edge("R4", "R1", 3)]
    net = build_network(fs, ["G1"] * 4, ["T1"], ["G1"], ["G1"], edges)
    lams = np.linalg.eigvals(net.L1)
    assert np.abs(lams.imag).max() > 1.0
    d = auto_design(net)
    for lam in lams:
        assert is_hurwitz(A.astype(complex) + d.c * lam * (B @ np.asarray(d.K)))


def test_typo_steady_state_uses_S_not_eq20() -> None:
    """The paper's (20) says every follower of a subgroup tracks sum_k b_k x_k / sum b.
    That holds only when the well-informed followers see all targets proportionally;
    in general the reference is S = -L1^-1 L2 (eq. 19), and the check warns."""
    fs, groups = ["R1", "R2"], ["G1", "G1"]
    # R1 hears T1, R2 hears T2 and R1: b = (1, 1), so (20) would give [0.5, 0.5] for both
    net = build_network(
        fs, groups, ["T1", "T2"], ["G1", "G1"], ["G1"], [Edge("T1", "R1", 1), Edge("T2", "R2", 1), Edge("R1", "R2", 1)]
    )
    eq20 = np.array([[0.5, 0.5], [0.5, 0.5]])
    # by hand: z1 = x1; 2 z2 = x2 + z1
    expected = np.array([[1.0, 0.0], [0.5, 0.5]])
    st_ = steady_state(net)
    np.testing.assert_allclose(st_.S, expected, atol=1e-12)
    assert not np.allclose(st_.S, eq20)
    assert any("distorted" in w for w in st_.warnings)
    # R1 hears both targets equally and R2 follows R1: S agrees with (20), no warning
    net = build_network(
        fs, groups, ["T1", "T2"], ["G1", "G1"], ["G1"], [Edge("T1", "R1", 1), Edge("T2", "R1", 1), Edge("R1", "R2", 1)]
    )
    st_ = steady_state(net)
    np.testing.assert_allclose(st_.S, eq20, atol=1e-12)
    assert st_.warnings == ()
