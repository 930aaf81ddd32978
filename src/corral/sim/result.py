"""The result of a run: the resolved scenario, the logged arrays, the measures and the metrics.

A :class:`Result` stands alone (no live problem or engine), so
:mod:`corral.runs` saves and loads it.

A ``Result`` knows no world and draws nothing: a kind of world adds the
metrics of its own to :meth:`Result.summary` through :func:`register_summary`
(:mod:`corral.sim.caging` adds the delivery metrics of a scenario with boxes),
and the pictures are :func:`corral.viz.plotting.plot_trajectories` and
:func:`~corral.viz.plotting.plot_error`, which read a Result.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .._arrays import Array
from .metrics import formation_error

if TYPE_CHECKING:
    from ..scenario import Scenario

#: Statuses a run ends with.
STATUSES = ("complete", "diverged", "interrupted")


@dataclass(frozen=True)
class SummaryExtension:
    """Metrics a kind of world adds to :meth:`Result.summary` (and ``summary.json``).

    Attributes
    ----------
    name : str
        What registered it (one entry per name).
    applies : callable
        ``applies(scenario)``: whether a run of the scenario gets them.
    metrics : callable
        ``metrics(result)``: the entries, from the Result (its arrays and
        scenario), JSON-ready but for non-finite floats, added after the
        standard ones.
    """

    name: str
    applies: Callable[[Scenario], bool]
    metrics: Callable[[Result], Mapping[str, Any]]


#: The summary extensions by name, in the order they were registered (the order
#: their entries appear in a summary).  A module registers its extension when it
#: is imported, so it must be imported before :meth:`Result.summary` is called:
#: the code that builds the loop (``build_loop``, which both engines import)
#: imports :mod:`corral.sim.caging` for a world's stages, and
#: :func:`corral.runs.load` imports it for a run folder read in a fresh process.
SUMMARY_EXTENSIONS: dict[str, SummaryExtension] = {}


def register_summary(
    name: str, applies: Callable[[Scenario], bool], metrics: Callable[[Result], Mapping[str, Any]]
) -> SummaryExtension:
    """Add the metrics of a kind of world to the summaries of the runs it ``applies`` to.

    Registering a ``name`` again replaces its entry (a reloaded module), keeping
    its place.

    Parameters
    ----------
    name : str
        What registers it (the module's kind of world: ``"caging"``).
    applies : callable
        ``applies(scenario) -> bool``: whether a run of the scenario gets the metrics.
    metrics : callable
        ``metrics(result) -> Mapping[str, Any]``: the entries to add, JSON-ready
        but for non-finite floats (:mod:`corral.runs` writes those as null).

    Returns
    -------
    SummaryExtension
        The entry now in :data:`SUMMARY_EXTENSIONS`.
    """
    ext = SummaryExtension(name, applies, metrics)
    SUMMARY_EXTENSIONS[name] = ext
    return ext


@dataclass(frozen=True)
class Result:
    """One run: its scenario, its logged arrays and what the engine measured along it.

    Arrays are logged samples (T of them, t = 0 and the last step included); N
    robots, the M followers (file order) then the targets.  The engines
    (:func:`corral.simulate`) build it; :func:`corral.runs.load` reads one back.

    Attributes
    ----------
    scenario : Scenario
        The resolved scenario (``controller.c`` the number used), so rerunning
        it reproduces the run.
    arrays : mapping of str to ndarray
        The logged channels by name; always ``t`` (T,) (s), ``x`` (T, N, 4)
        linear states ``[px, vx, py, vy]``, followers then targets, ``ref`` (T,
        M, 4) references ``h_i + (S x_E)_i``, ``u`` (T, M, 2), ``xi`` (T, M, 4),
        and for the unicycle ``pose`` (T, M, 3) robot centres and headings;
        stages may add channels of their own.  ``u`` is the input held at each
        logged time (zero-order hold), ``xi`` the local error at that time.
    law : str
        The control law, ``"continuous"`` or ``"discontinuous"``.
    dynamics : str
        The plant's name (``"unicycle"``, ``"double-integrator"``, ``"rigid-body unicycle"``).
    steps : int
        Simulation steps taken.
    status : str
        One of :data:`STATUSES`: ``"complete"``, ``"diverged"`` (a non-finite
        state or input, or a monitor saw the error grow) or ``"interrupted"``
        (Ctrl-C, SIGTERM or a stop request).
    error : str or None
        What ended a run that did not complete, in words.
    wall_time_s : float
        Wall-clock time of the run (s).
    effort : float
        Integral of |u|^2 dt over all followers.
    variation : float
        Total variation of u (sum over control updates and followers of
        |u_k - u_{k-1}|).
    saturated_steps : int
        Plant steps at which a limit of the robots (force, torque, speed)
        clipped what was asked.
    min_distance : float
        Smallest distance between two followers' centres over every step (m;
        inf for fewer than two).
    c : float
        The coupling gain the run used.
    theorem2_bound : float or None
        The Theorem 2 bound on |xi_F|^2, where the design has one.
    engine : str
        ``"reference"`` or ``"compiled"``.
    warnings : tuple of str
        What ``corral check`` warns about the scenario (mu <= sigma, c below a
        bound, ...).
    series : mapping or None
        The metrics of the logged series (:func:`series_metrics`) if the engine
        computed them for its whole batch at once; :meth:`metrics` computes them
        otherwise (not compared).
    settling : mapping or None
        The engine's convergence tracker (:func:`settling_of`: max_i |xi_i|
        against the tolerance at every control step, not only the logged ones);
        None judges convergence at the logged samples.
    contacts : mapping or None
        For a run with the avoidance metrics, what the engine's contact tracker
        saw at every plant step (:mod:`corral.sim.contacts`): ``min_gap`` and
        ``min_obstacle_gap`` (m, or None) and ``collisions``; None: the summary
        counts them at the logged samples.
    network : mapping or None
        For a distributed run (:mod:`corral.runtime`), what its transports and
        agents counted (``transport``, ``messages_sent``, ``messages_dropped``,
        ``stale_events``, ``latency_ms``, ``faults``); None: one process.

    Examples
    --------
    >>> from corral import assemble, load, simulate
    >>> res = simulate(assemble(load("rendezvous", ["duration=0.2"])), engine="reference")
    >>> res.status, res.followers, res.t.tolist()
    ('complete', ('R1', 'R2', 'R3', 'R4'), [0.0, 0.05, 0.1, 0.15, 0.2])
    >>> res.x.shape, res.x_F.shape, res.pose.shape  # 4 followers and 1 target, 5 samples
    ((5, 5, 4), (5, 4, 4), (5, 4, 3))
    >>> s = res.summary()
    >>> s["scenario"], s["simulated_time"], s["convergence_time"], round(s["final_error"], 3)
    ('rendezvous', 0.2, None, 0.967)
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
    #: The metrics of the logged series (:func:`series_metrics`) if the engine computed
    #: them for its whole batch at once; :meth:`metrics` computes them otherwise.
    series: Mapping[str, Any] | None = field(default=None, repr=False, compare=False)
    #: What the engine's convergence tracker saw at every control step (:func:`settling_of`);
    #: None: convergence is judged at the logged samples only.
    settling: Mapping[str, Any] | None = field(default=None, repr=False)
    #: What the engine's contact tracker saw at every plant step (corral.sim.contacts);
    #: None: the avoidance summary counts contacts at the logged samples only.
    contacts: Mapping[str, Any] | None = field(default=None, repr=False)
    #: What a distributed run's transports and agents counted (:mod:`corral.runtime`:
    #: ``transport``, ``messages_sent``, ``messages_dropped``, ``stale_events``,
    #: ``latency_ms``); None: a run of one process.  In the summary as they are.
    network: Mapping[str, Any] | None = field(default=None, repr=False)

    # the standard channels -----------------------------------------------------------
    @property
    def t(self) -> Array:
        """(T,) logged times (s)."""
        return self.arrays["t"]

    @property
    def x(self) -> Array:
        """(T, N, 4) linear states ``[px, vx, py, vy]``, followers then targets."""
        return self.arrays["x"]

    @property
    def ref(self) -> Array:
        """(T, M, 4) the followers' references ``h_i + (S x_E)_i``."""
        return self.arrays["ref"]

    @property
    def u(self) -> Array:
        """(T, M, 2) the inputs held at each logged time (zero-order hold)."""
        return self.arrays["u"]

    @property
    def xi(self) -> Array:
        """(T, M, 4) the local errors ``xi_i`` at each logged time."""
        return self.arrays["xi"]

    @property
    def pose(self) -> Array | None:
        """(T, M, 3) robot centres and headings ``[px, py, th]``; None without headings (double integrator)."""
        return self.arrays.get("pose")

    # names and derived arrays ----------------------------------------------------------
    @property
    def followers(self) -> tuple[str, ...]:
        """The followers' ids, file order."""
        return tuple(f.id for f in self.scenario.followers)

    @property
    def follower_groups(self) -> tuple[str, ...]:
        """Each follower's subgroup id, file order."""
        return tuple(f.subgroup for f in self.scenario.followers)

    @property
    def targets(self) -> tuple[str, ...]:
        """The targets' ids, file order."""
        return tuple(t.id for t in self.scenario.targets)

    @property
    def subgroups(self) -> tuple[str, ...]:
        """The subgroups' ids, file order."""
        return tuple(g.id for g in self.scenario.subgroups)

    @property
    def partial(self) -> bool:
        """Whether the run ended early (its status is not ``"complete"``)."""
        return self.status != "complete"

    @property
    def M(self) -> int:
        """The number of followers."""
        return len(self.scenario.followers)

    @property
    def x_F(self) -> Array:
        """(T, M, 4) the followers' linear states."""
        return self.x[:, : self.M]

    @property
    def x_E(self) -> Array:
        """(T, N - M, 4) the targets' linear states."""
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
        """Summary numbers (all on head points; SI units).

        Returns
        -------
        dict
            ``status``, ``partial``, ``error``, ``law``, ``dynamics``, ``steps``,
            the metrics of the logged series and of the engine's convergence
            tracker (:func:`series_metrics`: ``simulated_time``,
            ``final_error``, ``final_velocity_error``, ``tolerance``,
            ``convergence_time``, ``converged``, ``max_error_after_convergence``,
            ``max_xi_after_convergence``, ``xi_norm_final``, ``xi_norm_last_tenth``,
            ``xi_norm_last_twentieth``, ``limit_cycle_amplitude``, ``enclosed_fraction``), ``min_distance``,
            ``control_effort`` (:attr:`effort`), ``chattering`` (:attr:`variation`
            per simulated second), ``saturated_steps``, ``wall_time_s`` and
            ``engine``.
        """
        tol = self.scenario.tolerance
        ser = self.series
        if ser is None or ser["tolerance"] != tol:
            ser = series_metrics(self.scenario, {k: v[None] for k, v in self.arrays.items()}, [self.settling])[0]
        return {
            "status": self.status,
            "partial": self.partial,
            "error": self.error,
            "law": self.law,
            "dynamics": self.dynamics,
            "steps": self.steps,
            "simulated_time": ser["simulated_time"],
            "final_error": ser["final_error"],
            "final_velocity_error": ser["final_velocity_error"],
            "tolerance": tol,
            "convergence_time": ser["convergence_time"],
            "converged": ser["converged"],
            "max_error_after_convergence": ser["max_error_after_convergence"],
            "max_xi_after_convergence": ser["max_xi_after_convergence"],
            "xi_norm_final": ser["xi_norm_final"],
            "xi_norm_last_tenth": ser["xi_norm_last_tenth"],
            "xi_norm_last_twentieth": ser["xi_norm_last_twentieth"],
            "limit_cycle_amplitude": ser["limit_cycle_amplitude"],
            "min_distance": self.min_distance,
            "control_effort": self.effort,
            "chattering": self.variation / ser["simulated_time"] if ser["simulated_time"] > 0 else 0.0,
            "saturated_steps": self.saturated_steps,
            "wall_time_s": self.wall_time_s,
            "engine": self.engine,
            "enclosed_fraction": dict(ser["enclosed_fraction"]),
        }

    def summary(self) -> dict[str, Any]:
        """What ``summary.json`` holds.

        Returns
        -------
        dict
            :meth:`metrics` plus the scenario's name (``scenario``), ``c``,
            ``theorem2_bound``, ``warnings`` and ``forced`` (run with
            ``--force``), then the entries of every :data:`SUMMARY_EXTENSIONS`
            that applies to the scenario (for a scenario with boxes the delivery
            metrics of :func:`corral.sim.caging.delivery_summary`).  Non-finite
            floats are left as they are (:mod:`corral.runs` writes them as null).
        """
        out = self.metrics() | {
            "scenario": self.scenario.name,
            "c": self.c,
            "theorem2_bound": self.theorem2_bound,
            "warnings": list(self.warnings),
            "forced": any(w.startswith("run with --force") for w in self.warnings),
        }
        for ext in SUMMARY_EXTENSIONS.values():
            if ext.applies(self.scenario):
                out |= ext.metrics(self)
        if self.network is not None:
            out |= dict(self.network)
        return out


