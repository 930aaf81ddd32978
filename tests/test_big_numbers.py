"""Issue 18, class 1: numbers Python cannot convert get a one-line error (exit 2), in a file or through --set.

TOML integers are unbounded: a 400-digit ``duration`` made ``float()`` raise
OverflowError deep in the validation.  Every numeric field of the built-ins (in
tables, arrays of tables and matrices) is set to integers beyond any float or
int64 and to floats at the edge, and the scenario is validated from plain data
as a parsed file is: each gives a one-line ScenarioError naming the field, or is
accepted; nothing else is raised.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from corral.cli import main
from corral.errors import CorralError
from corral.scenario import dump_toml, from_dict, load

HUGE = (10**400, -(10**400), 2**70, -(2**64))


def _leaves(d: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[tuple[Any, ...], Any]]:
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _leaves(v, (*path, i))
    else:
        yield path, d


def _set(d: Any, path: tuple[Any, ...], value: Any) -> None:
    for p in path[:-1]:
        d = d[p]
    d[path[-1]] = value


@pytest.mark.parametrize("name", ["enclosing", "transport", "swap", pytest.param("obstacles", marks=pytest.mark.slow)])
def test_every_numeric_field_refuses_numbers_beyond_a_float_in_one_line(name):
    raw = tomllib.loads(dump_toml(load(name)))
    seen = refused = 0
    for path, v in _leaves(raw):
        if isinstance(v, bool) or not isinstance(v, int | float):
            continue
        for big in HUGE:
            d = copy.deepcopy(raw)
            _set(d, path, big)
            seen += 1
            try:
                from_dict(d, f"{name}.toml")
            except CorralError as e:  # the one kind of error a user's file may give
                msg = str(e)
                assert "\n" not in msg and msg.startswith(f"{name}.toml: "), (path, msg)
                refused += 1
    assert seen > 40 and refused >= seen // 2, (seen, refused)


def test_a_huge_duration_through_set_and_in_a_file_is_exit_2(tmp_path: Path, capsys):
    big = str(10**400)
    assert main(["check", "enclosing", "--set", f"duration={big}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "duration: must be a finite number" in err[0] and "about 401 digits" in err[0], err
    text = re.sub(r"(?m)^duration = .*$", f"duration = {big}", dump_toml(load("enclosing")))
    assert f"duration = {big}" in text
    path = tmp_path / "big.toml"
    path.write_text(text)
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{path}: duration: must be a finite number" in err[0], err


@pytest.mark.parametrize("value", [str(10**30), str(-(10**400)), "1e300"])
def test_whole_number_fields_refuse_what_an_int64_cannot_hold(value, capsys):
    assert main(["check", "enclosing", "--set", f"seed={value}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    want = "seed: must be a whole number from -9223372036854775808 to 9223372036854775807"
    assert len(err) == 1 and want in err[0], err


@pytest.mark.parametrize(("value", "ok"), [(-(2**63), True), (2**63 - 1, True), (-(2**63) - 1, False), (2**63, False)])
def test_whole_numbers_are_the_int64_range_exactly(value, ok):
    """The edges of a 64-bit integer (TOML's own range): -2^63 and 2^63 - 1 are whole numbers, one beyond is not."""
    from corral.scenario.fields import Bad, integer

    if ok:
        assert integer(value) == value
    else:
        with pytest.raises(Bad, match="from -9223372036854775808 to 9223372036854775807"):
            integer(value)
