"""``corral show NAME`` prints a built-in's file as written; ``corral new FILE --from NAME`` copies it.

Issue 20, item 7: a built-in's file, with its comments, was only found by
searching the installed package.
"""

from __future__ import annotations

from dataclasses import replace
from importlib import resources
from pathlib import Path

import pytest

from corral.cli import main
from corral.errors import ScenarioError
from corral.scenario import builtin_names, load
from corral.scenario.sections import to_dict


def _shipped(name: str) -> str:
    """The built-in's text, read from the package by its own means (not through corral's lookup)."""
    return resources.files("corral.scenario").joinpath("builtin", f"{name}.toml").read_text(encoding="utf-8")


@pytest.mark.parametrize("name", builtin_names())
def test_show_prints_the_file_as_written(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["show", name]) == 0
    out = capsys.readouterr().out
    assert out == _shipped(name).rstrip("\n") + "\n"
    assert out.lstrip().startswith("#")  # with its comments
    assert main(["show", name, "--path"]) == 0
    assert Path(capsys.readouterr().out.strip()).read_text(encoding="utf-8") == _shipped(name)


def test_show_of_a_typo_names_the_closest_built_in(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["show", "enclosin"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did you mean 'enclosing'?" in err[0], err
    with pytest.raises(
        ScenarioError, match=r"transprt: no such file or built-in scenario \(did you mean 'transport'\?"
    ):
        load("transprt")  # what corral check, run and sweep say of it


@pytest.mark.parametrize("name", builtin_names())
def test_new_copies_a_built_in_under_the_file_s_name(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The copy keeps every comment and loads to the built-in's scenario, its name the file's stem."""
    out = tmp_path / "my-scene.toml"
    assert main(["new", str(out), "--from", name]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    text, shipped = out.read_text(encoding="utf-8"), _shipped(name)
    assert [ln for ln in text.splitlines() if ln.startswith("#")] == [
        ln for ln in shipped.splitlines() if ln.startswith("#")
    ]
    mine, theirs = load(out), load(name)
    assert mine.name == "my-scene"
    assert to_dict(mine) == to_dict(replace(theirs, name="my-scene"))


def test_new_refuses_to_overwrite_unless_forced(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "a.toml"
    out.write_text("# mine\n")
    assert main(["new", str(out)]) == 2
    err = capsys.readouterr().err
    assert "exists already" in err and "Traceback" not in err
    assert out.read_text() == "# mine\n"  # untouched
    assert main(["new", str(out), "--force"]) == 0  # --from defaults to enclosing
    assert load(out).name == "a" and load(out).followers == load("enclosing").followers
    assert main(["new", str(tmp_path / "b.txt")]) == 2
    assert main(["new", str(tmp_path / "no" / "c.toml")]) == 2
    assert "does not exist" in capsys.readouterr().err
