"""The GCC stages of the loop, built from an assembled problem.

The observer (formation and local errors, eq. 11), the group controller (the
shared :class:`~corral.law.ControlLaw` over all rows), the closed-form target
source and the reference probe that the recorder logs.

Each declares its compiled form (``kernel()``, a
:class:`~corral.sim.layout.KernelSpec`) by packing what it computes with: the
observer its formation (:func:`formation_rows`) and graph, the target source its
target motions (:func:`target_rows`), the controller its gains, the probe S and
the monitor its thresholds.  The formations and target motions of the maths
modules are packed here, beside the stages that own them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse

from .._arrays import Array, Mask
from ..errors import CorralError, ScenarioError
from ..formation import Offsets, Ring, TeamFormation, ring_coefficients, team_reference
from ..law import LAWS, ControlLaw, formation_state, local_errors
from ..law_kernels import gains
from ..problem import Problem
from ..targets import TargetSet, compiled_motion
from .layout import (
    CURVE_COLUMNS,
    H_COLUMNS,
    H_COS,
    H_DX,
    H_DY,
    H_G1,
    H_G2,
    H_PHASE,
    H_R,
    H_RING,
    H_SIN,
    H_VS,
    H_W,
    TARGET_KINDS,
    KernelSpec,
    csr,
    f64,
)
from .stages import Observation, Sensed

#: From this many followers on, L1 and L2 are applied as sparse matrices.
SPARSE_FROM = 64


def laplacian_blocks(pb: Problem) -> tuple[Any, Any]:
    """``(L1, L2)`` of the problem, dense for small teams and sparse (CSR) from ``SPARSE_FROM`` on."""
    if pb.network.M >= SPARSE_FROM:
        return pb.network.L1_csr, pb.network.L2_csr
    return pb.network.L1, pb.network.L2


def ring_rows(n: int, radius: float, angular_speed: float, rotation: float = 0.0, period: float | None = None) -> Array:
    """(n, 11) formation rows of a :class:`corral.formation.Ring` (phases as it computes them).

    Parameters
    ----------
    n : int
        Robots on the ring.
    radius : float
        Ring radius (m).
    angular_speed : float
        Rotation rate of the ring (rad/s).
    rotation : float
        Phase of the first robot (rad).
    period : float, optional
        The control period of the feed-forward exact for the zero-order hold: the
        rows carry :func:`corral.formation.ring_coefficients` for it (None: the
        continuous feed-forward).

    Returns
    -------
    (n, 11) ndarray
        Rows indexed by the ``H_*`` constants of :mod:`corral.sim.layout`.
    """
    rows = np.zeros((n, H_COLUMNS))
    rows[:, H_RING] = 1.0
    rows[:, H_R] = radius
    rows[:, H_W] = angular_speed
    rows[:, H_PHASE] = rotation + 2.0 * np.pi * np.arange(n) / n
    rows[:, H_COS] = np.cos(rows[:, H_PHASE])
    rows[:, H_SIN] = np.sin(rows[:, H_PHASE])
    rows[:, H_VS], rows[:, H_G1], rows[:, H_G2] = ring_coefficients(radius, angular_speed, period)
    return rows


def formation_rows(formation: TeamFormation, M: int, period: float | None = None) -> Array | str:
    """(M, 11) rows ``H_*`` of every follower's formation, or why it has no compiled form.

    Parameters
    ----------
    formation : TeamFormation
        The team's formation: parts that are rings or constant offsets pack.
    M : int
        Followers.
    period : float, optional
        As for :func:`ring_rows`.

    Returns
    -------
    (M, 11) ndarray or str
        The rows, or the reason (a part given as a Python callable).
    """
    rows = np.zeros((M, H_COLUMNS))
    for idx, f in formation.parts:
        ix = list(idx)
        if type(f) is Ring:
            rows[ix] = ring_rows(f.size, f.radius, f.angular_speed, f.rotation, period)
        elif type(f) is Offsets:
            o = np.asarray(f.offsets, dtype=float).reshape(-1, 2)
            rows[ix, H_DX], rows[ix, H_DY] = o[:, 0], o[:, 1]
        else:
            return f"a Python-callable formation ({type(f).__name__})"
    return rows


def target_rows(targets: TargetSet) -> tuple[Array, Array, Array] | str:
    """(T, 7) rows ``T_*``, (n, 9) waypoint legs ``L_*`` and (m, 10) curves of the target motions.

    Each motion's compiled form (:func:`corral.targets.compiled_motion`) is one
    row: its kind's code (:data:`~corral.sim.layout.TARGET_KINDS`), ``(x, y, vx,
    vy)`` and the span of its pieces in ``legs`` (waypoints) or ``curves`` (the
    others); a motion without pieces spans none (0, 0).

    Parameters
    ----------
    targets : TargetSet
        The target motions: every motion with a compiled form packs.

    Returns
    -------
    tuple of ndarray or str
        ``(rows, legs, curves)``, or why they have no compiled form (a motion without one).
    """
    rows: list[list[float]] = []
    tables: dict[str, list[list[float]]] = {"legs": [], "curves": []}
    for m in targets.motions:
        form = compiled_motion(m)
        if form is None:
            return f"a Python-callable target motion ({type(m).__name__})"
        lo = hi = 0
        if form.pieces.size:
            width = 9 if form.kind == "legs" else CURVE_COLUMNS
            table = tables["legs" if form.kind == "legs" else "curves"]
            lo = len(table)
            for p in np.asarray(form.pieces, dtype=float):
                table.append([*p, *[0.0] * (width - len(p))])
            hi = len(table)
        rows.append([float(TARGET_KINDS[form.kind]), *form.row, float(lo), float(hi)])
    return (
        np.array(rows, dtype=float).reshape(-1, 7),
        np.array(tables["legs"], dtype=float).reshape(-1, 9),
        np.array(tables["curves"], dtype=float).reshape(-1, CURVE_COLUMNS),
    )


def _weights(L1: Any, L2: Any) -> tuple[Any, Any]:
    """The follower-follower and target-follower weights ``(W_F, W_T)``, exactly.

    From the Laplacian blocks ``L1 = D - W_F`` and ``L2 = -W_T`` (no self-loops: the
    diagonal of L1 is the degrees): the off-diagonal entries are ``-w``.
    """
    A = scipy.sparse.coo_array(L1)
    off = A.row != A.col
    W_F = scipy.sparse.csr_array((-A.data[off], (A.row[off], A.col[off])), shape=A.shape)
    return W_F, -scipy.sparse.csr_array(L2)


@dataclass(frozen=True)
class GroupObserver:
    """Every follower's view at once: the formation at t and the local errors.

    Attributes
    ----------
    L1, L2 : (M, M) and (M, T) ndarray or sparse array
        Laplacian blocks (:func:`laplacian_blocks`).
    formation : TeamFormation
        The team's formation.
    radii : (M,) ndarray
        Robot radii (m).
    period : float or None
        The control period of the feed-forward exact for the zero-order hold
        (``[controller] feedforward = "sampled"``): h then carries the velocity
        the held input realises at the samples and gamma the one held from t
        (:func:`corral.formation.team_reference`); None feeds ``gamma(t)`` forward.
    """

    L1: Any
    L2: Any
    formation: TeamFormation
    radii: Array
    period: float | None = None

    @classmethod
    def for_problem(cls, pb: Problem) -> GroupObserver:
        """The observer of ``pb``: its Laplacian blocks, formation and radii."""
        L1, L2 = laplacian_blocks(pb)
        return cls(L1, L2, pb.formation, pb.robots.radius, pb.feedforward_period)

    def __call__(self, t: float, sensed: Sensed, targets: Array) -> Observation:
        """The observation at t: formation, feed-forward and local errors (eq. 11)."""
        h, gam = team_reference(self.formation, t, self.period)
        xi = local_errors(self.L1, self.L2, formation_state(sensed.heads, h), targets)
        return Observation(
            t=t,
            heads=sensed.heads,
            targets=targets,
            centres=sensed.centres,
            radii=self.radii,
            pose=sensed.pose,
            h=h,
            gamma=gam,
            xi=xi,
            extra=sensed.extra,
        )

    def kernel(self) -> KernelSpec:
        """The compiled form: ``formation`` (M, 11) rows and the graph of eq. (11) in CSR form.

        The rows carry the feed-forward of ``period``; the graph is
        follower-follower ``nb_*`` and target-follower ``tg_*``; a refusal if the
        formation has no compiled form.
        """
        rows = formation_rows(self.formation, int(self.L1.shape[0]), self.period)
        if isinstance(rows, str):
            return KernelSpec.refused("observer", rows)
        W_F, W_T = _weights(self.L1, self.L2)
        (nb_ptr, nb_idx, nb_w), (tg_ptr, tg_idx, tg_w) = csr(W_F), csr(W_T)
        arrays = {"formation": f64(rows), "nb_ptr": nb_ptr, "nb_idx": nb_idx, "nb_w": nb_w}
        return KernelSpec("observer", "gcc", arrays | {"tg_ptr": tg_ptr, "tg_idx": tg_idx, "tg_w": tg_w})


@dataclass(frozen=True)
class GroupController:
    """All followers' law at once: ``u = c K xi + gamma - mu f(xi)`` on the local errors.

    A safety filter wraps its output; a per-robot agent calls the same
    :class:`ControlLaw` on its own row.

    Attributes
    ----------
    control_law : ControlLaw
        The law, its gains and parameters.

    Examples
    --------
    >>> from corral import assemble, load
    >>> ctrl = GroupController.for_problem(assemble(load("rendezvous", ["duration=0.2"])))
    >>> ctrl.law, ctrl.kernel().code, sorted(ctrl.kernel().arrays)
    ('continuous', 'continuous', ['K', 'btp'])
    """

    control_law: ControlLaw

    @classmethod
    def for_problem(cls, pb: Problem, law: str | None = None) -> GroupController:
        """The controller of ``pb``'s design with ``law`` (default the scenario's).

        Parameters
        ----------
        pb : Problem
            The assembled problem; its design is required.
        law : str, optional
            The control law's name.

        Returns
        -------
        GroupController
            The controller.
        """
        if not isinstance(pb, Problem):
            raise CorralError(f"GroupController.for_problem: pb: must be a Problem, got {type(pb).__name__}")
        if law is not None and law not in LAWS:
            raise ScenarioError(
                "GroupController.for_problem", "law", f"unknown law {law!r}; must be None or one of {LAWS}"
            )
        return cls(ControlLaw.from_design(pb.require(), law))

    @property
    def law(self) -> str:
        """The control law's name."""
        return self.control_law.law

    def __call__(self, obs: Observation) -> Array:
        """(B, M, 2) head-point accelerations from the observation's local errors."""
        return self.control_law(obs.xi, obs.gamma)

    def kernel(self) -> KernelSpec:
        """The compiled form: :func:`corral.law_kernels.control` with these gains (code: the law)."""
        g = gains(self.control_law)
        return KernelSpec("controller", self.law, {"K": g.K, "btp": g.btp}, {"c": g.c, "mu": g.mu, "kappa": g.kappa})


