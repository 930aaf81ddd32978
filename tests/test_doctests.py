"""The docstrings are an API reference: numpydoc, complete, and their Examples run.

ruff's D rules (numpy convention, pyproject.toml) check the layout of every
docstring; this file checks what ruff cannot: the Examples of the converted modules
run and give what they show (so they cannot rot), every public name of ``corral``
has a summary line, and in the converted modules every documented parameter list
names the function's real parameters and the main entry points keep an example.
"""

from __future__ import annotations

import dataclasses
import doctest
import importlib
import inspect
import re
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

import corral

ROOT = Path(__file__).resolve().parents[1]
#: modules whose docstrings are numpydoc (issue 14) and carry runnable Examples
WITH_EXAMPLES = [
    "corral.errors",
    "corral.model",
    "corral.formation",
    "corral.targets",
    "corral.law",
    "corral.graph",
    "corral.problem",
    "corral.design",
    "corral.scenario.files",
    "corral.scenario.dump",
    "corral.scenario.fields",
    "corral.scenario.overrides",
    "corral.sim.metrics",
    "corral.sim.starts",
    "corral",
    "corral.report",
    "corral.runs",
    "corral.sim.result",
    "corral.sim.world",
    "corral.sim.caging",
    "corral.viz.plotting",
    "corral.viz.animate",
    "corral.sim.engine",
    "corral.sim.loop",
    "corral.sim.gcc",
    "corral.sim.plants",
    "corral.sim.compiled",
    "corral.sim.layout",
    "corral.sweep",
    "corral.io",
    "corral._kernel_cache",
    "corral.cli",
    "corral.sim.control",
    "corral.safety",
    "corral.safety_kernels",
    "corral.sim.contacts",
    "corral.sim.avoidance",
    "corral.runtime.launch",
]
#: converted modules without examples of their own (numpydoc sections all the same)
CONVERTED = [
    *WITH_EXAMPLES,
    "corral._arrays",
    "corral.cage",
    "corral.law_kernels",
    "corral.scenario",
    "corral.scenario.generate",
    "corral.scenario.geometry",
    "corral.scenario.sections",
    "corral.scenario.spec",
    "corral.sim.series",
    "corral.viz",
    "corral.viz.sweep",
    "corral.viz.live",
    "corral._layers",
    "corral.sim.stages",
    "corral.sim.record",
    "corral.sim.grid",
    "corral.runtime",
    "corral.runtime.messages",
    "corral.runtime.transport",
    "corral.runtime.agent",
]
#: converted modules that define no public callable with parameters (packages, specs)
WITHOUT_PARAMETERS = (
    "corral",
    "corral.viz",
    "corral.scenario",
    "corral.scenario.spec",
    "corral.scenario.sections",
    "corral.runtime",
)
#: the main entry points: each keeps an Examples section that runs
ENTRY_POINTS = [
    "corral.problem.assemble",
    "corral.design.riccati_gain",
    "corral.design.lyapunov_phi",
    "corral.design.design",
    "corral.graph.build_network",
    "corral.graph.check_assumptions",
    "corral.graph.steady_state",
    "corral.law.local_error",
    "corral.law.local_errors",
    "corral.law.ControlLaw",
    "corral.law.team_step",
    "corral.law.robot_step",
    "corral.scenario.files.load",
    "corral.scenario.files.loads",
    "corral.formation.Ring",
    "corral.formation.Offsets",
    "corral.formation.CallableFormation",
    "corral.report.check_report",
    "corral.report.format_report",
    "corral.runs.save",
    "corral.runs.load",
    "corral.sim.result.Result",
    "corral.sim.caging.loop_overrides",
    "corral.sim.control.RunControl",
    "corral.sim.control.LogBlock",
    "corral.viz.plotting.plot_trajectories",
    "corral.viz.plotting.plot_error",
    "corral.sim.engine.simulate",
    "corral.sim.engine.simulate_batch",
    "corral.sim.engine.simulate_seeds",
    "corral.sim.engine.run_loop",
    "corral.sim.loop.build_loop",
    "corral.sim.compiled.supports",
    "corral.sim.gcc.GroupController",
    "corral.sim.plants.Unicycle",
    "corral.sweep.plan",
    "corral.sweep.run",
    "corral.sweep.sweep",
    "corral.sweep.parse_param",
    "corral.cli.main",
]


@pytest.mark.parametrize("name", WITH_EXAMPLES)
def test_examples_run(name: str) -> None:
    module = importlib.import_module(name)
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    result = doctest.testmod(module, optionflags=flags, report=True, verbose=False)
    assert result.attempted > 0, f"{name} has no examples left"
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {name} failed (see the output)"


def test_a_wrong_example_fails() -> None:
    """The check is live: an example whose output is wrong is counted as failed."""

    def f() -> None:
        """>>> 1 + 1
        3
        """

    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(verbose=False)
    for test in finder.find(f, "f", globs={}):
        runner.run(test, out=lambda _s: None)
    assert runner.summarize(verbose=False).failed == 1


# --------------------------------------------------------------------------- structure

