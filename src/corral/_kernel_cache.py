"""numba's on-disk cache for corral's kernels, fresh whatever a kernel compiles in.

numba caches a compiled function in ``__pycache__`` beside its file (an index
``*.nbi`` and data files ``*.nbc``) and trusts the cache while that one file is
unchanged.  A kernel also compiles in the kernels it calls (``inline="always"``
or not) and the module globals they read (numba freezes them as constants), and
those may live in other files: the compiled engine's loop inlines
:mod:`corral.law_kernels`, so an edit of ``law_kernels.py`` used to leave the
loop's cache entry in place, and a reverted edit still ran the edited law.

:func:`kernel_jit` is ``numba.njit`` whose cache also checks a *dependency key*
of the function: found by following the global names of its code (and of the
code nested in it), the key covers

- the source file of the function and of every kernel it reaches, however
  many calls deep and in whatever module (also through ``module.name``);
- the value of every plain global those read (numbers, strings, tuples,
  arrays, enums): a constant imported from a module without kernels (the
  compiled engine's layout constants) counts by its value, and a tuple of
  kernels by its kernels;
- the source file of any other object of the package they reference
  (a class, a function).

The key joins numba's own freshness stamp of the cache index, so an entry is
used only while everything it compiled in is unchanged, and a changed key
overwrites the entry in place (numba's handling of a stale index): nothing piles
up.  The index files a kernel left at an earlier line of its file (numba names
them by line number) are removed when it saves a new one.  Only the functions
decorated here are affected; numba's other users keep numba's own cache.

Everything here is used by the decorators alone, when a kernel is first
compiled or loaded (its first call); nothing is done at import time.
"""

from __future__ import annotations

import contextlib
import enum
import functools
import hashlib
import inspect
import os
import re
import sys
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np
from numba.core import caching, dispatcher

# numba's classes, untyped here: this module reaches into their internals (see KernelCache).
_FunctionCache: Any = caching.FunctionCache
_IndexDataCacheFile: Any = caching.IndexDataCacheFile
_Dispatcher: Any = dispatcher.Dispatcher

_F = TypeVar("_F", bound=Callable[..., Any])

#: Simple values whose repr is their identity.
_PLAIN = (bool, int, float, complex, str, bytes, type(None))


def kernel_jit(**options: Any) -> Callable[[_F], _F]:
    """``numba.njit(**options)``; with ``cache=True`` the cache is :class:`KernelCache`.

    Use it where ``@njit(cache=True, ...)`` would go: ``@kernel_jit(cache=True,
    inline="always")``.  Without ``cache`` (or with ``NUMBA_DISABLE_JIT=1``) it
    is ``njit`` itself.

    Parameters
    ----------
    **options
        numba's ``njit`` options; ``cache`` selects this module's cache.

    Returns
    -------
    callable
        A decorator of a Python function, giving its numba dispatcher.
    """
    from numba import njit

    cache = bool(options.pop("cache", False))

    def decorate(fn: _F) -> _F:
        jitted: Any = njit(**options)(fn)
        if cache and isinstance(jitted, _Dispatcher):
            # What Dispatcher.enable_caching does (njit(cache=True)), with this cache.
            jitted._cache = KernelCache(jitted.py_func)
        return cast(_F, jitted)

    return decorate


class KernelCache(_FunctionCache):  # type: ignore[misc]
    """numba's cache of one function, fresh only while its :func:`dependency_key` is unchanged.

    See the module docstring.

    Parameters
    ----------
    py_func : callable
        The Python function of the dispatcher.
    """

    def __init__(self, py_func: Callable[..., Any]) -> None:
        super().__init__(py_func)
        self._cache_file = _Index(
            self._cache_path, self._impl.filename_base, self._impl.locator.get_source_stamp(), py_func
        )

    def save_overload(self, sig: Any, data: Any) -> None:
        """Save a compiled overload as numba does, then remove the files it left at old line numbers."""
        super().save_overload(sig, data)
        _prune_moved(Path(self._cache_path), self._impl.filename_base)


class _Index(_IndexDataCacheFile):  # type: ignore[misc]
    """numba's index file of one function, stamped with the function's dependency key too.

    Its freshness stamp is numba's (the function's own file) together with the
    function's dependency key, computed when first needed (the first call, once
    every module is imported).
    """

    def __init__(self, cache_path: str, filename_base: str, source_stamp: Any, py_func: Callable[..., Any]) -> None:
        self._py_func = py_func
        self._key: str | None = None
        super().__init__(cache_path, filename_base, source_stamp)

    @property
    def _source_stamp(self) -> Any:
        if self._key is None:
            self._key = dependency_key(self._py_func)
        return (self._file_stamp, self._key)

    @_source_stamp.setter
    def _source_stamp(self, stamp: Any) -> None:
        self._file_stamp = stamp


def dependency_key(fn: Callable[..., Any]) -> str:
    """A hash of everything ``fn`` compiles in (see the module docstring).

    Parameters
    ----------
    fn : callable
        A Python function (a kernel's ``py_func``).

    Returns
    -------
    str
        A SHA-256 hex digest: equal keys mean the same sources and the same global
        values.

    Examples
    --------
    >>> from corral import law_kernels
    >>> key = dependency_key(law_kernels.control.py_func)
    >>> len(key), key == dependency_key(law_kernels.control.py_func)
    (64, True)
    """
    root = _package_root(fn)
    tokens: set[str] = set()
    seen: set[int] = set()
    _walk(fn, root, tokens, seen)
    digest = hashlib.sha256()
    for t in sorted(tokens):
        digest.update(t.encode("utf-8", "backslashreplace"))
        digest.update(b"\0")
    return digest.hexdigest()


