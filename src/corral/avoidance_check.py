"""What ``corral check`` says about avoidance: references through obstacles, and what the filter promises.

:func:`avoidance_check` evaluates every follower's reference ``h_i + (S
x_E)_i`` over the run (:func:`corral.references.reference_path` at
:func:`corral.references.instants`) and finds each reference that passes
through an obstacle, i.e. comes closer to it than the robot's radius plus the
``[safety]`` margin: there the robot cannot sit in its slot, so it must leave
the formation and rejoin it later.  It then says what the configured
``[safety]`` method can and cannot promise, and warns when obstacles are
present but nothing avoids them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .obstacles import distance
from .references import instants, reference_path

if TYPE_CHECKING:
    from .problem import Problem

#: Most crossings listed one a line (the rest are counted).
LISTED = 10


def crossings(pb: Problem) -> list[dict[str, Any]]:
    """Every (follower, obstacle) whose reference passes through the obstacle, by first time.

    Parameters
    ----------
    pb : Problem
        An assembled problem with a steady state.

    Returns
    -------
    list of dict
        ``{"follower", "obstacle", "time", "until", "depth"}``: the first and the
        last instant at which the reference lies within the robot's radius plus
        ``margin`` of the obstacle's surface (s), and how far inside that it
        comes (m); sorted by ``time``.
    """
    if pb.steady is None or not pb.obstacles:
        return []
    ts = instants(pb)
    pos, _, _ = reference_path(pb, ts)  # (M, N, 2)
    clear = np.asarray(pb.robots.radius)[:, None] + pb.safety.margin
    out = []
    for ob in pb.obstacles:
        inside = distance(ob, pos) - clear  # (M, N)
        for i in np.flatnonzero((inside < 0).any(axis=1)):
            hit = np.flatnonzero(inside[i] < 0)
            out.append(
                {
                    "follower": pb.network.followers[int(i)],
                    "obstacle": ob.id,
                    "time": float(ts[hit[0]]),
                    "until": float(ts[hit[-1]]),
                    "depth": float(-inside[i].min()),
                }
            )
    return sorted(out, key=lambda c: (c["time"], c["follower"]))


def promises(pb: Problem) -> list[str]:
    """What the ``[safety]`` method can and cannot promise, one line each."""
    s = pb.safety
    if s.method == "cbf":
        return [
            f"cbf keeps every robot's body at least margin {s.margin:g} m from the obstacles and from the other "
            f"robots it senses within range {s.range:g} m, at every control step whose QP is feasible (each robot "
            "minimally changes its own input, within its input and speed limits; basis: the exponential barrier "
            "of the head point's double integrator in continuous time, and the tests' campaign at every plant step)",
            "it cannot promise progress: a stuck robot turns right round the obstacles within deadlock_distance "
            f"{s.deadlock_distance:g} m and veers right of robots, but one boxed in on all sides may have to stop "
            "(numerical evidence: 52 of 52 random swaps and escorts recover in the tests, 97 of 100 further seeds "
            "in benchmarks/bench_avoidance_campaign.py); a step whose QP is infeasible is relaxed (the farthest "
            "bodies' constraints give way most, the neighbours take the whole of their pair's deficit at the next "
            "step) and counted (summary: infeasible_steps), with no clearance promised there; the formation "
            "guarantees above hold only while no constraint is active (summary: filter_active_steps)",
        ]
    if s.method == "apf":
        return [
            f"apf adds a repulsion from the obstacles and robots within range {s.range:g} m to each robot's input, "
            "bounded near contact, as the paper suggests: it steers away but promises no clearance (a fast robot "
            "or a crowd can still touch; summary: collisions, min_gap, min_obstacle_gap)",
            "the formation guarantees above hold only while no robot is within range of anything",
        ]
    return []


def avoidance_check(pb: Problem) -> tuple[dict[str, Any], list[str]]:
    """The ``avoidance`` section of ``corral check`` and its warnings.

    Parameters
    ----------
    pb : Problem
        A problem with obstacles or a ``[safety]`` method.

    Returns
    -------
    section : dict
        ``method``, ``margin``, ``range``, ``obstacles`` (ids), ``crossings``
        (:func:`crossings`), ``promises`` (:func:`promises`) and ``lines`` (what
        ``corral check`` prints under ``avoidance``).
    warnings : list of str
        With obstacles and method ``"none"``: that nothing avoids them.
    """
    s = pb.safety
    found = crossings(pb)
    lines = [
        f"method {s.method}, margin {s.margin:g} m, range {s.range:g} m; {len(pb.obstacles)} obstacle(s)"
        + (f": {', '.join(o.id for o in pb.obstacles)}" if 0 < len(pb.obstacles) <= LISTED else "")
    ]
    for c in found[:LISTED]:
        lines.append(
            f"the reference of {c['follower']} passes through obstacle {c['obstacle']} from t = {c['time']:.4g} s "
            f"to {c['until']:.4g} s (up to {c['depth']:.3g} m deep): it must leave its slot there"
        )
    if len(found) > LISTED:
        lines.append(f"... and {len(found) - LISTED} more")
    if pb.obstacles and pb.steady is not None and not found:
        lines.append("no reference passes through an obstacle: the robots can keep their slots")
    lines += promises(pb)
    warnings = []
    if pb.obstacles and s.method == "none":
        warnings.append(
            'safety.method: there are [[obstacles]] but [safety] method = "none": nothing avoids them (the robots '
            'drive through them; summary: collisions); set safety.method = "cbf" or "apf"'
        )
    section = {
        "method": s.method,
        "margin": s.margin,
        "range": s.range,
        "obstacles": [o.id for o in pb.obstacles],
        "crossings": found,
        "promises": promises(pb),
        "lines": lines,
    }
    return section, warnings
