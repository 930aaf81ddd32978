"""The GCC stages of the loop, built from an assembled problem: the observer
(formation and local errors, eq. 11), the group controller (the shared
:class:`~corral.law.ControlLaw` over all rows), the closed-form target source
and the reference probe that the recorder logs."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._arrays import Array, Mask
from ..formation import TeamFormation
from ..formation import gamma as feed_forward
from ..law import ControlLaw, formation_state, local_errors
from ..problem import Problem
from ..targets import TargetSet
from .stages import Observation, Sensed

#: From this many followers on, L1 and L2 are applied as sparse matrices.
SPARSE_FROM = 64


def laplacian_blocks(pb: Problem) -> tuple[Any, Any]:
    """``(L1, L2)`` of the problem, dense for small teams and sparse (CSR) from ``SPARSE_FROM`` on."""
    if pb.network.M >= SPARSE_FROM:
        return pb.network.L1_csr, pb.network.L2_csr
    return pb.network.L1, pb.network.L2


@dataclass(frozen=True)
class GroupObserver:
    """Every follower's view at once: the formation at t and the local errors."""

    L1: Any
    L2: Any
    formation: TeamFormation
    radii: Array

    @classmethod
    def for_problem(cls, pb: Problem) -> GroupObserver:
        L1, L2 = laplacian_blocks(pb)
        return cls(L1, L2, pb.formation, pb.robots.radius)

    def __call__(self, t: float, sensed: Sensed, targets: Array) -> Observation:
        h, hdot = self.formation.h(t), self.formation.hdot(t)
        xi = local_errors(self.L1, self.L2, formation_state(sensed.heads, h), targets)
        return Observation(
            t=t,
            heads=sensed.heads,
            targets=targets,
            centres=sensed.centres,
            radii=self.radii,
            pose=sensed.pose,
            h=h,
            gamma=feed_forward(h, hdot),
            xi=xi,
            extra=sensed.extra,
        )


@dataclass(frozen=True)
class GroupController:
    """All followers' law at once: ``u = c K xi + gamma - mu f(xi)`` on the
    observation's local errors.  A safety filter wraps its output; a per-robot
    agent calls the same :class:`ControlLaw` on its own row."""

    control_law: ControlLaw

    @classmethod
    def for_problem(cls, pb: Problem, law: str | None = None) -> GroupController:
        return cls(ControlLaw.from_design(pb.require(), law))

    @property
    def law(self) -> str:
        return self.control_law.law

    def __call__(self, obs: Observation) -> Array:
        return self.control_law(obs.xi, obs.gamma)


@dataclass(frozen=True)
class ClosedFormTargets:
    """Targets moving by their motion models, independent of the run (no state).

    offsets : optional (B, T, 2) per-copy shifts of every target's position (the
    ``[randomize] target_position`` draws of :mod:`corral.sim.starts`): copy b's
    target k moves as its model, shifted by ``offsets[b, k]``."""

    targets: TargetSet
    offsets: Array | None = None
    _shift: Array | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.offsets is not None:
            o = np.asarray(self.offsets, dtype=float)
            shift = np.zeros((*o.shape[:-1], 4))
            shift[..., 0], shift[..., 2] = o[..., 0], o[..., 1]
            object.__setattr__(self, "_shift", shift)

    def initial(self, batch: int) -> Any:
        return None

    def states(self, ts: Any, t: float, sensed: Sensed) -> Array:
        x = self.targets.states(t)
        if self._shift is not None:
            return np.asarray(x + self._shift)
        return np.broadcast_to(x, (*sensed.heads.shape[:-2], *x.shape))

    def advance(self, ts: Any, obs: Observation, dt: float) -> Any:
        return None


@dataclass(frozen=True)
class ReferenceProbe:
    """Logs each follower's reference ``h_i + (S x_E)_i`` (eq. 19); S dense for
    small teams, sparse (CSR) from ``SPARSE_FROM`` followers on."""

    S: Any

    @classmethod
    def for_problem(cls, pb: Problem) -> ReferenceProbe:
        if pb.steady is None:
            raise ValueError("no steady state: L1 is singular")
        return cls(pb.steady.S_csr if pb.network.M >= SPARSE_FROM else pb.steady.S)

    def __call__(self, obs: Observation) -> Mapping[str, Array]:
        if isinstance(self.S, np.ndarray):
            return {"ref": obs.h + np.matmul(self.S, obs.targets)}
        x = np.asarray(obs.targets)
        flat = np.moveaxis(x, -2, 0).reshape(x.shape[-2], -1)
        out = np.asarray(self.S @ flat).reshape((self.S.shape[0], *x.shape[:-2], x.shape[-1]))
        return {"ref": obs.h + np.moveaxis(out, 0, -2)}


@dataclass(frozen=True)
class GrowthMonitor:
    """Divergence without overflow: a follower whose formation error (head
    position against its reference, the summary's error) exceeds both ``growth``
    times its initial error and ``min_error`` (m).  From the scenario's
    ``[divergence]`` table."""

    growth: float
    min_error: float
    names: tuple[str, ...]

    @classmethod
    def for_problem(cls, pb: Problem) -> GrowthMonitor:
        d = pb.scenario.divergence
        return cls(d.growth, d.min_error, pb.network.followers)

    @staticmethod
    def errors(values: Mapping[str, Array]) -> Array:
        """(B, M) formation errors from the logged ``x`` and ``ref``."""
        M = values["ref"].shape[-2]
        d = values["x"][..., :M, :][..., [0, 2]] - values["ref"][..., [0, 2]]
        return np.asarray(np.hypot(d[..., 0], d[..., 1]))  # no overflow short of the largest float

    def initial(self, values: Mapping[str, Array]) -> Array:
        return np.maximum(self.growth * self.errors(values), self.min_error)

    def check(self, state: Array, t: float, values: Mapping[str, Array]) -> tuple[Mask, list[str]]:
        e = self.errors(values)
        bad = e > state
        reasons = []
        for b in range(len(bad)):
            if bad[b].any():
                i = int(np.argmax(np.where(bad[b], e[b], -np.inf)))
                reasons.append(
                    f"the formation error of robot {self.names[i]} grew to {e[b, i]:.3g} m at t = {t:.6g} s "
                    f"(over {self.growth:g} x its initial error and {self.min_error:g} m; see [divergence]); "
                    "the run was stopped"
                )
            else:
                reasons.append("")
        return np.asarray(bad), reasons