_SECTION = re.compile(r"^(?P<name>[A-Z][A-Za-z ]+)\n(?P<rule>-+)$", re.MULTILINE)


def sections(doc: str) -> dict[str, str]:
    """The numpydoc sections of a (cleaned) docstring: title -> body."""
    heads = [m for m in _SECTION.finditer(doc) if len(m["rule"]) == len(m["name"])]
    return {
        m["name"]: doc[m.end() : heads[k + 1].start() if k + 1 < len(heads) else len(doc)] for k, m in enumerate(heads)
    }


def documented_names(body: str) -> set[str]:
    """The names a Parameters section documents (``a, b : type`` lines at its margin)."""
    names: set[str] = set()
    for ln in body.splitlines():
        if ln and not ln[0].isspace():
            names |= {n.strip().lstrip("*") for n in ln.split(" : ")[0].split(",")}
    return names


def _public(module: Any) -> Iterator[tuple[str, Callable[..., Any]]]:
    """The public functions, classes and methods defined in ``module``."""
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isclass(obj):
            yield name, obj
            for mname, m in vars(obj).items():
                if not mname.startswith("_") and inspect.isfunction(m):
                    yield f"{name}.{mname}", m
        elif callable(obj) and (inspect.isfunction(obj) or hasattr(obj, "py_func")):
            yield name, obj


def _parameters(obj: Callable[..., Any]) -> list[str]:
    target = obj.__init__ if inspect.isclass(obj) else getattr(obj, "py_func", obj)  # type: ignore[misc]
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):
        return []
    return [p for p in sig.parameters if p not in ("self", "cls", "_")]


def pending_modules() -> set[str]:
    """The modules whose docstrings are not converted yet: those pyproject.toml still
    exempts from every D rule (the lead removes the exemption once a module is done)."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    ignores = config["tool"]["ruff"]["lint"].get("per-file-ignores", {})
    out = set()
    for pattern, rules in ignores.items():
        if "D" in rules and pattern.startswith("src/") and pattern.endswith(".py"):
            mod = pattern.removeprefix("src/").removesuffix(".py").replace("/", ".")
            out.add(mod.removesuffix(".__init__"))
    return out


def test_every_public_name_is_documented() -> None:
    """Every ``corral.X`` has a summary line; where its module is converted, the summary
    is one line and a callable with parameters has a Parameters (or, for a class,
    Attributes) section."""
    pending = pending_modules()
    for name in corral.__all__:
        obj = getattr(corral, name)
        doc = inspect.getdoc(obj) or ""
        first, _, rest = doc.partition("\n")
        assert first.strip(), f"corral.{name} has no summary line"
        if obj.__module__ in pending:
            continue
        assert not rest or rest.startswith("\n"), f"corral.{name}: the summary is not one line"
        secs = sections(doc)
        own_init = not inspect.isclass(obj) or "__init__" in vars(obj) or dataclasses.is_dataclass(obj)
        if _parameters(obj) and own_init:
            assert {"Parameters", "Attributes"} & set(secs), f"corral.{name} documents no parameters"


@pytest.mark.parametrize("name", CONVERTED)
def test_parameters_sections_name_the_real_parameters(name: str) -> None:
    """A Parameters section documents exactly the signature's parameters (a class's
    are those of ``__init__``): none missing, none left over after a rename."""
    module = importlib.import_module(name)
    checked = 0
    for qual, obj in _public(module):
        secs = sections(inspect.getdoc(obj) or "")
        if "Parameters" not in secs:
            continue
        real, documented = set(_parameters(obj)), documented_names(secs["Parameters"])
        assert documented == real, (
            f"{name}.{qual}: Parameters documents {sorted(documented)}, signature has {sorted(real)}"
        )
        checked += 1
    for qual, obj in _public(module):
        secs = sections(inspect.getdoc(obj) or "")
        if dataclasses.is_dataclass(obj) and "Attributes" in secs:
            missing = {f.name for f in dataclasses.fields(obj)} - documented_names(secs["Attributes"])
            assert not missing, f"{name}.{qual}: Attributes misses the fields {sorted(missing)}"
    assert checked or name in WITHOUT_PARAMETERS


@pytest.mark.parametrize("path", ENTRY_POINTS)
def test_entry_points_have_examples(path: str) -> None:
    module, _, attr = path.rpartition(".")
    doc = inspect.getdoc(getattr(importlib.import_module(module), attr)) or ""
    assert ">>>" in sections(doc).get("Examples", ""), f"{path} has no Examples section with a doctest"


def test_the_section_parser_reads_numpydoc() -> None:
    doc = inspect.cleandoc(
        """Summary.

        Parameters
        ----------
        x, y : (N, 4) ndarray
            States.
        *args
            More.

        Returns
        -------
        float
            A number : not a parameter.
        """
    )
    secs = sections(doc)
    assert list(secs) == ["Parameters", "Returns"]
    assert documented_names(secs["Parameters"]) == {"x", "y", "args"}
    assert documented_names(secs["Returns"]) == {"float"}