#: The channels :func:`series_metrics` reads.
SERIES_CHANNELS = ("t", "x", "ref", "xi", "pose")


#: A run that has not converged is in a limit cycle only if its |xi_F| does not decay
#: over the run's last tenth: the largest over the last twentieth is at least this
#: share of the largest over the whole tenth (a decay rate below about 2 ln(1/0.9) /
#: duration).
CYCLE_DECAY = 0.9


def settling_of(tolerance: float, dt: float, settle: int, peak: float, tail: float, last: float) -> dict[str, Any]:
    """The convergence tracker of one copy as :attr:`Result.settling`.

    From :class:`~corral.sim.loop.Copies`' ``settle`` and ``conv``: the
    ``tolerance`` it judged on, ``convergence_time`` (s, None if max_i |xi_i| was
    not below the tolerance at the last observation),
    ``max_xi_after_convergence``, and ``xi_norm_last_tenth`` /
    ``xi_norm_last_twentieth`` (the largest |xi_F| over the run's last tenth /
    twentieth, None if the run stopped before).
    """
    return {
        "tolerance": tolerance,
        "convergence_time": settle * dt if settle >= 0 else None,
        "max_xi_after_convergence": float(peak) if settle >= 0 else None,
        "xi_norm_last_tenth": float(tail) if tail != -np.inf else None,
        "xi_norm_last_twentieth": float(last) if last != -np.inf else None,
    }


