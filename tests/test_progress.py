"""The progress bar: shown on a terminal for a run longer than about a second,
never with --quiet or when stderr is not a terminal.  The bar's one-second delay
is injected as 0 (``CORRAL_PROGRESS_DELAY``) so the tests run short scenarios."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest

SHORT = ["rendezvous", "--set", "duration=2"]
ENV = os.environ | {"CORRAL_PROGRESS_DELAY": "0"}


def _run_on_pty(args: list[str]) -> str:
    """Run ``corral`` with stderr on a pseudo-terminal; return what it showed there."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal has a size
    proc = subprocess.Popen(
        [sys.executable, "-m", "corral.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=slave,
        stdin=subprocess.DEVNULL,
        env=ENV,
    )
    os.close(slave)
    chunks = []
    try:
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO once the child has closed its end
                break
            if not data:
                break
            chunks.append(data)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
    assert proc.returncode == 0
    return b"".join(chunks).decode(errors="replace")


@pytest.mark.parametrize("quiet", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_progress_bar_on_a_terminal_only_without_quiet(tmp_path: Path, quiet: bool) -> None:
    shown = _run_on_pty(["run", *SHORT, "--out", str(tmp_path / "o"), *(["--quiet"] if quiet else [])])
    assert ("step/s" in shown) is not quiet
    assert ("corral: simulating" in shown) is not quiet


@pytest.mark.slow
def test_no_progress_bar_when_stderr_is_not_a_terminal(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "corral.cli", "run", *SHORT, "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
    )
    assert r.returncode == 0
    assert "corral: simulating" in r.stderr
    assert "step/s" not in r.stderr and "\r" not in r.stderr
