"""The architecture of :mod:`corral._layers`, read from the source.

Every import of a corral module (at any depth: lazy ones and
``importlib.import_module("corral...")`` included) must point to a lower layer;
inside a subpackage with an order (``sim``, ``scenario``, ``viz``) the same
holds between its modules; the mathematics must not know the scenario files or
the file system; no module takes part in an import cycle.  Imports under ``if
TYPE_CHECKING:`` are annotations only: they are held to the order between units
(as they always were), but they neither break the order inside a subpackage
nor close a cycle (a stage annotates the Result it is summarised into, a type
checker reads no cycle).  The implicit import of a module's parent package is
not counted.  The package docstring and the README show the same list.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

import corral
from corral._layers import FORBIDDEN_FOR_MATHS, LAYERS, MATHS, PACKAGES, render

SRC = Path(__file__).resolve().parents[1] / "src" / "corral"
README = SRC.parents[1] / "README.md"

#: Imports that break the rules, each with why it is there and what would remove it.
#: (importing module, imported module) -> reason.  An entry no import matches any more
#: fails test_every_exemption_is_still_needed: delete it.
EXEMPTIONS: dict[tuple[str, str], str] = {
    ("corral.scenario.spec", "corral.scenario.sections"): (
        "Scenario.to_dict() is sections.to_dict(self), imported lazily: removing the method "
        "(callers use corral.scenario.to_dict) breaks this cycle"
    ),
}

UNITS = {u for names, _ in LAYERS for u in names}


@dataclass(frozen=True)
class Import:
    line: int
    module: str  # the corral module imported (the longest known prefix of what is named)
    typing_only: bool  # under ``if TYPE_CHECKING:``
    names_only_version: bool = False  # ``from corral import __version__``


def _module_name(path: Path, root: Path = SRC) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


SOURCES = sorted(SRC.rglob("*.py"))
#: Module name -> (is a package, source).
MODULES: dict[str, tuple[bool, str]] = {_module_name(p): (p.name == "__init__.py", p.read_text()) for p in SOURCES}


def _known(name: str, known: Iterable[str]) -> str | None:
    """The longest prefix of ``name`` (dotted) that is a module in ``known``."""
    mods = set(known)
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in mods:
            return ".".join(parts[:k])
    return None


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports(name: str, is_package: bool, text: str, known: Iterable[str]) -> list[Import]:
    """Every import of a corral module in module ``name``'s source, resolved to the
    modules in ``known``; lazy ones included."""
    known = set(known) | {name}
    package = name if is_package else name.rsplit(".", 1)[0]
    found: list[Import] = []

    def add(line: int, target: str, typing_only: bool, version: bool = False) -> None:
        if target.split(".")[0] != "corral":
            return
        mod = _known(target, known)
        found.append(Import(line, mod if mod is not None else target, typing_only, version))

    def visit(node: ast.AST, typing_only: bool) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.body:
                visit(child, True)
            for child in node.orelse:
                visit(child, typing_only)
            return
        if isinstance(node, ast.Import):
            for a in node.names:
                add(node.lineno, a.name, typing_only)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:  # from x import y: y is a module of x, or a name in x
                sub = f"{mod}.{a.name}"
                if sub in known:
                    add(node.lineno, sub, typing_only)
                else:
                    add(node.lineno, mod, typing_only, version=a.name == "__version__" and mod == "corral")
        elif (
            isinstance(node, ast.Call)
            and (
                (isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                or (isinstance(node.func, ast.Name) and node.func.id == "import_module")
            )
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
            and not node.args[0].value.startswith(".")
        ):
            add(node.lineno, node.args[0].value, typing_only)
        for child in ast.iter_child_nodes(node):
            visit(child, typing_only)

    visit(ast.parse(text), False)
    return found


def _unit(module: str) -> str | None:
    """'corral.sim.engine' -> 'sim'; 'corral' for the package root; None outside corral."""
    parts = module.split(".")
    if parts[0] != "corral":
        return None
    return parts[1] if len(parts) > 1 else "corral"


def _layer(layers: Iterable[tuple[tuple[str, ...], str]], name: str) -> int:
    return next(i for i, (names, _) in enumerate(layers) if name in names)


def _inner(module: str) -> tuple[str, str] | None:
    """'corral.sim.engine' -> ('sim', 'engine'); ('sim', '__init__') for the package;
    None for a module not inside an ordered subpackage."""
    parts = module.split(".")
    if len(parts) < 2 or parts[1] not in PACKAGES:
        return None
    return parts[1], parts[2] if len(parts) > 2 else "__init__"


def violations(
    name: str, is_package: bool, text: str, known: Iterable[str] = MODULES, exempt: Iterable[tuple[str, str]] = ()
) -> list[str]:
    """What in module ``name``'s source breaks the import order (``exempt``: pairs of
    importing and imported module to let pass)."""
    exempt = set(exempt)
    me = _unit(name)
    assert me is not None
    bad = []
    for imp in imports(name, is_package, text, known):
        mod, line = imp.module, imp.line
        if (name, mod) in exempt:
            continue
        other = _unit(mod)
        if other == "corral":
            if not imp.names_only_version:  # the version string comes from the lazy package root
                bad.append(f"line {line}: imports the package root (import the module instead)")
            continue
        if other is None:
            continue
        if other != me:
            if other not in UNITS:
                bad.append(f"line {line}: imports {mod}, which has no layer")
            elif me in MATHS and other in FORBIDDEN_FOR_MATHS:
                bad.append(f"line {line}: maths module imports {mod}")
            elif _layer(LAYERS, other) >= _layer(LAYERS, me):
                bad.append(
                    f"line {line}: {me} (layer {_layer(LAYERS, me)}) imports {mod} (layer {_layer(LAYERS, other)})"
                )
            continue
        inner, target = _inner(name), _inner(mod)
        if imp.typing_only or inner is None or target is None or inner[1] == "__init__" or mod == name:
            continue
        layers = PACKAGES[inner[0]]
        if target[1] == "__init__":
            bad.append(f"line {line}: {name} imports its own package {mod} (import the module instead)")
        elif not any(target[1] in names for names, _ in layers):
            bad.append(f"line {line}: imports {mod}, which has no layer in {inner[0]}")
        elif _layer(layers, target[1]) >= _layer(layers, inner[1]):
            bad.append(
                f"line {line}: {inner[1]} (layer {_layer(layers, inner[1])} of {inner[0]}) imports {mod} "
                f"(layer {_layer(layers, target[1])})"
            )
    return bad


def cycles(sources: Mapping[str, tuple[bool, str]], exempt: Iterable[tuple[str, str]] = ()) -> list[list[str]]:
    """The import cycles among ``sources`` (module -> (is a package, text)), each as
    the modules of one strongly connected component, sorted; imports under ``if
    TYPE_CHECKING:`` and the ``exempt`` edges left out."""
    skip = set(exempt)
    graph = {
        m: sorted(
            {
                i.module
                for i in imports(m, pkg, text, sources)
                if not i.typing_only and i.module in sources and i.module != m and (m, i.module) not in skip
            }
        )
        for m, (pkg, text) in sources.items()
    }
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def connect(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return sorted(out)


# ----------------------------------------------------------------------------- the source


def test_every_module_has_a_layer() -> None:
    units = {_unit(m) for m in MODULES} - {"corral"}
    assert units <= UNITS, f"modules without a layer in corral/_layers.py: {sorted(units - UNITS)}"
    for m in MODULES:
        inner = _inner(m)
        if inner is not None and inner[1] != "__init__":
            assert any(inner[1] in names for names, _ in PACKAGES[inner[0]]), (
                f"{m} has no layer in corral/_layers.py PACKAGES[{inner[0]!r}]"
            )


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(SRC)))
def test_imports_point_down(path: Path) -> None:
    name = _module_name(path)
    if name == "corral":  # the package root imports its exports lazily, by name
        return
    bad = violations(name, path.name == "__init__.py", path.read_text(), exempt=EXEMPTIONS)
    assert not bad, f"{path.relative_to(SRC)}: " + "; ".join(bad)


def test_no_import_cycles() -> None:
    found = cycles(MODULES, exempt=EXEMPTIONS)
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_every_exemption_is_still_needed() -> None:
    for (me, other), why in EXEMPTIONS.items():
        pkg, text = MODULES[me]
        assert any(i.module == other and not i.typing_only for i in imports(me, pkg, text, MODULES)), (
            f"{me} no longer imports {other} at runtime: delete its exemption ({why})"
        )


def _code_blocks(text: str) -> list[str]:
    return re.findall(r"```\n(.*?)```", text, flags=re.S)


def test_the_readme_shows_the_layers() -> None:
    section = README.read_text().split("## Architecture", 1)[1].split("\n## ", 1)[0]
    assert render() in _code_blocks(section), (
        "the README's architecture section must show corral/_layers.py's list in a ``` block:\n" + render()
    )


def test_the_package_docstring_shows_the_layers() -> None:
    expected = "".join(f"    {line}\n" if line else "\n" for line in render(packages=False).splitlines())
    assert corral.__doc__ is not None and expected in corral.__doc__, (
        "corral/__init__.py's docstring must show corral/_layers.py's list, indented by 4:\n" + expected
    )


# ----------------------------------------------------------------------------- the checker itself

#: A few modules of a made-up source tree, for the checker's own tests.
KNOWN = (
    "corral.sim.stages",
    "corral.sim.plants",
    "corral.sim.result",
    "corral.sim.caging",
    "corral.sim.engine",
    "corral.sim.compiled",
    "corral.scenario.spec",
    "corral.scenario.sections",
    "corral.law",
    "corral.problem",
)


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("corral.law", "from .sim import engine"),
        ("corral.law", "def f():\n    from .sim.engine import simulate\n"),  # lazy imports count
        ("corral.model", "from .scenario import Scenario"),
        ("corral.sim.plants", "from ..problem import Problem\nfrom ..runs import save"),
        ("corral.scenario.spec", "from ..design import DEFAULT_C_SAFETY"),
        ("corral.graph", "import corral.io"),
        ("corral.graph", "import corral"),
        ("corral.problem", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .sim.result import Result\n"),
        ("corral.sim.result", "def f():\n    from .caging import delivery_summary\n"),  # inside sim, lazily
        ("corral.sim.stages", "from . import plants"),
        ("corral.sim.result", "from ..viz.plotting import plot_error"),
        ("corral.sim.plants", "from corral.sim import engine"),
        ("corral.sim.engine", "import importlib\nm = importlib.import_module('corral.viz.plotting')"),
        ("corral.scenario.spec", "from .files import load"),
        ("corral.scenario.files", "from corral.scenario import Scenario"),  # its own package __init__
        ("corral.sim.plants", "from .teleport import beam"),  # a module without a layer
    ],
)
def test_the_checker_catches_upward_imports(name: str, text: str) -> None:
    assert violations(name, False, text, known=(*KNOWN, "corral.sim.teleport"))


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("corral.sim.engine", "from ..law import ControlLaw\nfrom .stages import Sensed\nfrom . import caging"),
        ("corral.sim.caging", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .engine import Loop\n"),
        ("corral.sim.engine", "import importlib\nm = importlib.import_module('corral.sim.compiled')"),
        ("corral.scenario.dump", "def f():\n    from .. import __version__\n"),
        ("corral.sim", "from .engine import simulate"),  # a package's __init__ sits above its modules
    ],
)
def test_the_checker_accepts_downward_imports(name: str, text: str) -> None:
    assert not violations(name, name == "corral.sim", text, known=KNOWN)


def test_the_checker_resolves_what_is_imported() -> None:
    text = "from . import caging, SOMETHING\nimport corral.sim.result as r\nfrom ..law import team_step\n"
    got = [(i.module, i.typing_only) for i in imports("corral.sim.engine", False, text, KNOWN)]
    assert got == [
        ("corral.sim.caging", False),
        ("corral.sim", False),
        ("corral.sim.result", False),
        ("corral.law", False),
    ]


def _tree(**modules: str) -> dict[str, tuple[bool, str]]:
    return {"corral." + k.replace("__", "."): (False, v) for k, v in modules.items()}


def test_a_cycle_inside_sim_is_caught() -> None:
    """The cycle issue 14 found: result imported the caging code lazily, which imports result."""
    tree = _tree(
        sim__stages="",
        sim__result="def summary():\n    from .caging import delivery_summary\n",
        sim__caging="from .result import register_summary\nfrom .stages import Observation\n",
    )
    assert cycles(tree) == [["corral.sim.caging", "corral.sim.result"]]
    assert violations("corral.sim.result", False, tree["corral.sim.result"][1], known=tree)  # and it points up
    assert cycles(tree, exempt=[("corral.sim.result", "corral.sim.caging")]) == []


def test_a_longer_cycle_and_one_through_importlib_are_caught() -> None:
    tree = _tree(
        sim__engine="import importlib\ndef f():\n    return importlib.import_module('corral.sim.compiled')\n",
        sim__compiled="from .record import Recorder\n",
        sim__record="def f():\n    from . import engine\n",
        viz__plotting="from ..sim.result import Result\n",
        sim__result="def plot(self):\n    from ..viz.plotting import plot_error\n",
    )
    assert cycles(tree) == [
        ["corral.sim.compiled", "corral.sim.engine", "corral.sim.record"],
        ["corral.sim.result", "corral.viz.plotting"],
    ]


def test_an_annotation_closes_no_cycle() -> None:
    tree = _tree(
        sim__result="from .metrics import f\n",
        sim__metrics="from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .result import Result\n",
    )
    assert cycles(tree) == []
    tree = _tree(
        sim__result="from .metrics import f\n",
        sim__metrics="import typing\nif typing.TYPE_CHECKING:\n    pass\nelse:\n    from .result import Result\n",
    )
    assert cycles(tree) == [["corral.sim.metrics", "corral.sim.result"]]  # the else branch runs
