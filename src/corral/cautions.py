"""Every warning about a problem, gathered once: what ``check``, ``run``, ``sweep`` and Python share.

``corral check`` prints the warnings, ``corral run`` prints them and writes them
into ``summary.json``, ``corral sweep`` writes them into every row of
``runs.csv``, and :func:`corral.simulate` puts them into every
:class:`~corral.sim.result.Result`: all from :func:`cautions`, so the four never
disagree.  The sections they come from (the references, the avoidance promises,
the transport notes) are kept with them, for ``check`` to print.

Every warning starts with the scenario field it is about (``controller.c = 0.3 is below ...``,
``edges: ...``), so that a user knows what to change.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import Any

from .avoidance_check import avoidance_check
from .cage import transport_check
from .geometry_check import geometry_section
from .problem import Problem
from .references import check_section

#: A ``[world]`` of more rigid-body sub-steps a control step than this is a warning (a slow run).
SUBSTEPS_WARN = 100
#: The start of the line added for a problem that ``check`` refuses and that ran all the same.
FORCED = "run with --force although check refuses it: "


@dataclass(frozen=True)
class Cautions:
    """What can go wrong with a problem, and the sections of ``check`` that found it.

    Attributes
    ----------
    warnings : tuple of str
        One line each, each starting with the field it is about.
    references : dict or None
        :func:`corral.references.check_section` (None without a design or when an
        assumption fails).
    geometry : dict or None
        :func:`corral.geometry_check.geometry_section` (None without S).
    avoidance : dict or None
        The ``avoidance`` section (:func:`corral.avoidance_check.avoidance_check`),
        with obstacles or a ``[safety]`` method.
    transport : list of str or None
        The transport notes (:func:`corral.cage.transport_check`), with a ``[world]``.
    """

    warnings: tuple[str, ...]
    references: dict[str, Any] | None = None
    geometry: dict[str, Any] | None = None
    avoidance: dict[str, Any] | None = None
    transport: list[str] | None = None


#: Each problem's cautions, by id (the entry goes with the problem).
_known: dict[int, tuple[weakref.ref[Problem], Cautions]] = {}


def cautions(pb: Problem) -> Cautions:
    """The warnings of ``pb`` and the sections they come from, computed once per problem.

    Parameters
    ----------
    pb : Problem
        An assembled problem.

    Returns
    -------
    Cautions
        The problem's own warnings (:attr:`corral.problem.Problem.warnings`), the
        references', the geometry's, the avoidance check's, the transport check's
        and the world's, in that order.

    Examples
    --------
    >>> from corral import assemble, load
    >>> cautions(assemble(load("rendezvous", ["controller.c=0.5"]))).warnings
    ('controller.c = 0.5 is below the proven Theorem 1 bound 2.215: no theorem covers this c',)
    """
    hit = _known.get(id(pb))
    if hit is not None and hit[0]() is pb:
        return hit[1]
    sc = pb.scenario
    warned = list(pb.warnings)
    references = avoidance = transport = None
    if pb.assumptions_hold and pb.design is not None:  # what the robots can follow
        references = check_section(pb)
        warned += references["warnings"] if references else []
    geometry = geometry_section(pb)  # slots, bodies, boxes, cages, walls
    warned += geometry["warnings"] if geometry else []
    if sc.obstacles or sc.safety.method != "none":  # references through obstacles; the filter's promise
        avoidance, more = avoidance_check(pb)
        warned += more
    if sc.world is not None:  # the world, the force budget, hold-back and sigma
        transport, more = transport_check(pb)
        warned += more
        sub = max(1, math.ceil(sc.dt / sc.world.substep - 1e-9))  # as the world splits a plant step
        if sub * sc.hold > SUBSTEPS_WARN:
            warned.append(
                f"world.substep = {sc.world.substep:g} s makes {sub * sc.hold} rigid-body sub-steps a control step "
                f"({sub * sc.steps:.3g} over the run): the run is about {sub} times slower than at substep = dt"
            )
    out = Cautions(tuple(warned), references, geometry, avoidance, transport)
    key = id(pb)
    _known[key] = (weakref.ref(pb, lambda _: _known.pop(key, None)), out)
    return out


def run_warnings(pb: Problem) -> tuple[str, ...]:
    """What a run of ``pb`` warns about: its ``Result.warnings`` and ``summary.json``'s ``warnings``.

    :func:`cautions`' warnings and, for a problem that ``check`` refuses (run with
    ``--force``, or from Python), the line that says so, which makes the summary's
    ``forced`` true.

    Parameters
    ----------
    pb : Problem
        An assembled problem.

    Returns
    -------
    tuple of str
        One line each.
    """
    warned = cautions(pb).warnings
    if pb.refusal is not None:
        warned += (FORCED + pb.refusal,)
    return warned
