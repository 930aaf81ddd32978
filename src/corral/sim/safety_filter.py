"""The safety filter stage of the reference engine: every robot's own filter, row by row.

Between the controller and the actuator (:class:`~corral.sim.stages.Filter`):
each robot filters its own GCC input from what it senses within
``settings.range`` of its centre (the other robots' bodies and the
obstacles' surfaces), by :func:`filter_one`, the function a per-robot agent
calls alone; the maths is :mod:`corral.safety`.  Neighbours come from a
KD-tree over the centres rebuilt each control step (``O(M log M + close
pairs)``), never from all pairs.

Its compiled form (:meth:`SafetyFilter.kernel`) is the kernel ``"safety"`` of
the compiled engine: the same maths transcribed in :mod:`corral.safety_kernels`,
with the neighbours from a hashed grid rebuilt at every control step; the two
agree to rounding (tests/test_safety_compiled.py).

Logged channels: ``"u_nominal"`` (B, M, 2) the controller's input,
``"filter_active"`` (B, M) and ``"infeasible"`` (B, M), flags as 0.0 / 1.0.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from .._arrays import Array
from ..model import Robots
from ..obstacles import Obstacle, distance
from ..problem import Problem
from ..safety import Outcome, SafetySettings, constraints, safe_input
from ..safety_kernels import pack_obstacles, pack_settings
from ..view import Body, robot_views
from .layout import KernelSpec
from .stages import Observation


@dataclass(frozen=True)
class Others:
    """The robots one robot senses (or may sense: :func:`filter_one` applies the range).

    Attributes
    ----------
    heads : (n, 4) ndarray
        Their head-point states ``[x, vx, y, vy]``.
    centres : (n, 2) ndarray
        Their centres (m).
    radius : (n,) ndarray
        Their body radii (m).
    offset : (n,) ndarray
        Their head offsets (m; 0 for a plant whose centre is its head point).
    relaxed : (n,) ndarray, optional
        Flags (true or 1) of those whose QP was relaxed at the previous control
        step (each robot publishes it with its state); default none.
    """

    heads: Array
    centres: Array
    radius: Array
    offset: Array
    relaxed: Array | None = None

    @classmethod
    def none(cls) -> Others:
        """No robot."""
        return cls(np.zeros((0, 4)), np.zeros((0, 2)), np.zeros(0), np.zeros(0))


def _a_max(body: Any) -> float:
    f, m = float(body.max_force), float(body.mass)
    return f / m if np.isfinite(f) else np.inf


def filter_one(
    body: Any,
    head: Array,
    centre: Array,
    others: Others,
    obstacles: Sequence[Obstacle],
    u_nom: Array,
    settings: SafetySettings,
    *,
    headings: bool = True,
) -> Outcome:
    """One robot's filtered input, from its own state and what it senses.

    Parameters
    ----------
    body : Body or RobotView
        Its body (a :class:`~corral.view.RobotView`'s ``body``, or the view): its
        ``radius``, ``head_offset``, ``max_force`` and ``mass``.
    head : (4,) array_like
        Its head-point state ``[x, vx, y, vy]``.
    centre : (2,) array_like
        Its centre (m).
    others : Others
        Robots it may sense; those whose body is farther than ``settings.range``
        from its centre are dropped (the others keep their order).
    obstacles : sequence of Obstacle
        Obstacles it may sense; those farther than ``settings.range`` from its
        centre are dropped.
    u_nom : (2,) array_like
        Its nominal input (m/s^2).
    settings : SafetySettings
        The method and its gains.
    headings : bool
        False for a plant without headings (the double integrator), whose
        centre is its head point: the head offset is then 0.

    Returns
    -------
    Outcome
        ``u``, and whether the filter was active and the QP infeasible.
    """
    b = getattr(body, "body", body)
    c = np.asarray(centre, dtype=float)
    offset = float(b.head_offset) if headings else 0.0
    near = np.hypot(*(others.centres - c).T) - others.radius <= settings.range if len(others.radius) else []
    sensed = [ob for ob in obstacles if float(distance(ob, c)) <= settings.range]
    cons = constraints(
        head,
        float(b.radius),
        offset,
        others.heads[near],
        others.radius[near],
        others.offset[near] if headings else np.zeros(int(np.sum(near))),
        sensed,
        settings,
        others.relaxed[near] if others.relaxed is not None and len(others.radius) else None,
    )
    x = np.asarray(head, dtype=float)
    return safe_input(cons, x[[1, 3]], u_nom, _a_max(b), settings, float(b.max_speed))


@dataclass(frozen=True)
class SafetyFilter:
    """Every robot's safety filter (:func:`filter_one`), a :class:`~corral.sim.stages.Filter`.

    Attributes
    ----------
    settings : SafetySettings
        The method and gains.
    obstacles : tuple of Obstacle
        The obstacles.
    bodies : tuple
        Each follower's body (``radius``, ``head_offset``, ``max_force``,
        ``mass``), e.g. the :class:`~corral.view.RobotView` bodies.
    """

    settings: SafetySettings
    obstacles: tuple[Obstacle, ...]
    bodies: tuple[Any, ...]
    _cols: tuple[Array, Array] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        object.__setattr__(self, "bodies", tuple(self.bodies))
        radius = np.array([float(b.radius) for b in self.bodies])
        offset = np.array([float(b.head_offset) for b in self.bodies])
        object.__setattr__(self, "_cols", (radius, offset))

    @classmethod
    def for_problem(
        cls,
        pb: Problem,
        settings: SafetySettings | None = None,
        obstacles: Sequence[Obstacle] | None = None,
    ) -> SafetyFilter | None:
        """The filter of ``pb`` (its ``safety`` and ``obstacles``), or None for method ``"none"``.

        Parameters
        ----------
        pb : Problem
            The assembled problem; each robot's body comes from its view
            (:func:`corral.view.robot_views`).
        settings : SafetySettings, optional
            Overrides ``pb.safety`` (default: method ``"none"``).
        obstacles : sequence of Obstacle, optional
            Overrides ``pb.obstacles`` (default: none).

        Returns
        -------
        SafetyFilter or None
        """
        st = settings if settings is not None else getattr(pb, "safety", None)
        if st is None or st.method == "none":
            return None
        obs = tuple(obstacles) if obstacles is not None else tuple(getattr(pb, "obstacles", ()))
        return cls(st, obs, tuple(v.body for v in robot_views(pb)))

    @classmethod
    def from_robots(cls, settings: SafetySettings, obstacles: Sequence[Obstacle], robots: Robots) -> SafetyFilter:
        """The filter of robots given as :class:`~corral.model.Robots` columns (no problem needed).

        Parameters
        ----------
        settings : SafetySettings
            The method and gains.
        obstacles : sequence of Obstacle
            The obstacles.
        robots : Robots
            Per-follower parameters; follower i's body is row i.

        Returns
        -------
        SafetyFilter
        """
        names = list(Robots.__dataclass_fields__)
        cols = [np.broadcast_to(np.asarray(getattr(robots, k), dtype=float), np.shape(robots.radius)) for k in names]
        return cls(settings, tuple(obstacles), tuple(Body(*map(float, row)) for row in zip(*cols, strict=True)))

    def neighbours(self, centres: Array) -> list[list[int]]:
        """Each robot's candidate neighbours (ascending), from a KD-tree over the centres.

        Parameters
        ----------
        centres : (M, 2) ndarray
            The centres of one copy.

        Returns
        -------
        list of list of int
            Robots whose centres are within ``range + 2 max radius`` (a superset of
            those sensed; :func:`filter_one` applies the exact range).
        """
        M = len(centres)
        out: list[list[int]] = [[] for _ in range(M)]
        if M < 2:
            return out
        radius = self._cols[0]
        reach = self.settings.range + 2.0 * float(radius.max())
        for i, j in cKDTree(centres).query_pairs(reach, output_type="ndarray").tolist():
            out[i].append(j)
            out[j].append(i)
        return [sorted(n) for n in out]

    def __call__(self, obs: Observation, u: Array) -> tuple[Array, Mapping[str, Array]]:
        """The filtered inputs (B, M, 2) and the channels ``u_nominal``, ``filter_active``, ``infeasible``.

        The robots whose QP was relaxed at the previous control step come from
        ``obs.held["infeasible"]`` (none at the first).
        """
        heads, centres = np.asarray(obs.heads), np.asarray(obs.centres)
        B, M = heads.shape[0], heads.shape[1]
        headings = obs.pose is not None
        radius, offset = self._cols
        out = np.array(u, dtype=float, copy=True)
        active, infeasible = np.zeros((B, M)), np.zeros((B, M))
        held = obs.held.get("infeasible")  # who was relaxed at the previous control step
        relaxed = np.zeros((B, M)) if held is None else (np.asarray(held) > 0.0).astype(float)
        for b in range(B):
            seen = [distance(ob, centres[b]) <= self.settings.range for ob in self.obstacles]  # over the robots
            sees = [[ob for ob, m in zip(self.obstacles, seen, strict=True) if m[i]] for i in range(M)]
            for i, nb in enumerate(self.neighbours(centres[b])):
                others = Others(heads[b, nb], centres[b, nb], radius[nb], offset[nb], relaxed[b, nb])
                res = filter_one(
                    self.bodies[i],
                    heads[b, i],
                    centres[b, i],
                    others,
                    sees[i],
                    u[b, i],
                    self.settings,
                    headings=headings,
                )
                out[b, i] = res.u
                active[b, i], infeasible[b, i] = float(res.active), float(res.infeasible)
        return out, {"u_nominal": np.array(u, dtype=float), "filter_active": active, "infeasible": infeasible}

    def kernel(self) -> KernelSpec:
        """The compiled form: the kernel ``"safety"`` (:mod:`corral.safety_kernels`, row by row).

        Arrays: the packed settings, each follower's radius, head offset,
        acceleration box and speed limit, and the packed obstacles (the compiled engine zeroes the
        head offsets for the double integrator, as :meth:`__call__` does).
        """
        ob = pack_obstacles(self.obstacles)
        radius, offset = self._cols
        return KernelSpec(
            "filter",
            "safety",
            arrays={
                "params": pack_settings(self.settings),
                "radius": radius.copy(),
                "offset": offset.copy(),
                "a_max": np.array([_a_max(b) for b in self.bodies], dtype=float),
                "v_max": np.array([float(b.max_speed) for b in self.bodies], dtype=float),
                "ob_kind": ob.kind,
                "ob_ptr": ob.ptr,
                "ob_xy": ob.xy,
                "ob_r": ob.radius,
            },
        )
