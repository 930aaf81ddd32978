"""The package is lint-clean, formatted and type-checks (ruff and mypy as configured
in pyproject.toml), and every public name is importable and documented."""

from __future__ import annotations

import dataclasses
import inspect
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import corral

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str) -> str:
    exe = Path(sys.executable).with_name(name)
    path = str(exe) if exe.exists() else shutil.which(name)
    if path is None:
        pytest.fail(f"{name} is not installed; it is part of the test extras")
    return path


def test_ruff_lint_clean() -> None:
    r = subprocess.run([_tool("ruff"), "check", "."], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_ruff_format_clean() -> None:
    r = subprocess.run([_tool("ruff"), "format", "--check", "."], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_mypy_clean() -> None:
    r = subprocess.run([_tool("mypy")], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def _written_doc(obj: object) -> str:
    """The docstring someone wrote: a dataclass without one gets ``Name(field, ...)``
    filled in automatically, which documents nothing."""
    doc = inspect.getdoc(obj) or ""
    name = getattr(obj, "__name__", "")
    if dataclasses.is_dataclass(obj) and doc.startswith(f"{name}(") and "\n" not in doc:
        return ""
    return doc


def test_public_names_documented() -> None:
    for name in corral.__all__:
        obj = getattr(corral, name)
        assert len(_written_doc(obj)) > 20, f"corral.{name} has no written docstring"


def test_the_documentation_check_sees_auto_generated_docstrings() -> None:
    @dataclasses.dataclass
    class Bare:
        x: int

    @dataclasses.dataclass
    class Written:
        """A point on the line, in metres from the origin."""

        x: int

    assert Bare.__doc__  # filled in by dataclasses
    assert _written_doc(Bare) == ""
    assert _written_doc(Written)


def test_py_typed_shipped() -> None:
    assert (Path(corral.__file__).parent / "py.typed").exists()


def test_exports_match_their_modules() -> None:
    """The lazy ``corral.X`` names resolve to the objects their modules define."""
    import importlib

    for name in corral.__all__:
        module = importlib.import_module(f"corral.{corral._EXPORTS[name]}")
        assert getattr(corral, name) is getattr(module, name)
    assert sorted(corral.__all__) == sorted(corral._EXPORTS)


def test_cli_start_does_not_import_the_maths() -> None:
    """``corral --help`` must not pay for numpy/scipy/matplotlib (argparse only)."""
    code = "import sys, corral.cli; print(any(m in sys.modules for m in ('scipy', 'matplotlib', 'numpy')))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "False"
