"""Assembly: a validated :class:`~corral.scenario.Scenario` becomes a GCC problem.

The problem holds the network, the assumption findings, the steady state, the
design, the formations, the targets and the initial states.  Pure; the engine,
the check report and the agents all start here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from ._arrays import Array, frozen
from .design import Design, DesignError, design
from .errors import AssumptionError, CorralError, FeasibilityError, ScenarioError
from .formation import CallableFormation, Formation, Offsets, Ring, TeamFormation, check_feasible
from .geometry_check import GeometryCheck, check_geometry
from .graph import (
    Edge,
    Network,
    SteadyState,
    build_network,
    check_assumptions,
    informed_targets,
    steady_state,
    subgroup_order,
)
from .model import Robots, head_state
from .obstacles import Circle, Obstacle, Polygon, Wall
from .references import ReferenceCheck, check_references
from .safety import SafetySettings
from .scenario import FormationSpec, ObstacleSpec, SafetySpec, Scenario, TargetSpec
from .targets import (
    CallableTarget,
    CircularMotion,
    ConstantVelocity,
    Lissajous,
    Spline,
    TargetMotion,
    TargetSet,
    Waypoints,
)


@dataclass(frozen=True)
class Problem:
    """Everything needed to simulate or run a scenario; built by :func:`assemble`.

    Attributes
    ----------
    scenario : Scenario
        The validated scenario it comes from.
    network : Network
        The communication graph.
    violations : dict of str to list of AssumptionError
        Typed errors per assumption (``"1"``, ``"2"``, ``"3"``); empty lists hold.
    order : tuple of str or None
        Subgroup order, upstream first (None when Assumption 2 fails).
    steady : SteadyState or None
        None when L1 is singular (Assumption 1 fails).
    design : Design or None
        None when L1 is singular, and also when an assumption fails and the design
        cannot be computed for it (e.g. a cycle of subgroups in a large team).  With
        the assumptions holding, a numerical design that fails is an error
        (:func:`assemble` raises it).
    formation : TeamFormation
        Every follower's formation.
    targets : TargetSet
        The targets' motions.
    robots : Robots
        Per-follower physical parameters.
    x0 : (M, 4) ndarray
        Initial head-point states (at rest).
    pose0 : (M, 3) ndarray
        Initial centre poses ``[px, py, th]``.
    obstacles : tuple of Circle, Polygon or Wall
        The static obstacles (``[[obstacles]]``), file order.
    safety : SafetySettings
        How the robots avoid them and each other (``[safety]``; method
        ``"none"`` by default: nothing avoids anything).
    """

    scenario: Scenario
    network: Network
    violations: dict[str, list[AssumptionError]]
    order: tuple[str, ...] | None
    steady: SteadyState | None
    design: Design | None
    formation: TeamFormation
    targets: TargetSet
    robots: Robots
    x0: Array = field(repr=False)
    pose0: Array = field(repr=False)
    obstacles: tuple[Obstacle, ...] = ()
    safety: SafetySettings = field(default_factory=lambda: SafetySettings(method="none"))

    @property
    def assumptions_hold(self) -> bool:
        """True when no Assumption 1-3 is violated."""
        return not any(self.violations.values())

    @property
    def feedforward_period(self) -> float | None:
        """The control period the formation feed-forward is exact for, or None.

        ``dt * hold`` (the period the law is held over) with ``[controller]
        feedforward = "sampled"``, None with ``"continuous"`` (``gamma(t_k)`` is
        held); see :func:`corral.formation.sampled_reference`.
        """
        sc = self.scenario
        return float(sc.dt * sc.hold) if sc.controller.feedforward == "sampled" else None

    @property
    def refusal(self) -> str | None:
        """Why this problem must not be run although its assumptions hold, or None.

        Set when ``c = "auto"`` found no c that is both proven and sampled-stable
        (and says what would be), else when a follower cannot follow its
        reference (:attr:`references`: too fast, too far, out of the world, or a
        residual of the held feed-forward above the tolerance), else when the
        geometry cannot work (:attr:`geometry`: a cage's body slot inside its box,
        a box goal through a wall).  ``corral check``
        exits 2 with it; ``run`` refuses too unless forced (:meth:`require` does
        not look at it, so a forced run uses ``design.c``).
        """
        if self.design is None:
            return None
        if self.design.refusal is not None:
            return self.design.refusal
        refs = self.references
        if refs is not None and refs.refusal is not None:
            return refs.refusal
        geo = self.geometry  # slots inside their cage's boxes, a box goal through a wall
        return None if geo is None else geo.refusal

    @cached_property
    def references(self) -> ReferenceCheck | None:
        """Whether the robots can follow their references over the run (:func:`corral.references.check_references`).

        Computed once, when first asked for; None without a steady state.
        """
        return check_references(self)

    @cached_property
    def geometry(self) -> GeometryCheck | None:
        """Slots, bodies, boxes, cages and walls (:func:`corral.geometry_check.check_geometry`); None without S."""
        return check_geometry(self)

    @property
    def partially_informed(self) -> dict[str, tuple[tuple[str, ...], tuple[str, ...]]]:
        """``{follower: (targets heard, targets missed)}`` of its own subgroup.

        For every follower that is neither well-informed nor uninformed (the
        paper's Assumption 1 fails for it; corral's weaker reading accepts it).
        """
        return informed_targets(self.network)

    @property
    def warnings(self) -> tuple[str, ...]:
        """Every warning about this problem, one line each.

        From the steady state (distorted formations, foreign targets), unheard
        targets, the paper's Assumption 1, and the design (a given c outside what
        the theory or the sampled loop allows, mu not above sigma), a Python
        target motion faster than its sigma.  ``corral
        check`` prints them; ``run`` can too.
        """
        net = self.network
        out: list[str] = list(self.steady.warnings) if self.steady is not None else []
        heard = np.bincount(net.WT_csr.indices, minlength=net.n_targets)
        unheard = [net.targets[k] for k in np.flatnonzero(heard == 0)]
        if unheard:
            out.append(f"edges: target(s) {', '.join(unheard)} are heard by no follower: they have no effect")
        partial = self.partially_informed
        if partial:
            who = "; ".join(f"{f} hears {', '.join(h)}, not {', '.join(m)}" for f, (h, m) in partial.items())
            out.append(
                f"edges: the paper's Assumption 1 fails (partially informed followers: {who}); corral's weaker "
                "reading holds, and each follower tracks its row of S instead of the paper's eq. (20)"
            )
        if self.design is not None:
            out += self.design.warnings
        out += self.targets.warnings
        return tuple(out)

    def require(self) -> Design:
        """The design, or the first reason there is none.

        Returns
        -------
        Design

        Raises
        ------
        AssumptionError
            The first violated assumption.
        CorralError
            No design although no violation is recorded.
        """
        for errs in self.violations.values():
            if errs:
                raise errs[0]
        if self.design is None:
            raise CorralError("controller: no design (the assumptions fail)")
        return self.design

    def reference(self, t: float, x_E: Array) -> Array:
        """Each follower's reference ``h_i + (S (x) I4) x_E`` (eq. 19).

        Parameters
        ----------
        t : float
            Time (s), for the formation.
        x_E : (T, 4) ndarray
            Target states at ``t``.

        Returns
        -------
        (M, 4) ndarray
            Where each follower's head point should be.

        Raises
        ------
        CorralError
            There is no steady state (L1 is singular).
        """
        if self.steady is None:
            raise CorralError("no steady state: L1 is singular")
        return np.asarray(self.formation.h(t) + self.steady.apply(x_E))


def target_motion(t: TargetSpec) -> TargetMotion:
    """The motion model of a target spec (:mod:`corral.targets`), one class a ``motion``.

    :class:`ConstantVelocity` (``static``, ``constant-velocity``),
    :class:`Waypoints`, :class:`CircularMotion`, :class:`Lissajous` or :class:`Spline`.
    """
    if t.motion == "waypoints":
        assert t.speed is not None and t.max_accel is not None  # validated by scenario
        return Waypoints(t.position, t.waypoints, t.speed, t.max_accel)
    if t.motion == "circle":
        assert t.center is not None and t.radius is not None and t.angular_speed is not None
        return CircularMotion(t.center, t.radius, t.angular_speed, float(t.phase or 0.0))  # type: ignore[arg-type]
    if t.motion == "lissajous":
        assert t.amplitude is not None and t.frequency is not None
        phase = t.phase if isinstance(t.phase, tuple) else (0.0, 0.0)
        return Lissajous(t.position, t.amplitude, t.frequency, phase)
    if t.motion == "spline":
        assert t.speed is not None
        return Spline(t.waypoints, t.speed, bool(t.closed))
    return ConstantVelocity(t.position, t.velocity)


def _given_targets(sc: Scenario, targets: Any) -> dict[str, TargetMotion]:
    """The ``targets`` argument of :func:`assemble`, checked: target ids to motions."""
    if targets is None:
        return {}
    if not isinstance(targets, Mapping):
        raise CorralError(f"assemble: targets must be a dict of target id to motion, got {type(targets).__name__}")
    known = [t.id for t in sc.targets]
    for k, m in targets.items():
        if k not in known:
            raise CorralError(
                f"assemble: targets[{k!r}]: no target {k!r} in {sc.source}; its targets are {', '.join(known)}"
            )
        if not all(callable(getattr(m, f, None)) for f in ("state", "accel")) or not hasattr(m, "sigma"):
            raise CorralError(
                f"assemble: targets[{k!r}] must be a target motion (CallableTarget, CircularMotion, Spline, ...: sigma,"
                f" state(t), accel(t)), got {type(m).__name__}"
            )
    return dict(targets)


def obstacle(spec: ObstacleSpec) -> Obstacle:
    """The geometry of one ``[[obstacles]]`` entry (:mod:`corral.obstacles`)."""
    if spec.shape == "circle":
        return Circle(spec.id, np.array(spec.center), spec.radius)
    if spec.shape == "polygon":
        return Polygon(spec.id, np.array(spec.vertices))
    return Wall(spec.id, np.array(spec.points))


def safety_settings(spec: SafetySpec) -> SafetySettings:
    """The :class:`~corral.safety.SafetySettings` of a ``[safety]`` table."""
    return SafetySettings(method=spec.method, margin=spec.margin, range=spec.range, **dict(spec.gains))


def shape(spec: FormationSpec, n: int) -> Formation:
    """The formation of a subgroup's spec for its ``n`` followers.

    ``circle`` and ``polygon`` are a :class:`Ring`, ``offsets`` an
    :class:`Offsets`, ``none`` zero offsets.
    """
    if spec.shape in ("circle", "polygon"):
        return Ring(n, spec.radius, spec.angular_speed, spec.rotation)
    if spec.shape == "offsets":
        return Offsets(spec.offsets)
    return Offsets.zeros(n)


def _delay_periods(max_delay: float | None, period: float) -> int | None:
    """``[runtime] max_delay`` in whole control periods, ``ceil(max_delay / period)`` (None: no demand).

    The ``1e-9`` keeps a delay of exactly k periods, written in decimal, at k.
    """
    if max_delay is None:
        return None
    return max(0, math.ceil(max_delay / period - 1e-9))


def _known_feasible(f: Formation, feasible: set[Formation]) -> bool:
    """``f`` equals a built-in formation already found feasible.

    The check depends on the formation and the horizon only.
    """
    try:
        return f in feasible
    except TypeError:  # unhashable
        return False


def _given_formations(sc: Any, formations: Any) -> dict[str, Formation]:
    """The ``formations`` argument of :func:`assemble`, checked: subgroup ids to formations."""
    if not isinstance(sc, Scenario):
        raise CorralError(f"assemble: sc must be a Scenario (corral.load), got {type(sc).__name__}")
    if formations is None:
        return {}
    if not isinstance(formations, Mapping):
        raise CorralError(
            f"assemble: formations must be a dict of subgroup id to formation, got {type(formations).__name__}"
        )
    known = [g.id for g in sc.subgroups]
    for k, f in formations.items():
        if k not in known:
            raise CorralError(
                f"assemble: formations[{k!r}]: no subgroup {k!r} in {sc.source}; its subgroups are {', '.join(known)}"
            )
        if not all(callable(getattr(f, m, None)) for m in ("h", "hdot")) or not isinstance(
            getattr(f, "size", None), int
        ):
            raise CorralError(
                f"assemble: formations[{k!r}] must be a formation (CallableFormation, Ring, Offsets: size, h(t),"
                f" hdot(t)), got {type(f).__name__}"
            )
    return dict(formations)


def assemble(
    sc: Scenario, formations: dict[str, Formation] | None = None, targets: dict[str, TargetMotion] | None = None
) -> Problem:
    """Build the problem of a scenario.

    The Assumptions 1-3 are reported in ``violations``, not raised.  Built-in
    formations that are equal are checked for feasibility once (a swarm's
    subgroups share one).

    Parameters
    ----------
    sc : Scenario
        A validated scenario (:func:`corral.scenario.load`).
    formations : dict of str to Formation, optional
        Replaces a subgroup's file formation by a Python one (e.g.
        :class:`~corral.formation.CallableFormation`), keyed by subgroup id.
    targets : dict of str to TargetMotion, optional
        Replaces a target's file motion by a Python one (e.g.
        :class:`~corral.targets.CallableTarget`, :class:`~corral.targets.Spline`),
        keyed by target id.  A :class:`~corral.targets.CallableTarget` is
        checked at t = 0 and sampled over the run (an acceleration above its
        sigma is a warning); it runs on the reference engine only.

    Returns
    -------
    Problem

    Raises
    ------
    AssumptionError
        A structural graph error (:func:`corral.graph.build_network`).
    FeasibilityError
        A formation is infeasible (eq. 7); it names the subgroup.
    ScenarioError
        The numerical design fails although the assumptions hold; it names the
        field most likely at fault.
    CorralError
        A formation in ``formations`` has the wrong number of slots; an entry of
        ``formations`` or ``targets`` names no subgroup or target, or is not one.

    Examples
    --------
    >>> from corral.scenario import load
    >>> pb = assemble(load("rendezvous"))
    >>> pb.assumptions_hold, pb.order, pb.x0.shape
    (True, ('G',), (4, 4))
    >>> pb.steady.S.ravel()  # every follower tracks the one target
    array([1., 1., 1., 1.])
    >>> pb.reference(0.0, pb.targets.states(0.0))[0]
    array([1.2, 0. , 0.5, 0. ])
    """
    given = _given_formations(sc, formations)
    moves = _given_targets(sc, targets)
    followers = tuple(f.id for f in sc.followers)
    fgroup = tuple(f.subgroup for f in sc.followers)
    owners: dict[str, tuple[str, ...]] = {}
    for g in sc.subgroups:  # a target shared by subgroups has several (README, Scenario files)
        for tid in g.targets:
            owners[tid] = (*owners.get(tid, ()), g.id)
    target_ids = tuple(t.id for t in sc.targets)
    net = build_network(
        followers,
        fgroup,
        target_ids,
        tuple(owners[t][0] if len(owners[t]) == 1 else owners[t] for t in target_ids),
        tuple(g.id for g in sc.subgroups),
        tuple(Edge(e.source, e.sink, e.weight) for e in sc.edges),
    )
    violations = check_assumptions(net)

    parts = []
    feasible: set[Formation] = set()
    for g in sc.subgroups:
        idx = net.members(g.id)
        f = given.get(g.id) or shape(g.formation, len(idx))
        if f.size != len(idx):
            raise CorralError(
                f"assemble: formations[{g.id!r}] has {f.size} slots for the {len(idx)} followers of subgroup {g.id}"
            )
        if isinstance(f, CallableFormation):
            f = replace(f, label=f"subgroup {g.id}") if not f.label else f
            f.validate()
        if not _known_feasible(f, feasible):
            try:
                check_feasible(f, [followers[i] for i in idx], sc.duration)
            except FeasibilityError as e:
                raise FeasibilityError(e.follower, e.time, e.residual, subgroup=g.id) from None
            if isinstance(f, Ring | Offsets):
                feasible.add(f)
        parts.append((idx, f))
    team = TeamFormation(len(followers), tuple(parts))
    motions = []
    for t in sc.targets:
        m = moves.get(t.id) or target_motion(t)
        if isinstance(m, CallableTarget):
            m = m.checked(f"targets[{t.id}]", sc.duration)
        motions.append(m)
    tset = TargetSet(tuple(motions))

    order = None if violations["2"] else subgroup_order(net)
    steady = des = None
    if not violations["1"]:
        try:
            steady = steady_state(net)
        except AssumptionError as e:  # "1" (a follower unreached) or "2" (signed weights around a cycle)
            violations[e.assumption].append(e)
    if steady is not None:
        blocks = tuple(net.members(gid) for gid in (order or net.groups))
        c = sc.controller
        try:
            des = design(
                np.array(c.Q),
                np.array(c.R),
                net.L1_csr,
                blocks,
                net.target_weights(),
                c=c.c,
                mu=c.mu,
                kappa=c.kappa,
                law=c.law,
                sigma=tset.sigma,
                c_safety=c.c_safety,
                period=1.0 / sc.control_rate,
                labels=net.followers,
                max_delay_periods=_delay_periods(sc.runtime.max_delay, 1.0 / sc.control_rate),
                max_delay=sc.runtime.max_delay,
            )
            gains = (des.P, des.K, des.c, des.bounds.margin, des.bounds.proven, des.beta, des.sampled_radius)
            if not all(np.isfinite(g).all() for g in gains):
                raise DesignError(
                    "controller",
                    "the gains are not finite: keep the eigenvalues of Q and R within [1e-6, 1e6], kappa at "
                    "least 1e-9 and every |edge weight| within [1e-6, 1e6]",
                )
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as e:  # DesignError, or a solver's own
            if any(violations.values()):  # the failed assumptions are the report: no design, no error
                des = None
            elif isinstance(e, DesignError):
                raise ScenarioError(sc.source, e.field, f"the gain design failed: {e.problem}") from None
            else:  # say what to change, not the solver's words
                raise ScenarioError(
                    sc.source,
                    "controller",
                    "the gain design failed numerically: keep the eigenvalues of Q and R within [1e-6, 1e6] with "
                    "condition numbers at most 1e8, and the edge weights within [1e-6, 1e6]",
                ) from None

    rob = [f.robot for f in sc.followers]

    def col(name: str) -> Array:
        return frozen([np.inf if getattr(r, name) is None else getattr(r, name) for r in rob])

    robots = Robots(*(col(k) for k in Robots.__dataclass_fields__))
    pose0 = np.array([f.pose for f in sc.followers], dtype=float)
    x0 = head_state(np.hstack([pose0, np.zeros((len(pose0), 2))]), robots.head_offset)  # at rest
    return Problem(
        scenario=sc,
        network=net,
        violations=violations,
        order=order,
        steady=steady,
        design=des,
        formation=team,
        targets=tset,
        robots=robots,
        x0=frozen(x0),
        pose0=frozen(pose0),
        obstacles=tuple(obstacle(o) for o in sc.obstacles),
        safety=safety_settings(sc.safety),
    )
