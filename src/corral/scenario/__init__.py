"""Scenario files: TOML in, typed and validated frozen objects out, and back.

Every error is a :class:`~corral.errors.ScenarioError` naming the file, the field
(list entries by id, e.g. ``followers[R2].pose``) and what is wrong.  Unknown keys
are errors.

- :mod:`.spec`: the frozen dataclasses (:class:`Scenario` and one spec per
  section) and the constants naming what a file may say;
- :mod:`.fields`: the validation toolkit (a table being read, value converters);
- :mod:`.sections`: the one registry of sections, each a reader and a writer side
  by side; :func:`from_dict` and :func:`to_dict` walk it;
- :mod:`.generate`: a ``[swarm]`` table becomes its targets, subgroups,
  followers and edges, before validation;
- :mod:`.files`: built-in names, paths, :func:`load` and :func:`loads`;
- :mod:`.overrides`: ``--set KEY=VALUE`` on the raw data, before validation;
- :mod:`.dump`: :func:`dump_toml`, TOML laid out like the built-in files.

This package imports nothing of corral but :mod:`corral.errors` (no mathematics,
no scipy or matplotlib).
"""

from __future__ import annotations

from .dump import dump_toml
from .files import builtin_names, builtin_path, load, loads, read_raw, resolve
from .overrides import apply_overrides
from .sections import LIST_TABLES, SECTIONS, Context, Section, from_dict, log_bytes, to_dict
from .spec import (
    DEFAULT_C_SAFETY,
    DYNAMICS,
    FEEDFORWARDS,
    LAW_NAMES,
    MAX_LOG_BYTES,
    MAX_STEPS,
    MAX_SUBSTEPS,
    MOTIONS,
    OBSTACLE_SHAPES,
    ROBOT_KEYS,
    RUNTIME_COMMANDS,
    SAFETY_GAINS,
    SAFETY_METHODS,
    SHAPES,
    SUBGROUP_MAX,
    BoxSpec,
    ControllerSpec,
    DivergenceSpec,
    EdgeSpec,
    FollowerSpec,
    FormationSpec,
    ObstacleSpec,
    RandomizeSpec,
    RobotSpec,
    RuntimeSpec,
    SafetySpec,
    Scenario,
    SubgroupSpec,
    SwarmSpec,
    TargetSpec,
    TransportSpec,
    WorldSpec,
)

__all__ = [
    "DEFAULT_C_SAFETY",
    "DYNAMICS",
    "FEEDFORWARDS",
    "LAW_NAMES",
    "LIST_TABLES",
    "MAX_LOG_BYTES",
    "MAX_STEPS",
    "MAX_SUBSTEPS",
    "MOTIONS",
    "OBSTACLE_SHAPES",
    "ROBOT_KEYS",
    "RUNTIME_COMMANDS",
    "SAFETY_GAINS",
    "SAFETY_METHODS",
    "SECTIONS",
    "SHAPES",
    "SUBGROUP_MAX",
    "BoxSpec",
    "Context",
    "ControllerSpec",
    "DivergenceSpec",
    "EdgeSpec",
    "FollowerSpec",
    "FormationSpec",
    "ObstacleSpec",
    "RandomizeSpec",
    "RobotSpec",
    "RuntimeSpec",
    "SafetySpec",
    "Scenario",
    "Section",
    "SubgroupSpec",
    "SwarmSpec",
    "TargetSpec",
    "TransportSpec",
    "WorldSpec",
    "apply_overrides",
    "builtin_names",
    "builtin_path",
    "dump_toml",
    "from_dict",
    "load",
    "loads",
    "log_bytes",
    "read_raw",
    "resolve",
    "to_dict",
]
