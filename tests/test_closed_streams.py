"""Issue 18, class 4: a command started with stdout or stderr closed keeps its exit code, and stdout stays
what it claims (JSON stays JSON): Python leaves a closed standard stream as None, where a print to stderr
lands on stdout and a flush of stdout raises."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

CORRAL = [sys.executable, "-c", "import sys; from corral.cli import main; sys.exit(main(sys.argv[1:]))"]


def _run(args: list[str], close: int) -> subprocess.CompletedProcess[str]:
    """``corral ARGS`` with file descriptor ``close`` (1 or 2) closed, the other captured."""
    import os

    return subprocess.run(
        CORRAL + args, capture_output=True, text=True, timeout=120, preexec_fn=lambda: os.close(close)
    )


CASES = [
    (["list"], 0),
    (["check", "rendezvous"], 0),
    (["check", "rendezvous", "--json"], 0),
    (["check", "/nonexist", "--json"], 2),
    (["check", "rendezvous", "--set", "duration=x"], 2),
    pytest.param(["run", "rendezvous", "--set", "duration=0.2", "--out", "{tmp}/r"], 0, marks=pytest.mark.slow),
    pytest.param(
        ["sweep", "rendezvous", "--set", "duration=0.2", "--param", "controller.mu=0.05,0.1", "--out", "{tmp}/s"],
        0,
        marks=pytest.mark.slow,
    ),
    pytest.param(["launch", "rendezvous", "--set", "duration=0.2", "--out", "{tmp}/l"], 0, marks=pytest.mark.slow),
    (["launch", "rendezvous", "--loss", "2"], 2),
]


@pytest.mark.parametrize("close", [1, 2], ids=["stdout-closed", "stderr-closed"])
@pytest.mark.parametrize(("args", "code"), CASES, ids=lambda a: " ".join(a) if isinstance(a, list) else str(a))
def test_a_closed_stream_keeps_the_exit_code_and_stdout_clean(args, code, close, tmp_path: Path):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    done = _run(args, close)
    assert done.returncode == code, (done.returncode, done.stdout[-500:], done.stderr[-500:])
    assert "Traceback" not in done.stdout + done.stderr
    if close == 2:  # stdout open: what it says is the command's output only
        assert "corral: " not in done.stdout, done.stdout[:300]
        if "--json" in args:
            json.loads(done.stdout)
    if close == 1 and code == 2:
        assert len(done.stderr.strip().splitlines()) == 1  # the error line, where it belongs
