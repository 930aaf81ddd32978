"""The package is lint-clean, formatted and type-checks (ruff and mypy as configured
in pyproject.toml), and every public name is importable and documented."""

from __future__ import annotations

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


def test_public_names_documented() -> None:
    for name in corral.__all__:
        obj = getattr(corral, name)
        assert obj.__doc__, f"corral.{name} has no docstring"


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
