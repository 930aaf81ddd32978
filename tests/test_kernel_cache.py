"""numba's cache of corral's kernels cannot go stale (issue 14, item 6).

A kernel's cache entry must be used only while everything it compiled in is
unchanged: the kernels it inlines from other files and the constants it reads
from other modules.  Checked the way it went wrong: by editing sources in a
temporary copy and running again in a fresh process (numba's
``stats.cache_hits`` / ``cache_misses`` say whether the cache was used).  The
quick test does it on a small package of three modules; the slow one on a copy
of corral, editing the law kernels the compiled engine's loop inlines."""

from __future__ import annotations

import importlib
import json
import os
import pkgutil
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from numba import njit
from numba.core.caching import FunctionCache, NullCache
from numba.core.dispatcher import Dispatcher

import corral
from corral._kernel_cache import KernelCache, kernel_jit

SRC = Path(corral.__file__).resolve().parents[1]

#: A package whose kernel ``b.total`` inlines ``a.scaled`` (another file) and reads
#: ``OFFSET`` from ``consts`` (a module without kernels); ``other`` is not used by it.
DEMO = {
    "__init__.py": "",
    "consts.py": "OFFSET = 0.5\n",
    "other.py": "UNUSED = 1.0\n",
    "a.py": (
        "from corral._kernel_cache import kernel_jit\n\n"
        "SCALE = 2.0\n\n\n"
        '@kernel_jit(cache=True, inline="always")\n'
        "def scaled(x):\n"
        "    return x * SCALE\n"
    ),
    "b.py": (
        "from corral._kernel_cache import kernel_jit\n\n"
        "from . import a\n"
        "from .consts import OFFSET\n\n\n"
        "@kernel_jit(cache=True)\n"
        "def total(x):\n"
        "    return a.scaled(x) + OFFSET\n"
    ),
}

DEMO_RUN = """\
import json
from kcdemo import b
value = b.total(1.0)
stats = b.total.stats
print(json.dumps({"value": value, "hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values())}))
"""


def _run(script: str, path: Path, cwd: Path) -> dict[str, Any]:
    """Run ``script`` in a fresh interpreter with ``path`` first on the import path; its JSON line."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["PYTHONPATH"] = os.pathsep.join([str(path), str(SRC)])
    proc = subprocess.run(
        [sys.executable, "-c", script], cwd=cwd, env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert proc.returncode == 0, proc.stderr
    return dict(json.loads(proc.stdout.strip().splitlines()[-1]))


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert text.count(old) == 1, f"{old!r} is not once in {path}"
    path.write_text(text.replace(old, new))


def test_an_edit_of_what_a_kernel_compiles_in_is_never_served_from_the_cache(tmp_path: Path) -> None:
    pkg = tmp_path / "kcdemo"
    pkg.mkdir()
    for name, text in DEMO.items():
        (pkg / name).write_text(text)

    def run() -> dict[str, Any]:
        return _run(DEMO_RUN, tmp_path, tmp_path)

    first = run()
    assert first == {"value": 2.5, "hits": 0, "misses": 1}
    _edit(pkg / "other.py", "1.0", "2.0")  # not compiled in: the entry stays good
    assert run() == {"value": 2.5, "hits": 1, "misses": 0}
    _edit(pkg / "a.py", "SCALE = 2.0", "SCALE = 3.0")  # an inlined kernel's file
    assert run() == {"value": 3.5, "hits": 0, "misses": 1}
    _edit(pkg / "a.py", "SCALE = 3.0", "SCALE = 2.0")  # reverted: the original code, not the edited one
    _edit(pkg / "consts.py", "0.5", "0.25")  # a constant from a module without kernels
    _edit(pkg / "b.py", "@kernel_jit", "\n@kernel_jit")  # and total moves down a line
    assert run() == {"value": 2.25, "hits": 0, "misses": 1}
    # numba names a function's files by its first line (7, now 8): the files of line 7 are gone
    names = sorted(p.name for p in (pkg / "__pycache__").glob("b.total-*.nb*"))
    assert names and all(n.startswith("b.total-8.") for n in names), names


def test_every_cached_kernel_of_corral_uses_the_kernel_cache() -> None:
    """A kernel added with numba's plain ``njit(cache=True)`` would go stale again."""
    kernels: list[str] = []
    for info in pkgutil.walk_packages(corral.__path__, "corral."):
        module = importlib.import_module(info.name)
        for name, value in vars(module).items():
            if isinstance(value, Dispatcher) and value.py_func.__module__ == info.name:
                kernels.append(f"{info.name}.{name}")
                assert type(value._cache) is KernelCache, f"{info.name}.{name}: use corral._kernel_cache.kernel_jit"
    assert "corral.law_kernels.control" in kernels and len(kernels) > 10


