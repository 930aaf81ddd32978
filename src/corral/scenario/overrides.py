"""The ``--set KEY=VALUE`` language: edits of the raw data, before validation (so
an override is checked exactly like the file it changes)."""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from typing import Any

from ..errors import ScenarioError
from .sections import LIST_TABLES


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(raw: dict[str, Any], overrides: Sequence[str], source: str) -> None:
    """Apply ``KEY=VALUE`` strings in place.  Keys are dotted; entries of the list
    tables (targets, subgroups, followers, edges) are addressed by id or by index
    (``followers.R1.pose=[0,0,0]``, ``edges.0.weight=2``).  Values are TOML values;
    anything that does not parse as one is taken as a string (``dynamics=unicycle``)."""
    for item in overrides:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(source, key or item, "override must look like KEY=VALUE")
        parts = key.split(".")
        if not all(parts):
            raise ScenarioError(source, key, "override key has an empty part")
        node: Any = raw
        where: list[str] = []
        for i, part in enumerate(parts[:-1]):
            where.append(part)
            if isinstance(node, list):
                node = _entry(node, part, ".".join(where[:-1]), source, key)
                continue
            if not isinstance(node, dict):
                raise ScenarioError(source, key, f"{'.'.join(where[:-1])} is not a table")
            if part not in node:
                if part in LIST_TABLES and i == 0:
                    raise ScenarioError(source, key, f"the scenario has no {part}")
                node[part] = {}
            node = node[part]
        last = parts[-1]
        if isinstance(node, list):
            if node and not isinstance(node[0], dict):
                raise ScenarioError(source, key, f"{'.'.join(parts[:-1])} is an array: set it whole, e.g. [x, y]")
            raise ScenarioError(source, key, "address a field of one entry, e.g. followers.R1.pose")
        if not isinstance(node, dict):
            raise ScenarioError(source, key, f"{'.'.join(parts[:-1])} is not a table")
        node[last] = _parse_value(value.strip())


def _entry(items: list[Any], label: str, table: str, source: str, key: str) -> Any:
    for it in items:
        if isinstance(it, dict) and it.get("id") == label:
            return it
    if label.isdigit() and int(label) < len(items):
        return items[int(label)]
    raise ScenarioError(source, key, f"{table} has no entry with id {label!r}")