@dataclass(frozen=True)
class ClosedFormTargets:
    """Targets moving by their motion models, independent of the run (no state).

    Attributes
    ----------
    targets : TargetSet
        The target motions.
    offsets : (B, T, 2) ndarray or None
        Per-copy shifts of every target's position (m; the ``[randomize]
        target_position`` draws of :mod:`corral.sim.starts`): copy b's target k moves
        as its model, shifted by ``offsets[b, k]``.
    _shift : (B, T, 4) ndarray or None
        Private: ``offsets`` as shifts of the states ``[x, vx, y, vy]``, made once.
    """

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
        """No state: None."""
        return None

    def states(self, ts: Any, t: float, sensed: Sensed) -> Array:
        """(B, T, 4) target states ``[x, vx, y, vy]`` at time t."""
        x = self.targets.states(t)
        if self._shift is not None:
            return np.asarray(x + self._shift)
        return np.broadcast_to(x, (*sensed.heads.shape[:-2], *x.shape))

    def advance(self, ts: Any, obs: Observation, dt: float) -> Any:
        """No state: None."""
        return None

    def kernel(self) -> KernelSpec:
        """The compiled form: ``target`` (T, 7), ``legs`` (n, 9) and ``curves`` (m, 10) rows of the motions.

        With the per-copy ``offsets`` (B, T, 2) if any; a refusal if a motion has no
        compiled form.
        """
        rows = target_rows(self.targets)
        if isinstance(rows, str):
            return KernelSpec.refused("targets", rows)
        arrays = {"target": rows[0], "legs": rows[1], "curves": rows[2]}
        if self.offsets is not None:
            arrays["offsets"] = f64(self.offsets)
        return KernelSpec("targets", "closed-form", arrays)


