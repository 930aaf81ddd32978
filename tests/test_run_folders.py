"""Run folders under concurrency and kills: one writer at a time, one run's files, no leftovers.

Two writers of one folder (threads or processes) take turns through
``runs.claim`` (``fcntl.flock`` on ``.corral.lock``): ``runs.save`` waits, the
CLI refuses in one line; a writer killed by SIGKILL leaves its staging folder,
which the next writer removes, and never leaves the folder locked.  Whether a
writer is waiting is read from ``/proc/locks`` (the kernel's list of locks and
of their blocked waiters), never from a clock.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import re
import signal
import subprocess
import sys
import threading
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import corral
import corral.runtime.launch
from corral import runs, sweep
from corral.cli import main
from corral.errors import CorralError
from corral.sim.engine import simulate
from corral.sim.result import Result

FORK = multiprocessing.get_context("fork")
#: The CLI as a user runs it.
CORRAL = Path(sys.executable).parent / "corral"
#: A refusal's message, with the holder's pid and start time.
BUSY = re.compile(
    r"(?P<out>.+) is being written by another corral process \(pid (?P<pid>\d+), since \d\d:\d\d:\d\d\); "
    r"wait for it or choose another --out"
)


def _result(duration: float) -> Result:
    return simulate(corral.assemble(corral.load("rendezvous", [f"duration={duration}"])), engine="reference")


@pytest.fixture(scope="module")
def two() -> tuple[Result, Result]:
    """Two runs whose files tell them apart (20 steps and 5 samples, 40 steps and 9 samples)."""
    return _result(0.2), _result(0.4)


@pytest.fixture
def no_fsync(monkeypatch: pytest.MonkeyPatch) -> None:
    """Saves without fsync (what the loops test is the lock, not the disk)."""
    monkeypatch.setattr(os, "fsync", lambda fd: None)


def ident(res: Result) -> tuple[float, int, int]:
    """A run's duration, steps and number of samples."""
    return res.scenario.duration, res.steps, len(res.t)


def which(folder: Path) -> tuple[float, int, int]:
    """The run in ``folder``, each number read from a different file: they must be one run's."""
    duration = tomllib.loads((folder / "scenario.toml").read_text())["duration"]
    steps = json.loads((folder / "summary.json").read_text())["steps"]
    with np.load(folder / "run.npz") as z:
        samples = len(z["t"])
    return duration, steps, samples


def entries(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()} if folder.exists() else set()


def inode(path: Path) -> int:
    return os.stat(path).st_ino


def locks_on(path: Path) -> tuple[int, int]:
    """(held, waiting) flock locks on ``path``, as /proc/locks lists them."""
    ino = inode(path)
    held = waiting = 0
    for line in Path("/proc/locks").read_text().splitlines():
        fields = line.split()
        where = [f for f in fields if f.count(":") == 2]
        if "FLOCK" in fields and where and int(where[0].rsplit(":", 1)[1]) == ino:
            if "->" in fields:
                waiting += 1
            else:
                held += 1
    return held, waiting


def until(check: Callable[[], bool], what: str, tries: int = 200_000) -> None:
    """Poll ``check`` until it holds (bounded by a count of tries, not a clock)."""
    for _ in range(tries):
        if check():
            return
        os.sched_yield()
    raise AssertionError(f"never: {what}")


pytestmark = pytest.mark.skipif(not Path("/proc/locks").exists(), reason="needs Linux's /proc/locks")


# ----------------------------------------------------------------------------- concurrent writers


def _save_loop(res: Result, folder: Path, n: int) -> None:
    for _ in range(n):
        runs.save(res, folder, pictures=False)