def series_metrics(
    scenario: Scenario, arrays: Mapping[str, Array], settling: Sequence[Mapping[str, Any] | None] | None = None
) -> list[dict[str, Any]]:
    """The metrics of the logged series of B copies of ``scenario``, T samples each.

    One implementation for a run and a batch: copy b of a batch gets exactly what
    it gets alone (tests/test_metrics.py).

    Parameters
    ----------
    scenario : Scenario
        The scenario every copy ran (its tolerance, subgroups and targets).
    arrays : mapping of str to ndarray
        ``t`` (B, T), ``x`` (B, T, N, 4), ``ref`` and ``xi`` (B, T, M, 4) and,
        for the unicycle, ``pose`` (B, T, M, 3) (others are ignored).
    settling : sequence of mapping or None, optional
        Per copy, what the engine's convergence tracker saw at every control
        step (:func:`settling_of`); a copy without it (None, or a tracker of
        another tolerance) is judged at its logged samples only.

    Returns
    -------
    list of dict
        Per copy, what :meth:`Result.metrics` reports of them:

        - ``convergence_time``: the first time from which the whole local error
          max_i |xi_i| (positions and velocities) stays below the tolerance at
          every control step (and logged step) to the end; None if it is not
          below at the end.  ``converged`` is whether there is one;
        - ``max_xi_after_convergence``: the largest max_i |xi_i| from then on;
        - ``max_error_after_convergence``: the largest position error max_i
          |e_i| at the logged samples from then on;
        - ``final_error`` and ``final_velocity_error``: max over followers of
          |e_i| and of the velocity error |e'_i| at the last sample;
          ``xi_norm_final``: |xi_F| at the last sample; ``xi_norm_last_tenth``: the
          largest |xi_F| over the run's last tenth (steps from ``steps - steps //
          10`` on; every control step where the engine tracked it), None if the
          run stopped before; ``xi_norm_last_twentieth`` the same over the last
          twentieth;
        - ``limit_cycle_amplitude``: for a run that did not converge although
          its logged position error stayed below the tolerance over the run's
          last tenth, and whose |xi_F| does not decay over that tenth (the
          largest over the last twentieth is at least :data:`CYCLE_DECAY` of the
          largest over the tenth): a sampled switching law's period-2 cycle that
          position samples do not see.  The largest |xi_F| over that tenth
          (``xi_norm_last_tenth``); None otherwise (converged, or still on its
          way);
        - ``enclosed_fraction``: per target, the share of the logged samples from
          the convergence time on at which it is inside the convex hull of its
          subgroup's robot centres (head points for the double integrator),
          among those at which the robots span an area
          (:func:`~corral.sim.metrics.spans_area`); None if never converged, the
          subgroup has fewer than three robots, or its hull is degenerate
          (collapsed or on a line) at every such sample;
        - ``simulated_time`` and the ``tolerance`` used.

        With no samples (T = 0) every metric but the time (0.0), ``converged``
        (False) and the tolerance is None.
    """
    from .metrics import SPAN_FRACTION, convergence_index, inside_hull, local_error_max, spans_area
    from .series import HULL_TRIPLES, series_pass

    t = np.asarray(arrays["t"])
    B, T = t.shape
    tol = scenario.tolerance
    targets = [g.id for g in scenario.targets]
    if T == 0:
        nothing = dict.fromkeys(
            (
                "final_error", "final_velocity_error", "convergence_time", "max_error_after_convergence",
                "max_xi_after_convergence", "xi_norm_final", "xi_norm_last_tenth",
                "xi_norm_last_twentieth", "limit_cycle_amplitude",
            )
        )  # fmt: skip
        return [
            {"simulated_time": 0.0, **nothing, "converged": False, "enclosed_fraction": dict.fromkeys(targets),
             "tolerance": tol}
            for _ in range(B)
        ]  # fmt: skip
    M = len(scenario.followers)
    x = np.ascontiguousarray(arrays["x"], dtype=float)
    xi = np.ascontiguousarray(arrays["xi"], dtype=float)
    pose = arrays.get("pose")
    pos, px, py = (x, 0, 2) if pose is None else (np.ascontiguousarray(pose, dtype=float), 0, 1)
    of_group: dict[str, list[int]] = {g.id: [] for g in scenario.subgroups}
    for i, f in enumerate(scenario.followers):
        of_group[f.subgroup].append(i)
    members: dict[str, list[int]] = {tid: [] for tid in targets}  # a shared target: every subgroup of it
    for g in scenario.subgroups:
        for tid in g.targets:
            members[tid] = sorted(members[tid] + of_group[g.id])
    radius = {tid: max((scenario.followers[i].robot.radius for i in members[tid]), default=0.0) for tid in targets}
    floor = {tid: math.pi * radius[tid] ** 2 for tid in targets}
    # the convergence time: the engine's tracker where it has one, else the logged samples
    tracked = [s if s is not None and s.get("tolerance") == tol else None for s in (settling or [None] * B)]
    if len(tracked) != B:
        raise ValueError(f"settling has {len(tracked)} entries for {B} copies")
    if any(s is None for s in tracked):
        with np.errstate(over="ignore", invalid="ignore"):
            logged = convergence_index(local_error_max(xi), tol) if M else np.zeros(B, dtype=np.int64)
    tc: list[float | None] = []
    since = np.empty(B, dtype=np.int64)
    for b, s in enumerate(tracked):
        if s is None:
            k = int(logged[b])
            tc.append(float(t[b, k]) if k < T else None)
            since[b] = k
        else:
            c = s["convergence_time"]
            tc.append(None if c is None else float(c))
            since[b] = T if c is None else int(np.searchsorted(t[b], float(c), side="left"))
    converged = np.array([c is not None for c in tc]) & (since < T)
    since[~converged] = T
    compiled = [j for j, tid in enumerate(targets) if 3 <= len(members[tid]) <= HULL_TRIPLES]
    ptr = np.cumsum([0] + [len(members[targets[j]]) for j in compiled], dtype=np.int64)
    idx = np.array([i for j in compiled for i in members[targets[j]]], dtype=np.int64)
    final, vfinal, after, xi_final = np.empty(B), np.empty(B), np.empty(B), np.empty(B)
    start = np.empty(B, dtype=np.int64)
    hits = np.zeros((B, len(compiled)), dtype=np.int64)
    spans = np.zeros((B, len(compiled)), dtype=np.int64)
    series_pass(
        x, np.ascontiguousarray(arrays["ref"], dtype=float), xi, pos, px, py, float(tol), ptr, idx,
        np.array(compiled, dtype=np.int64), np.array([floor[targets[j]] for j in compiled], dtype=float),
        SPAN_FRACTION, since, final, vfinal, start, after, xi_final, hits, spans,
    )  # fmt: skip
    fractions: dict[str, list[float | None]] = {tid: [None] * B for tid in targets}
    for h, j in enumerate(compiled):
        fractions[targets[j]] = [float(hits[b, h] / spans[b, h]) if spans[b, h] else None for b in range(B)]
    for j, tid in enumerate(targets):  # larger subgroups: scipy, over the kept samples only
        if len(members[tid]) > HULL_TRIPLES and converged.any():
            keep = np.arange(T) >= since[:, None]
            group = pos[:, :, members[tid]][keep][..., [px, py]]
            area = spans_area(group, radius[tid])
            inside = np.logical_and(area, inside_hull(group, x[:, :, M + j, 0:3:2][keep]))
            rows = np.repeat(np.arange(B), keep.sum(axis=1))
            hit = np.bincount(rows, weights=inside, minlength=B)
            span = np.bincount(rows, weights=area, minlength=B)
            fractions[tid] = [float(hit[b] / span[b]) if span[b] else None for b in range(B)]
    # the limit cycle: not converged, the position error below the tolerance over the last
    # tenth, |xi_F| not decaying over it
    tail_t = (scenario.steps - scenario.steps // 10) * scenario.dt - 0.5 * scenario.dt
    last_t = (scenario.steps - scenario.steps // 20) * scenario.dt - 0.5 * scenario.dt
    out = []
    for b in range(B):
        s = tracked[b]
        tail_k, last_k = (int(np.searchsorted(t[b], v, side="left")) for v in (tail_t, last_t))
        if s is None:
            with np.errstate(over="ignore", invalid="ignore"):
                norm = np.sqrt((xi[b] ** 2).sum(axis=(-2, -1)))
            amp = float(norm[tail_k:].max()) if tail_k < T else None
            end = float(norm[last_k:].max()) if last_k < T else None
        else:
            amp, end = s["xi_norm_last_tenth"], s["xi_norm_last_twentieth"]
        cycle = (
            not converged[b] and amp is not None and end is not None and start[b] <= tail_k < T
            and end >= CYCLE_DECAY * amp
        )  # fmt: skip
        out.append(
            {
                "simulated_time": float(t[b, -1]),
                "final_error": float(final[b]),
                "final_velocity_error": float(vfinal[b]),
                "convergence_time": tc[b] if converged[b] else None,
                "converged": bool(converged[b]),
                "max_error_after_convergence": float(after[b]) if converged[b] else None,
                "max_xi_after_convergence": (
                    (
                        s["max_xi_after_convergence"]
                        if s is not None
                        else float(local_error_max(xi[b, since[b] :]).max())
                    )
                    if converged[b]
                    else None
                ),
                "xi_norm_final": float(xi_final[b]),
                "xi_norm_last_tenth": amp,
                "xi_norm_last_twentieth": end,
                "limit_cycle_amplitude": amp if cycle else None,
                "enclosed_fraction": {tid: fractions[tid][b] for tid in targets},
                "tolerance": tol,
            }
        )
    return out


#: The summary keys of the engines' convergence tracker a saved run keeps (issue 15 on).
_TAILS = ("xi_norm_last_tenth", "xi_norm_last_twentieth")
#: The avoidance summary's keys a saved run keeps as its contact tracker's (the summary reports them again).
_CONTACTS = ("min_gap", "min_obstacle_gap", "collisions")
#: A distributed run's counts (:attr:`Result.network`), kept as written.
_NETWORK = ("transport", "messages_sent", "messages_dropped", "stale_events", "latency_ms", "faults")


def from_saved(scenario: Scenario, arrays: Mapping[str, Array], s: Mapping[str, Any]) -> Result:
    """A run rebuilt from what was saved of it: its scenario, its arrays and its summary.

    What :func:`corral.runs.load` and :func:`corral.records.read_mcap` return:
    the accumulated measures come back from the summary's entries, so the
    rebuilt run's :meth:`Result.summary` reports them again.

    Parameters
    ----------
    scenario : Scenario
        The resolved scenario.
    arrays : mapping of str to ndarray
        Every logged channel.
    s : mapping
        The summary (:meth:`Result.summary`, non-finite numbers as None), with
        at least ``law``, ``dynamics``, ``steps``, ``status``,
        ``saturated_steps`` and ``c``, checked by the caller.

    Returns
    -------
    Result
    """
    simulated = float(s.get("simulated_time") or 0.0)

    def num(key: str, default: float = math.inf) -> float:
        v = s.get(key)
        return default if v is None else float(v)

    return Result(
        scenario=scenario,
        arrays=arrays,
        law=s["law"],
        dynamics=s["dynamics"],
        steps=int(s["steps"]),
        status=s["status"],
        error=s.get("error"),
        wall_time_s=num("wall_time_s", 0.0),
        effort=num("control_effort", 0.0),
        variation=num("chattering", 0.0) * simulated,
        saturated_steps=int(s["saturated_steps"]),
        min_distance=num("min_distance"),
        c=float(s["c"]),
        theorem2_bound=s.get("theorem2_bound"),
        engine=s.get("engine") or "reference",
        warnings=tuple(s.get("warnings") or ()),
        settling=(  # the engine's convergence tracker, as the summary reports it (absent before issue 15)
            {k: s.get(k) for k in ("tolerance", "convergence_time", "max_xi_after_convergence", *_TAILS)}
            if all(k in s for k in _TAILS)
            else None
        ),
        contacts={k: s[k] for k in _CONTACTS} if all(k in s for k in _CONTACTS) else None,
        network={k: s[k] for k in _NETWORK if k in s} if "transport" in s else None,
    )
