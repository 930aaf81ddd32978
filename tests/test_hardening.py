"""Hardening (issue 7, the command line, files and input): no traceback, no lost
or stale result, limits that hold, honest messages.  One test per class of
fault, written as a user meets it: in-process through :func:`corral.cli.main`
where the command line is the subject, the real executable where signals or a
closed or full stdout are; and a fuzz test over mutated built-in scenarios.

Pictures are stubbed (``fast_pictures``) where they are not the subject: drawing
them is most of a short run's time."""

from __future__ import annotations

import copy
import errno
import json
import os
import re
import signal
import stat
import subprocess
import sys
import time
import tomllib
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

import corral.cli
import corral.io
import corral.runs
import corral.scenario
import corral.sim.engine
from corral.cli import main
from corral.scenario import builtin_names, resolve

CORRAL = Path(sys.executable).with_name("corral")
PNG = b"\x89PNG\r\n\x1a\n"
OUTPUTS = {"scenario.toml", "run.npz", "summary.json", "run.mcap", "trajectories.png", "error.png"}
#: A run that overflows at its first step: no speed limits, no growth test, a huge gain.
OVERFLOW = ("--set", "dynamics=double-integrator", "--set", "divergence.growth=1e300", "--set", "controller.c=1e308")


# ----------------------------------------------------------------------------- helpers


def cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_error(err: str) -> str:
    """The single line on stderr, which must be a corral error."""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("corral: error: "), err
    return lines[0]


def corral_cmd(*argv: str) -> list[str]:
    return [str(CORRAL), *argv] if CORRAL.exists() else [sys.executable, "-m", "corral.cli", *argv]


def listing(d: Path) -> set[str]:
    return {p.name for p in d.iterdir()} if d.exists() else set()


def summary(d: Path) -> dict[str, Any]:
    return json.loads((d / "summary.json").read_text())


def samples(d: Path) -> int:
    with np.load(d / "run.npz") as z:
        n = len(z["t"])
        assert all(len(z[k]) == n for k in z.files)  # every channel holds the same samples
        return n


def assert_whole_set(d: Path) -> dict[str, Any]:
    """``d`` holds one run, whole: its files (pictures iff two samples or more), no
    temporary or staging files, and a summary that agrees with the arrays."""
    names = listing(d)
    assert not [n for n in names if n.endswith(".tmp") or n.startswith(".corral-")], names
    s = summary(d)
    n = samples(d)
    expected = OUTPUTS if n > 1 else OUTPUTS - set(corral.runs.PICTURES)
    assert expected <= names and not (set(corral.runs.PICTURES) - expected) & names, names
    for png in expected & set(corral.runs.PICTURES):
        assert (d / png).read_bytes()[:8] == PNG
    assert s["partial"] is (s["status"] != "complete")
    corral.scenario.load(d / "scenario.toml")  # the resolved scenario reads back
    return s