def _threads_race(two: tuple[Result, Result], folder: Path, n: int) -> None:
    """Each iteration: two threads save different runs at once; the last to take the lock owns the folder whole."""
    order: list[tuple[float, int, int]] = []
    real = runs.WRITERS["summary.json"]

    def summary(res: Result, path: Path) -> None:  # written under the lock: the order the saves hold it in
        order.append(ident(res))
        real.write(res, path)

    runs.register(runs.Writer("summary.json", real.description, summary, order=real.order), replace=True)
    try:
        for i in range(n):
            order.clear()
            start = threading.Barrier(2)
            errors: list[BaseException] = []

            def one(res: Result, start: threading.Barrier, errors: list[BaseException]) -> None:
                try:
                    start.wait()
                    runs.save(res, folder, pictures=False)
                except BaseException as e:  # reported below
                    errors.append(e)

            ts = [threading.Thread(target=one, args=(r, start, errors)) for r in two]
            for t in ts:
                t.start()
            for t in ts:
                t.join()
            assert errors == [], f"iteration {i}"
            assert len(order) == 2, f"iteration {i}: both saves ran"
            assert which(folder) == order[-1], f"iteration {i}: the folder is not wholly the last save's"
            assert entries(folder) == {"scenario.toml", "run.npz", "summary.json", "run.mcap"}, f"iteration {i}"
    finally:
        runs.register(real, replace=True)


def test_two_threads_saving_into_one_folder_leave_one_runs_files(
    two: tuple[Result, Result], tmp_path: Path, no_fsync: None
) -> None:
    _threads_race(two, tmp_path / "run", 25)


def _processes_race(two: tuple[Result, Result], folder: Path, n: int) -> None:
    """Two processes save in a loop while this one, holding the lock in turn, checks the folder in between."""
    runs.save(two[0], folder, pictures=False)
    ps = [FORK.Process(target=_save_loop, args=(r, folder, n)) for r in two]
    for p in ps:
        p.start()
    seen: set[tuple[float, int, int]] = set()
    checks = 0
    while any(p.is_alive() for p in ps) or checks == 0:
        with runs.claim(folder, wait=True):
            got = which(folder)
            assert got in (ident(two[0]), ident(two[1])), f"check {checks}: files of two runs: {got}"
            assert entries(folder) == {"scenario.toml", "run.npz", "summary.json", "run.mcap", runs.LOCK}
            seen.add(got)
            checks += 1
    for p in ps:
        p.join()
        assert p.exitcode == 0
    assert which(folder) in (ident(two[0]), ident(two[1]))
    assert entries(folder) == {
        "scenario.toml",
        "run.npz",
        "summary.json",
        "run.mcap",
    }  # the lock file went with the last one


def test_two_processes_saving_into_one_folder_leave_one_runs_files(
    two: tuple[Result, Result], tmp_path: Path, no_fsync: None
) -> None:
    _processes_race(two, tmp_path / "run", 15)


@pytest.mark.slow
def test_three_hundred_races_of_threads_and_of_processes(
    two: tuple[Result, Result], tmp_path: Path, no_fsync: None
) -> None:
    """The issue's 300 trials (14 of which mixed two runs before the lock)."""
    _threads_race(two, tmp_path / "threads", 300)
    _processes_race(two, tmp_path / "processes", 300)


def test_a_second_save_waits_for_the_first_and_then_replaces_it_whole(
    two: tuple[Result, Result], tmp_path: Path
) -> None:
    """Held by a writer (here this thread), a save in another thread waits in the kernel, then writes."""
    out = tmp_path / "run"
    runs.save(two[0], out, pictures=False)
    done: list[str] = []
    with runs.claim(out, wait=True):
        t = threading.Thread(target=lambda: done.append(str(runs.save(two[1], out, pictures=False))))
        t.start()
        until(lambda: locks_on(out / runs.LOCK) == (1, 1), "the save waits on the lock")
        assert done == [] and which(out) == ident(two[0])  # it waited: nothing of it was written
        with pytest.raises(CorralError) as ei:  # a thread of the same process is refused as well
            runs.claim(out, wait=False)
        assert BUSY.fullmatch(str(ei.value)) and f"(pid {os.getpid()}," in str(ei.value)
    t.join()
    assert done == [str(out)] and which(out) == ident(two[1])
    assert entries(out) == {"scenario.toml", "run.npz", "summary.json", "run.mcap"}


