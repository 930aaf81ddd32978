"""corral: group coordinated control (GCC) of networked mobile robots.

Layers, imports pointing down only::

    cli, io, plotting            (I/O and pictures)
    engine, plants, result, metrics   (simulation)
    problem, report              (assembly of a scenario into maths)
    scenario                     (typed data)
    law, design, formation, targets, graph, model   (the mathematics)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: public name -> the module that defines it (imported on first use, so that
#: ``corral --help`` and ``import corral.errors`` stay fast)
_EXPORTS = {
    "AssumptionError": "errors",
    "CallableFormation": "formation",
    "ControlLaw": "law",
    "CorralError": "errors",
    "Design": "design",
    "FeasibilityError": "errors",
    "GroupController": "engine",
    "Network": "graph",
    "Offsets": "formation",
    "Problem": "problem",
    "Result": "result",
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
    "simulate": "engine",
    "steady_state": "graph",
}

__all__ = [
    "AssumptionError",
    "CallableFormation",
    "ControlLaw",
    "CorralError",
    "Design",
    "FeasibilityError",
    "GroupController",
    "Network",
    "Offsets",
    "Problem",
    "Result",
    "Ring",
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
    "simulate",
    "steady_state",
]
__version__ = "0.1.0"

if TYPE_CHECKING:
    from .design import Design, riccati_gain
    from .engine import GroupController, simulate
    from .errors import AssumptionError, CorralError, FeasibilityError, ScenarioError, SimulationError
    from .formation import CallableFormation, Offsets, Ring
    from .graph import Network, build_network, check_assumptions, steady_state
    from .law import ControlLaw, local_error, local_errors
    from .problem import Problem, assemble
    from .result import Result
    from .scenario import Scenario, load, loads


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'corral' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
