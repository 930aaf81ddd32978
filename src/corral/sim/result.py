"""The result of a run: the resolved scenario, the logged arrays, the
accumulated measures and the metrics.  It stands alone (no live problem or
engine), so :mod:`corral.runs` saves and loads it; plotting lives in
:mod:`corral.viz` and the ``plot_*`` methods only delegate.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .._arrays import Array
from .metrics import convergence_time, enclosed_fraction, formation_error

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..scenario import Scenario

#: Statuses a run ends with.
STATUSES = ("complete", "diverged", "interrupted")


@dataclass(frozen=True)
class Result:
    """Arrays are logged samples (T of them, t = 0 and the last step included).

    arrays : by name; always ``t`` (T,), ``x`` (T, N, 4) linear states, followers
    (file order) then targets, ``ref`` (T, M, 4) references ``h_i + (S x_E)_i``,
    ``u`` (T, M, 2), ``xi`` (T, M, 4), and for the unicycle ``pose`` (T, M, 3)
    robot centres and headings; stages may add channels of their own.  ``u`` is
    the input held at each logged time (zero-order hold), ``xi`` the local error
    at that time.  scenario : the resolved scenario (``controller.c`` the number
    used), so rerunning it reproduces the run.  effort : integral of |u|^2 dt
    over all followers; variation : total variation of u (sum over control
    updates and followers of |u_k - u_{k-1}|).
    """

    scenario: Scenario = field(repr=False)
    arrays: Mapping[str, Array] = field(repr=False)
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
    c: float
    theorem2_bound: float | None = None
    engine: str = "reference"
    #: What ``corral check`` warns about the scenario (mu <= sigma, c below a bound, ...).
    warnings: tuple[str, ...] = ()

    # the standard channels -----------------------------------------------------------
    @property
    def t(self) -> Array:
        return self.arrays["t"]

    @property
    def x(self) -> Array:
        return self.arrays["x"]

    @property
    def ref(self) -> Array:
        return self.arrays["ref"]

    @property
    def u(self) -> Array:
        return self.arrays["u"]

    @property
    def xi(self) -> Array:
        return self.arrays["xi"]

    @property
    def pose(self) -> Array | None:
        return self.arrays.get("pose")

    # names and derived arrays ----------------------------------------------------------
    @property
    def followers(self) -> tuple[str, ...]:
        return tuple(f.id for f in self.scenario.followers)

    @property
    def follower_groups(self) -> tuple[str, ...]:
        return tuple(f.subgroup for f in self.scenario.followers)

    @property
    def targets(self) -> tuple[str, ...]:
        return tuple(t.id for t in self.scenario.targets)

    @property
    def subgroups(self) -> tuple[str, ...]:
        return tuple(g.id for g in self.scenario.subgroups)

    @property
    def partial(self) -> bool:
        return self.status != "complete"

    @property
    def M(self) -> int:
        return len(self.scenario.followers)

    @property
    def x_F(self) -> Array:
        return self.x[:, : self.M]

    @property
    def x_E(self) -> Array:
        return self.x[:, self.M :]

    @property
    def error_norms(self) -> Array:
        """(T, M) formation error |e_i(t)| of every follower (m; inf where it overflows)."""
        with np.errstate(over="ignore", invalid="ignore"):
            return formation_error(self.x_F, self.ref)

    @property
    def max_error(self) -> Array:
        """(T,) max over followers of |e_i(t)| (m)."""
        e = self.error_norms
        return e.max(axis=1) if e.size else np.zeros(len(self.t))

    @property
    def xi_norm(self) -> Array:
        """(T,) |xi_F(t)| (inf where it overflows)."""
        with np.errstate(over="ignore", invalid="ignore"):
            return np.asarray(np.sqrt((self.xi**2).sum(axis=(1, 2))))

    def metrics(self) -> dict[str, Any]:
        """Summary numbers (all on head points; SI units)."""
        tol = self.scenario.tolerance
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
            "engine": self.engine,
            "enclosed_fraction": self.enclosed_fractions(tc),
        }

    def enclosed_fractions(self, since: float | None) -> dict[str, float | None]:
        """Per target, the share of logged time from ``since`` (the convergence
        time) on that the target is inside the convex hull of its subgroup's robots
        (their centres; head points for the double integrator).  None where the
        run never converged or the subgroup has fewer than three robots."""
        if not len(self.t):
            return {tid: None for tid in self.targets}
        where = self.pose[..., :2] if self.pose is not None else self.x_F[..., [0, 2]]
        owner = {tid: g.id for g in self.scenario.subgroups for tid in g.targets}
        out: dict[str, float | None] = {}
        for k, tid in enumerate(self.targets):
            members = [i for i, g in enumerate(self.follower_groups) if g == owner[tid]]
            target = self.x_E[:, k][:, [0, 2]]
            out[tid] = enclosed_fraction(self.t, where[:, members], target, since)
        return out

    def summary(self) -> dict[str, Any]:
        """What ``summary.json`` holds: :meth:`metrics` plus the scenario's name, c and the
        Theorem 2 bound, and for a scenario with boxes the delivery metrics of
        :func:`~corral.sim.transport.transport_summary`."""
        out = self.metrics() | {
            "scenario": self.scenario.name,
            "c": self.c,
            "theorem2_bound": self.theorem2_bound,
            "warnings": list(self.warnings),
            "forced": any(w.startswith("run with --force") for w in self.warnings),
        }
        if self.scenario.boxes:
            from .transport import transport_summary

            out |= transport_summary(self)
        return out

    # plotting delegates ------------------------------------------------------------
    def plot_trajectories(self, ax: Any = None) -> Figure:
        from ..viz.plotting import plot_trajectories

        return plot_trajectories(self, ax=ax)

    def plot_error(self, ax: Any = None) -> Figure:
        from ..viz.plotting import plot_error

        return plot_error(self, ax=ax)
