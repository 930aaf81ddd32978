"""The closed-loop simulator.

One loop, four pluggable pieces (see the README's architecture section):

* the **plant** (:mod:`corral.plants`) advanced by RK4 at ``dt``;
* the **controller**, sampled at ``control_rate`` with zero-order hold, here
  :class:`GroupController` around the shared :class:`~corral.law.ControlLaw`;
* the **targets** (:mod:`corral.targets`), evaluated in closed form;
* the **recorder**, which keeps every ``log_every``-th step (plus the last) so
  memory stays bounded on long runs.

:func:`simulate` never raises for a run that goes wrong: a non-finite state or a
Ctrl-C ends the loop and the :class:`~corral.result.Result` carries what was
computed, with ``status`` saying why it stopped.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import scipy.sparse

from ._arrays import Array
from .errors import SimulationError
from .law import ControlLaw, local_errors
from .metrics import min_pairwise_distance
from .model import wrap_angle
from .plants import Plant, plant_for
from .problem import Problem
from .result import Result

ProgressFn = Callable[[int, int], None]


class Controller(Protocol):
    """Maps what the followers observe at a sampling instant to their inputs."""

    def __call__(self, t: float, x_F: Array, x_E: Array) -> Array:
        """(M, 2) inputs from x_F : (M, 4) follower and x_E : (T, 4) target states."""
        ...


#: From this many followers on, L1 and L2 are applied as sparse matrices.
SPARSE_FROM = 64


@dataclass(frozen=True)
class LocalErrors:
    """``xi_F(t)`` of eq. (11) for the whole team.

    L1, L2 : dense arrays, or scipy sparse matrices for large teams."""

    problem: Problem
    L1: Any
    L2: Any

    @classmethod
    def for_problem(cls, pb: Problem) -> LocalErrors:
        L1: Any = pb.network.L1
        L2: Any = pb.network.L2
        if pb.network.M >= SPARSE_FROM:
            L1, L2 = scipy.sparse.csr_array(L1), scipy.sparse.csr_array(L2)
        return cls(pb, L1, L2)

    def __call__(self, t: float, x_F: Array, x_E: Array) -> Array:
        """(M, 4) local errors."""
        return local_errors(self.L1, self.L2, x_F - self.problem.formation.h(t), x_E)


@dataclass(frozen=True)
class GroupController:
    """All followers' law evaluated at once: ``xi_F`` (eq. 11), then
    ``u = c K xi + gamma - mu f(xi)``.  A safety filter or a networked version
    wraps or replaces this object; the law itself is shared."""

    errors: LocalErrors
    law: ControlLaw

    @classmethod
    def for_problem(cls, pb: Problem, law: str | None = None) -> GroupController:
        return cls(LocalErrors.for_problem(pb), ControlLaw.from_design(pb.require(), law))

    def __call__(self, t: float, x_F: Array, x_E: Array) -> Array:
        return self.law(self.errors(t, x_F, x_E), self.errors.problem.formation.gamma(t))


class Recorder:
    """Preallocated logs of every ``every``-th step and of the final step."""

    def __init__(self, steps: int, every: int, M: int, n_targets: int, pose: bool) -> None:
        self.steps, self.every = steps, every
        n = steps // every + 1 + (steps % every != 0)
        N = M + n_targets
        self.t = np.zeros(n)
        self.x = np.zeros((n, N, 4))
        self.ref = np.zeros((n, M, 4))
        self.u = np.zeros((n, M, 2))
        self.xi = np.zeros((n, M, 4))
        self.pose = np.zeros((n, M, 3)) if pose else None
        self.count = 0

    def wants(self, k: int) -> bool:
        return k % self.every == 0 or k == self.steps

    def record(
        self, k: int, t: float, x_F: Array, x_E: Array, ref: Array, u: Array, xi: Array, pose: Array | None
    ) -> None:
        i = -(-k // self.every)  # ceil: the final step takes the slot after the last multiple
        self.t[i] = t
        M = len(x_F)
        self.x[i, :M] = x_F
        self.x[i, M:] = x_E
        self.ref[i] = ref
        self.u[i] = u
        self.xi[i] = xi
        if self.pose is not None and pose is not None:
            self.pose[i, :, :2] = pose[:, :2]
            self.pose[i, :, 2] = wrap_angle(pose[:, 2])
        self.count = i + 1


def simulate(
    pb: Problem,
    *,
    plant: Plant | None = None,
    controller: Controller | None = None,
    law: str | None = None,
    progress: ProgressFn | None = None,
) -> Result:
    """Run the closed loop of ``pb`` for its duration.

    plant : defaults to the scenario's dynamics; controller : defaults to
    :class:`GroupController` with the scenario's law (or ``law``).
    Returns a :class:`Result`; ``status`` is ``"complete"``, ``"diverged"`` or
    ``"interrupted"`` (KeyboardInterrupt), with the arrays up to that point.
    """
    sc = pb.scenario
    plant = plant_for(pb) if plant is None else plant
    ctrl = GroupController.for_problem(pb, law) if controller is None else controller
    law_name = ctrl.law.law if isinstance(ctrl, GroupController) else law or sc.controller.law
    observe = ctrl.errors if isinstance(ctrl, GroupController) else LocalErrors.for_problem(pb)
    steps, hold, dt = sc.steps, sc.hold, sc.dt
    M, names = pb.network.M, pb.network.followers
    s = plant.initial_state(pb)
    rec = Recorder(steps, sc.log_every, M, pb.network.n_targets, plant.pose(s) is not None)
    u = np.zeros((M, 2))
    effort = 0.0
    variation = 0.0
    saturated = 0
    min_dist = min_pairwise_distance(plant.centres(s))
    status, error = "complete", None
    k = 0
    t = 0.0
    every = max(1, steps // 200)
    start = time.perf_counter()
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # divergence is reported, not warned
        try:
            if progress is not None:
                progress(0, steps)
            for k in range(steps + 1):
                t = k * dt
                update = k % hold == 0 and k < steps  # sample, then hold over the control period
                log = rec.wants(k)
                if update or log:
                    x_F, x_E = plant.head(s), pb.targets.states(t)
                if update:
                    u_new = ctrl(t, x_F, x_E)
                    if k > 0:
                        variation += float(np.sqrt(((u_new - u) ** 2).sum(axis=1)).sum())
                    u = u_new
                if log:  # xi as it is now, u as it is held now
                    rec.record(k, t, x_F, x_E, pb.reference(t, x_E), u, observe(t, x_F, x_E), plant.pose(s))
                if update and not (finite_u := np.isfinite(u).all(axis=1)).all():
                    raise SimulationError(t, names[int(np.flatnonzero(~finite_u)[0])], "control input")
                if k == steps:
                    break
                s, sat = plant.step(s, u, dt)
                saturated += int(sat)
                effort += float((u * u).sum()) * dt
                finite = np.isfinite(s).all(axis=1)
                if not finite.all():
                    raise SimulationError(t + dt, names[int(np.flatnonzero(~finite)[0])])
                min_dist = min(min_dist, min_pairwise_distance(plant.centres(s)))
                if progress is not None and k % every == 0:
                    progress(k, steps)
        except SimulationError as e:
            status, error = "diverged", str(e)
        except KeyboardInterrupt:
            status, error = "interrupted", f"interrupted at t = {t:.6g} s"
    wall = time.perf_counter() - start
    if progress is not None and status == "complete":
        progress(steps, steps)
    n = rec.count
    return Result(
        problem=pb,
        t=rec.t[:n].copy(),
        x=rec.x[:n].copy(),
        ref=rec.ref[:n].copy(),
        u=rec.u[:n].copy(),
        xi=rec.xi[:n].copy(),
        pose=None if rec.pose is None else rec.pose[:n].copy(),
        law=law_name,
        dynamics=plant.name,
        steps=k,
        status=status,
        error=error,
        wall_time_s=wall,
        effort=effort,
        variation=variation,
        saturated_steps=saturated,
        min_distance=min_dist,
    )
