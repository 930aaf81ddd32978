"""Topology helpers: the edges a subgroup's ``topology`` and ``informed`` keys stand for.

A ``[[subgroups]]`` entry may say ``topology = "ring"`` (or another of
:data:`TOPOLOGIES`) with a ``weight`` (default 1) and ``informed = ["R1", ...]``
instead of writing its edges one by one; :func:`subgroup_edges` lists them, and
:func:`~.sections.read_edges` merges them with the file's ``[[edges]]`` (an
explicit edge with the same ends overrides the weight, any other adds).  An edge
``(a, b)`` here means what ``from = a, to = b`` means: ``b`` listens to ``a``.

Over the subgroup's followers ``R1 .. Rn`` in file order:

- ``"ring"``: ``R1 -> R2 -> ... -> Rn -> R1``;
- ``"bidirectional-ring"``: the ring both ways;
- ``"chain"``: ``R1 -> R2 -> ... -> Rn`` (no edge back);
- ``"star"``: ``R1 ->`` every other follower;
- ``"complete"``: every ordered pair.

``informed`` followers each hear every target of the subgroup.  Those edges
come first (in the order ``informed`` lists them, targets in the subgroup's
order), then the topology's; a pair that would appear twice (a ring of two
followers) appears once.  Plain strings in, plain tuples out: no validation
(the reader checks ids) and no mathematics.
"""

from __future__ import annotations

from collections.abc import Sequence

#: The ``topology`` names.
TOPOLOGIES = ("ring", "bidirectional-ring", "complete", "chain", "star")


def topology_pairs(topology: str, followers: Sequence[str]) -> list[tuple[str, str]]:
    """The ``(from, to)`` pairs of one topology over ``followers`` (file order).

    Parameters
    ----------
    topology : str
        One of :data:`TOPOLOGIES`.
    followers : sequence of str
        The subgroup's follower ids, in file order.

    Returns
    -------
    list of (str, str)
        Each pair once, in the order described in the module docstring; none
        for a single follower (no self-loops).

    Raises
    ------
    ValueError
        ``topology`` is not one of :data:`TOPOLOGIES`.

    Examples
    --------
    >>> topology_pairs("ring", ["a", "b", "c"])
    [('a', 'b'), ('b', 'c'), ('c', 'a')]
    >>> topology_pairs("bidirectional-ring", ["a", "b"])
    [('a', 'b'), ('b', 'a')]
    >>> topology_pairs("star", ["a", "b", "c"])
    [('a', 'b'), ('a', 'c')]
    """
    f = list(followers)
    n = len(f)
    if topology == "ring":
        pairs = [(f[i], f[(i + 1) % n]) for i in range(n)]
    elif topology == "bidirectional-ring":
        pairs = [p for i in range(n) for p in ((f[i], f[(i + 1) % n]), (f[(i + 1) % n], f[i]))]
    elif topology == "chain":
        pairs = [(f[i], f[i + 1]) for i in range(n - 1)]
    elif topology == "star":
        pairs = [(f[0], g) for g in f[1:]]
    elif topology == "complete":
        pairs = [(a, b) for a in f for b in f]
    else:
        raise ValueError(f"unknown topology {topology!r}; one of {', '.join(TOPOLOGIES)}")
    return _unique([(a, b) for a, b in pairs if a != b])


def subgroup_edges(
    followers: Sequence[str],
    targets: Sequence[str],
    topology: str | None,
    informed: Sequence[str],
    weight: float,
) -> list[tuple[str, str, float]]:
    """The edges ``(from, to, weight)`` a subgroup's helper keys generate.

    Parameters
    ----------
    followers : sequence of str
        The subgroup's follower ids, in file order.
    targets : sequence of str
        The subgroup's target ids.
    topology : str or None
        One of :data:`TOPOLOGIES`, or None for no follower edges.
    informed : sequence of str
        Followers that each hear every target.
    weight : float
        The weight of every generated edge.

    Returns
    -------
    list of (str, str, float)
        The informed edges first, then the topology's, each pair once.

    Examples
    --------
    >>> subgroup_edges(["a", "b"], ["T"], "chain", ["a"], 2.0)
    [('T', 'a', 2.0), ('a', 'b', 2.0)]
    """
    pairs = [(t, i) for i in informed for t in targets]
    if topology is not None:
        pairs += topology_pairs(topology, followers)
    return [(a, b, weight) for a, b in _unique(pairs)]


def _unique(pairs: list[tuple[str, str]]) -> list[tuple[str, str]]:
    return list(dict.fromkeys(pairs))
