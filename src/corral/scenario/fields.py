"""The validation toolkit: a :class:`Table` being read, and converters.

A converter turns one raw value into a typed one or says, in a few words, what
is wrong with it.

A converter takes ``(value, key)`` and returns the typed value or raises
:class:`Bad` with the problem ("must be positive, got -1"); :meth:`Table.get`
turns that into a :class:`~corral.errors.ScenarioError` naming the file and the
field (``followers[R2].pose``).  :meth:`Table.done` rejects every key nobody
asked for, so unknown keys are errors everywhere.
"""

from __future__ import annotations

import datetime
import difflib
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, NoReturn, TypeVar

from ..errors import ScenarioError

T = TypeVar("T")
#: A converter: raw value and its key in, typed value out (or :class:`Bad`).
Converter = Callable[[Any, str], T]

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
#: An id: letters, digits, '_' and '-' (no dots: dots separate the parts of a ``--set`` key).
ID = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_-]*")
#: Longest id or scenario name (characters).
MAX_ID = 64
#: Longest description (characters).
MAX_LINE = 300
#: Largest magnitude of a coordinate, angle, size, speed or acceleration (SI units):
#: beyond it the motion cannot be computed in floating point (squares overflow or
#: a step is lost in rounding).
MAX_MAGNITUDE = 1e6
#: Smallest positive size, mass or limit (SI units).
MIN_MAGNITUDE = 1e-9
#: Longest value or key shown in a message (characters).
SHOWN = 40

_ROBOT = ("radius", "head_offset", "mass", "inertia", "max_speed", "max_angular_speed", "max_force", "max_torque")
#: Every key each table of a scenario file can hold, by its path without entry labels
#: (``followers[R2]`` is ``followers``, ``subgroups[G1].formation`` is
#: ``subgroups.formation``): what "did you mean" suggests from, and what it never
#: calls unknown.  ``tests/test_did_you_mean.py`` keeps it equal to what the readers ask for.
KNOWN_KEYS: dict[str, frozenset[str]] = {
    k: frozenset(v)
    for k, v in {
        "": (
            "name", "description", "duration", "dt", "control_rate", "dynamics", "seed", "log_every", "tolerance",
            "controller", "robot", "divergence", "swarm", "targets", "subgroups", "followers", "edges", "world",
            "boxes", "transport", "randomize", "obstacles", "safety", "runtime",
        ),
        "controller": ("law", "c", "c_safety", "mu", "kappa", "Q", "R", "feedforward"),
        "robot": _ROBOT,
        "divergence": ("growth", "min_error"),
        "swarm": ("size", "subgroups", "radius", "angular_speed", "spacing", "start_radius", "link_weight"),
        "targets": (
            "id", "motion", "position", "velocity", "waypoints", "speed", "max_accel", "center", "radius",
            "angular_speed", "phase", "amplitude", "frequency", "closed",
        ),
        "subgroups": ("id", "targets", "formation", "topology", "informed", "weight"),
        "subgroups.formation": (
            "shape", "radius", "angular_speed", "rotation", "offsets", "box", "robots", "clearance", "speed",
            "max_accel",
        ),
        "followers": ("id", "subgroup", "pose", *_ROBOT),
        "edges": ("from", "to", "weight"),
        "world": ("size", "walls", "substep", "contact_friction"),
        "boxes": ("id", "size", "position", "heading", "mass", "friction", "goal"),
        "transport": ("hold_back", "hold_threshold", "deliver_tolerance", "hold_ramp"),
        "randomize": ("pose", "target_position"),
        "obstacles": ("id", "shape", "center", "radius", "vertices", "points"),
        "safety": (
            "method", "margin", "range", "k1", "k0", "brake", "speed_gain", "apf_gain", "apf_distance",
            "apf_range", "apf_damping", "deadlock_distance", "deadlock_speed", "deadlock_bias",
        ),
        "runtime": (
            "predict", "max_delay", "stale_timeout", "stop_after", "tracker_rate", "tracker_noise",
            "tracker_heading_noise", "tracker_latency", "command", "key_prefix",
        ),
    }.items()
}  # fmt: skip
#: How close (difflib's ratio) an unknown key must be to a known one to be suggested.
CLOSE = 0.75


def known_keys(path: str) -> frozenset[str]:
    """The keys a table of this path can hold (:data:`KNOWN_KEYS`; empty for a path not listed).

    Examples
    --------
    >>> sorted(known_keys("world"))
    ['contact_friction', 'size', 'substep', 'walls']
    """
    return KNOWN_KEYS.get(re.sub(r"\[[^\]]*\]", "", path), frozenset())