@pytest.fixture
def fast_pictures(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(corral.runs, "_savefig", lambda fig, fh: fh.write(PNG + b" stub"))


@pytest.fixture
def child() -> Iterator[list[subprocess.Popen[str]]]:
    """Processes started by a test; killed and reaped whatever happens."""
    procs: list[subprocess.Popen[str]] = []
    try:
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate(timeout=30)


def _start_long_run(out: Path, procs: list[subprocess.Popen[str]]) -> subprocess.Popen[str]:
    """``corral run enclosing`` for 1e7 steps (logging every 100th, to write little), once
    it announced its loop."""
    p = subprocess.Popen(
        corral_cmd("run", "enclosing", "--set", "duration=100000", "--set", "log_every=100", "--out", str(out)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    procs.append(p)
    assert p.stderr is not None
    for _ in range(5):
        line = p.stderr.readline()
        if line.startswith("corral: simulating enclosing") or not line:
            break
    assert line.startswith("corral: simulating enclosing"), line
    return p


def _assert_interrupted(p: subprocess.Popen[str], out: Path, code: int) -> tuple[str, dict[str, Any]]:
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    assert "Traceback" not in err and all(ln.startswith("corral: ") for ln in err.splitlines()), err
    s = assert_whole_set(out)
    assert s["status"] == "interrupted" and s["partial"] is True
    assert samples(out) > 1  # the loop ran a while: what it computed is there
    return err, s


# ----------------------------------------------------------------------------- tracebacks


@pytest.mark.parametrize("table", ["targets", "subgroups", "followers"])
def test_empty_lists_are_a_one_line_exit_2(table: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    for cmd in (("check", "rendezvous"), ("run", "rendezvous", "--out", str(out))):
        code, stdout, err = cli(capsys, *cmd, "--set", f"{table}=[]")
        assert code == 2 and stdout == ""
        assert f"--set {table}=[]: {table}: must hold at least one entry" in one_error(err)
    # the command: every list emptied at once
    empty = [a for t in ("targets", "subgroups", "followers", "edges") for a in ("--set", f"{t}=[]")]
    for cmd in (("check", "rendezvous"), ("run", "rendezvous", "--out", str(out))):
        code, _, err = cli(capsys, *cmd, *empty)
        assert code == 2 and "must hold at least one entry" in one_error(err)
    assert not out.exists()


def test_structural_edge_cases_fail_an_assumption_cleanly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """No edges (no target heard), and a subgroup whose every follower is isolated:
    Assumption 1 fails, check says so (exit 2), run refuses in one line."""
    isolated = 'edges=[{from="T1",to="R1"},{from="T2",to="R1"},{from="R1",to="R2"},{from="R1",to="R3"}]'
    out = tmp_path / "o"
    for name, override, culprit in (("rendezvous", "edges=[]", "G"), ("enclosing", isolated, "G2")):
        code, stdout, err = cli(capsys, "check", name, "--set", override)
        assert code == 2 and err == ""
        assert "1: FAILS" in stdout and culprit in stdout
        code, stdout, err = cli(capsys, "run", name, "--set", override, "--out", str(out))
        assert code == 2 and stdout == ""
        assert "Assumption 1" in one_error(err) and culprit in err
    assert not out.exists()


def test_deeply_nested_toml_is_a_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    deep = "[" * 5000 + "]" * 5000
    code, _, err = cli(capsys, "check", "rendezvous", "--set", f"duration={deep}")
    line = one_error(err)
    assert code == 2 and "--set duration=[[[" in line and "nested too deeply" in line and len(line) < 300
    path = tmp_path / "deep.toml"
    path.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    code, _, err = cli(capsys, "check", str(path))
    assert code == 2 and f"{path}: " in one_error(err) and "nested too deeply" in err


def test_ctrl_c_while_starting_exits_130_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, child: list[Any]
) -> None:
    """In-process: a Ctrl-C while the scenario is read; then the real executable,
    interrupted as soon as corral's handler is in place (numpy not yet imported)."""
    real = corral.scenario.load

    def interrupted_load(*a: Any, **kw: Any) -> Any:
        os.kill(os.getpid(), signal.SIGINT)
        return real(*a, **kw)

    monkeypatch.setattr(corral.scenario, "load", interrupted_load)
    out = tmp_path / "o"
    code, stdout, err = cli(capsys, "run", "enclosing", "--out", str(out))
    assert code == 130 and stdout == "" and one_error(err) == "corral: error: interrupted; nothing was written"
    code, _, err = cli(capsys, "check", "enclosing")
    assert code == 130 and one_error(err) == "corral: error: interrupted"
    assert not out.exists()

    status = Path("/proc/self/status")
    if not status.exists():
        pytest.skip("needs /proc to see when the handler is installed")
    p = subprocess.Popen(corral_cmd("run", "enclosing", "--out", str(out)), stderr=subprocess.PIPE, text=True)
    child.append(p)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # SIGTERM is caught once corral's handler is in place
        caught = [ln for ln in Path(f"/proc/{p.pid}/status").read_text().splitlines() if ln.startswith("SigCgt")]
        if caught and int(caught[0].split()[1], 16) & (1 << (signal.SIGTERM - 1)):
            break
        time.sleep(0.001)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert one_error(err).startswith("corral: error: interrupted")
    assert not out.exists()


# ----------------------------------------------------------------------------- results lost or stale


def test_a_second_ctrl_c_a_few_ms_later_loses_nothing(tmp_path: Path, child: list[Any]) -> None:
    out = tmp_path / "int"
    p = _start_long_run(out, child)
    time.sleep(0.3)
    for pause in (0.005, 0.003, 0.0):
        p.send_signal(signal.SIGINT)
        time.sleep(pause)
    err, s = _assert_interrupted(p, out, 130)
    assert "interrupted at t = " in s["error"]
    assert f"partial results in {out}" in err


def test_later_signals_are_only_recorded_in_process(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, fast_pictures: None
) -> None:
    """The first SIGINT stops the loop; one right after the engine returned and
    more while the files are written are only recorded: the set is written whole."""
    from corral.sim.gcc import GroupController

    real_simulate, real_savefig = corral.sim.engine.simulate, corral.runs._savefig

    def simulate(pb: Any, **kw: Any) -> Any:
        ctrl, calls = GroupController.for_problem(pb), [0]

        def controller(obs: Any) -> Any:
            calls[0] += 1
            if calls[0] == 20:
                os.kill(os.getpid(), signal.SIGINT)
            return ctrl(obs)

        res = real_simulate(pb, **kw, controller=controller)
        os.kill(os.getpid(), signal.SIGINT)  # the window between the loop and the writer
        return res

    def savefig(fig: Any, fh: Any) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        real_savefig(fig, fh)

    monkeypatch.setattr(corral.sim.engine, "simulate", simulate)
    monkeypatch.setattr(corral.runs, "_savefig", savefig)
    out = tmp_path / "o"
    code, stdout, err = cli(capsys, "run", "formation", "--set", "log_every=1", "--out", str(out))
    assert code == 130, err
    assert "[INTERRUPTED: partial]" in stdout
    assert f"writing the results into {out}" in err and "partial results in" in err
    s = assert_whole_set(out)
    assert s["status"] == "interrupted" and samples(out) > 1


@pytest.mark.slow
def test_sigterm_is_handled_like_ctrl_c(tmp_path: Path, child: list[Any]) -> None:
    out = tmp_path / "term"
    p = _start_long_run(out, child)
    time.sleep(0.3)
    p.send_signal(signal.SIGTERM)
    err, s = _assert_interrupted(p, out, 143)
    assert s["error"].startswith("terminated by SIGTERM at t = ")
    assert "corral: error: terminated by SIGTERM at t = " in err


def test_sigterm_while_writing_waits_for_the_whole_set(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, fast_pictures: None
) -> None:
    stub = corral.runs._savefig

    def savefig(fig: Any, fh: Any) -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        stub(fig, fh)

    monkeypatch.setattr(corral.runs, "_savefig", savefig)
    out = tmp_path / "o"
    code, _, err = cli(capsys, "run", "rendezvous", "--set", "duration=1", "--out", str(out))
    assert code == 143
    assert (
        err.splitlines()[-1]
        == f"corral: error: terminated (SIGTERM) after the run completed; the complete results are in {out}"
    )
    assert assert_whole_set(out)["status"] == "complete"


def test_an_unwritable_out_is_refused_before_simulating(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def never(*a: Any, **kw: Any) -> Any:
        raise AssertionError("simulated although the results could not be written")

    monkeypatch.setattr(corral.sim.engine, "simulate", never)
    taken = tmp_path / "taken"
    (taken / "summary.json").mkdir(parents=True)
    code, _, err = cli(capsys, "run", "rendezvous", "--out", str(taken))
    assert code == 2 and f"{taken}/summary.json is a folder" in one_error(err) and ".tmp" not in err
    a_file = tmp_path / "file"
    a_file.write_text("mine")
    code, _, err = cli(capsys, "run", "rendezvous", "--out", str(a_file / "sub"))
    assert code == 2 and str(a_file / "sub") in one_error(err)
    code, _, err = cli(capsys, "run", "rendezvous", "--out", str(a_file))
    assert code == 2 and f"{a_file}: exists and is not a folder" in one_error(err)
    assert a_file.read_text() == "mine"

    read_only = tmp_path / "ro"
    read_only.mkdir()
    if os.geteuid() == 0:  # root writes anywhere: make the folder refuse as a read-only one would
        real = corral.runs.tempfile.mkstemp

        def refuse(*a: Any, dir: Any = None, **kw: Any) -> Any:
            if dir is not None and Path(dir) == read_only:
                raise PermissionError(errno.EACCES, "Permission denied")
            return real(*a, dir=dir, **kw)

        monkeypatch.setattr(corral.runs.tempfile, "mkstemp", refuse)
    else:
        read_only.chmod(0o555)
    try:
        code, _, err = cli(capsys, "run", "rendezvous", "--out", str(read_only / "run"))
    finally:
        read_only.chmod(0o755)
    assert code == 2
    assert one_error(err) == f"corral: error: {read_only / 'run'}: cannot write there: Permission denied"
    assert listing(read_only) == set()


def test_a_full_disk_names_the_file_and_keeps_the_earlier_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, fast_pictures: None
) -> None:
    out = tmp_path / "o"
    assert cli(capsys, "run", "rendezvous", "--set", "duration=1", "--out", str(out), "--quiet")[0] == 0
    before = {n: (out / n).read_bytes() for n in listing(out)}
    real, calls = os.fsync, [0]

    def fsync(fd: int) -> None:
        calls[0] += 1
        if calls[0] == 5:  # the fifth file: trajectories.png (after run.mcap, scenario.toml, run.npz, summary.json)
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd)

    monkeypatch.setattr(corral.io.os, "fsync", fsync)
    code, stdout, err = cli(capsys, "run", "rendezvous", "--set", "duration=2", "--out", str(out))
    assert code == 2 and stdout == ""
    assert err.splitlines()[-1] == (
        f"corral: error: cannot write {out}/trajectories.png: No space left on device; "
        f"{out} keeps what it had (nothing of this run was written)"
    )
    assert {n: (out / n).read_bytes() for n in listing(out)} == before  # the earlier run, whole
    # a fresh folder is not left behind either
    calls[0] = 0
    code, _, err = cli(capsys, "run", "rendezvous", "--set", "duration=2", "--out", str(tmp_path / "new" / "o"))
    assert code == 2 and not (tmp_path / "new").exists()
    # the atomic writers name the destination, never their temporary file
    calls[0] = 4
    with pytest.raises(OSError) as ei:
        corral.io.write_text(tmp_path / "x.txt", "x")
    assert ei.value.filename == str(tmp_path / "x.txt") and ei.value.errno == errno.ENOSPC
    assert listing(tmp_path) == {"o"}


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_stdout_is_said_once() -> None:
    with open("/dev/full", "w") as full:
        p = subprocess.run(
            corral_cmd("check", "rendezvous"), stdout=full, stderr=subprocess.PIPE, text=True, timeout=120
        )
    assert p.returncode == 2
    assert p.stderr == "corral: error: cannot write to standard output: No space left on device\n"


def test_a_run_folder_never_mixes_two_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fast_pictures: None
) -> None:
    """A diverged run of one sample after a complete one: the old pictures go
    (and corral says so); a user's own file stays."""
    out = tmp_path / "o"
    assert cli(capsys, "run", "enclosing", "--set", "duration=1", "--out", str(out), "--quiet")[0] == 0
    (out / "notes.txt").write_text("my notes")
    assert listing(out) == OUTPUTS | {"notes.txt"}
    code, _, err = cli(capsys, "run", "enclosing", *OVERFLOW, "--set", "duration=1", "--out", str(out))
    assert code == 1
    assert f"removed the earlier run's trajectories.png and error.png from {out}" in err
    s = assert_whole_set(out)
    assert s["status"] == "diverged" and samples(out) == 1
    assert listing(out) == OUTPUTS - {"trajectories.png", "error.png"} | {"notes.txt"}
    assert (out / "notes.txt").read_text() == "my notes"


def test_the_input_is_never_overwritten_and_out_is_never_empty(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    mine = tmp_path / "scenario.toml"
    text = "# my own comments\n" + resolve("rendezvous").read_text()
    mine.write_text(text)
    monkeypatch.chdir(tmp_path)
    for argv in (
        ("scenario.toml", "--out", "."),
        (str(mine), "--out", str(tmp_path)),
        ("./scenario.toml", "--out", ""),
    ):
        code, _, err = cli(capsys, "run", *argv)
        assert code == 2
        assert "would overwrite it" in one_error(err) or "--out must not be empty" in err
    assert mine.read_text() == text and listing(tmp_path) == {"scenario.toml"}


def test_results_get_the_usual_permissions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fast_pictures: None
) -> None:
    old = os.umask(0o027)
    try:
        assert cli(capsys, "run", "rendezvous", "--set", "duration=1", "--out", str(tmp_path / "o"), "--quiet")[0] == 0
    finally:
        os.umask(old)
    modes = {n: stat.S_IMODE((tmp_path / "o" / n).stat().st_mode) for n in OUTPUTS}
    assert modes == dict.fromkeys(OUTPUTS, 0o640)


def test_a_run_without_pictures_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    code, _, err = cli(capsys, "run", "enclosing", *OVERFLOW, "--set", "duration=1", "--out", str(out))
    assert code == 1
    assert "corral: no pictures: the run logged 1 sample (trajectories.png and error.png need two)" in err.splitlines()
    assert listing(out) == {"scenario.toml", "run.npz", "summary.json", "run.mcap"}


def test_run_shows_and_records_checks_warnings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], fast_pictures: None
) -> None:
    out = tmp_path / "o"
    argv = ("moving-targets", "--set", "controller.mu=0.01", "--set", "controller.c=0.1", "--set", "duration=1")
    code, _, err = cli(capsys, "run", *argv, "--out", str(out), "--quiet")
    assert code == 0
    warned = [ln.removeprefix("corral: warning: ") for ln in err.splitlines() if ln.startswith("corral: warning: ")]
    assert len(warned) == len(err.splitlines())  # --quiet keeps warnings, and only them
    assert any("mu = 0.01 does not exceed sigma" in w for w in warned)
    assert any("c = 0.1 is below" in w for w in warned)
    assert summary(out)["warnings"] == warned
    main(["check", *argv, "--json"])
    assert json.loads(capsys.readouterr().out)["warnings"] == warned
    assert corral.runs.load(out).warnings == tuple(warned)


