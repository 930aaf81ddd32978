"""The closed-loop simulator: one loop over the stages of :mod:`corral.sim.stages`.

:func:`run_loop` is the loop; it knows no GCC, no plant and no file format.
:func:`~corral.sim.loop.build_loop` (in :mod:`corral.sim.loop`, with
:class:`~corral.sim.loop.Loop` and :class:`~corral.sim.loop.Copies`, re-exported
here) wires the GCC stages of an assembled problem, and :func:`simulate` /
:func:`simulate_batch` are the conveniences on top.

Bookkeeping lives here once: the zero-order hold of the controller over
``hold`` plant steps, logging every ``log_every``-th step (and the last), the
accumulated measures (control effort, input variation, saturation, closest
robots, the convergence tracker: max_i |xi_i| against the tolerance at
every control and logged step, and for a run with the avoidance metrics the
gaps and contact events of every plant step, :mod:`corral.sim.contacts`;
:class:`~corral.sim.loop.Copies`), and per-copy status.  A copy whose sensed state or input turns
non-finite stops as ``"diverged"`` while the other copies of a batch go on; a
stop asked through the run's :class:`~corral.sim.control.RunControl` (polled
every step), or a KeyboardInterrupt raised by Python itself (a Ctrl-C with no
handler of corral's installed), ends every copy still running as
``"interrupted"``.  The loop never raises for a run that goes wrong: the results
carry what was computed.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from .._arrays import Array, Mask
from ..cautions import run_warnings
from ..errors import CorralError, ScenarioError, SimulationError
from ..model import wrap_angle
from ..problem import Problem
from ..scenario import Scenario
from .control import ProgressFn, RunControl, as_control
from .loop import Copies, Loop, Probe, build_loop
from .metrics import min_pairwise_distance
from .record import BlockFeed, Recorder
from .result import SERIES_CHANNELS, Result, series_metrics, settling_of
from .stages import Actuator, Controller, Filter, Observation, Plant, Sensed, TargetSource
from .starts import check_starts
from .starts import draw as draw_starts

__all__ = [
    "ENGINES",
    "Copies",
    "Loop",
    "Probe",
    "build_loop",
    "engine_for",
    "run_loop",
    "simulate",
    "simulate_batch",
    "simulate_seeds",
]


def _min_distances(centres: Array) -> Array:
    return np.array([min_pairwise_distance(c) for c in centres])


def _logged(loop: Loop, obs: Observation, u: Array) -> dict[str, Array]:
    """The standard channels at a logged step: states, held input, local errors, probes, pose."""
    values = {"x": np.concatenate([obs.heads, obs.targets], axis=-2), "u": u, "xi": obs.xi}
    for probe in loop.probes:
        values |= probe(obs)
    if obs.pose is not None:
        values["pose"] = np.concatenate([obs.pose[..., :2], wrap_angle(obs.pose[..., 2:3])], axis=-1)
    return values


def run_loop(loop: Loop, pose0: Array, progress: ProgressFn | None = None, control: RunControl | None = None) -> Copies:
    """Run ``loop`` from the centre poses ``pose0``, at rest: the reference engine.

    observe -> control -> filters -> (actuate inside) the plant step -> record,
    with the controller sampled every ``hold`` steps and held in between.  A copy
    that diverges (a non-finite input or state, or a monitor's verdict) stops
    with its last finite state logged at the time it was computed.

    Parameters
    ----------
    loop : Loop
        The wired stages and timing (:func:`build_loop`).
    pose0 : (B, M, 3) array_like
        Start pose ``(x, y, theta)`` of each robot's centre in each of the B copies
        (m, m, rad).
    progress : callable, optional
        ``progress(k, steps)``; the same as ``RunControl(progress=...)``.
    control : RunControl, optional
        Polled before every step (a stop ends every running copy as
        ``"interrupted"``) and fed the samples logged since the last block at the
        progress points (about every 1/200 of the run) and once at the end.

    Returns
    -------
    Copies
        The per-copy outcome: recorder, status, error, steps and measures.  It
        never raises for a run that goes wrong.

    Examples
    --------
    >>> from corral import assemble, load
    >>> from corral.sim.starts import draw
    >>> pb = assemble(load("rendezvous", ["duration=0.2"]))
    >>> pose0 = draw(pb, [0, 1]).pose0  # two copies of the four robots
    >>> pose0.shape
    (2, 4, 3)
    >>> out = run_loop(build_loop(pb), pose0)
    >>> out.status, out.steps.tolist(), out.recorder.count.tolist()
    (['complete', 'complete'], [20, 20], [5, 5])
    """
    ctl = as_control(control, progress)
    pose0 = np.asarray(pose0, dtype=float)
    B, M = pose0.shape[0], pose0.shape[1]
    steps, hold, dt = loop.steps, loop.hold, loop.dt
    plant = loop.plant
    s = plant.initial_state(pose0)
    ts = loop.targets.initial(B)
    sensed: Sensed = plant.sense(s)
    rec = Recorder(steps, loop.log_every, B, ctl.log_dir)
    out = Copies(
        recorder=rec,
        status=["complete"] * B,
        error=[None] * B,
        steps=np.full(B, steps),
        effort=np.zeros(B),
        variation=np.zeros(B),
        saturated=np.zeros(B, dtype=int),
        min_distance=np.full(B, np.inf),
        settle=np.full(B, -1, dtype=np.int64),
        conv=np.full((B, 3), -np.inf),
        alive=np.ones(B, dtype=bool),
    )
    alive = out.alive
    tracker = None
    if loop.contacts is not None:  # gaps and contact events at every plant step
        from .contacts import ContactTracker

        tracker = ContactTracker(loop.contacts, B)
        out.contacts = tracker.results()
    settle, conv = out.settle, np.asarray(out.conv)
    tail, last = steps - steps // 10, steps - steps // 20
    u = np.zeros((B, M, 2))
    obs: Observation | None = None
    monitor_state: list[Any] = []
    k = 0
    t = 0.0
    stopped = False
    every = max(1, steps // 200)
    flush = BlockFeed(ctl, rec)  # after every chunk, and once at the end

    def stop(stopped: Mask, k_end: int, reasons: Sequence[str], last: Observation, u_last: Array) -> None:
        """End the ``stopped`` copies at step k_end.

        Logs ``last`` for those whose last sample is not already step k_end.
        """
        force = np.array([bool(stopped[b]) and not rec.logged(b, k_end) for b in range(B)])
        if force.any():
            rec.record(k_end, k_end * dt, _logged(loop, last, u_last), force)
        for b in np.flatnonzero(stopped):
            out.status[b], out.error[b], out.steps[b] = "diverged", reasons[int(b)], k_end
            alive[b] = False

    def track(k: int, xi: Array) -> None:
        """The convergence tracker at an observation of step k (:class:`Copies`' settle, conv)."""
        sq = (xi * xi).sum(axis=-1)  # (B, M) |xi_i|^2
        m = np.sqrt(sq).max(axis=-1) if sq.shape[-1] else np.full(B, -np.inf)
        below = m < loop.tolerance
        settle[:] = np.where(alive, np.where(below, np.where(settle < 0, k, settle), -1), settle)
        conv[:, 0] = np.where(alive, np.where(below, np.maximum(conv[:, 0], m), -np.inf), conv[:, 0])
        if k >= tail:
            n = np.sqrt(sq.sum(axis=-1))
            conv[:, 1] = np.where(alive, np.maximum(conv[:, 1], n), conv[:, 1])
            if k >= last:
                conv[:, 2] = np.where(alive, np.maximum(conv[:, 2], n), conv[:, 2])

    def non_finite(bad: Mask, when: float, what: str) -> tuple[Mask, list[str]]:
        """(B,) copies with a non-finite row in ``bad`` (B, M) and the reason naming the first robot."""
        hit = bad.any(axis=-1) & alive
        reasons = [
            str(SimulationError(when, loop.names[int(np.flatnonzero(bad[b])[0])], what)) if hit[b] else ""
            for b in range(B)
        ]
        return np.asarray(hit), reasons

    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # every standard channel exists, even if empty
        rec.declare(_logged(loop, loop.observer(0.0, sensed, loop.targets.states(ts, 0.0, sensed)), u))
        out.min_distance = _min_distances(sensed.centres)
        if tracker is not None:
            tracker.update(sensed.centres, alive)
    start = time.perf_counter()
    channels: dict[str, Array] = {}
    here = (0, sensed, ts, u, channels)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # divergence is reported, not warned
        try:
            ctl.report(0, steps)
            for k in range(steps + 1):
                t = k * dt
                here = (k, sensed, ts, u, channels)  # the state of step k, whole (a stop logs it)
                if ctl.should_stop():
                    stopped = True
                    break
                update = k % hold == 0 and k < steps  # sample, then hold over the control period
                log = rec.wants(k)
                if update or log:
                    obs = loop.observer(t, sensed, loop.targets.states(ts, t, sensed))
                    track(k, obs.xi)
                if update:
                    assert obs is not None
                    u_new = _stage_inputs("the controller", loop.controller(obs), u.shape)
                    if loop.filters:  # they see the channels held since the previous update
                        seen = replace(obs, held=channels)
                        channels = {}  # the filters' channels, held with u until the next update
                        for j, flt in enumerate(loop.filters):
                            got = flt(seen, u_new)
                            if not (isinstance(got, tuple) and len(got) == 2):
                                raise CorralError(
                                    f"filters[{j}] must return (inputs, logged channels), got {type(got).__name__}"
                                )
                            u_new = _stage_inputs(f"filters[{j}]", got[0], u.shape)
                            channels |= got[1]
                    if k > 0:
                        out.variation += np.where(alive, np.sqrt(((u_new - u) ** 2).sum(axis=-1)).sum(axis=-1), 0.0)
                    u = u_new
                if log:  # xi as it is now, u as it is held now
                    assert obs is not None
                    values = _logged(loop, obs, u) | channels
                    rec.record(k, t, values, alive)
                    for j, monitor in enumerate(loop.monitors):
                        if k == 0:
                            monitor_state.append(monitor.initial(values))
                        grown, why = monitor.check(monitor_state[j], t, values)
                        hit = grown.any(axis=-1) & alive
                        if hit.any():
                            stop(hit, k, why, obs, u)
                if update:
                    assert obs is not None
                    hit, why = non_finite(np.asarray(~np.isfinite(u).all(axis=-1)), t, "control input")
                    if hit.any():
                        stop(hit, k, why, obs, u)
                if k == steps or not alive.any():
                    break
                assert obs is not None
                before, ts_before = sensed, ts
                s, sat = plant.step(s, u, dt, loop.actuator)
                ts = loop.targets.advance(ts, obs, dt)
                out.saturated += np.asarray(sat) & alive
                out.effort += np.where(alive, (u * u).sum(axis=(-2, -1)) * dt, 0.0)
                sensed = plant.sense(s)
                finite = np.isfinite(sensed.heads).all(axis=-1) & np.isfinite(sensed.centres).all(axis=-1)
                hit, why = non_finite(np.asarray(~finite), t + dt, "state")
                if hit.any():  # the last finite state is the one before this step
                    stop(hit, k, why, loop.observer(t, before, loop.targets.states(ts_before, t, before)), u)
                    if not alive.any():
                        break
                closest = _min_distances(sensed.centres)
                out.min_distance = np.where(alive, np.minimum(out.min_distance, closest), out.min_distance)
                if tracker is not None:
                    tracker.update(sensed.centres, alive)
                if k % every == 0:
                    ctl.report(k, steps)
                    flush()
            if not stopped and all(st == "complete" for st in out.status):
                ctl.report(steps, steps)  # inside the try: an interrupt here still keeps every result
        except KeyboardInterrupt:  # Python's own Ctrl-C (no handler of corral's installed)
            stopped = True
        if stopped:  # the running copies end at the step they stopped at, logged (as a run of that duration)
            k, sensed, ts, u, channels = here
            t = k * dt
            force = alive & np.array([not rec.logged(b, k) for b in range(B)])
            if force.any():
                obs = loop.observer(t, sensed, loop.targets.states(ts, t, sensed))
                rec.record(k, t, _logged(loop, obs, u) | channels, force)
            for b in np.flatnonzero(alive):
                out.status[b], out.error[b] = "interrupted", f"interrupted at t = {t:.6g} s"
                out.steps[b] = k
    out.wall_time_s = time.perf_counter() - start
    flush()
    return out


#: Engines :func:`simulate` can use: ``"auto"`` is the compiled one wherever it
#: supports the problem and its stages, else this reference loop.
ENGINES = ("auto", "compiled", "reference")


def _compiled_for(pb: Problem, loop: Loop) -> tuple[Any, str | None]:
    """(the compiled engine's module, None) if it runs ``pb`` with ``loop``, else (None, why not).

    It runs it if every stage declares a compiled form
    (:func:`corral.sim.compiled.supports`).
    """
    try:
        compiled = importlib.import_module("corral.sim.compiled")
    except ImportError as e:
        return None, f"the compiled engine is not available ({e})"
    reason = compiled.supports(pb, loop)
    return (compiled, None) if reason is None else (None, reason)


def engine_for(pb: Problem, engine: str = "auto") -> str:
    """The engine :func:`simulate` would run ``pb`` on with its default stages.

    Parameters
    ----------
    pb : Problem
        The assembled problem.
    engine : {"auto", "compiled", "reference"}
        The engine asked for (:data:`ENGINES`).

    Returns
    -------
    str
        ``"compiled"`` or ``"reference"``: the one :func:`simulate` and
        :func:`simulate_seeds` run.

    Raises
    ------
    ValueError
        If ``engine`` is not one of :data:`ENGINES`.
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {ENGINES}")
    if engine == "reference":
        return engine
    return "compiled" if _compiled_for(pb, build_loop(pb))[0] is not None else "reference"


def _run(pb: Problem, loop: Loop, pose0: Array, control: RunControl | None, engine: str) -> Copies:
    """Run with the engine asked for; returns the per-copy outcome and records which engine ran."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {ENGINES}")
    if engine != "reference":
        compiled, reason = _compiled_for(pb, loop)
        if reason is None:
            out: Copies = compiled.run_compiled(pb, pose0, loop=loop, control=control)
            out.engine = "compiled"
            return out
        if engine == "compiled":
            raise CorralError(f"the compiled engine cannot run this scenario: {reason}")
    return run_loop(loop, pose0, control=control)


def _series(sc: Scenario, rec: Recorder, settling: Sequence[Any]) -> list[Any]:
    """:func:`~corral.sim.result.series_metrics` of every copy.

    Computed for the copies with the same number of samples at once (all of them,
    unless some stopped early); ``settling`` is each copy's convergence tracker.
    """
    out: list[Any] = [None] * rec.batch
    counts = rec.count
    for n in map(int, np.unique(counts)):
        pick: Any = slice(None) if (counts == n).all() else np.flatnonzero(counts == n)
        arrays = {k: rec.channels[k][pick, :n] for k in SERIES_CHANNELS if k in rec.channels}
        copies = list(range(rec.batch) if isinstance(pick, slice) else map(int, pick))
        for b, m in zip(copies, series_metrics(sc, arrays, [settling[b] for b in copies]), strict=True):
            out[b] = m
    return out


def _results(pb: Problem, loop: Loop, out: Copies) -> list[Result]:
    d = pb.require()
    warned = run_warnings(pb)  # what corral run writes into summary.json: check's warnings, and --force's line
    sc = replace(pb.scenario, controller=replace(pb.scenario.controller, c=d.c))
    conv = np.full((len(out.status), 3), -np.inf) if out.conv is None else out.conv
    settle = np.full(len(out.status), -1) if out.settle is None else out.settle
    settling = [
        settling_of(loop.tolerance, loop.dt, int(settle[b]), *map(float, conv[b])) for b in range(len(out.status))
    ]
    series = _series(sc, out.recorder, settling)
    contacts: list[Any] = [None] * len(out.status)
    if out.contacts is not None:  # the tracker's gaps and contact events at every plant step
        from .contacts import per_copy

        contacts = [per_copy(out.contacts, b) for b in range(len(out.status))]
    return [
        Result(
            scenario=sc,
            arrays=out.recorder.arrays(b),
            law=loop.law,
            dynamics=loop.plant.name,
            steps=int(out.steps[b]),
            status=out.status[b],
            error=out.error[b],
            wall_time_s=out.wall_time_s,
            effort=float(out.effort[b]),
            variation=float(out.variation[b]),
            saturated_steps=int(out.saturated[b]),
            min_distance=float(out.min_distance[b]),
            c=d.c,
            theorem2_bound=d.theorem2,
            engine=out.engine,
            series=series[b],
            settling=settling[b],
            contacts=contacts[b],
            warnings=warned,
        )
        for b in range(len(out.status))
    ]


def _stage_inputs(who: str, u: Any, shape: tuple[int, ...]) -> Array:
    """A stage's inputs as a float array of ``shape`` (B, M, 2), else a CorralError saying what it returned."""
    try:
        a = np.asarray(u, dtype=float)
    except (TypeError, ValueError):
        raise CorralError(f"{who} must return inputs of shape {shape} (B, M, 2), got {type(u).__name__}") from None
    if a.shape != shape:
        raise CorralError(f"{who} must return inputs of shape {shape} (B, M, 2), got shape {a.shape}")
    return a


# ----------------------------------------------------------------------------- the public calls' arguments


def _bad(fn: str, arg: str, problem: str) -> ScenarioError:
    """The error of a bad argument: ``"simulate_batch: pose0[1, 2]: ..."`` (a CorralError and a ValueError)."""
    return ScenarioError(fn, arg, problem)


def _check_call(
    fn: str,
    pb: Any,
    *,
    engine: Any,
    law: Any = None,
    control: Any = None,
    progress: Any = None,
    hold: Any = None,
) -> None:
    """Refuse the arguments of :func:`simulate` and its kin that no run can take, naming the argument."""
    from ..law import LAWS

    if not isinstance(pb, Problem):
        raise _bad(fn, "pb", f"must be a Problem (corral.assemble(scenario)), got {type(pb).__name__}")
    if not isinstance(engine, str) or engine not in ENGINES:
        raise _bad(fn, "engine", f"must be one of {', '.join(map(repr, ENGINES))}, got {engine!r}")
    if law is not None and (not isinstance(law, str) or law not in LAWS):
        raise _bad(fn, "law", f"must be None or one of {', '.join(map(repr, LAWS))}, got {law!r}")
    if control is not None and not isinstance(control, RunControl):
        raise _bad(fn, "control", f"must be a RunControl (corral.sim.control), got {type(control).__name__}")
    if progress is not None and not callable(progress):
        raise _bad(fn, "progress", f"must be a callable progress(k, steps), got {type(progress).__name__}")
    if hold is not None and (isinstance(hold, bool) or not isinstance(hold, int | np.integer) or hold < 1):
        raise _bad(fn, "hold", f"must be a positive whole number of plant steps, got {hold!r}")


def _numbers(fn: str, arg: str, value: Any, shape: tuple[int | None, ...], what: str, entry: Any = None) -> Array:
    """``value`` as a float array of ``shape`` (None: any length), finite; else an error naming the entry.

    ``entry(index)`` says what an entry is (``"robot R2's start x"``).
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _bad(fn, arg, f"must be an array of numbers {what}, got {type(value).__name__}") from None
    want = "(" + ", ".join("B" if n is None else str(n) for n in shape) + ")"
    if a.ndim != len(shape) or any(n is not None and m != n for m, n in zip(a.shape, shape, strict=True)):
        raise _bad(fn, arg, f"must have shape {want} {what}, got shape {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        at = tuple(int(i) for i in np.argwhere(bad)[0])
        name = f" ({entry(at)})" if entry is not None else ""
        raise _bad(fn, f"{arg}[{', '.join(map(str, at))}]", f"is not finite{name}: got {float(a[at])!r}")
    return a


def _check_poses(fn: str, pb: Problem, pose0: Any, arg: str = "pose0") -> Array:
    """The (B, M, 3) start poses of a batch: finite, each copy's a valid start (:func:`check_starts`).

    ``arg = "pb.pose0"``: the problem's own (M, 3) start, checked as one copy.
    """
    M = pb.network.M
    names = pb.network.followers
    one = arg == "pb.pose0"
    a = _numbers(
        fn,
        arg,
        pose0,
        (M, 3) if one else (None, M, 3),
        f"(a start [x, y, heading] for each of the {M} robots)",
        lambda at: f"robot {names[at[-2]]}'s start {('x', 'y', 'heading')[at[-1]]}",
    )
    if one:
        check_starts(pb, a, where=f"{fn}: {arg}")
        return a[None]
    if len(a) == 0:
        raise _bad(fn, arg, "must hold at least one copy, got shape (0, ...)")
    for b in range(len(a)):
        check_starts(pb, a[b], where=f"{fn}: {arg}[{b}]")
    return a


def simulate(
    pb: Problem,
    *,
    plant: Plant | None = None,
    actuator: Actuator | None = None,
    controller: Controller | None = None,
    filters: Sequence[Filter] = (),
    targets: TargetSource | None = None,
    law: str | None = None,
    progress: ProgressFn | None = None,
    engine: str = "auto",
    control: RunControl | None = None,
    safety_filter: bool = True,
    hold: int | None = None,
) -> Result:
    """Run the closed loop of ``pb`` for its duration; every stage can be replaced.

    A scenario with ``[randomize]`` starts from the draws of its ``seed``
    (:func:`corral.sim.starts.draw`).

    Parameters
    ----------
    pb : Problem
        The assembled problem (:func:`corral.problem.assemble`).
    plant, actuator, controller, targets : stage, optional
        Replace the default stage (:func:`build_loop`).
    filters : sequence of Filter
        Input filters applied after the controller, in order.
    law : str, optional
        The control law; default the scenario's ``controller.law``.
    progress : callable, optional
        ``progress(k, steps)``: the progress callback of ``control``.
    engine : {"auto", "compiled", "reference"}
        ``"auto"`` is the compiled engine where every stage declares a compiled
        form (:func:`corral.sim.compiled.supports`), else the reference loop
        (:data:`ENGINES`).
    control : RunControl, optional
        Stops and watches the run (:class:`~corral.sim.control.RunControl`).
    safety_filter : bool
        False leaves the scenario's ``[safety]`` filter out (:func:`build_loop`).
    hold : int, optional
        Plant steps per controller call (default the scenario's control period):
        1 lets a controller stage see every plant step (the world of a wall-clock
        launch, which applies each command from the step it arrives at).

    Returns
    -------
    Result
        ``status`` is ``"complete"``, ``"diverged"`` or ``"interrupted"`` (a stop
        asked through ``control``, or Python's KeyboardInterrupt), with the arrays
        up to that point; ``engine`` says which engine ran.

    Raises
    ------
    ValueError
        If ``engine`` is not one of :data:`ENGINES`.
    CorralError
        If ``engine="compiled"`` and the compiled engine cannot run the loop (the
        message says which stage), or the loop cannot be built (:func:`build_loop`).

    Examples
    --------
    >>> from corral import assemble, load
    >>> res = simulate(assemble(load("rendezvous", ["duration=0.2"])), engine="reference")
    >>> res.status, res.engine, res.x.shape  # 5 samples of 4 followers and 1 target
    ('complete', 'reference', (5, 5, 4))
    """
    _check_call("simulate", pb, engine=engine, law=law, control=control, progress=progress, hold=hold)
    if controller is not None and not callable(controller):
        raise _bad(
            "simulate",
            "controller",
            f"must be a callable from an Observation to inputs, got {type(controller).__name__}",
        )
    given: Any = filters  # (what a caller passes, whatever its type)
    if isinstance(given, str | bytes) or not all(callable(f) for f in given):
        raise _bad(
            "simulate", "filters", "must be a sequence of callable filters (observation, inputs) -> (inputs, channels)"
        )
    _check_poses("simulate", pb, pb.pose0, "pb.pose0")
    starts = draw_starts(pb, [pb.scenario.seed])
    loop = build_loop(
        pb,
        plant=plant,
        actuator=actuator,
        controller=controller,
        filters=filters,
        targets=targets,
        law=law,
        target_offsets=starts.target_offsets,
        safety_filter=safety_filter,
    )
    if hold is not None:
        loop = replace(loop, hold=int(hold))
    return _results(pb, loop, _run(pb, loop, starts.pose0, as_control(control, progress), engine))[0]


def simulate_batch(
    pb: Problem,
    pose0: Array,
    *,
    target_offsets: Array | None = None,
    law: str | None = None,
    progress: ProgressFn | None = None,
    engine: str = "auto",
    control: RunControl | None = None,
) -> list[Result]:
    """B copies of the closed loop of ``pb``, along a leading batch axis.

    Each copy has its own status and result.

    Parameters
    ----------
    pb : Problem
        The assembled problem.
    pose0 : (B, M, 3) array_like
        Start pose ``(x, y, theta)`` of each robot's centre in each copy (m, m, rad).
    target_offsets : (B, T, 2) ndarray, optional
        Shifts of each copy's target positions (m), or None.
    law : str, optional
        The control law; default the scenario's.
    progress : callable, optional
        ``progress(k, steps)``: the progress callback of ``control``.
    engine : {"auto", "compiled", "reference"}
        As for :func:`simulate`.
    control : RunControl, optional
        Stops and watches the batch (:func:`simulate`).

    Returns
    -------
    list of Result
        One per copy, in the order of ``pose0``.

    Raises
    ------
    ValueError, CorralError
        As for :func:`simulate`.

    Examples
    --------
    >>> import numpy as np
    >>> from corral import assemble, load
    >>> pb = assemble(load("rendezvous", ["duration=0.2"]))
    >>> pose0 = np.zeros((2, 4, 3))
    >>> pose0[:, :, 0] = [[0, 1, 2, 3], [0, -1, -2, -3]]  # two rows of robots
    >>> [r.status for r in simulate_batch(pb, pose0, engine="reference")]
    ['complete', 'complete']
    """
    _check_call("simulate_batch", pb, engine=engine, law=law, control=control, progress=progress)
    pose = _check_poses("simulate_batch", pb, pose0)
    if target_offsets is not None:
        T = len(pb.network.targets)
        target_offsets = _numbers(
            "simulate_batch",
            "target_offsets",
            target_offsets,
            (len(pose), T, 2),
            f"(a shift of each of the {T} targets)",
            lambda at: f"target {pb.network.targets[at[1]]}'s shift in {'xy'[at[2]]}",
        )
    loop = build_loop(pb, law=law, target_offsets=target_offsets)
    ctl = as_control(control, progress)
    if len(pose) > 1 and pb.scenario.world is not None:  # the rigid-body world runs one copy at a time
        out: list[Result] = []
        for b in range(len(pose)):
            one = None if target_offsets is None else target_offsets[b : b + 1]
            loop = build_loop(pb, law=law, target_offsets=one)
            out += _results(pb, loop, _run(pb, loop, pose[b : b + 1], ctl, engine))
        return out
    return _results(pb, loop, _run(pb, loop, pose, ctl, engine))


def simulate_seeds(
    pb: Problem,
    seeds: Sequence[int],
    *,
    law: str | None = None,
    progress: ProgressFn | None = None,
    engine: str = "auto",
    control: RunControl | None = None,
) -> list[Result]:
    """One copy per seed, in one batch.

    Copy b starts from the ``[randomize]`` draws of ``seeds[b]`` and equals
    :func:`simulate` of the scenario with ``seed = seeds[b]`` (its result's scenario
    says that seed).

    Parameters
    ----------
    pb : Problem
        The assembled problem.
    seeds : sequence of int
        One seed per copy.
    law : str, optional
        The control law; default the scenario's.
    progress : callable, optional
        ``progress(k, steps)``: the progress callback of ``control``.
    engine : {"auto", "compiled", "reference"}
        As for :func:`simulate`.
    control : RunControl, optional
        Stops and watches the batch.

    Returns
    -------
    list of Result
        One per seed, in the order of ``seeds``.

    Raises
    ------
    ValueError, CorralError
        As for :func:`simulate`.

    Examples
    --------
    >>> from corral import assemble, load
    >>> pb = assemble(load("rendezvous", ["duration=0.2"]))
    >>> [(r.status, r.scenario.seed) for r in simulate_seeds(pb, [1, 2], engine="reference")]
    [('complete', 1), ('complete', 2)]
    """
    _check_call("simulate_seeds", pb, engine=engine, law=law, control=control, progress=progress)
    if isinstance(seeds, str | bytes) or not all(
        isinstance(x, int | np.integer) and not isinstance(x, bool) for x in seeds
    ):
        raise _bad("simulate_seeds", "seeds", f"must be a sequence of whole numbers, got {seeds!r:.80}")
    if len(seeds) == 0:
        raise _bad("simulate_seeds", "seeds", "must hold at least one seed")
    starts = draw_starts(pb, seeds)
    out = simulate_batch(
        pb,
        starts.pose0,
        target_offsets=starts.target_offsets,
        law=law,
        progress=progress,
        engine=engine,
        control=control,
    )
    return [replace(r, scenario=replace(r.scenario, seed=int(s))) for r, s in zip(out, seeds, strict=True)]