def did_you_mean(key: str, options: Iterable[str]) -> str:
    """`` (did you mean 'k'?)`` for the option closest to ``key``, or ``""`` when none is close.

    Examples
    --------
    >>> did_you_mean("angular_sped", ["radius", "angular_speed"])
    " (did you mean 'angular_speed'?)"
    >>> did_you_mean("colour", ["radius", "angular_speed"])
    ''
    """
    best = difflib.get_close_matches(key, sorted(o for o in options if o != key), n=1, cutoff=CLOSE)
    return f" (did you mean {printable(best[0])!r}?)" if best else ""


class Bad(Exception):
    """What is wrong with one value (the message is the problem, without the field)."""


class Table:
    """A mapping being validated.

    Typed getters name the field on error, and :meth:`done` rejects whatever key
    nobody asked for.

    Parameters
    ----------
    data : Any
        The raw value; anything but a mapping is an error.
    source : str
        The file, for messages.
    path : str
        The table's dotted name (``""`` for the top level, ``followers[R2]``).

    Raises
    ------
    ScenarioError
        ``data`` is not a table, or holds a key that is not one of
        :func:`known_keys` but close to one it lacks (a typo: reported first,
        before whatever else it causes).

    Examples
    --------
    >>> t = Table({"radius": 0.04, "mass": -1.0, "colour": "red"}, "a.toml", "robot")
    >>> t.get("radius", positive)
    0.04
    >>> t.get("inertia", positive, 1.6e-4)
    0.00016
    >>> t.get("mass", positive)
    Traceback (most recent call last):
    ...
    corral.errors.ScenarioError: a.toml: robot.mass: must be positive, got -1
    >>> t.done()
    Traceback (most recent call last):
    ...
    corral.errors.ScenarioError: a.toml: robot.colour: unknown key
    """

    def __init__(self, data: Any, source: str, path: str) -> None:
        self.source, self.path = source, path
        if not isinstance(data, Mapping):
            self.fail("", f"must be a table, got {kind(data)}")
        self.data: Mapping[str, Any] = data
        self.used: set[str] = set()
        known = known_keys(path)
        for k in data if known else ():  # a typo is the first thing said about its table, whatever it causes
            if k not in known and (hint := did_you_mean(k, known.difference(data))):
                self.fail(k, "unknown key" + hint)

    def field(self, key: str) -> str:
        """The dotted name of ``key`` in this table, as messages show it.

        A key that is not printable or too long is shown escaped and cut.
        """
        k = printable(key)
        return f"{self.path}.{k}" if self.path else k

    def fail(self, key: str, problem: str) -> NoReturn:
        """Raise the :class:`~corral.errors.ScenarioError` for ``key`` (or the table itself)."""
        raise ScenarioError(self.source, self.field(key) if key else self.path, problem)

    def has(self, key: str) -> bool:
        """Whether the table holds ``key`` (it is not marked as asked for)."""
        return key in self.data

    def get(self, key: str, conv: Converter[Any], default: Any = ..., required: bool = False) -> Any:
        """The value at ``key``, converted; marks ``key`` as asked for.

        Parameters
        ----------
        key : str
            The key.
        conv : Converter
            ``conv(value, key)`` returns the typed value or raises :class:`Bad`.
        default : Any, optional
            Returned when the key is absent; without one the key is required.
        required : bool, optional
            The key must be there even though a default is given.

        Returns
        -------
        Any
            ``conv`` of the value, or ``default``.

        Raises
        ------
        ScenarioError
            Naming the field: the converter's problem, or "missing required key".
        """
        self.used.add(key)
        if key not in self.data:
            if required or default is ...:
                self.misspelt(key)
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

    def misspelt(self, key: str) -> None:
        """Reject an unknown key of this table close to ``key``, which is missing, as its misspelling.

        A typo of a required key is reported as the typo (``angular_sped: unknown
        key (did you mean 'angular_speed'?)``), not as the key it was meant to be
        missing.  A key this table can hold (:func:`known_keys`) is never taken
        for a typo.
        """
        known = known_keys(self.path) | self.used
        for k in self.data:
            if k not in known and did_you_mean(k, [key]):
                self.fail(k, "unknown key" + did_you_mean(k, [key]))

    def done(self) -> None:
        """Reject a key that no getter asked for, with the closest known key when one is close.

        A key with a close known one (a typo) is reported before one without.
        """
        extra = [k for k in self.data if k not in self.used]
        if extra:
            options = self.used | known_keys(self.path)
            k = next((k for k in extra if did_you_mean(k, options)), extra[0])  # a typo first
            self.fail(k, "unknown key" + did_you_mean(k, options))


