"""The wired loop: its stages and timing (:class:`Loop`), the GCC loop of a problem
(:func:`build_loop`) and what a run of it gives per copy (:class:`Copies`).

Both engines take a :class:`Loop` and return :class:`Copies`: the reference loop
(:func:`corral.sim.engine.run_loop`) and the compiled one
(:func:`corral.sim.compiled.run_compiled`), which runs a loop whose every stage
declares a compiled form.  Neither engine imports the other.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._arrays import Array, Mask
from ..errors import CorralError
from ..problem import Problem
from .caging import loop_overrides
from .gcc import ClosedFormTargets, GroupController, GroupObserver, GrowthMonitor, ReferenceProbe
from .plants import plant_for
from .record import Recorder
from .stages import Actuator, Controller, Filter, Monitor, Observation, Observer, Plant, TargetSource

Probe = Callable[[Observation], Mapping[str, Array]]


@dataclass(frozen=True)
class Loop:
    """The wired stages of one closed loop and its timing.

    steps : plant steps; dt : plant step (s); hold : plant steps per control
    update; log_every : keep every n-th step; names : follower ids (for messages);
    probes : extra channels computed from the observation at logged steps;
    tolerance : the convergence tolerance (m) both engines judge max_i |xi_i| on at
    every observation (:class:`Copies`' ``settle``).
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


@dataclass
class Copies:
    """Per-copy outcome of :func:`run_loop`: every field is indexed by copy.

    settle and conv are the convergence tracker, updated at every observation (every
    control step and every logged step) of a running copy: settle (B,) the first
    step from which max_i |xi_i| has stayed below the loop's tolerance (-1 if it is
    not below at the last observation), conv (B, 3) the largest max_i |xi_i| since
    that step and the largest |xi_F| over the run's last tenth (steps >= steps -
    steps // 10) and over its last twentieth (steps >= steps - steps // 20),
    ``-inf`` where there is none.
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
) -> Loop:
    """The GCC loop of an assembled problem; every stage can be replaced.  A scenario
    with a ``[world]`` gets the rigid-body world, its hold-back targets and its probe
    (:func:`~corral.sim.caging.loop_overrides`).  target_offsets : (B, T, 2)
    per-copy shifts of the closed-form targets' positions (``[randomize]``)."""
    sc = pb.scenario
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
        filters=tuple(filters),
        probes=(ReferenceProbe.for_problem(pb), *world.get("probes", ())),
        monitors=(GrowthMonitor.for_problem(pb),),
        tolerance=sc.tolerance,
    )
