"""The dense path as it was before sparse assembly (``graph.py`` and ``design.py``
of commit c39ba47, frozen), and helpers that run it on a network the way
:func:`corral.problem.assemble` did, so that tests and benchmarks compare the
sparse implementation with it on the same input."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

import corral.graph

from . import design, graph

__all__ = ["dense_design", "dense_network", "design", "graph"]


def dense_network(net: corral.graph.Network) -> graph.Network:
    """The dense reference's network for the same nodes, subgroups and edges."""
    return graph.build_network(
        net.followers,
        net.follower_group,
        net.targets,
        net.target_group,
        net.groups,
        [graph.Edge(e.source, e.sink, e.weight) for e in net.edges],
    )


def dense_design(
    dnet: graph.Network,
    *,
    Q: Any = None,
    R: Any = None,
    c: float | None = None,
    mu: float = 0.1,
    kappa: float = 0.01,
    law: str = "continuous",
    sigma: float = 0.0,
    period: float = 0.02,
    order: Sequence[str] | None = None,
) -> design.Design:
    """The old assembly's design call (followers sorted by id, blocks in the subgroup order)."""
    order = graph.subgroup_order(dnet) if order is None else order
    return design.design(
        np.eye(4) if Q is None else Q,
        np.eye(2) if R is None else R,
        dnet.L1,
        tuple(dnet.members(g) for g in order),
        dnet.target_weights(),
        c=c,
        mu=mu,
        kappa=kappa,
        law=law,
        sigma=sigma,
        period=period,
        labels=dnet.followers,
    )