def entries(top: Table, key: str, required: bool = True) -> list[Table]:
    """The entries of the array of tables ``[[key]]``.

    Each is named by its id when it has one (``followers[R2]``), else by its
    index (``edges[0]``).

    Parameters
    ----------
    top : Table
        The table holding the array.
    key : str
        The array's key.
    required : bool, optional
        At least one entry is needed.

    Returns
    -------
    list of Table

    Raises
    ------
    ScenarioError
        Not an array of tables, or empty (or absent) when required.
    """
    top.used.add(key)
    raw = top.data.get(key)
    if raw is None:
        if required:
            top.misspelt(key)
            top.fail(key, "missing: at least one entry is needed")
        return []
    if not isinstance(raw, list):
        top.fail(key, f"must be an array of tables ([[{key}]]), got {kind(raw)}")
    if required and not raw:
        top.fail(key, "must hold at least one entry, got an empty array")
    return [Table(item, top.source, f"{key}[{entry_label(item, i)}]") for i, item in enumerate(raw)]


def is_id(v: Any) -> bool:
    """Whether ``v`` is a valid id (see :func:`ident`)."""
    return isinstance(v, str) and len(v) <= MAX_ID and ID.fullmatch(v) is not None


def entry_label(item: Any, index: int) -> str:
    """How messages name an entry of an array of tables.

    Its id when it has a valid one, else its index (``followers[R2]``, ``edges[0]``).
    """
    i = item.get("id") if isinstance(item, Mapping) else None
    return i if isinstance(i, str) and is_id(i) else str(index)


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


# ----------------------------------------------------------------------------- messages


def printable(s: str, limit: int = SHOWN) -> str:
    r"""``s`` for a one-line message, at most ``limit`` characters.

    Characters that are not printable are escaped (a newline or an ANSI escape
    never reaches the terminal raw).

    Examples
    --------
    >>> printable("R1\n\x1b[31m")
    'R1\\n\\x1b[31m'
    """
    out = "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in s)
    return out if len(out) <= limit else out[: limit - 3] + "..."


def shown(v: Any, limit: int = SHOWN) -> str:
    """A raw value as a message quotes it: its ``repr``, one line, at most ``limit`` characters."""
    r = repr(v)
    return printable(r if len(r) <= 4 * limit else r[: 4 * limit], limit)


def magnitude_text(x: float) -> str:
    """1e6 and 1e-9 as people write them (not 1e+06)."""
    return f"{x:.0e}".replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")


# ----------------------------------------------------------------------------- converters


def kind(v: Any) -> str:
    """What a raw value is, for messages ("a string", "an array", ...)."""
    if isinstance(v, datetime.date | datetime.time):
        return "a date or time"
    return {bool: "a boolean", str: "a string", list: "an array", dict: "a table"}.get(
        type(v), "a number" if isinstance(v, int | float) else type(v).__name__
    )


#: Largest magnitude of a whole number (int64).
MAX_INT = 2**63 - 1


def _huge(v: int) -> str:
    """How to name an integer too large for a float or an int64, without printing it."""
    digits = int(v.bit_length() * math.log10(2)) + 1
    return f"an integer of about {digits} digits"


