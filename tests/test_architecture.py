"""The one-way import order of the README's architecture section, read from the
source: every ``import`` of a corral module (at any depth, lazy ones included)
must point to a lower layer, and the mathematics must not know the scenario
files or the file system."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "corral"

#: Lowest first.  A module may import only modules of strictly lower layers (and its own unit).
LAYERS: list[set[str]] = [
    {"_arrays", "errors", "_kernel_cache"},
    {"io", "scenario", "model"},
    {"graph", "formation", "targets"},
    {"design"},
    {"law", "law_kernels"},
    {"problem"},
    {"cage"},  # what a transport cage can push and what hold-back does to sigma: used by report and sim
    {"report", "sim"},
    {"viz"},
    {"runs"},
    {"sweep"},
    {"cli"},
]
#: The mathematics is pure: matrices in, results out.
MATHS = {"model", "graph", "formation", "targets", "design", "law", "law_kernels"}
FORBIDDEN_FOR_MATHS = {"scenario", "io", "problem", "sim", "viz", "runs", "sweep", "cli"}
#: Documented exceptions: (importing unit, imported unit, why).
EXCEPTIONS = {
    ("sim", "viz"): "Result.plot_* import corral.viz lazily so that a result can plot itself",
}
UNITS = {u for layer in LAYERS for u in layer}


def _unit(module: str) -> str | None:
    """'corral.sim.engine' -> 'sim'; None for a module outside corral."""
    parts = module.split(".")
    if parts[0] != "corral":
        return None
    return parts[1] if len(parts) > 1 else "corral"


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(name: str, is_package: bool, text: str) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in module ``name``'s source, lazy ones included."""
    package = name if is_package else name.rsplit(".", 1)[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if node.level and not node.module:  # from . import x: x is a module of the package
                found += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
            else:
                found.append((node.lineno, mod))
    return found


def _layer(unit: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if unit in layer)


SOURCES = sorted(p for p in SRC.rglob("*.py") if p.name != "__init__.py" or p.parent != SRC)


def test_every_module_has_a_layer() -> None:
    units = {_unit(_module_name(p)) for p in SOURCES}
    assert units <= UNITS, f"modules without a layer in the architecture: {units - UNITS}"


def violations(name: str, is_package: bool, text: str) -> list[str]:
    """What in module ``name``'s source breaks the import order."""
    me = _unit(name)
    assert me is not None
    bad = []
    for line, mod in _imports(name, is_package, text):
        if mod == "corral.__version__":  # the version string, from the lazy package root
            continue
        other = _unit(mod)
        if other == "corral" and mod == "corral":
            bad.append(f"line {line}: imports the package root (import the module instead)")
            continue
        if other is None or other == me or (me, other) in EXCEPTIONS:
            continue
        if me in MATHS and other in FORBIDDEN_FOR_MATHS:
            bad.append(f"line {line}: maths module imports {mod}")
        elif _layer(other) >= _layer(me):
            bad.append(f"line {line}: {me} (layer {_layer(me)}) imports {mod} (layer {_layer(other)})")
    return bad


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(SRC)))
def test_imports_point_down(path: Path) -> None:
    bad = violations(_module_name(path), path.name == "__init__.py", path.read_text())
    assert not bad, f"{path.relative_to(SRC)}: " + "; ".join(bad)


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("corral.law", "from .sim import engine"),
        ("corral.law", "def f():\n    from .sim.engine import simulate\n"),  # lazy imports count
        ("corral.model", "from .scenario import Scenario"),
        ("corral.sim.plants", "from ..problem import Problem\nfrom ..runs import save"),
        ("corral.scenario.spec", "from ..design import DEFAULT_C_SAFETY"),
        ("corral.graph", "import corral.io"),
    ],
)
def test_the_checker_catches_upward_imports(name: str, text: str) -> None:
    assert violations(name, False, text)


def test_the_checker_accepts_downward_imports() -> None:
    assert not violations("corral.sim.engine", False, "from ..law import ControlLaw\nfrom .stages import Sensed")