def test_kernel_jit_leaves_other_functions_alone() -> None:
    """Only what kernel_jit decorates gets the kernel cache; numba's own decorator is unchanged."""

    def f(x: float) -> float:
        return x + 1.0

    assert type(njit(cache=True)(f)._cache) is FunctionCache
    assert type(njit(f)._cache) is NullCache
    assert type(kernel_jit()(f)._cache) is NullCache  # type: ignore[attr-defined]
    assert type(kernel_jit(cache=True)(f)._cache) is KernelCache  # type: ignore[attr-defined]


COMPILED_RUN = """\
import json
import corral
from corral.problem import assemble
from corral.scenario import load
from corral.sim import compiled
from corral.sim.engine import simulate
from numba.core.dispatcher import Dispatcher

res = simulate(assemble(load("enclosing", ["duration=0.5"])), engine="compiled")
kernels = [k for k in vars(compiled).values() if isinstance(k, Dispatcher)]
print(json.dumps({
    "file": corral.__file__,
    "engine": res.engine,
    "u": float(res.arrays["u"].sum()),
    "hits": sum(sum(k.stats.cache_hits.values()) for k in kernels),
    "misses": sum(sum(k.stats.cache_misses.values()) for k in kernels),
}))
"""


@pytest.mark.slow
def test_an_edit_of_the_law_kernels_recompiles_the_compiled_loop(tmp_path: Path) -> None:
    """The case of the issue: the compiled loop inlines law_kernels.py; an edit of
    the law there changes what a compiled run computes (it did not: the loop's
    cache entry, keyed on compiled.py alone, was used)."""
    copy = tmp_path / "corral"
    shutil.copytree(SRC / "corral", copy)  # with the cache beside it: the first run may reuse it

    def run() -> dict[str, Any]:
        return _run(COMPILED_RUN, tmp_path, tmp_path)

    before = run()
    assert before["file"] == str(copy / "__init__.py") and before["engine"] == "compiled"
    again = run()
    assert again["u"] == before["u"] and again["misses"] == 0 and again["hits"] > 0
    _edit(copy / "law_kernels.py", "u0 = c * (", "u0 = 0.5 * c * (")
    edited = run()
    assert edited["misses"] > 0 and edited["u"] != before["u"]


def test_the_dependency_key_follows_what_a_kernel_reads() -> None:
    """In process, on kernels defined from text: the key changes with a constant a
    kernel reads, however many calls deep and through a tuple of kernels, and not
    with a global nothing reads."""
    from corral._kernel_cache import dependency_key

    ns: dict[str, Any] = {"kernel_jit": kernel_jit}
    # kernels from text: they have no file, so only their globals count
    exec(
        "SCALE = 2.0\nOFFSETS = (0.5, 1.0)\nUNUSED = 1\n"
        "@kernel_jit(inline='always')\ndef inner(x):\n    return x * SCALE + OFFSETS[0]\n"
        "TABLE = (inner,)\n"
        "@kernel_jit()\ndef outer(x):\n    return TABLE[0](x)\n",
        ns,
    )
    key = dependency_key(ns["outer"].py_func)
    assert dependency_key(ns["outer"].py_func) == key
    ns["UNUSED"] = 2
    assert dependency_key(ns["outer"].py_func) == key
    for name, value in [("SCALE", 3.0), ("OFFSETS", (0.25, 1.0))]:
        old = ns[name]
        ns[name] = value
        assert dependency_key(ns["outer"].py_func) != key, name
        ns[name] = old
    assert dependency_key(ns["outer"].py_func) == key
