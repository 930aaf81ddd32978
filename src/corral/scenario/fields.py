"""The validation toolkit: a :class:`Table` being read, and converters that turn one
raw value into a typed one or say, in a few words, what is wrong with it.

A converter takes ``(value, key)`` and returns the typed value or raises
:class:`Bad` with the problem ("must be positive, got -1"); :meth:`Table.get`
turns that into a :class:`~corral.errors.ScenarioError` naming the file and the
field (``followers[R2].pose``).  :meth:`Table.done` rejects every key nobody
asked for, so unknown keys are errors everywhere.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, NoReturn, TypeVar

import numpy as np

from ..errors import ScenarioError

T = TypeVar("T")
#: A converter: raw value and its key in, typed value out (or :class:`Bad`).
Converter = Callable[[Any, str], T]

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


class Bad(Exception):
    """What is wrong with one value (the message is the problem, without the field)."""


class Table:
    """A mapping being validated: typed getters that name the field on error,
    and :meth:`done` that rejects whatever key nobody asked for."""

    def __init__(self, data: Any, source: str, path: str) -> None:
        self.source, self.path = source, path
        if not isinstance(data, Mapping):
            self.fail("", f"must be a table, got {kind(data)}")
        self.data: Mapping[str, Any] = data
        self.used: set[str] = set()

    def field(self, key: str) -> str:
        """The dotted name of ``key`` in this table, as messages show it."""
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key: str, problem: str) -> NoReturn:
        """Raise the :class:`~corral.errors.ScenarioError` for ``key`` (or the table itself)."""
        raise ScenarioError(self.source, self.field(key) if key else self.path, problem)

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, conv: Converter[Any], default: Any = ..., required: bool = False) -> Any:
        """``conv`` of the value at ``key``; ``default`` when absent (absent and no
        default, or ``required``: a "missing required key" error)."""
        self.used.add(key)
        if key not in self.data:
            if required or default is ...:
                self.fail(key, "missing required key")
            return default
        try:
            return conv(self.data[key], key)
        except Bad as e:
            self.fail(key, str(e))

    def table(self, key: str, default: Any = None) -> Table:
        """The sub-table at ``key`` (``default``, or an empty table, when absent)."""
        self.used.add(key)
        return Table(self.data.get(key, {} if default is None else default), self.source, self.field(key))

    def done(self) -> None:
        """Reject the first key that no getter asked for."""
        extra = [k for k in self.data if k not in self.used]
        if extra:
            self.fail(extra[0], "unknown key")


def entries(top: Table, key: str, required: bool = True) -> list[Table]:
    """The entries of the array of tables ``[[key]]``, each named by its id when it
    has one (``followers[R2]``), else by its index (``edges[0]``)."""
    top.used.add(key)
    raw = top.data.get(key)
    if raw is None:
        if required:
            top.fail(key, "missing: at least one entry is needed")
        return []
    if not isinstance(raw, list):
        top.fail(key, f"must be an array of tables ([[{key}]]), got {kind(raw)}")
    out = []
    for i, item in enumerate(raw):
        ident_ = item.get("id") if isinstance(item, Mapping) else None
        label = f"{key}[{ident_}]" if isinstance(ident_, str) and ident_ else f"{key}[{i}]"
        out.append(Table(item, top.source, label))
    return out


def unique_ids(tables: Iterable[Table], what: str) -> list[str]:
    """The ``id`` of every entry, in order; a duplicate is an error on its entry."""
    seen: list[str] = []
    known: set[str] = set()  # for the membership test: a swarm has 10^5 ids
    for t in tables:
        i = t.get("id", ident, required=True)
        if i in known:
            t.fail("id", f"duplicate {what} id {i!r}")
        seen.append(i)
        known.add(i)
    return seen


# ----------------------------------------------------------------------------- converters


def kind(v: Any) -> str:
    """What a raw value is, for messages ("a string", "an array", ...)."""
    return {bool: "a boolean", str: "a string", list: "an array", dict: "a table"}.get(
        type(v), "a number" if isinstance(v, int | float) else type(v).__name__
    )


def number(v: Any, _: str = "") -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise Bad(f"must be a number, got {kind(v)}")
    if not math.isfinite(v):
        raise Bad(f"must be finite, got {v}")
    return float(v)


def positive(v: Any, _: str = "") -> float:
    x = number(v)
    if x <= 0:
        raise Bad(f"must be positive, got {x:g}")
    return x


def nonnegative(v: Any, _: str = "") -> float:
    x = number(v)
    if x < 0:
        raise Bad(f"must be non-negative, got {x:g}")
    return x


def boolean(v: Any, _: str = "") -> bool:
    if not isinstance(v, bool):
        raise Bad(f"must be true or false, got {kind(v)}")
    return v


def integer(v: Any, _: str = "") -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise Bad(f"must be an integer, got {kind(v)}")
    return int(v)


def positive_integer(v: Any, _: str = "") -> int:
    x = integer(v)
    if x < 1:
        raise Bad(f"must be a positive integer, got {x}")
    return x


def string(v: Any, _: str = "") -> str:
    if not isinstance(v, str):
        raise Bad(f"must be a string, got {kind(v)}")
    return v


def ident(v: Any, _: str = "") -> str:
    """An id: any string with something other than blanks in it."""
    s = string(v)
    if not s.strip():
        raise Bad("must not be empty")
    return s


def run_name(v: Any, _: str = "") -> str:
    """A scenario name: it names the output folder, so no path separators."""
    s = string(v)
    if not NAME.fullmatch(s):
        raise Bad(f"must be letters, digits, '.', '_' or '-' (it names the output folder), got {s!r}")
    return s


def choice(options: Sequence[str]) -> Converter[str]:
    """A converter accepting one of ``options``."""

    def conv(v: Any, _: str = "") -> str:
        s = string(v)
        if s not in options:
            raise Bad(f"must be one of {', '.join(repr(o) for o in options)}, got {s!r}")
        return s

    return conv


def vector(n: int, elem: Converter[float] = number) -> Converter[tuple[float, ...]]:
    """A converter accepting an array of ``n`` numbers (each checked by ``elem``)."""

    def conv(v: Any, k: str = "") -> tuple[float, ...]:
        if not isinstance(v, list) or len(v) != n:
            raise Bad(
                f"must be an array of {n} numbers, got {kind(v) if not isinstance(v, list) else f'{len(v)} entries'}"
            )
        try:
            return tuple(elem(x, k) for x in v)
        except Bad as e:
            raise Bad(f"every entry {e}") from None

    return conv


def points(v: Any, k: str = "") -> tuple[tuple[float, float], ...]:
    """An array of ``[x, y]`` points (possibly empty)."""
    if not isinstance(v, list):
        raise Bad(f"must be an array of [x, y] points, got {kind(v)}")
    try:
        return tuple(vector(2)(p, k) for p in v)  # type: ignore[misc]
    except Bad as e:
        raise Bad(f"every point {e}") from None


def id_list(v: Any, _: str = "") -> tuple[str, ...]:
    """An array of ids (possibly empty)."""
    if not isinstance(v, list):
        raise Bad(f"must be an array of ids, got {kind(v)}")
    try:
        return tuple(ident(x) for x in v)
    except Bad as e:
        raise Bad(f"every entry {e}") from None


def spd_matrix(n: int) -> Converter[tuple[tuple[float, ...], ...]]:
    """A converter accepting a symmetric positive definite n x n matrix, given as
    its ``n`` diagonal entries or as ``n`` rows; the result is always the rows."""

    def conv(v: Any, k: str = "") -> tuple[tuple[float, ...], ...]:
        if isinstance(v, list) and len(v) == n and all(not isinstance(x, list) for x in v):
            m = np.diag(vector(n)(v, k))
        elif isinstance(v, list) and len(v) == n:
            m = np.array([vector(n)(r, k) for r in v])
        else:
            raise Bad(f"must be {n} diagonal entries or an {n}x{n} array")
        if not np.allclose(m, m.T, rtol=0, atol=1e-12 * max(1.0, np.abs(m).max())):
            raise Bad("must be symmetric")
        if np.linalg.eigvalsh(m).min() <= 0:
            raise Bad("must be positive definite")
        return tuple(tuple(float(x) for x in r) for r in m)

    return conv


def c_value(v: Any, _: str = "") -> float | None:
    """The coupling gain: a positive number, or ``"auto"`` (None)."""
    if v == "auto":
        return None
    if isinstance(v, str):
        raise Bad(f'must be a positive number or "auto", got {v!r}')
    return positive(v)
