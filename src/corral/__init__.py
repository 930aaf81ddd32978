"""corral: group coordinated control (GCC) of networked mobile robots.

Layers, highest first; a module imports only the layers below its own (the list
is :data:`corral._layers.LAYERS`, which the README's architecture section shows
with the order inside the subpackages; tests/test_architecture.py reads every
import and enforces it)::

    cli                             the command line
    runtime                         the distributed runtime: agents, the world and launches over transports
    sweep                           sweeps: a grid of parameters times seeds, runs.csv
    cluster                         a dask.distributed cluster to run a sweep on: connect or start one, its failures
    runs                            run folders: the registry of their files, save and load
    viz                             pictures (matplotlib)
    records                         run records: MCAP logs written from the log blocks as a run goes, and read back
    report, sim                     the check report; the closed-loop simulator
    cautions                        every warning about a problem, gathered once for check, run, sweep and a Result
    cage, avoidance_check           what a cage can push, hold-back and sigma; references through obstacles
    view                            one robot's slice of a problem
    problem                         a scenario assembled into maths
    geometry_check                  slots against bodies, boxes, obstacles and walls; cages too loose or too tight
    references                      what the robots must follow over the run; S's amplification; the held residual
    safety_kernels                  the safety filter as numba row kernels
    safety                          one robot's safety constraints (CBF, APF) and its exact 2-D QP
    law, law_kernels                the control law as pure functions; the same as numba row kernels
    design, sampled                 gains and bounds; envelopes of the sampled, held loop
    graph, formation, targets       the network and its assumptions; formations; target motion
    io, scenario, model, obstacles  atomic files; typed scenario data (imports no maths); robot model; obstacle geometry
    _arrays, errors                 array conventions, typed errors
    _layers, _kernel_cache          this list; numba's cache for corral's kernels (import no corral module)

The names of ``corral.__all__`` are the public API, each imported from its
module on first use (so that ``corral --help`` and ``import corral.errors``
stay fast): a scenario is read (:func:`load`, :func:`loads`), assembled into
maths (:func:`assemble`, a :class:`Problem`) and simulated (:func:`simulate`,
or :func:`simulate_batch` for many starts at once: a :class:`Result` per run);
:mod:`corral.runs` saves a Result as a run folder and :mod:`corral.report`
gives ``corral check``'s report.  The errors corral raises on purpose are
:class:`CorralError` and its subclasses.

Examples
--------
>>> import corral
>>> pb = corral.assemble(corral.load("rendezvous", ["duration=0.2"]))
>>> pb.assumptions_hold
True
>>> res = corral.simulate(pb, engine="reference")
>>> res.status, res.summary()["scenario"], res.x.shape
('complete', 'rendezvous', (5, 5, 4))
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: public name -> the module that defines it (imported on first use, so that
#: ``corral --help`` and ``import corral.errors`` stay fast)
_EXPORTS = {
    "AssumptionError": "errors",
    "CallableFormation": "formation",
    "CallableTarget": "targets",
    "ControlLaw": "law",
    "CorralError": "errors",
    "Design": "design",
    "FeasibilityError": "errors",
    "GroupController": "sim.gcc",
    "Observation": "sim.stages",
    "Network": "graph",
    "Offsets": "formation",
    "Problem": "problem",
    "Result": "sim.result",
    "RobotController": "view",
    "RobotView": "view",
    "Ring": "formation",
    "Scenario": "scenario",
    "ScenarioError": "errors",
    "SimulationError": "errors",
    "assemble": "problem",
    "build_network": "graph",
    "check_assumptions": "graph",
    "load": "scenario",
    "loads": "scenario",
    "local_error": "law",
    "local_errors": "law",
    "riccati_gain": "design",
    "robot_view": "view",
    "robot_views": "view",
    "robot_step": "law",
    "simulate": "sim.engine",
    "simulate_batch": "sim.engine",
    "team_step": "law",
    "steady_state": "graph",
    "team_csr": "view",
}

__all__ = [
    "AssumptionError",
    "CallableFormation",
    "CallableTarget",
    "ControlLaw",
    "CorralError",
    "Design",
    "FeasibilityError",
    "GroupController",
    "Network",
    "Observation",
    "Offsets",
    "Problem",
    "Result",
    "Ring",
    "RobotController",
    "RobotView",
    "Scenario",
    "ScenarioError",
    "SimulationError",
    "assemble",
    "build_network",
    "check_assumptions",
    "load",
    "loads",
    "local_error",
    "local_errors",
    "riccati_gain",
    "robot_step",
    "robot_view",
    "robot_views",
    "simulate",
    "simulate_batch",
    "steady_state",
    "team_csr",
    "team_step",
]
__version__ = "0.1.0"

if TYPE_CHECKING:
    from .design import Design, riccati_gain
    from .errors import AssumptionError, CorralError, FeasibilityError, ScenarioError, SimulationError
    from .formation import CallableFormation, Offsets, Ring
    from .graph import Network, build_network, check_assumptions, steady_state
    from .law import ControlLaw, local_error, local_errors, robot_step, team_step
    from .problem import Problem, assemble
    from .scenario import Scenario, load, loads
    from .sim.engine import simulate, simulate_batch
    from .sim.gcc import GroupController
    from .sim.result import Result
    from .sim.stages import Observation
    from .targets import CallableTarget
    from .view import RobotController, RobotView, robot_view, robot_views, team_csr


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'corral' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
