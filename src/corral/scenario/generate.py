"""Generated scenarios: a ``[swarm]`` table becomes the lists it describes.

The targets, subgroups, followers and edges are generated before validation.

:func:`expand` runs first in :func:`~.sections.from_dict`, on the raw data (after
``--set`` overrides, so ``--set swarm.size=20`` works), and adds the generated
lists; the ordinary readers then validate them like any file's.  A scenario
read from a ``[swarm]`` keeps its :class:`~.spec.SwarmSpec` in
``Scenario.swarm``, and its writers write the ``[swarm]`` table instead of the
lists (a dumped swarm of 10^5 followers stays a few lines long; reading it back
generates the same lists, so the round trip holds).

The generated team (``n = size`` followers per subgroup, ``S = subgroups``):

- targets ``T1..TS``, static, on a square grid of ``ceil(sqrt(S))`` columns
  ``spacing`` m apart, the first at ``(spacing / 2, spacing / 2)``;
- subgroups ``G1..GS``, subgroup ``Gk`` owning target ``Tk``, with a circle
  formation of ``radius`` turning at ``angular_speed``;
- followers ``R1..R(S n)`` in subgroup order; follower j of a subgroup starts
  on a circle of ``start_radius`` around the subgroup's target at its slot's
  phase ``2 pi j / n``, facing along the circle in the formation's sense;
- edges: ``Tk -> `` the subgroup's first follower (weight 1), a directed ring
  ``j -> j + 1`` (mod n, weight 1) inside each subgroup, and from each subgroup
  to the next the zero-sum pair first follower ``+link_weight``, second
  follower ``-link_weight`` into the next subgroup's first follower
  (Assumption 3; the two agree in steady state, so the coupling vanishes there).

Importing this module imports no mathematics (plain floats from :mod:`math`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from .fields import Bad, Table, number, positive, positive_integer
from .spec import SUBGROUP_MAX, SwarmSpec

#: The lists a ``[swarm]`` generates (a file with a swarm must leave them out).
GENERATED = ("targets", "subgroups", "followers", "edges")
#: Largest generated team (followers).
MAX_FOLLOWERS = 10**6
#: Largest length, angular speed or weight of a swarm, and smallest length or
#: weight (SI units; the limits of any coordinate or size of a scenario).
LARGEST, SMALLEST = 1e6, 1e-9


def length(v: Any, _: str = "") -> float:
    """A positive length or weight, between :data:`SMALLEST` and :data:`LARGEST`."""
    x = positive(v)
    if not SMALLEST <= x <= LARGEST:
        raise Bad(f"must be between 1e-9 and 1e6 (SI units), got {x:g}")
    return x


def rate(v: Any, _: str = "") -> float:
    """A number within +-:data:`LARGEST` (an angular speed)."""
    x = number(v)
    if abs(x) > LARGEST:
        raise Bad(f"must be between -1e6 and 1e6 (SI units), got {x:g}")
    return x


def read_swarm(t: Table) -> SwarmSpec:
    """The ``[swarm]`` table, validated."""
    d = SwarmSpec()
    subgroups = t.get("subgroups", positive_integer, d.subgroups)
    size = t.get("size", positive_integer, d.size)
    spacing = t.get("spacing", length, d.spacing)
    radius = t.get("radius", length, d.radius)
    angular_speed = t.get("angular_speed", rate, d.angular_speed)
    start_radius = t.get("start_radius", length, d.start_radius)
    link_weight = t.get("link_weight", length, d.link_weight)
    if not 1e-6 <= link_weight <= 1e6:  # the generated edges must pass the edge-weight limits
        t.fail("link_weight", f"must be between 1e-6 and 1e6 (an edge weight), got {link_weight:g}")
    t.done()
    if subgroups > 1 and size < 2:
        t.fail("size", f"must be at least 2 with {subgroups} subgroups (each link to the next is a zero-sum pair)")
    if size > SUBGROUP_MAX:  # refused before any list is generated (and long before the design's dense blocks)
        t.fail(
            "size",
            f"{size} followers in a subgroup; at most {SUBGROUP_MAX} per subgroup (the design computes each "
            "subgroup's block of L1 densely): raise subgroups instead",
        )
    if subgroups * size > MAX_FOLLOWERS:
        t.fail(
            "subgroups", f"{subgroups} subgroups of {size} make {subgroups * size} followers; at most {MAX_FOLLOWERS}"
        )
    if spacing <= 2 * max(radius, start_radius):
        t.fail(
            "spacing",
            f"must exceed twice the larger of radius and start_radius ({2 * max(radius, start_radius):g} m) "
            f"so that the subgroups keep apart, got {spacing:g}",
        )
    return SwarmSpec(subgroups, size, spacing, radius, angular_speed, start_radius, link_weight)


def swarm_dict(spec: SwarmSpec) -> dict[str, Any]:
    """The ``[swarm]`` table of a spec, every key written out."""
    return {
        "subgroups": spec.subgroups,
        "size": spec.size,
        "spacing": spec.spacing,
        "radius": spec.radius,
        "angular_speed": spec.angular_speed,
        "start_radius": spec.start_radius,
        "link_weight": spec.link_weight,
    }


def swarm_lists(spec: SwarmSpec) -> dict[str, list[dict[str, Any]]]:
    """The raw ``targets``, ``subgroups``, ``followers`` and ``edges`` of a swarm.

    As a file would hold them (see the module docstring for the layout).

    Parameters
    ----------
    spec : SwarmSpec
        The validated ``[swarm]`` table.

    Returns
    -------
    dict of str to list of dict
        The four lists, keyed by their table names.
    """
    n, cols = spec.size, math.ceil(math.sqrt(spec.subgroups))
    turn = math.pi / 2 if spec.angular_speed >= 0 else -math.pi / 2
    formation = {"shape": "circle", "radius": spec.radius, "angular_speed": spec.angular_speed}
    targets, subgroups, followers, edges = [], [], [], []
    for k in range(spec.subgroups):
        tid, gid = f"T{k + 1}", f"G{k + 1}"
        cx, cy = (k % cols + 0.5) * spec.spacing, (k // cols + 0.5) * spec.spacing
        targets.append({"id": tid, "position": [cx, cy]})
        subgroups.append({"id": gid, "targets": [tid], "formation": dict(formation)})
        ids = [f"R{k * n + j + 1}" for j in range(n)]
        for j, fid in enumerate(ids):
            phase = 2.0 * math.pi * j / n
            x, y = cx + spec.start_radius * math.cos(phase), cy + spec.start_radius * math.sin(phase)
            followers.append({"id": fid, "subgroup": gid, "pose": [x, y, phase + turn]})
        edges.append({"from": tid, "to": ids[0], "weight": 1.0})
        if n > 1:
            edges += [{"from": ids[j], "to": ids[(j + 1) % n], "weight": 1.0} for j in range(n)]
        if k > 0:
            up = [f"R{(k - 1) * n + 1}", f"R{(k - 1) * n + 2}"]
            edges.append({"from": up[0], "to": ids[0], "weight": spec.link_weight})
            edges.append({"from": up[1], "to": ids[0], "weight": -spec.link_weight})
    return {"targets": targets, "subgroups": subgroups, "followers": followers, "edges": edges}


def expand(data: Mapping[str, Any], source: str) -> Mapping[str, Any]:
    """``data`` with the lists its ``[swarm]`` generates (``data`` itself when it has none).

    Parameters
    ----------
    data : Mapping
        The raw scenario data (after overrides).
    source : str
        The file, for messages.

    Returns
    -------
    Mapping
        A new mapping with the generated lists added.

    Raises
    ------
    ScenarioError
        The ``[swarm]`` table is invalid, or the file has both a swarm and one of
        the lists it generates.
    """
    if not isinstance(data, Mapping) or "swarm" not in data:
        return data
    t = Table(data["swarm"], source, "swarm")
    present = [k for k in GENERATED if k in data]
    if present:
        what = f"{', '.join(GENERATED[:-1])} and {GENERATED[-1]}"
        t.fail("", f"generates the {what}: leave [[{present[0]}]] out of a scenario with a [swarm]")
    return {**data, **swarm_lists(read_swarm(t))}
