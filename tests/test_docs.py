"""Every Python example in the README runs, and the README's Quick start is the
two commands CI runs."""

from __future__ import annotations

import re
from pathlib import Path

import corral

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_python_examples_run(capsys: object) -> None:
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert blocks, "the README has no Python example"
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {"corral": corral})


def test_quick_start_has_two_commands_and_ci_runs_the_second() -> None:
    section = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    (block,) = re.findall(r"```sh\n(.*?)```", section, flags=re.S)
    commands = [line for line in block.splitlines() if line.strip()]
    assert len(commands) == 2
    assert "corral run enclosing" in commands[0]
    assert commands[1] in (ROOT / ".ci" / "run").read_text()


def test_readme_lists_every_builtin_scenario() -> None:
    from corral.scenario import builtin_names

    for name in builtin_names():
        assert f"| `{name}` |" in README
