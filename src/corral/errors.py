"""Typed exceptions.

Every user-facing failure is one of these, and each renders as one line that
names where the problem is and what is wrong.  All derive from
:class:`CorralError`, so ``except CorralError`` catches every deliberate failure
and lets programming errors through.
"""

from __future__ import annotations


class CorralError(Exception):
    """Base class of every error corral raises on purpose."""


class ScenarioError(CorralError, ValueError):
    """A scenario file (or an override) is malformed.

    Parameters
    ----------
    source : str
        The file (or ``"<override>"``).
    field : str
        A dotted path such as ``followers[R2].pose``; empty when the whole file is
        at fault.
    problem : str
        What is wrong, e.g. ``"must be finite, got nan"``.

    Examples
    --------
    >>> str(ScenarioError("a.toml", "followers[R2].pose", "must have 3 entries"))
    'a.toml: followers[R2].pose: must have 3 entries'
    """

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {problem}")


class AssumptionError(CorralError, ValueError):
    """A standing assumption of the paper (or a structural rule) does not hold.

    Parameters
    ----------
    assumption : str
        ``"1"``, ``"2"``, ``"3"`` (the paper's Assumptions) or ``"structure"`` (a
        structural rule of the graph, see :func:`corral.graph.build_network`).
    problem : str
        What does not hold.
    culprits : tuple of str, optional
        The nodes or subgroups at fault.
    """

    def __init__(self, assumption: str, problem: str, culprits: tuple[str, ...] = ()) -> None:
        self.assumption = assumption
        self.problem = problem
        self.culprits = culprits
        label = f"Assumption {assumption}" if assumption.isdigit() else "graph"
        super().__init__(f"{label}: {problem}")


class FeasibilityError(CorralError, ValueError):
    """A formation violates the feasibility condition, eq. (7).

    Parameters
    ----------
    follower : str
        The follower whose formation entry is infeasible.
    time : float
        The first sampled time (s) at which it is.
    residual : float
        The largest gap between the velocity entries and the time derivative of
        the position entries at that time.
    subgroup : str or None, optional
        The follower's subgroup, when known.
    """

    def __init__(self, follower: str, time: float, residual: float, subgroup: str | None = None) -> None:
        self.follower = follower
        self.time = time
        self.residual = residual
        self.subgroup = subgroup
        super().__init__(
            f"formation of follower {follower} is infeasible (eq. 7) at t = {time:.6g} s: "
            f"its velocity entries differ from the time derivative of its position "
            f"entries by {residual:.3g}"
        )


class SimulationError(CorralError, RuntimeError):
    """The closed loop produced a non-finite state.

    Parameters
    ----------
    time : float
        Simulated time (s) at which it was found.
    robot : str
        The robot whose state is not finite.
    what : str, optional
        Which quantity, ``"state"`` by default.
    """

    def __init__(self, time: float, robot: str, what: str = "state") -> None:
        self.time = time
        self.robot = robot
        super().__init__(f"non-finite {what} of robot {robot} at t = {time:.6g} s; the run was stopped")