def test_save_with_the_lock_already_held_reuses_it(two: tuple[Result, Result], tmp_path: Path) -> None:
    out = tmp_path / "run"
    with runs.claim(out, wait=False) as lock:
        runs.save(two[0], out, lock=lock, pictures=False)  # no second claim (it would wait for itself)
        assert which(out) == ident(two[0]) and lock.held
        with pytest.raises(CorralError, match="is being written by another corral process"):
            runs.save(two[1], out, wait=False, pictures=False)
    assert not lock.held and which(out) == ident(two[0])
    with runs.claim(tmp_path / "other", wait=False) as other, pytest.raises(ValueError, match="not a held lock"):
        runs.save(two[0], out, lock=other, pictures=False)
    with pytest.raises(ValueError, match="not a held lock"):
        runs.save(two[0], out, lock=lock, pictures=False)  # released


def test_a_thread_holding_the_lock_is_told_rather_than_left_waiting_for_itself(
    two: tuple[Result, Result], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    with runs.claim(out, wait=True):
        with pytest.raises(RuntimeError, match="this thread holds its lock already"):
            runs.save(two[0], out, pictures=False)
        with pytest.raises(RuntimeError, match="this thread holds its lock already"):
            runs.claim(tmp_path / "." / "run", wait=True)
    assert not out.exists()  # the claim made it, nothing was written: it went on release


def test_every_spelling_of_one_folder_is_one_lock(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (tmp_path / "link").symlink_to(out.name)
    monkeypatch.chdir(tmp_path)
    with runs.claim(tmp_path / "link", wait=False):
        for spelling in (out, Path("run"), Path("link") / ".." / "run", tmp_path / "link" / "." / "." / ""):
            with pytest.raises(CorralError) as ei:
                runs.claim(spelling, wait=False)
            assert BUSY.fullmatch(str(ei.value)) and str(ei.value).startswith(f"{spelling} ")


# ----------------------------------------------------------------------------- killed writers


def _stuck_save(res: Result, folder: Path, ready: Any) -> None:
    """Save through an extra writer that writes 1 MB, says so, and never returns (until SIGKILL)."""

    def stuck(result: Result, path: Path) -> None:
        path.write_bytes(b"\0" * 1_000_000)
        ready.set()
        threading.Event().wait()

    runs.register(runs.Writer("stuck.bin", "never finishes", stuck, order=25))
    runs.save(res, folder, pictures=False)


def _size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def test_a_writer_killed_while_writing_leaves_staging_that_the_next_save_removes(
    two: tuple[Result, Result], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    runs.save(two[0], out, pictures=False)
    sizes = []
    for kill in range(3):
        ready = FORK.Event()
        p = FORK.Process(target=_stuck_save, args=(two[1], out, ready))
        p.start()
        assert ready.wait(60), "the writer never got inside its staging folder"
        staging = [n for n in entries(out) if n.startswith(runs.STAGING)]
        assert len(staging) == 1 and (out / staging[0] / "stuck.bin").stat().st_size == 1_000_000
        os.kill(p.pid, signal.SIGKILL)
        p.join()
        assert p.exitcode == -signal.SIGKILL
        assert set(staging) < entries(out)  # the killed writer's staging folder (and its lock file) are left
        assert runs.LOCK in entries(out) and which(out) == ident(two[kill % 2])  # the folder is the last run's
        runs.save(two[(kill + 1) % 2], out, wait=False, pictures=False)  # not locked: the kernel dropped it
        assert entries(out) == {
            "scenario.toml",
            "run.npz",
            "summary.json",
            "run.mcap",
        }  # leftovers removed, lock file too
        assert which(out) == ident(two[(kill + 1) % 2])
        sizes.append(_size(out))
    assert sizes[0] == sizes[2] and _size(out) < 1_000_000  # three kills, no growth


def _hold(folder: Path, ready: Any, fork_child: bool) -> None:
    lock = runs.claim(folder, wait=False)
    if fork_child:  # a process it forks must not keep the folder locked once it is gone
        child = os.fork()
        if child == 0:
            threading.Event().wait()
        (folder.parent / "grandchild").write_text(str(child))
    ready.set()
    threading.Event().wait()
    lock.release()


@pytest.mark.parametrize("fork_child", [False, True], ids=["holder", "holder-that-forked"])
def test_refused_with_the_holders_pid_and_free_once_it_is_killed(tmp_path: Path, fork_child: bool) -> None:
    out = tmp_path / "run"
    ready = FORK.Event()
    p = FORK.Process(target=_hold, args=(out, ready, fork_child))
    p.start()
    grandchild = None
    try:
        assert ready.wait(60)
        with pytest.raises(CorralError) as ei:
            runs.claim(out, wait=False)
        m = BUSY.fullmatch(str(ei.value))
        assert m and m["out"] == str(out) and int(m["pid"]) == p.pid and "\n" not in str(ei.value)
        if fork_child:
            grandchild = int((tmp_path / "grandchild").read_text())
        os.kill(p.pid, signal.SIGKILL)
        p.join()
        assert entries(out) == {runs.LOCK}  # the killed holder's lock file stays, unlocked
        with runs.claim(out, wait=False) as lock:  # (with a forked child still alive, holding a copy)
            assert lock.held and f"{os.getpid()} " in (out / runs.LOCK).read_text()
        assert entries(out) == set()  # the lock file goes on release (the folder stays: this claim did not make it)
    finally:
        if grandchild is not None:
            os.kill(grandchild, signal.SIGKILL)  # (not our child: the holder's, now init's)
        if p.is_alive():
            p.kill()
            p.join()


def test_a_refusal_when_the_holder_stamp_is_unreadable_says_another_process(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with runs.claim(out, wait=False):
        (out / runs.LOCK).write_text("garbage")
        with pytest.raises(CorralError) as ei:
            runs.claim(out, wait=False)
        assert str(ei.value) == f"{out} is being written by another process; wait for it or choose another --out"


# ----------------------------------------------------------------------------- the lock file is no output


def test_the_lock_file_is_no_output_no_foreign_file_and_not_loaded(two: tuple[Result, Result], tmp_path: Path) -> None:
    out = tmp_path / "run"
    runs.save(two[0], out, pictures=False)
    (out / runs.LOCK).write_text("12345 0 elsewhere\n")  # a killed writer's
    assert runs.LOCK not in runs.outputs(two[0]) and runs.LOCK not in runs.names()
    assert runs.stale(two[0], out) == [] and runs.stale(two[0], out, pictures=True) == []
    assert runs.check_folder(out) == out  # not a folder corral refuses
    assert ident(runs.load(out)) == ident(two[0])
    with runs.claim(out, wait=False) as lock:
        assert lock.clean() == [] and runs.LOCK in entries(out)  # never cleaned away while held
        assert runs.check_folder(out) == out and ident(runs.load(out)) == ident(two[0])
        runs.save(two[1], out, lock=lock, pictures=False)
        assert runs.LOCK in entries(out)
    assert entries(out) == {"scenario.toml", "run.npz", "summary.json", "run.mcap"}


def test_clean_removes_only_what_killed_writers_leave(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    leftovers = {".corral-staging-ab_c1234", ".corral-probe-x1y2z3w4", ".runs.csv.k2j3h4g5.tmp"}
    kept = {"notes.txt", ".runs.csv.notes", ".runs.csv.k2j3h4g5.tmp.bak", ".sweep.png.toolong12.tmp", "runs.csv"}
    (out / ".corral-staging-ab_c1234").mkdir()
    (out / ".corral-staging-ab_c1234" / "run.npz").write_bytes(b"x")
    for name in {*leftovers, *kept} - {".corral-staging-ab_c1234"}:
        (out / name).write_text(name)
    os.symlink(tmp_path / "precious", out / ".corral-staging-link")
    (tmp_path / "precious").mkdir()
    (tmp_path / "precious" / "f").write_text("keep")
    with runs.claim(out, wait=False) as lock:
        removed = lock.clean(("runs.csv", "sweep.png"))
    assert removed == sorted({*leftovers, ".corral-staging-link"})
    assert entries(out) == kept and (tmp_path / "precious" / "f").read_text() == "keep"  # a link is not followed
    with pytest.raises(RuntimeError, match="released"):
        lock.clean()


@pytest.mark.parametrize("kind", ["folder", "link", "fifo"])
def test_a_lock_file_name_taken_by_something_else_is_one_line(tmp_path: Path, kind: str) -> None:
    out = tmp_path / "run"
    out.mkdir()
    target = tmp_path / "victim"
    target.write_text("untouched")
    {"folder": lambda p: p.mkdir(), "link": lambda p: p.symlink_to(target), "fifo": os.mkfifo}[kind](out / runs.LOCK)
    with pytest.raises(CorralError) as ei:
        runs.claim(out, wait=False)
    assert str(ei.value).startswith(f"{out / runs.LOCK}: is not a regular file") and "\n" not in str(ei.value)
    assert target.read_text() == "untouched"


def test_a_lock_file_of_another_user_read_only_still_locks(tmp_path: Path) -> None:
    if os.geteuid() == 0:
        pytest.skip("root can write any file")
    out = tmp_path / "run"
    out.mkdir()
    (out / runs.LOCK).write_text("")
    (out / runs.LOCK).chmod(0o444)
    with runs.claim(out, wait=False) as lock:
        assert lock.held
        with pytest.raises(CorralError, match="is being written by another process"):
            runs.claim(out, wait=False)


# ----------------------------------------------------------------------------- the command line


def _one_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def held(tmp_path: Path) -> Iterator[Path]:
    """An output folder holding an earlier run's file, locked by this process as another writer would."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "runs.csv").write_text("the first one's\n")
    with runs.claim(out, wait=False):
        yield out
    assert (out / "runs.csv").read_text() == "the first one's\n"


def test_corral_run_into_a_folder_being_written_is_refused_before_simulating(held: Path) -> None:
    cmd = [str(CORRAL)] if CORRAL.exists() else [sys.executable, "-m", "corral.cli"]
    p = subprocess.run(
        [*cmd, "run", "rendezvous", "--set", "duration=0.2", "--out", str(held)], capture_output=True, text=True
    )
    line = _one_error(p.stderr)
    assert p.returncode == 2 and p.stdout == ""
    assert line.startswith("corral: error: ") and BUSY.fullmatch(line.removeprefix("corral: error: "))
    assert f"(pid {os.getpid()}," in line
    assert entries(held) == {"runs.csv", runs.LOCK}  # nothing written


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "rendezvous", "--set", "duration=0.2"],
        ["launch", "rendezvous", "--set", "duration=0.2", "--transport", "inproc"],
        ["sweep", "rendezvous", "--set", "duration=0.2", "--param", "controller.mu=0.1,0.2"],
    ],
    ids=["run", "launch", "sweep"],
)
def test_every_command_refuses_a_folder_being_written_in_one_line(
    held: Path, argv: list[str], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def never(*a: Any, **kw: Any) -> Any:
        raise AssertionError("it ran")

    monkeypatch.setattr(corral.sim.engine, "simulate", never)
    monkeypatch.setattr(sweep, "run", never)
    monkeypatch.setattr(corral.runtime.launch, "launch_inproc", never)
    code = main([*argv, "--out", str(held)])
    out, err = capsys.readouterr()
    line = _one_error(err)
    assert code == 2 and out == "" and BUSY.fullmatch(line.removeprefix("corral: error: ")), line
    assert entries(held) == {"runs.csv", runs.LOCK}


def test_a_sweep_holds_its_folder_to_the_end_and_cleans_a_killed_sweeps_temporary_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    out.mkdir()
    (out / ".runs.csv.k2j3h4g5.tmp").write_text("half a csv")  # a sweep killed while writing it
    refused: list[str] = []
    real = sweep.write_plot

    def write_plot(*a: Any, **kw: Any) -> None:  # the last file: the folder is still held
        try:
            runs.claim(out, wait=False)
        except CorralError as e:
            refused.append(str(e))
        real(*a, **kw)

    monkeypatch.setattr(sweep, "write_plot", write_plot)
    argv = ["sweep", "rendezvous", "--set", "duration=0.2", "--param", "controller.mu=0.1,0.2", "--workers", "1"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    assert len(refused) == 1 and BUSY.fullmatch(refused[0])
    assert entries(out) == {"runs.csv", "sweep.png"}  # the leftover went, and the lock file with the sweep


def test_a_run_that_fails_after_claiming_a_new_folder_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def broken(*a: Any, **kw: Any) -> Any:
        raise CorralError("the engine refused")

    monkeypatch.setattr(corral.sim.engine, "simulate", broken)
    out = tmp_path / "new" / "deeper"
    assert main(["run", "rendezvous", "--set", "duration=0.2", "--out", str(out), "--quiet"]) == 2
    assert _one_error(capsys.readouterr().err) == "corral: error: the engine refused"
    assert not (tmp_path / "new").exists()
    with runs.claim(out, wait=False):  # and not left locked
        pass


#: A ``corral run`` whose extra writer writes 1 MB into its staging folder, says so, and hangs (until SIGKILL).
STUCK_RUN = """
import sys, threading
from pathlib import Path
from corral import runs
from corral.cli import main

def stuck(result, path):
    path.write_bytes(b"\\0" * 1_000_000)
    Path(sys.argv[2]).write_text("inside")
    threading.Event().wait()

runs.register(runs.Writer("stuck.bin", "never finishes", stuck, order=25))
sys.exit(main(["run", "rendezvous", "--set", "duration=0.2", "--quiet", "--out", sys.argv[1]]))
"""


@pytest.mark.slow
def test_corral_run_killed_while_writing_three_times_leaves_nothing_after_the_next_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The issue's case: SIGKILL while writing, three times; each next ``corral run`` removes the leftovers."""
    import time

    out = tmp_path / "out"
    argv = ["run", "rendezvous", "--set", "duration=0.2", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    files = entries(out)
    assert files == {"scenario.toml", "run.npz", "summary.json", "run.mcap", "trajectories.png", "error.png"}
    sizes = []
    for kill in range(3):
        ready = tmp_path / f"ready{kill}"
        p = subprocess.Popen([sys.executable, "-c", STUCK_RUN, str(out), str(ready)], stderr=subprocess.PIPE)
        for _ in range(60_000):  # (a bound on the tries, not a timing)
            if ready.exists() or p.poll() is not None:
                break
            time.sleep(0.005)
        assert ready.exists(), p.communicate()[1]
        p.kill()
        p.communicate()
        assert len([n for n in entries(out) if n.startswith(runs.STAGING)]) == 1  # the killed run's leftovers
        assert main(argv) == 0, capsys.readouterr().err  # not refused: the kernel dropped the lock
        assert entries(out) == files  # the leftovers and the lock file are gone
        sizes.append(_size(out))
    assert max(sizes) - min(sizes) < 1000  # no growth (each leftover was 1 MB; the summary's wall time varies)


def test_a_filesystem_without_locks_writes_unlocked_and_says_so(
    two: tuple[Result, Result], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """flock fails with ENOLCK (NFS without lockd; Lustre without -o flock gives ENOSYS): no lock, one warning."""
    import errno
    import fcntl

    def no_locks(fd: int, op: int) -> None:
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    out = tmp_path / "run"
    out.mkdir()
    (out / ".corral-staging-abcd1234").mkdir()  # perhaps another writer's: not removed without a lock
    monkeypatch.setattr(fcntl, "flock", no_locks)
    with runs.claim(out, wait=False) as lock:
        assert lock.unlocked == f"{out}: its filesystem has no locks (No locks available)"
        assert lock.clean() == []
    runs.save(two[0], out, pictures=False)
    assert which(out) == ident(two[0]) and ".corral-staging-abcd1234" in entries(out)
    assert main(["run", "rendezvous", "--set", "duration=0.2", "--quiet", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert err == (
        f"corral: warning: {out}: its filesystem has no locks (No locks available): "
        "another corral writing it at the same time would not be noticed\n"
    )


def test_a_new_run_removes_the_earlier_runs_animation_and_report(tmp_path: Path) -> None:
    """animation.gif/.mp4 and report.html are written later by other commands; a new run into the folder
    removes the earlier run's (they would show a run the folder no longer holds), and keeps foreign files."""
    import corral
    from corral import runs
    from corral.scenario import load

    res = corral.simulate(corral.assemble(load("rendezvous", ["duration=0.5"])))
    out = tmp_path / "o"
    runs.save(res, out, pictures=False, mcap=False)
    later = {"animation.gif", "animation.mp4", "report.html", "run.gif"}
    for name in later:
        (out / name).write_bytes(b"of the earlier run")
    (out / "notes.txt").write_text("mine")
    assert set(runs.stale(res, out, pictures=False, mcap=False)) == later
    runs.save(res, out, pictures=False, mcap=False)
    assert not any((out / n).exists() for n in later)
    assert (out / "notes.txt").read_text() == "mine"
    assert "report.html" not in runs.outputs(res)