# ----------------------------------------------------------------------------- limits and noise


def test_long_runs_say_their_estimated_time_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``rendezvous --set duration=1e6 --set log_every=1000`` is 1e8 steps: corral
    times probes and says how long it will take (the run itself is stopped at once)."""
    real = corral.sim.engine.simulate
    probes: list[int] = []

    def simulate(pb: Any, **kw: Any) -> Any:
        if "progress" not in kw:  # a probe
            probes.append(pb.scenario.steps)
        if pb.scenario.steps < 10**6:
            return real(pb, **kw)

        def stop(obs: Any) -> Any:
            raise KeyboardInterrupt

        return real(pb, **kw, controller=stop)

    monkeypatch.setattr(corral.sim.engine, "simulate", simulate)
    monkeypatch.setattr(corral.cli, "LONG_RUN_S", 1.0)  # over a minute on any machine would take it long
    code, _, err = cli(
        capsys, "run", "rendezvous", "--set", "duration=1e6", "--set", "log_every=1000", "--out", str(tmp_path / "o")
    )
    assert code == 130 and probes
    first = err.splitlines()[0]
    assert re.fullmatch(r"corral: about \d+ (s|min|h|days) for 1e8 steps; Ctrl-C keeps what was computed", first), err
    probes.clear()
    code, _, err = cli(capsys, "run", "rendezvous", "--set", "duration=1", "--out", str(tmp_path / "p"))
    assert code == 0 and not probes and "about" not in err


def test_scenario_files_are_limited_in_size_and_kind(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    big = tmp_path / "big.toml"
    with big.open("wb") as fh:  # sparse: 1 GiB that nobody reads
        fh.truncate(2**30)
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    cases = {
        big: "is 1.0 GiB; a scenario file may be at most 16.0 MiB",
        tmp_path: "is a folder, not a scenario file",
        fifo: "is not a regular file (a FIFO, socket or device)",  # and reading it would block
    }
    for path, words in cases.items():
        code, _, err = cli(capsys, "check", str(path))
        assert code == 2 and one_error(err).startswith(f"corral: error: {path}: {words}"), err
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + resolve("rendezvous").read_bytes())
    assert cli(capsys, "check", str(bom))[0] == 0  # a byte-order mark is accepted
    utf16 = tmp_path / "utf16.toml"
    utf16.write_text(resolve("rendezvous").read_text(), encoding="utf-16")
    code, _, err = cli(capsys, "check", str(utf16))
    assert code == 2 and one_error(err).endswith("is UTF-16 text; save it as UTF-8")


@pytest.mark.parametrize(
    ("override", "words"),
    [
        ("followers.R1.id=" + "R" * 1_000_000, "must be at most 64 characters, got 1000000"),
        ('followers.R1.id="R\\n1"', "must be letters, digits, '_' or '-', got 'R\\n1'"),
        ('targets.T.id="\\u001b[31mT"', "must be letters, digits, '_' or '-', got '\\x1b[31mT'"),
        ('subgroups.G.id="G 1"', "must be letters, digits, '_' or '-', got 'G 1'"),
        ("name=" + "n" * 65, "must be at most 64 characters (it names the output folder), got 65"),
        ('description="two\\nlines"', "must be one line of printable text; character 4 is U+000A"),
        ('description="\\u001b[2Jgone"', "must be one line of printable text; character 1 is U+001B"),
        ("colour\x1b[31m=1", "--set colour\\x1b[31m=1: colour\\x1b[31m: unknown key"),
    ],
    ids=[
        "long-id",
        "newline-id",
        "ansi-id",
        "space-id",
        "long-name",
        "newline-description",
        "ansi-description",
        "ansi-key",
    ],
)
def test_ids_names_and_descriptions_are_short_printable_lines(
    override: str, words: str, capsys: pytest.CaptureFixture[str]
) -> None:
    start = time.monotonic()
    code, _, err = cli(capsys, "check", "rendezvous", "--set", override)
    assert code == 2
    line = one_error(err)  # one line: nothing of the value reaches the terminal raw
    assert "\x1b" not in line and len(line) < 400
    assert words in line, line
    assert time.monotonic() - start < 10


@pytest.mark.parametrize(
    ("name", "override", "field"),
    [
        ("moving-targets", "targets.T1.waypoints=[[1e308, 1e308]]", "targets[T1].waypoints"),
        ("rendezvous", "followers.R1.pose=[1e7, 0, 0]", "followers[R1].pose"),
        ("rendezvous", "targets.T.position=[0, -2e6]", "targets[T].position"),
        ("rendezvous", "robot.radius=1e-300", "robot.radius"),
        ("rendezvous", "followers.R2.max_speed=1e300", "followers[R2].max_speed"),
        ("moving-targets", "targets.T1.speed=1e9", "targets[T1].speed"),
        ("enclosing", "subgroups.G2.formation.angular_speed=1e300", "subgroups[G2].formation.angular_speed"),
        ("enclosing", "edges.0.weight=1e300", "edges[0].weight"),
    ],
)
def test_values_out_of_range_are_refused_naming_the_field(
    name: str, override: str, field: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # and no RuntimeWarning on the way
        code, _, err = cli(capsys, "check", name, "--set", override)
    assert code == 2
    line = one_error(err)
    assert line.startswith(f"corral: error: --set {override}: {field}: ") and "between" in line, line


def test_stderr_carries_corral_lines_only(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A diverging run (overflow inside numpy) and a library warning while drawing
    (a glyph the font lacks) print corral's lines only; pytest turns any stray
    warning into an error here."""

    def savefig(fig: Any, fh: Any) -> None:
        warnings.warn("Glyph 28450 missing from current font.", UserWarning, stacklevel=1)
        np.float64(1e308) * 10  # a RuntimeWarning: overflow
        fh.write(PNG)

    monkeypatch.setattr(corral.runs, "_savefig", savefig)
    out = tmp_path / "o"
    code, _, err = cli(capsys, "run", "enclosing", *OVERFLOW[:-2], "--set", "controller.c=1e200", "--out", str(out))
    assert code == 1 and samples(out) > 1  # the pictures were drawn
    assert err and all(ln.startswith("corral: ") for ln in err.splitlines()), err


