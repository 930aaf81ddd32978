"""Did-you-mean for misspelt keys (issue 20, item 6): every key of every built-in's every table.

A key misspelt (its last letter doubled) is reported as an unknown key that names
the key it was meant to be, also where that key is required (the typo is
reported, not the key it was meant to be as missing), and through ``--set``.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import pytest

from corral.errors import ScenarioError
from corral.scenario import builtin_names, fields, from_dict, load, read_raw, resolve
from corral.scenario.fields import KNOWN_KEYS, did_you_mean, is_id

#: Keys too short for a doubled letter to be close (difflib ratio 2/3 < CLOSE): no suggestion is promised.
SHORT = {"c", "Q", "R"}


def _tables(raw: dict[str, Any]) -> Iterator[tuple[list[Any], str]]:
    """(steps to a table, its name in messages) for every table of a raw scenario: the top level, the
    sections, the first entry of each array of tables and their inline tables."""
    yield [], ""
    for k, v in raw.items():
        if isinstance(v, dict):
            yield [k], k
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            label = v[0]["id"] if is_id(v[0].get("id")) else "0"
            yield [k, 0], f"{k}[{label}]"
            for kk, vv in v[0].items():
                if isinstance(vv, dict):
                    yield [k, 0, kk], f"{k}[{label}].{kk}"


def _cases() -> Iterator[Any]:
    for name in builtin_names():
        raw = read_raw(resolve(name))
        for steps, where in _tables(raw):
            node: Any = raw
            for s in steps:
                node = node[s]
            for key in node:
                if key not in SHORT:
                    yield pytest.param(name, steps, where, key, id=f"{name}:{where or 'top'}.{key}")


def _misspell(raw: dict[str, Any], steps: list[Any], key: str) -> dict[str, Any]:
    import copy

    out = copy.deepcopy(raw)
    node: Any = out
    for s in steps:
        node = node[s]
    items = list(node.items())
    node.clear()
    for k, v in items:  # the typo where the key was
        node[k + k[-1] if k == key else k] = v
    return out


@pytest.mark.parametrize(("name", "steps", "where", "key"), list(_cases()))
def test_a_misspelt_key_names_the_key_meant(name: str, steps: list[Any], where: str, key: str) -> None:
    raw = _misspell(read_raw(resolve(name)), steps, key)
    typo = key + key[-1]
    if key == "id":  # the entry loses its id: messages name it by index
        where = re.sub(r"\[[^\]]*\]$", "[0]", where)
    with pytest.raises(ScenarioError) as e:
        from_dict(raw, "a.toml")
    field = f"{where}.{typo}" if where else typo
    assert str(e.value) == f"a.toml: {field}: unknown key (did you mean {key!r}?)"


def test_the_issue_typo_of_a_required_key() -> None:
    with pytest.raises(ScenarioError) as e:
        load("enclosing", ['subgroups.G1.formation={shape="circle", radius=0.4, angular_sped=0.15}'])
    assert str(e.value) == (
        '--set subgroups.G1.formation={shape="circle", radius=0.4, angular_sped=0.15}: '
        "subgroups[G1].formation.angular_sped: unknown key (did you mean 'angular_speed'?)"
    )


def test_set_of_an_unknown_key_suggests() -> None:
    with pytest.raises(ScenarioError) as e:
        load("transport", ["transport.hold_treshold=0.02"])
    assert str(e.value).endswith("transport.hold_treshold: unknown key (did you mean 'hold_threshold'?)")
    # a misspelt table on the way: the override wrote it, so the message names the override
    with pytest.raises(ScenarioError) as e:
        load("enclosing", ["controler.mu=0.2"])
    assert str(e.value) == "--set controler.mu=0.2: controler: unknown key (did you mean 'controller'?)"
    with pytest.raises(ScenarioError) as e:
        load("enclosing", ["folowers.R1.pose=[0, 0, 0]"])
    assert str(e.value) == "--set folowers.R1.pose=[0, 0, 0]: folowers: unknown key (did you mean 'followers'?)"
    with pytest.raises(ScenarioError) as e:  # nothing close: no suggestion
        load("enclosing", ["colour=red"])
    assert str(e.value) == "--set colour=red: colour: unknown key"


def test_a_known_key_is_never_taken_for_a_typo() -> None:
    # "speed" is a target's key (for waypoints): on a static target it is unknown there, not a typo of anything
    assert did_you_mean("speed", ["position"]) == ""
    with pytest.raises(ScenarioError) as e:
        load("rendezvous", ["targets.0.speed=1"])
    assert "did you mean" not in str(e.value) and "targets[T].speed" in str(e.value)


def test_the_registry_holds_every_key_the_readers_ask_for(monkeypatch: pytest.MonkeyPatch) -> None:
    asked: set[tuple[str, str]] = set()
    get, table = fields.Table.get, fields.Table.table

    def spy_get(self: fields.Table, key: str, *a: Any, **k: Any) -> Any:
        asked.add((self.path, key))
        return get(self, key, *a, **k)

    def spy_table(self: fields.Table, key: str, *a: Any, **k: Any) -> Any:
        asked.add((self.path, key))
        return table(self, key, *a, **k)

    monkeypatch.setattr(fields.Table, "get", spy_get)
    monkeypatch.setattr(fields.Table, "table", spy_table)
    for name in builtin_names():
        load(name)
    missing = sorted((p, k) for p, k in asked if k not in fields.known_keys(p))
    assert not missing, f"add these to corral.scenario.fields.KNOWN_KEYS: {missing}"
    assert set(KNOWN_KEYS) >= {re.sub(r"\[[^\]]*\]", "", p) for p, _ in asked}


@pytest.mark.parametrize(
    ("override", "want"),
    [
        ("subgroups.G1.formation.shape=Circle", "(did you mean 'circle'?)"),
        ("controller.law=continous", "(did you mean 'continuous'?)"),
        ("dynamics=unicylce", "(did you mean 'unicycle'?)"),
        ("targets.T1.motion=waypoint", "(did you mean 'waypoints'?)"),
    ],
)
def test_a_mistyped_choice_names_the_closest_one(override: str, want: str) -> None:
    """A value of a choice (a shape, a law, the dynamics, a motion) gets the closest option too."""
    with pytest.raises(ScenarioError) as e:
        load("enclosing", [override])
    assert str(e.value).endswith(want), str(e.value)