@dataclass(frozen=True)
class ReferenceProbe:
    """Logs each follower's reference ``h_i + (S x_E)_i`` (eq. 19).

    Attributes
    ----------
    S : (M, T) ndarray or sparse array
        The steady-state map; dense for small teams, sparse (CSR) from
        ``SPARSE_FROM`` followers on.
    """

    S: Any

    @classmethod
    def for_problem(cls, pb: Problem) -> ReferenceProbe:
        """The probe of ``pb``'s steady state.

        Parameters
        ----------
        pb : Problem
            The assembled problem.

        Returns
        -------
        ReferenceProbe
            The probe.

        Raises
        ------
        ValueError
            If ``pb`` has no steady state (L1 is singular).
        """
        if pb.steady is None:
            raise ValueError("no steady state: L1 is singular")
        return cls(pb.steady.S_csr if pb.network.M >= SPARSE_FROM else pb.steady.S)

    def __call__(self, obs: Observation) -> Mapping[str, Array]:
        """``{"ref": (B, M, 4)}``: each follower's reference at the observation's time."""
        if isinstance(self.S, np.ndarray):
            return {"ref": obs.h + np.matmul(self.S, obs.targets)}
        x = np.asarray(obs.targets)
        flat = np.moveaxis(x, -2, 0).reshape(x.shape[-2], -1)
        out = np.asarray(self.S @ flat).reshape((self.S.shape[0], *x.shape[:-2], x.shape[-1]))
        return {"ref": obs.h + np.moveaxis(out, 0, -2)}

    def kernel(self) -> KernelSpec:
        """The compiled form: S in CSR form without its zeros (``s_ptr``, ``s_idx``, ``s_w``)."""
        s_ptr, s_idx, s_w = csr(self.S)
        return KernelSpec("probe", "reference", {"s_ptr": s_ptr, "s_idx": s_idx, "s_w": s_w})


