"""The ``--set KEY=VALUE`` language: edits of the raw data, before validation.

Because the edits come before validation, an override is checked exactly like
the file it changes.

An error in a value an override set names the ``--set`` argument, not the file
(``--set duration=abc: duration: must be a number, got a string``): every
override is recorded as an :class:`Applied`, and :func:`blame` turns a
validation error on a field that an override set into an :class:`OverrideError`.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..errors import ScenarioError
from .fields import entry_label, printable, shown
from .sections import LIST_TABLES


class OverrideError(ScenarioError):
    """A ``--set`` argument is malformed, or the value it set is invalid.

    The message names the argument.

    Parameters
    ----------
    scenario : str
        The file or built-in it was applied to.
    override : str
        The ``KEY=VALUE`` text.
    field : str
        The field at fault (empty for a malformed argument).
    problem : str
        What is wrong.
    """

    def __init__(self, scenario: str, override: str, field: str, problem: str) -> None:
        self.scenario, self.override = scenario, override
        super().__init__(f"--set {printable(override, 80)}", field, problem)


@dataclass(frozen=True)
class _Entry:
    """A step into an entry of an array of tables (kept by identity)."""

    entry: Any


@dataclass
class Applied:
    """One applied override: its ``KEY=VALUE`` text and the steps to the value it set."""

    item: str
    steps: list[str | _Entry] = field(default_factory=list)

    def field(self, raw: Mapping[str, Any]) -> str | None:
        """The field this override set, named as validation messages name it.

        Such as ``followers[R1].pose`` or ``edges[0].weight``; None when a later
        override replaced the table or entry it went into.
        """
        node: Any = raw
        out = ""
        for s in self.steps:
            if isinstance(s, _Entry):
                idx = next((i for i, it in enumerate(node) if it is s.entry), None) if isinstance(node, list) else None
                if idx is None:
                    return None
                out, node = f"{out}[{entry_label(s.entry, idx)}]", s.entry
            else:
                if not isinstance(node, Mapping) or s not in node:
                    return None
                out, node = (f"{out}.{printable(s)}" if out else printable(s)), node[s]
        return out


def _parse_value(text: str) -> Any:
    """A TOML value; a bare word that is not one is taken as a string.

    Raises ValueError with the problem for what looks like a TOML value but is
    not one.
    """
    try:
        doc = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError as e:
        if text[:1] in "[{\"'":
            raise ValueError(f"not a valid TOML value: {e}") from None
        return text
    except RecursionError:
        raise ValueError("the value is nested too deeply (arrays or tables inside each other)") from None
    if set(doc) != {"v"}:
        raise ValueError("must be one TOML value (it holds a line break)")
    return doc["v"]


def apply_overrides(raw: dict[str, Any], overrides: Sequence[str], source: str) -> list[Applied]:
    """Apply ``KEY=VALUE`` strings to the raw data in place.

    Keys are dotted; entries of the list tables (targets, subgroups, followers,
    edges) are addressed by id or by index (``followers.R1.pose=[0,0,0]``,
    ``edges.0.weight=2``).  Values are TOML values; anything that does not parse
    as one is taken as a string (``dynamics=unicycle``).

    Parameters
    ----------
    raw : dict
        The raw scenario data (:func:`~corral.scenario.files.read_raw`), edited.
    overrides : sequence of str
        The ``KEY=VALUE`` strings, applied in order.
    source : str
        The file or built-in, for messages.

    Returns
    -------
    list of Applied
        What was applied, for :func:`blame`.

    Raises
    ------
    OverrideError
        A malformed override, or one addressing what the data does not hold.

    Examples
    --------
    >>> raw = {"duration": 10.0, "followers": [{"id": "R1", "pose": [0, 0, 0]}]}
    >>> done = apply_overrides(raw, ["duration=20", "followers.R1.pose=[1, 2, 0]", "dynamics=unicycle"], "a.toml")
    >>> raw
    {'duration': 20, 'followers': [{'id': 'R1', 'pose': [1, 2, 0]}], 'dynamics': 'unicycle'}
    >>> [a.field(raw) for a in done]
    ['duration', 'followers[R1].pose', 'dynamics']
    """
    applied: list[Applied] = []
    for item in overrides:
        key, sep, value = item.partition("=")
        key = key.strip()

        def fail(problem: str, item: str = item, key: str = key) -> OverrideError:
            return OverrideError(source, item, printable(key), problem)

        if not sep or not key:
            raise OverrideError(source, item, "", "must look like KEY=VALUE (e.g. --set duration=20)")
        parts = key.split(".")
        if not all(parts):
            raise fail("the key has an empty part (keys look like controller.mu or followers.R1.pose)")
        node: Any = raw
        where: list[str] = []
        done = Applied(item)
        for i, part in enumerate(parts[:-1]):
            where.append(part)
            if isinstance(node, list):
                node = _entry(node, part, ".".join(where[:-1]), source, fail)
                done.steps.append(_Entry(node))
                continue
            if not isinstance(node, dict):
                raise fail(f"{'.'.join(where[:-1])} is not a table")
            if part not in node:
                if part in LIST_TABLES and i == 0:
                    raise fail(f"{source} has no [[{part}]]")
                node[part] = {}
            node = node[part]
            done.steps.append(part)
        last = parts[-1]
        if isinstance(node, list):
            if node and not isinstance(node[0], dict):
                raise fail(f"{'.'.join(parts[:-1])} is an array: set it whole, e.g. [x, y]")
            raise fail("address a field of one entry, e.g. followers.R1.pose")
        if not isinstance(node, dict):
            raise fail(f"{'.'.join(parts[:-1])} is not a table")
        try:
            node[last] = _parse_value(value.strip())
        except ValueError as e:
            raise fail(str(e)) from None
        done.steps.append(last)
        applied.append(done)
    return applied


def _entry(items: list[Any], label: str, table: str, source: str, fail: Any) -> Any:
    for it in items:
        if isinstance(it, dict) and it.get("id") == label:
            return it
    if label.isdigit() and int(label) < len(items):
        return items[int(label)]
    raise fail(f"{source} has no {table} entry with id or index {shown(label)}")


def blame(err: ScenarioError, applied: Sequence[Applied], raw: Mapping[str, Any]) -> ScenarioError:
    """``err`` as an :class:`OverrideError` when its field is one an override set; else ``err`` itself.

    A field inside one counts too (``--set followers=[]`` is blamed for
    ``followers[0].pose``), and so does an unknown key an override wrote on its
    way (``--set folowers.R1.pose=...`` for ``folowers``); the most specific
    override wins.
    """
    best: tuple[int, Applied] | None = None
    for a in applied:
        f = a.field(raw)
        if f is None:
            continue
        inside = err.field == f or err.field.startswith((f"{f}.", f"{f}["))
        made = err.problem.startswith("unknown key") and f.startswith((f"{err.field}.", f"{err.field}["))
        if (inside or made) and (best is None or len(f) >= best[0]):  # made: the override wrote the unknown key
            best = (len(f), a)
    if best is None:
        return err
    return OverrideError(err.source, best[1].item, err.field, err.problem)
