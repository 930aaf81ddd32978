"""The wired loop: its stages and timing, the GCC loop of a problem, a run's outcome.

:class:`Loop` holds the stages and timing, :func:`build_loop` wires the GCC loop of
a problem and :class:`Copies` is what a run of it gives per copy.

Both engines take a :class:`Loop` and return :class:`Copies`: the reference loop
(:func:`corral.sim.engine.run_loop`) and the compiled one
(:func:`corral.sim.compiled.run_compiled`), which runs a loop whose every stage
declares a compiled form.  Neither engine imports the other.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .._arrays import Array, Mask
from ..errors import CorralError
from ..problem import Problem
from . import avoidance  # (registers the avoidance metrics of the summary)
from .caging import loop_overrides
from .gcc import ClosedFormTargets, GroupController, GroupObserver, GrowthMonitor, ReferenceProbe
from .plants import plant_for
from .record import Recorder
from .stages import Actuator, Controller, Filter, Monitor, Observation, Observer, Plant, TargetSource

if TYPE_CHECKING:
    from .contacts import ContactSpec

Probe = Callable[[Observation], Mapping[str, Array]]


@dataclass(frozen=True)
class Loop:
    """The wired stages of one closed loop and its timing.

    Attributes
    ----------
    plant, actuator, targets, observer, controller : stage
        The stages of :mod:`corral.sim.stages`.
    steps : int
        Plant steps of the run.
    dt : float
        Plant step (s).
    hold : int
        Plant steps per control update (the zero-order hold).
    log_every : int
        Keep every n-th step (and the last).
    names : tuple of str
        Follower ids (for messages).
    law : str
        The control law's name, for the result.
    filters : tuple of Filter
        Input filters applied after the controller, in order.
    probes : tuple of callable
        Extra channels computed from the observation at logged steps.
    monitors : tuple of Monitor
        Checks of the logged values that stop a copy (growth of the error).
    tolerance : float
        The convergence tolerance (m) both engines judge max_i |xi_i| on at every
        observation (:class:`Copies`' ``settle``).
    contacts : ContactSpec or None
        The robot bodies and obstacles whose gaps and contact events both engines
        track at every plant step (:mod:`corral.sim.contacts`); None: none tracked.
    """

    plant: Plant
    actuator: Actuator
    targets: TargetSource
    observer: Observer
    controller: Controller
    steps: int
    dt: float
    hold: int
    log_every: int
    names: tuple[str, ...]
    law: str = ""
    filters: tuple[Filter, ...] = ()
    probes: tuple[Probe, ...] = ()
    monitors: tuple[Monitor, ...] = ()
    tolerance: float = 0.01
    contacts: ContactSpec | None = None


@dataclass
class Copies:
    """Per-copy outcome of :func:`~corral.sim.engine.run_loop`: every field is indexed by copy.

    Attributes
    ----------
    recorder : Recorder
        The logged channels of every copy.
    status : list of str
        ``"complete"``, ``"diverged"`` or ``"interrupted"``.
    error : list of str or None
        Why a copy did not complete.
    steps : (B,) ndarray of int
        Plant steps each copy ran.
    effort : (B,) ndarray
        Accumulated control effort: ``|u|^2`` summed over the robots, integrated over time.
    variation : (B,) ndarray
        Accumulated input variation: ``|u_new - u|`` summed over the robots and updates.
    saturated : (B,) ndarray of int
        Plant steps where a limit acted (force, torque or speed).
    min_distance : (B,) ndarray
        Closest approach of two robot centres (m).
    wall_time_s : float
        Wall time of the run (s).
    engine : str
        ``"reference"`` or ``"compiled"``: the engine that ran.
    alive : (B,) ndarray of bool
        The copies still running at the end.
    settle : (B,) ndarray of int
        The convergence tracker, updated at every observation (every control step
        and every logged step) of a running copy: the first step from which
        max_i |xi_i| has stayed below the loop's tolerance (-1 if it is not below
        at the last observation).
    conv : (B, 3) ndarray
        The largest max_i |xi_i| since ``settle``, and the largest |xi_F| over the
        run's last tenth (steps >= steps - steps // 10) and over its last twentieth
        (steps >= steps - steps // 20); ``-inf`` where there is none.
    contacts : dict of str to ndarray, or None
        With the loop's ``contacts``: per copy ``min_gap`` and
        ``min_obstacle_gap`` (B,) (m; inf with fewer than two robots, or without
        obstacles) and ``collisions`` (B,) int, over the initial state and every
        plant step (:mod:`corral.sim.contacts`).
    """

    recorder: Recorder
    status: list[str]
    error: list[str | None]
    steps: Any
    effort: Array
    variation: Array
    saturated: Any
    min_distance: Array
    settle: Any = None
    conv: Array | None = None
    wall_time_s: float = 0.0
    engine: str = "reference"
    alive: Mask = field(default_factory=lambda: np.zeros(0, dtype=bool))
    contacts: dict[str, Array] | None = None


def _safety_filters(pb: Problem) -> tuple[Filter, ...]:
    """The ``[safety]`` filter of ``pb`` (none for method ``"none"``: the loop is as before)."""
    if pb.safety.method == "none":
        return ()
    from .safety_filter import SafetyFilter  # the filter's module only when a scenario asks for it

    f = SafetyFilter.for_problem(pb)
    return () if f is None else (f,)


def build_loop(
    pb: Problem,
    *,
    plant: Plant | None = None,
    actuator: Actuator | None = None,
    controller: Controller | None = None,
    filters: Sequence[Filter] = (),
    targets: TargetSource | None = None,
    law: str | None = None,
    target_offsets: Array | None = None,
    safety_filter: bool = True,
) -> Loop:
    """The GCC loop of an assembled problem; every stage can be replaced.

    A scenario with a ``[world]`` gets the rigid-body world, its hold-back targets
    and its probe (:func:`~corral.sim.caging.loop_overrides`).

    Parameters
    ----------
    pb : Problem
        The assembled problem.
    plant, actuator, controller, targets : stage, optional
        Replace the default: the plant of the scenario's dynamics (or the world's),
        the plant's own actuator, the :class:`~corral.sim.gcc.GroupController` of
        ``law``, the closed-form targets (or the world's).
    filters : sequence of Filter
        Input filters applied after the controller, in order; the scenario's
        ``[safety]`` filter (:class:`~corral.sim.safety_filter.SafetyFilter`),
        if any, comes after them.
    law : str, optional
        The control law; default the scenario's ``controller.law``.
    target_offsets : (B, T, 2) ndarray, optional
        Per-copy shifts of the closed-form targets' positions (m, ``[randomize]``).
    safety_filter : bool
        False leaves the scenario's ``[safety]`` filter out (for a controller that
        filters its own inputs: the agents of :mod:`corral.runtime`).

    Returns
    -------
    Loop
        The wired stages, with the scenario's timing, and for a scenario with
        obstacles or a safety method the contacts to track
        (:meth:`~corral.sim.contacts.ContactSpec.for_problem`).

    Raises
    ------
    CorralError
        If ``target_offsets`` is given with a custom target source or a world's.
    TypeError
        If ``plant`` has no default actuator and no ``actuator`` is given.

    Examples
    --------
    >>> from corral import assemble, load
    >>> loop = build_loop(assemble(load("rendezvous", ["duration=0.2"])))
    >>> type(loop.plant).__name__, loop.steps, loop.dt, loop.hold, loop.names, loop.law
    ('Unicycle', 20, 0.01, 1, ('R1', 'R2', 'R3', 'R4'), 'continuous')
    """
    sc = pb.scenario
    contacts = None
    if avoidance.applies(sc):  # (numba's kernels only for a run that tracks contacts)
        from .contacts import ContactSpec

        contacts = ContactSpec.for_problem(pb)
    world = loop_overrides(pb)
    if target_offsets is not None and (targets is not None or "targets" in world):
        raise CorralError("randomised target positions shift the closed-form targets only, not a custom target source")
    p: Any = (world.get("plant") or plant_for(sc.dynamics, pb.robots)) if plant is None else plant
    ctrl: Controller = GroupController.for_problem(pb, law) if controller is None else controller
    if actuator is None:
        if not hasattr(p, "actuator"):
            raise TypeError("a plant without a default actuator needs actuator=")
        actuator = p.actuator()
    return Loop(
        plant=p,
        actuator=actuator,
        targets=(world.get("targets") or ClosedFormTargets(pb.targets, target_offsets)) if targets is None else targets,
        observer=GroupObserver.for_problem(pb),
        controller=ctrl,
        steps=sc.steps,
        dt=sc.dt,
        hold=sc.hold,
        log_every=sc.log_every,
        names=pb.network.followers,
        law=getattr(ctrl, "law", law or sc.controller.law),
        filters=(*filters, *(_safety_filters(pb) if safety_filter else ())),
        probes=(ReferenceProbe.for_problem(pb), *world.get("probes", ())),
        monitors=(GrowthMonitor.for_problem(pb),),
        tolerance=sc.tolerance,
        contacts=contacts,
    )