def _package_root(fn: Callable[..., Any]) -> Path | None:
    """The folder of the top-level package ``fn`` belongs to (corral's, for corral's kernels)."""
    top = (getattr(fn, "__module__", None) or "").partition(".")[0]
    module = sys.modules.get(top)
    file = getattr(module, "__file__", None)
    if file is None:
        return None
    path = Path(file).resolve()
    return path.parent if path.name == "__init__.py" else None


def _inside(path: str | None, root: Path | None) -> bool:
    if path is None or root is None:
        return False
    try:
        return Path(path).resolve().is_relative_to(root)
    except (OSError, ValueError):
        return False


@functools.cache
def _file_hash(path: str, mtime_ns: int, size: int) -> str:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def _source_token(path: str) -> str:
    st = os.stat(path)
    return f"file {Path(path).name} {_file_hash(path, st.st_mtime_ns, st.st_size)}"


def _codes(code: types.CodeType) -> Iterator[types.CodeType]:
    """``code`` and the code objects nested in it (comprehensions, inner functions)."""
    yield code
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            yield from _codes(c)


def _walk(fn: Callable[..., Any], root: Path | None, tokens: set[str], seen: set[int]) -> None:
    """Add the tokens of function ``fn`` and of everything it references."""
    if id(fn) in seen:
        return
    seen.add(id(fn))
    file = inspect.getsourcefile(fn) or inspect.getfile(fn)
    if os.path.exists(file):
        tokens.add(_source_token(file))
    names = {n for c in _codes(fn.__code__) for n in c.co_names}
    env = fn.__globals__
    for name in sorted(names):
        if name not in env:
            continue  # an attribute name, or a builtin
        value = env[name]
        if isinstance(value, types.ModuleType):
            if _inside(getattr(value, "__file__", None), root):
                tokens.add(_source_token(value.__file__))  # type: ignore[arg-type]
                for attr in sorted(names):  # module.name: what the code reads from it
                    if attr in vars(value):
                        _token(f"{value.__name__}.{attr}", vars(value)[attr], root, tokens, seen)
            continue
        _token(name, value, root, tokens, seen)


def _token(name: str, value: Any, root: Path | None, tokens: set[str], seen: set[int]) -> None:
    """Add the token of the global ``name`` bound to ``value``."""
    if isinstance(value, _Dispatcher):
        tokens.add(f"kernel {name} {sorted((k, repr(v)) for k, v in value.targetoptions.items())}")
        _walk(value.py_func, root, tokens, seen)
        return
    text = _value(value)
    if text is not None:
        tokens.add(f"value {name} {text}")
        return
    if isinstance(value, tuple | list):  # a table of kernels, say
        for i, item in enumerate(value):
            _token(f"{name}[{i}]", item, root, tokens, seen)
        return
    owner = value if inspect.isclass(value) or inspect.isfunction(value) else type(value)
    try:  # a class or function of the package (or an object of one of its classes): its file
        file = inspect.getsourcefile(owner)
    except (TypeError, OSError):  # built in, or without a source file: not the package's
        file = None
    if _inside(file, root):
        tokens.add(_source_token(file))  # type: ignore[arg-type]


def _value(v: Any, depth: int = 0) -> str | None:
    """The identity of a plain value (what numba would freeze as a constant), else None."""
    if depth > 8:
        return None
    if isinstance(v, enum.Enum):
        return f"{type(v).__qualname__}.{v.name}={_value(v.value, depth + 1)}"
    if isinstance(v, _PLAIN):
        return f"{type(v).__name__}:{v!r}"
    if isinstance(v, np.generic):
        return f"{v.dtype.str}:{v!r}"
    if isinstance(v, np.ndarray):
        data = np.ascontiguousarray(v)
        return f"array {data.dtype.str} {data.shape} {hashlib.sha256(data.tobytes()).hexdigest()}"
    if isinstance(v, tuple | list | frozenset):
        parts = [_value(x, depth + 1) for x in v]
        if any(p is None for p in parts):
            return None
        texts = [str(p) for p in parts]
        inner = sorted(texts) if isinstance(v, frozenset) else texts
        return f"{type(v).__name__}({', '.join(inner)})"
    return None


def _prune_moved(cache_path: Path, filename_base: str) -> None:
    """Remove the index and data files the same function left at other line numbers of its file.

    Those are ``name-LINE.pyXY.nbi`` / ``name-LINE.pyXY.N.nbc``.
    """
    m = re.fullmatch(r"(.*)-(\d+)(\.py\d+.*)", filename_base)
    if m is None:
        return
    name, line, version = m.groups()
    pattern = re.compile(re.escape(name) + r"-(\d+)" + re.escape(version) + r"(\.nbi|\.\d+\.nbc)")
    try:
        entries = list(os.scandir(cache_path))
    except OSError:
        return
    for entry in entries:
        hit = pattern.fullmatch(entry.name)
        if hit is not None and hit[1] != line:
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
