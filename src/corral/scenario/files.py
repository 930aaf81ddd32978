"""Where scenarios come from: the built-in files shipped in ``builtin/``, paths,
and TOML text; every error names the file."""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from importlib import resources
from importlib.abc import Traversable
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from .overrides import apply_overrides
from .sections import from_dict
from .spec import Scenario


def _builtin_dir() -> Traversable:
    return resources.files(__package__ or "corral.scenario").joinpath("builtin")


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with corral (``corral/scenario/builtin/*.toml``)."""
    return sorted(p.name[:-5] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def resolve(name_or_path: str | Path) -> Path:
    """A path to an existing file, or the path of a built-in scenario by name."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    name = str(name_or_path)
    if name in builtin_names():
        return Path(str(_builtin_dir().joinpath(f"{name}.toml")))
    raise ScenarioError(name, "", f"no such file or built-in scenario (built-ins: {', '.join(builtin_names())})")


def read_raw(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; errors name the file."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as e:
        raise ScenarioError(str(p), "", f"cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ScenarioError(str(p), "", "not UTF-8 text") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(str(p), "", f"not valid TOML: {e}") from None


def load(name_or_path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Load a scenario file (or built-in name), apply ``--set`` overrides, validate."""
    path = resolve(name_or_path)
    raw = read_raw(path)
    src = str(name_or_path) if not Path(name_or_path).is_file() else str(path)
    apply_overrides(raw, overrides, src)
    return from_dict(raw, src)


def loads(text: str, source: str = "<string>") -> Scenario:
    """Validate a scenario given as TOML text; ``source`` names it in messages."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(source, "", f"not valid TOML: {e}") from None
    return from_dict(raw, source)
