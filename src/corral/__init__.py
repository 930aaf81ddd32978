"""corral: group coordinated control (GCC) of networked mobile robots.

Layers, imports pointing down only::

    cli, io, plotting            (I/O and pictures)
    engine, plants, result       (simulation)
    problem, report              (assembly of a scenario into maths)
    scenario                     (typed data)
    law, design, formation, targets, graph, model   (the mathematics)
"""

from .design import Design, design, riccati_gain
from .engine import GroupController, simulate
from .errors import AssumptionError, CorralError, FeasibilityError, ScenarioError, SimulationError
from .formation import CallableFormation, Offsets, Ring
from .graph import Network, build_network, check_assumptions, steady_state
from .law import ControlLaw, local_error, local_errors
from .problem import Problem, assemble
from .result import Result
from .scenario import Scenario, load, loads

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
    "design",
    "load",
    "loads",
    "local_error",
    "local_errors",
    "riccati_gain",
    "simulate",
    "steady_state",
]
__version__ = "0.1.0"
