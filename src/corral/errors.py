"""Typed exceptions.  Every user-facing failure is one of these, and each renders
as one line that names where the problem is and what is wrong.
"""

from __future__ import annotations


class CorralError(Exception):
    """Base class of every error corral raises on purpose."""


class ScenarioError(CorralError, ValueError):
    """A scenario file (or an override) is malformed.

    ``source`` is the file (or ``"<override>"``), ``field`` a dotted path such as
    ``followers[R2].pose``.
    """

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {problem}")


class AssumptionError(CorralError, ValueError):
    """A standing assumption of the paper (or a structural rule) does not hold.

    ``assumption`` is ``"1"``, ``"2"``, ``"3"`` or ``"structure"``;
    ``culprits`` names the nodes or subgroups at fault.
    """

    def __init__(self, assumption: str, problem: str, culprits: tuple[str, ...] = ()) -> None:
        self.assumption = assumption
        self.problem = problem
        self.culprits = culprits
        label = f"Assumption {assumption}" if assumption.isdigit() else "graph"
        super().__init__(f"{label}: {problem}")


class FeasibilityError(CorralError, ValueError):
    """A formation violates the feasibility condition, eq. (7)."""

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
    """The closed loop produced a non-finite state."""

    def __init__(self, time: float, robot: str, what: str = "state") -> None:
        self.time = time
        self.robot = robot
        super().__init__(f"non-finite {what} of robot {robot} at t = {time:.6g} s; the run was stopped")
