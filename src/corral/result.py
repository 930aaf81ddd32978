"""The result of a run: logged arrays, accumulated measures and the metrics.

Plotting lives in :mod:`corral.plotting`; the ``plot_*`` methods only delegate.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .metrics import convergence_time, formation_error

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .problem import Problem

from ._arrays import Array


@dataclass(frozen=True)
class Result:
    """Arrays are logged samples (T of them, t = 0 and the last step included).

    t : (T,); x : (T, N, 4) linear states, followers (file order) then targets;
    ref : (T, M, 4) references ``h_i + (S x_E)_i``; u : (T, M, 2); xi : (T, M, 4);
    pose : (T, M, 3) robot centres and headings, unicycle only.  ``u`` and ``xi``
    are the values the controller holds at each logged time (zero-order hold).
    effort : integral of |u|^2 dt over all followers; variation : total
    variation of u (sum over control updates and followers of |u_k - u_{k-1}|).
    """

    problem: Problem = field(repr=False)
    t: Array = field(repr=False)
    x: Array = field(repr=False)
    ref: Array = field(repr=False)
    u: Array = field(repr=False)
    xi: Array = field(repr=False)
    pose: Array | None = field(repr=False)
    law: str
    dynamics: str
    steps: int
    status: str
    error: str | None
    wall_time_s: float
    effort: float
    variation: float
    saturated_steps: int
    min_distance: float

    @property
    def partial(self) -> bool:
        return self.status != "complete"

    @property
    def M(self) -> int:
        return int(self.ref.shape[1])

    @property
    def x_F(self) -> Array:
        return self.x[:, : self.M]

    @property
    def x_E(self) -> Array:
        return self.x[:, self.M :]

    @property
    def error_norms(self) -> Array:
        """(T, M) formation error |e_i(t)| of every follower (m)."""
        return formation_error(self.x_F, self.ref)

    @property
    def max_error(self) -> Array:
        """(T,) max over followers of |e_i(t)| (m)."""
        e = self.error_norms
        return e.max(axis=1) if e.size else np.zeros(len(self.t))

    @property
    def xi_norm(self) -> Array:
        """(T,) |xi_F(t)|."""
        return np.asarray(np.sqrt((self.xi**2).sum(axis=(1, 2))))

    def metrics(self) -> dict[str, Any]:
        """Summary numbers (all on head points; SI units)."""
        sc = self.problem.scenario
        tol = sc.tolerance
        me = self.max_error
        tc = convergence_time(self.t, me, tol) if len(self.t) else None
        after = me[self.t >= tc] if tc is not None else None
        simulated = float(self.t[-1]) if len(self.t) else 0.0
        return {
            "status": self.status,
            "partial": self.partial,
            "error": self.error,
            "law": self.law,
            "dynamics": self.dynamics,
            "steps": self.steps,
            "simulated_time": simulated,
            "final_error": float(me[-1]) if len(me) else None,
            "tolerance": tol,
            "convergence_time": tc,
            "max_error_after_convergence": float(after.max()) if after is not None and after.size else None,
            "xi_norm_final": float(self.xi_norm[-1]) if len(self.t) else None,
            "min_distance": self.min_distance,
            "control_effort": self.effort,
            "chattering": self.variation / simulated if simulated > 0 else 0.0,
            "saturated_steps": self.saturated_steps,
            "wall_time_s": self.wall_time_s,
        }

    # plotting delegates ------------------------------------------------------------
    def plot_trajectories(self, ax: Any = None) -> Figure:
        from .plotting import plot_trajectories

        return plot_trajectories(self, ax=ax)

    def plot_error(self, ax: Any = None) -> Figure:
        from .plotting import plot_error

        return plot_error(self, ax=ax)