def number(v: Any, _: str = "") -> float:
    """A finite number (not a boolean), as a float."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise Bad(f"must be a number, got {kind(v)}")
    if isinstance(v, int) and v.bit_length() > 1023:  # beyond any float: float(v) would raise
        raise Bad(f"must be a finite number (at most about 1.8e308 in size), got {_huge(v)}")
    if not math.isfinite(v):
        raise Bad(f"must be finite, got {v}")
    return float(v)


def positive(v: Any, _: str = "") -> float:
    """A finite number above 0."""
    x = number(v)
    if x <= 0:
        raise Bad(f"must be positive, got {x:g}")
    return x


def nonnegative(v: Any, _: str = "") -> float:
    """A finite number at least 0."""
    x = number(v)
    if x < 0:
        raise Bad(f"must be non-negative, got {x:g}")
    return x


def boolean(v: Any, _: str = "") -> bool:
    """``true`` or ``false``."""
    if not isinstance(v, bool):
        raise Bad(f"must be true or false, got {kind(v)}")
    return v


def bounded(v: Any, _: str = "") -> float:
    """A number within +-:data:`MAX_MAGNITUDE` (a coordinate, velocity, angle or rate)."""
    x = number(v)
    if abs(x) > MAX_MAGNITUDE:
        lim = magnitude_text(MAX_MAGNITUDE)
        raise Bad(f"must be between -{lim} and {lim} (SI units), got {x:g}")
    return x


def bounded_positive(v: Any, _: str = "") -> float:
    """A positive size, mass, speed, acceleration or limit.

    Between :data:`MIN_MAGNITUDE` and :data:`MAX_MAGNITUDE`.
    """
    x = positive(v)
    if not MIN_MAGNITUDE <= x <= MAX_MAGNITUDE:
        lo, hi = magnitude_text(MIN_MAGNITUDE), magnitude_text(MAX_MAGNITUDE)
        raise Bad(f"must be between {lo} and {hi} (SI units), got {x:g}")
    return x


def integer(v: Any, _: str = "") -> int:
    """A whole number (``2.0`` and ``1e3`` are accepted as 2 and 1000)."""
    if isinstance(v, float) and math.isfinite(v) and v.is_integer():
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int):
        raise Bad(f"must be a whole number, got {f'{v:g}' if isinstance(v, float) else kind(v)}")
    if not -MAX_INT - 1 <= v <= MAX_INT:  # a 64-bit integer, as TOML's own
        raise Bad(f"must be a whole number from {-MAX_INT - 1} to {MAX_INT}, got {_huge(v)}")
    return int(v)


def positive_integer(v: Any, _: str = "") -> int:
    """A whole number at least 1 (see :func:`integer`)."""
    x = integer(v)
    if x < 1:
        raise Bad(f"must be a positive whole number, got {x}")
    return x


def string(v: Any, _: str = "") -> str:
    """A string, as it is."""
    if not isinstance(v, str):
        raise Bad(f"must be a string, got {kind(v)}")
    return v


def ident(v: Any, _: str = "") -> str:
    """An id: letters, digits, '_' or '-', at most :data:`MAX_ID` characters.

    Ids label pictures and messages, and ``--set`` addresses entries by them.
    """
    s = string(v)
    if not s.strip():
        raise Bad("must not be empty")
    if len(s) > MAX_ID:
        raise Bad(f"must be at most {MAX_ID} characters, got {len(s)}")
    if not ID.fullmatch(s):
        raise Bad(f"must be letters, digits, '_' or '-', got {shown(s)}")
    return s


def run_name(v: Any, _: str = "") -> str:
    """A scenario name: it names the output folder, so no path separators."""
    s = string(v)
    if len(s) > MAX_ID:
        raise Bad(f"must be at most {MAX_ID} characters (it names the output folder), got {len(s)}")
    if not NAME.fullmatch(s):
        raise Bad(f"must be letters, digits, '.', '_' or '-' (it names the output folder), got {shown(s)}")
    return s


def line(v: Any, _: str = "") -> str:
    """One line of printable text (a description), at most :data:`MAX_LINE` characters."""
    s = string(v)
    bad = next((i for i, ch in enumerate(s) if not ch.isprintable()), None)
    if bad is not None:
        raise Bad(
            f"must be one line of printable text; character {bad + 1} is U+{ord(s[bad]):04X} "
            "(a line break, tab, escape or other control character)"
        )
    if len(s) > MAX_LINE:
        raise Bad(f"must be at most {MAX_LINE} characters, got {len(s)}")
    return s


def choice(options: Sequence[str]) -> Converter[str]:
    """A converter accepting one of ``options``."""

    def conv(v: Any, _: str = "") -> str:
        s = string(v)
        if s not in options:
            same = [o for o in options if o.lower() == s.lower()]  # "Ring" is 'ring'; "rng" is close to it
            hint = f" (did you mean {same[0]!r}?)" if same else did_you_mean(s, options)
            raise Bad(f"must be one of {', '.join(repr(o) for o in options)}, got {shown(s)}{hint}")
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
    """An array of ``[x, y]`` points (possibly empty), each coordinate :func:`bounded`."""
    if not isinstance(v, list):
        raise Bad(f"must be an array of [x, y] points, got {kind(v)}")
    out = []
    for i, p in enumerate(v):
        try:
            out.append(vector(2, bounded)(p, k))
        except Bad as e:
            raise Bad(f"point {i + 1}: {e}") from None
    return tuple(out)  # type: ignore[arg-type]


def id_list(v: Any, _: str = "") -> tuple[str, ...]:
    """An array of ids (possibly empty)."""
    if not isinstance(v, list):
        raise Bad(f"must be an array of ids, got {kind(v)}")
    try:
        return tuple(ident(x) for x in v)
    except Bad as e:
        raise Bad(f"every entry {e}") from None


def spd_matrix(n: int) -> Converter[tuple[tuple[float, ...], ...]]:
    """A converter accepting a symmetric positive definite n x n matrix.

    Given as its ``n`` diagonal entries or as ``n`` rows; the result is always
    the rows.

    Examples
    --------
    >>> spd_matrix(2)([1.0, 2.0], "R")
    ((1.0, 0.0), (0.0, 2.0))
    >>> spd_matrix(2)([[1.0, 2.0], [2.0, 1.0]], "R")
    Traceback (most recent call last):
    ...
    corral.scenario.fields.Bad: must be positive definite
    """

    def conv(v: Any, k: str = "") -> tuple[tuple[float, ...], ...]:
        import numpy as np  # here, so that reading a scenario file without matrices needs no numpy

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
        raise Bad(f'must be a positive number or "auto", got {shown(v)}')
    return positive(v)
