"""Where scenarios come from: the built-in files, paths and TOML text.

The built-in files are shipped in ``builtin/``; every error names the file (or
the ``--set`` argument at fault).

A scenario file is a regular file of at most :data:`MAX_FILE_BYTES`, UTF-8 (a
byte-order mark is accepted and dropped); its size is checked before it is read.
"""

from __future__ import annotations

import codecs
import difflib
import os
import stat
import tomllib
from collections.abc import Sequence
from importlib import resources
from importlib.abc import Traversable
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from .overrides import apply_overrides, blame
from .sections import from_dict
from .spec import Scenario

#: Largest scenario file read (bytes); the built-ins are a few kB.
MAX_FILE_BYTES = 16 * 2**20


def _builtin_dir() -> Traversable:
    return resources.files(__package__ or "corral.scenario").joinpath("builtin")


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with corral (``corral/scenario/builtin/*.toml``)."""
    return sorted(p.name[:-5] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def builtin_path(name: str) -> Path:
    """The file of the built-in scenario ``name``, with its comments (``corral show NAME``).

    Parameters
    ----------
    name : str
        A built-in's name (:func:`builtin_names`).

    Returns
    -------
    Path

    Raises
    ------
    ScenarioError
        Not a built-in: naming the closest one, if any, and every one.

    Examples
    --------
    >>> builtin_path("enclosing").name
    'enclosing.toml'
    >>> builtin_path("enclosin")
    Traceback (most recent call last):
    ...
    corral.errors.ScenarioError: enclosin: no built-in scenario of that name (did you mean 'enclosing'?; built-ins: \
cluster, enclosing, formation, moving-targets, obstacles, rendezvous, swap, swarm, transport)
    """
    names = builtin_names()
    if name not in names:
        raise ScenarioError(
            name, "", f"no built-in scenario of that name ({_closest(name, names)}built-ins: {', '.join(names)})"
        )
    return Path(str(_builtin_dir().joinpath(f"{name}.toml")))


def _closest(name: str, names: Sequence[str]) -> str:
    """``"did you mean 'x'?; "`` for the name closest to ``name``, or ``""`` when none is close."""
    near = difflib.get_close_matches(name, names, n=1, cutoff=0.6)
    return f"did you mean {near[0]!r}?; " if near else ""


def _stat(p: Path) -> os.stat_result | None:
    try:
        return p.stat()
    except (FileNotFoundError, NotADirectoryError):
        return None
    except (OSError, ValueError) as e:  # permission on a parent, a loop of links, a name too long, a NUL byte
        raise ScenarioError(str(p), "", f"cannot read: {getattr(e, 'strerror', None) or e}") from None


def resolve(name_or_path: str | Path) -> Path:
    """A path to an existing regular file, or the path of a built-in scenario by name.

    A built-in name wins over a folder of that name.

    Parameters
    ----------
    name_or_path : str or Path
        A file or the name of a built-in (:func:`builtin_names`).

    Returns
    -------
    Path

    Raises
    ------
    ScenarioError
        No such file or built-in, a folder, or not a regular file.
    """
    p = Path(name_or_path)
    st = _stat(p)
    if st is not None and stat.S_ISREG(st.st_mode):
        return p
    name = str(name_or_path)
    if name in builtin_names():
        return builtin_path(name)
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise ScenarioError(name, "", "is a folder, not a scenario file (give a .toml file or a built-in name)")
    if st is not None:
        raise ScenarioError(name, "", "is not a regular file (a FIFO, socket or device): give a .toml file")
    names = builtin_names()
    raise ScenarioError(
        name, "", f"no such file or built-in scenario ({_closest(name, names)}built-ins: {', '.join(names)})"
    )


def _size(n: int) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"


def read_raw(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file into plain data, unvalidated.

    Parameters
    ----------
    path : str or Path
        A regular file of at most :data:`MAX_FILE_BYTES` (checked before
        reading), UTF-8 (a byte-order mark is dropped).

    Returns
    -------
    dict
        The TOML document.

    Raises
    ------
    ScenarioError
        Naming the file: unreadable, not a regular file, too large, not UTF-8 or
        not valid TOML.
    """
    p = Path(path)
    limit = f"a scenario file may be at most {_size(MAX_FILE_BYTES)}"
    try:
        st = p.stat()
        if not stat.S_ISREG(st.st_mode):
            what = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file (a FIFO, socket or device)"
            raise ScenarioError(str(p), "", f"is {what}, not a scenario file")
        if st.st_size > MAX_FILE_BYTES:
            raise ScenarioError(str(p), "", f"is {_size(st.st_size)}; {limit}")
        with p.open("rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise ScenarioError(str(p), "", f"cannot read: {e.strerror or e}") from None
    if len(data) > MAX_FILE_BYTES:  # it grew since the check
        raise ScenarioError(str(p), "", f"is over {_size(MAX_FILE_BYTES)}; {limit}")
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        raise ScenarioError(str(p), "", "is UTF-16 text; save it as UTF-8")
    try:
        text = data.decode("utf-8-sig")  # a byte-order mark is dropped
    except UnicodeDecodeError as e:
        raise ScenarioError(str(p), "", f"not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})") from None
    return _parse(text, str(p))


def _parse(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(source, "", f"not valid TOML: {e}") from None
    except RecursionError:
        raise ScenarioError(
            source, "", "not valid TOML here: arrays or tables are nested too deeply inside each other"
        ) from None


def load(name_or_path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Load a scenario file (or built-in name), apply ``--set`` overrides, validate.

    Parameters
    ----------
    name_or_path : str or Path
        A scenario file, or the name of a built-in (:func:`builtin_names`).
    overrides : sequence of str, optional
        ``KEY=VALUE`` settings applied to the raw data before validation (see
        :func:`~corral.scenario.overrides.apply_overrides`).

    Returns
    -------
    Scenario
        Validated and frozen.

    Raises
    ------
    ScenarioError
        Naming the file and the field; an error in a value an override set names
        the override (:class:`~corral.scenario.overrides.OverrideError`).

    Examples
    --------
    >>> sc = load("rendezvous", ["duration=2"])
    >>> sc.name, sc.duration, [f.id for f in sc.followers]
    ('rendezvous', 2.0, ['R1', 'R2', 'R3', 'R4'])
    >>> load("rendezvous", ["controller.mu=-1"])
    Traceback (most recent call last):
    ...
    corral.scenario.overrides.OverrideError: --set controller.mu=-1: controller.mu: must be non-negative, got -1
    """
    if not isinstance(name_or_path, str | os.PathLike):
        raise ScenarioError(
            "load", "name_or_path", f"must be a file path or a built-in name, got {type(name_or_path).__name__}"
        )
    given: Any = overrides  # (what a caller passes, whatever its type)
    if given is None:
        overrides = ()
    elif isinstance(given, str | bytes) or not all(isinstance(o, str) for o in given):
        raise ScenarioError("load", "overrides", f"must be a list of KEY=VALUE strings, got {given!r:.80}")
    path = resolve(name_or_path)
    raw = read_raw(path)
    src = str(path) if path == Path(name_or_path) else str(name_or_path)
    applied = apply_overrides(raw, overrides, src)
    try:
        return from_dict(raw, src)
    except ScenarioError as e:
        raise blame(e, applied, raw) from None


def loads(text: str, source: str = "<string>") -> Scenario:
    """Validate a scenario given as TOML text.

    Parameters
    ----------
    text : str
        The TOML document.
    source : str, optional
        Names it in messages.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Naming ``source`` and the field at fault.

    Examples
    --------
    One unicycle following a static target (everything else takes its default):

    >>> text = '''
    ... name = "pair"
    ... duration = 5.0
    ... dt = 0.01
    ... dynamics = "unicycle"
    ... targets = [{ id = "T", position = [1.0, 0.0] }]
    ... subgroups = [{ id = "G", targets = ["T"] }]
    ... followers = [{ id = "R1", subgroup = "G", pose = [0.0, 0.0, 0.0] }]
    ... edges = [{ from = "T", to = "R1", weight = 1.0 }]
    ... '''
    >>> sc = loads(text, "pair.toml")
    >>> sc.control_rate, sc.controller.law, sc.subgroups[0].formation.shape
    (100.0, 'continuous', 'none')
    >>> loads(text.replace("weight = 1.0", 'weight = "one"'), "pair.toml")
    Traceback (most recent call last):
    ...
    corral.errors.ScenarioError: pair.toml: edges[0].weight: must be a number, got a string
    """
    if not isinstance(text, str):
        raise ScenarioError("loads", "text", f"must be TOML text (a str), got {type(text).__name__}")
    return from_dict(_parse(text, source), source)