# ----------------------------------------------------------------------------- messages and conventions


@pytest.mark.parametrize(
    ("argv", "file", "field"),
    [
        (("{bad}",), "{bad}", None),
        (("{missing}",), "{missing}", None),
        (("rendezvous", "--set", "duration=abc"), "rendezvous", "duration"),
        (("rendezvous", "--set", "followers.R9.pose=[0,0,0]"), "rendezvous", "followers.R9.pose"),
        (("rendezvous", "--bogus"), None, None),
        (("rendezvous", "--set", "edges.0.weight=-1"), "rendezvous", "edges"),
    ],
    ids=["not-toml", "missing", "bad-set", "set-no-entry", "bad-argument", "graph"],
)
def test_check_json_prints_json_on_every_error(
    argv: tuple[str, ...], file: str | None, field: str | None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = minimal\n")
    names = {"bad": str(bad), "missing": str(tmp_path / "missing.toml")}
    code, stdout, err = cli(capsys, "check", *(a.format(**names) for a in argv), "--json")
    assert code == 2
    e = json.loads(stdout)["error"]
    assert e["file"] == (file.format(**names) if file else None) and e["field"] == field
    assert e["message"] == one_error(err).removeprefix("corral: error: ")


@pytest.mark.slow
def test_a_closed_stdout_is_not_a_failure(tmp_path: Path) -> None:
    for argv in (("list",), ("run", "rendezvous", "--set", "duration=1", "--out", str(tmp_path / "o"))):
        p = subprocess.Popen(corral_cmd(*argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert p.stdout is not None
        p.stdout.close()  # `| head -0`: the reader is gone before corral writes
        assert p.stderr is not None
        with p.stderr:
            err = p.stderr.read()
        p.wait(timeout=120)
        assert p.returncode == 0, err
        assert "Exception ignored" not in err and "Traceback" not in err
        assert all(ln.startswith("corral: ") for ln in err.splitlines()), err
    assert_whole_set(tmp_path / "o")


def test_messages_say_what_is_wrong_in_words(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cases = {
        ("log_every=2.5",): "--set log_every=2.5: log_every: must be a whole number, got 2.5",
        ("duration=abc",): "--set duration=abc: duration: must be a number, got a string",
        ("followers.R1.pose=[0,0",): "--set followers.R1.pose=[0,0: followers.R1.pose: not a valid TOML value",
        ("followers.R9.pose=[0,0,0]",): "rendezvous has no followers entry with id or index 'R9'",
        ("duration=2", "dt=-1"): "--set dt=-1: dt: must be positive, got -1",
    }
    for overrides, words in cases.items():
        code, _, err = cli(capsys, "check", "rendezvous", *(a for o in overrides for a in ("--set", o)))
        assert code == 2 and words in one_error(err), err
    # an error the override did not cause still names the file
    path = tmp_path / "s.toml"
    path.write_text(resolve("rendezvous").read_text().replace("dt = 0.01", "dt = -0.01"))
    code, _, err = cli(capsys, "check", str(path), "--set", "duration=2")
    assert code == 2 and one_error(err).startswith(f"corral: error: {path}: dt: must be positive")
    assert cli(capsys, "check", "rendezvous", "--set", "log_every=1e3")[0] == 0  # a whole number written as a float


def test_help_shows_exit_codes_the_set_syntax_and_the_version(capsys: pytest.CaptureFixture[str]) -> None:
    code, text, _ = cli(capsys, "--help")
    assert code == 0
    for words in ("exit codes:", "130", "143", "SIGTERM", "corral run enclosing"):
        assert words in text, words
    code, text, _ = cli(capsys, "run", "--help")
    assert code == 0
    for words in ("--set KEY=VALUE", "(repeatable)", "followers.R1.pose", "edges.0.weight", "exit codes:", "staging"):
        assert words in text, words
    code, text, _ = cli(capsys, "--version")
    assert code == 0 and text.strip() == f"corral {corral.__version__}"


# ----------------------------------------------------------------------------- fuzz

#: Values a mutation may put anywhere: wrong types, empty things, extremes, ids.
ODD = [[], {}, "", "x", 0, -1, 1e308, -1e308, 1e-300, True, 2.5, [0.0], [[0.0, 0.0]], [0.0, 0.0, 0.0], {"id": "Z"}]
ODD += ["y" * 300, "R1", "T1", "G1", "auto", "circle", "waypoints", [{}], 1e6, "\x1b[31m"]
#: Built-ins the fuzz starts from (swarm's design takes seconds; transport needs pymunk).
FUZZED = [n for n in builtin_names() if n not in ("swarm", "transport")]


def _paths(d: Any, pre: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    items = d.items() if isinstance(d, dict) else enumerate(d) if isinstance(d, list) else ()
    for k, v in items:
        yield (*pre, k)
        yield from _paths(v, (*pre, k))


@st.composite
def mutated(draw: st.DrawFn) -> dict[str, Any]:
    """A built-in scenario with one to three mutations: a value replaced (an odd one,
    or a number scaled), a key deleted, an entry duplicated or removed."""
    raw = tomllib.loads(resolve(draw(st.sampled_from(FUZZED))).read_text())
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(list(_paths(raw))))
        node = raw
        for k in path[:-1]:
            node = node[k]
        key, cur = path[-1], node[path[-1]]
        op = draw(st.sampled_from(["odd", "scale", "delete", "duplicate"]))
        if op == "scale" and isinstance(cur, int | float) and not isinstance(cur, bool):
            node[key] = cur * draw(st.sampled_from([0, -1, 0.5, 3, 1e3, 1e-9]))
        elif op == "delete":
            del node[key]
        elif op == "duplicate" and isinstance(node, list):
            node.append(copy.deepcopy(cur))
        else:
            node[key] = copy.deepcopy(draw(st.sampled_from(ODD)))
    if isinstance(raw.get("duration"), int | float) and not isinstance(raw["duration"], bool):
        raw["duration"] = min(raw["duration"], 0.5)  # short runs
    return raw


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(raw=mutated())
def test_fuzzed_builtins_exit_cleanly(
    raw: dict[str, Any],
    tmp_path_factory: pytest.TempPathFactory,
    capsys: pytest.CaptureFixture[str],
    fast_pictures: None,
) -> None:
    """Exit 0, 1 or 2 only, corral's lines only on stderr, nothing written on 2,
    and every set written whole and consistent with its exit code."""
    d = tmp_path_factory.mktemp("fuzz")
    path, out = d / "s.toml", d / "o"
    try:
        path.write_text(tomli_w.dumps(raw))
    except (TypeError, ValueError):  # not expressible in TOML (tomli_w's own limits)
        assume(False)
    for cmd in (("check", str(path)), ("run", str(path), "--out", str(out), "--quiet")):
        code, stdout, err = cli(capsys, *cmd)
        event(f"{cmd[0]} exit {code}")
        assert code in (0, 1, 2), err
        assert "Traceback" not in err and all(ln.startswith("corral: ") for ln in err.splitlines()), err
        if code == 2 and cmd[0] == "check" and not err:  # the report says why: run must refuse too
            assert "\nresult: " in stdout
            continue
        if code == 2:
            assert one_error(err) and not out.exists()
            return
    s = assert_whole_set(out)
    assert s["status"] == {0: "complete", 1: "diverged"}[code]