@dataclass(frozen=True)
class GrowthMonitor:
    """Divergence without overflow: a formation error over its threshold.

    A follower diverges when its formation error (head position against its
    reference, the summary's error) exceeds both ``growth`` times its initial error
    and ``min_error``.  From the scenario's ``[divergence]`` table.

    Attributes
    ----------
    growth : float
        Factor over the initial error.
    min_error : float
        Least error that counts (m).
    names : tuple of str
        Follower ids (for the reasons).
    """

    growth: float
    min_error: float
    names: tuple[str, ...]

    @classmethod
    def for_problem(cls, pb: Problem) -> GrowthMonitor:
        """The monitor of ``pb``'s ``[divergence]`` table."""
        d = pb.scenario.divergence
        return cls(d.growth, d.min_error, pb.network.followers)

    @staticmethod
    def errors(values: Mapping[str, Array]) -> Array:
        """(B, M) formation errors from the logged ``x`` and ``ref``."""
        M = values["ref"].shape[-2]
        d = values["x"][..., :M, :][..., [0, 2]] - values["ref"][..., [0, 2]]
        return np.asarray(np.hypot(d[..., 0], d[..., 1]))  # no overflow short of the largest float

    def initial(self, values: Mapping[str, Array]) -> Array:
        """(B, M) thresholds from the first logged values."""
        return np.maximum(self.growth * self.errors(values), self.min_error)

    def kernel(self) -> KernelSpec:
        """The compiled form: the thresholds ``growth`` and ``min_error``."""
        return KernelSpec(
            "monitor", "growth", params={"growth": float(self.growth), "min_error": float(self.min_error)}
        )

    def check(self, state: Array, t: float, values: Mapping[str, Array]) -> tuple[Mask, list[str]]:
        """(B, M) which robots are over their threshold, and per copy a one-line reason."""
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
