"""Issue 18, class 2: ``corral sweep --cluster ADDRESS|local`` (dask.distributed).

The rows on a cluster are the rows on threads; a scheduler that cannot be
reached is one line (exit 2, nothing written); a worker lost mid-sweep keeps the
finished rows and reports the lost runs in one line (exit 1).  Loopback only;
no process is left behind.
"""

from __future__ import annotations

import contextlib
import csv
import os
import types
from concurrent.futures import CancelledError, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from conftest import line_with
from corral import cluster, sweep
from corral.cli import main

SHORT = ["duration=0.5", "randomize.pose=[0.05,0.05,0.5]"]


def _read(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _alive_children() -> list[Any]:
    """This process's children still running, but multiprocessing's resource tracker (it lives as long as we do)."""
    import psutil

    out = [c for c in psutil.Process().children(recursive=True) if c.status() != psutil.STATUS_ZOMBIE]
    return [c for c in out if "resource_tracker" not in " ".join(c.cmdline())]


@pytest.mark.parametrize(
    ("address", "words"),
    [
        ("tcp://127.0.0.1:1", "cannot reach the dask scheduler at tcp://127.0.0.1:1: Connection refused"),
        ("127.0.0.1:1", "cannot reach the dask scheduler at 127.0.0.1:1: Connection refused"),
        ("bogus", "cannot reach the dask scheduler at bogus: not an address like tcp://HOST:PORT"),
        ("tcp://127.0.0.1:99999", "cannot reach the dask scheduler at tcp://127.0.0.1:99999: not an address"),
        (" ", "--cluster must be a dask scheduler's address (tcp://host:8786) or local"),
    ],
)
def test_a_scheduler_that_cannot_be_reached_is_one_line(
    address: str, words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    assert main(["sweep", "rendezvous", "--set", "duration=0.2", "--cluster", address, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("corral: error: ") and words in err[0], err
    assert not out.exists()


def test_workers_of_a_remote_cluster_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "rendezvous", "--cluster", "tcp://127.0.0.1:1", "--workers", "2"]) == 2
    assert "--workers is for --cluster local" in capsys.readouterr().err


def test_the_watch_tells_the_clusters_failures_from_a_batchs_own() -> None:
    from distributed import KilledWorker
    from distributed.comm.core import CommClosedError

    watch = cluster.Watch(client=None, address="tcp://10.0.0.1:8786")
    killed = KilledWorker("run_task-1", types.SimpleNamespace(address="tcp://10.0.0.2:4000"), 3)
    assert watch(killed) == "the worker tcp://10.0.0.2:4000 died while running it"
    assert watch(CancelledError()) == "cancelled by the cluster"
    assert watch(CommClosedError("in <TCP>: Stream is closed")).startswith(
        "the connection to the dask scheduler at tcp://10.0.0.1:8786 failed: in <TCP>: Stream is closed"
    )
    assert watch(ValueError("a bug")) is None and watch(ZeroDivisionError()) is None


def test_a_cluster_without_workers_is_gone_after_a_while(monkeypatch: pytest.MonkeyPatch) -> None:
    class Client:
        status = "running"

        def __init__(self) -> None:
            self.threads = {"w": 1}

        def nthreads(self) -> dict[str, int]:
            return self.threads

    clock = [100.0]
    monkeypatch.setattr(cluster.time, "monotonic", lambda: clock[0])
    client = Client()
    watch = cluster.Watch(client, "tcp://10.0.0.1:8786")
    assert watch.gone() is None
    client.threads = {}
    clock[0] += cluster.LOOK_EVERY_S
    assert watch.gone() is None  # not yet: workers may come back
    clock[0] += cluster.GONE_AFTER_S
    assert watch.gone() == "the dask cluster at tcp://10.0.0.1:8786 has had no worker (or no scheduler) for 30 s"
    client.threads = {"w": 1}
    clock[0] += cluster.LOOK_EVERY_S
    assert watch.gone() is None


class _Lost:
    """A ``lost`` of :func:`corral.sweep.run` that calls a LookupError the cluster's."""

    def __init__(self, gone_after: int | None = None) -> None:
        self.calls = 0
        self.gone_after = gone_after

    def __call__(self, e: BaseException) -> str | None:
        return f"lost: {e}" if isinstance(e, LookupError) else None

    def gone(self) -> str | None:
        self.calls += 1
        return "no worker" if self.gone_after is not None and self.calls > self.gone_after else None


def test_lost_batches_are_kept_apart_and_the_others_finish(monkeypatch: pytest.MonkeyPatch) -> None:
    p = sweep.plan("formation", [], 4, SHORT)
    real = sweep.run_task

    def task(t: sweep.Task, stop: Any = None) -> list[dict[str, Any]]:
        if t.seeds[0] == 1:
            raise LookupError("worker w1 died")
        return real(t, stop)

    monkeypatch.setattr(sweep, "run_task", task)
    with ThreadPoolExecutor(2) as ex, pytest.raises(sweep.SweepLost) as e:
        sweep.run(p, executor=ex, batch=1, lost=_Lost())
    assert [r["seed"] for r in e.value.rows] == [0, 2, 3] and e.value.runs == [1]
    assert str(e.value) == "1 run lost on the dask cluster: lost: worker w1 died"
    with ThreadPoolExecutor(2) as ex, pytest.raises(ValueError, match="a bug"):  # a batch's own failure
        monkeypatch.setattr(sweep, "run_task", lambda t, stop=None: (_ for _ in ()).throw(ValueError("a bug")))
        sweep.run(p, executor=ex, batch=1, lost=_Lost())


def test_a_cluster_that_is_gone_loses_the_pending_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    import threading

    p = sweep.plan("formation", [], 3, SHORT)
    real = sweep.run_task
    release = threading.Event()

    def task(t: sweep.Task, stop: Any = None) -> list[dict[str, Any]]:
        if t.seeds[0] != 0:
            release.wait(timeout=30)  # held until the sweep has given up on them
        return real(t, stop)

    monkeypatch.setattr(sweep, "run_task", task)
    with ThreadPoolExecutor(3) as ex:
        try:
            with pytest.raises(sweep.SweepLost) as e:
                sweep.run(p, executor=ex, batch=1, lost=_Lost(gone_after=3))
        finally:
            release.set()
    assert [r["seed"] for r in e.value.rows] == [0] and e.value.runs == [1, 2] and e.value.reason == "no worker"


@pytest.mark.slow
def test_a_local_cluster_gives_the_rows_of_threads(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--cluster local`` (two worker processes on the loopback): the rows of the
    same sweep on threads, nothing of dask's on stderr, and no process left."""
    sets = [x for s in SHORT for x in ("--set", s)]
    args = ["sweep", "formation", "--param", "controller.mu=0.05,0.1", "--seeds", "2", *sets]
    assert main([*args, "--cluster", "local", "--out", str(tmp_path / "c")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "corral: sweeping formation: 4 runs (2 grid points x 2 seeds) of 50 steps, 2 workers on the dask cluster local"
    ]
    assert main([*args, "--workers", "2", "--out", str(tmp_path / "t"), "--quiet"]) == 0
    on_cluster, on_threads = _read(tmp_path / "c" / "runs.csv"), _read(tmp_path / "t" / "runs.csv")
    assert len(on_cluster) == 4
    assert [r | {"wall_time_s": ""} for r in on_cluster] == [r | {"wall_time_s": ""} for r in on_threads]
    assert _alive_children() == []


@pytest.mark.slow
def test_a_worker_lost_mid_sweep_keeps_the_finished_rows(tmp_path: Path) -> None:
    """A worker of ``--cluster local`` killed while it runs (dask told to retry
    nothing, so its batches are lost rather than rerun): exit 1, one line naming
    the lost runs, the others' rows in runs.csv, and no process left."""
    import signal
    import subprocess
    import sys
    import time

    import psutil

    out = tmp_path / "s"
    env = dict(os.environ, DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="0")
    exe = Path(sys.executable).with_name("corral")
    cmd = [
        str(exe),
        "sweep",
        "transport",
        "--seeds",
        "24",
        "--set",
        "duration=2",
        "--cluster",
        "local",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    every: list[Any] = []
    try:
        assert proc.stderr is not None and line_with(proc.stderr, "on the dask cluster local")
        time.sleep(3.0)  # into the runs (not a measurement)
        every = psutil.Process(proc.pid).children(recursive=True)
        workers = [c for c in every if "spawn_main" in " ".join(c.cmdline())]
        assert len(workers) == 2, [c.cmdline() for c in every]
        workers[0].send_signal(signal.SIGKILL)
        _, err = proc.communicate(timeout=120)  # a hang guard
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err  # the line after "sweeping ..."
    assert (
        lines[0].startswith("corral: error: ") and " lost on the dask cluster: the worker tcp://127.0.0.1:" in lines[0]
    )
    rows = _read(out / "runs.csv")
    lost = int(lines[0].split("error: ")[1].split(" run")[0])
    assert lost >= 1 and len(rows) == 24 - lost and all(r["status"] == "complete" for r in rows)
    assert f"the {len(rows)} of 24 runs that finished are in" in lines[0]
    _, alive = psutil.wait_procs(every, timeout=15)  # the resource tracker ends soon after corral (a hang guard)
    assert not [c for c in alive if c.status() != psutil.STATUS_ZOMBIE]


SCHEDULER = """
import logging, sys, time
from distributed import LocalCluster
if __name__ == "__main__":
    c = LocalCluster(n_workers=2, threads_per_worker=1, scheduler_port=0, host="127.0.0.1",
                     dashboard_address=None, silence_logs=logging.CRITICAL)
    print(c.scheduler_address, flush=True)
    for _ in range(3000):  # says when it holds a finished batch (a hang guard of 5 minutes)
        if any(ts.state == "memory" for ts in list(c.scheduler.tasks.values())):
            time.sleep(2.0)  # and the client has fetched its rows (a margin, not a measurement)
            print("a batch finished", flush=True)
            break
        time.sleep(0.1)
    time.sleep(300)
"""


def _kill_but_the_tracker(pgid: int) -> None:
    """SIGKILL a process group except multiprocessing's resource tracker, then let the tracker end.

    The tracker unlinks the semaphores its killed processes leave in /dev/shm once
    the last of them is gone (killing it too left 12 there a run)."""
    import signal

    import psutil

    tracker = []
    for p in psutil.process_iter(["pid", "cmdline"]):
        with contextlib.suppress(psutil.Error):
            if os.getpgid(p.pid) != pgid:
                continue
            if any("resource_tracker" in a for a in p.info["cmdline"] or ()):
                tracker.append(p)
            else:
                p.send_signal(signal.SIGKILL)
    psutil.wait_procs(tracker, timeout=30)  # a hang guard: the caller's killpg ends what is left


@pytest.mark.slow
def test_a_scheduler_lost_mid_sweep_keeps_the_finished_rows(tmp_path: Path) -> None:
    """``--cluster tcp://...`` whose scheduler (and workers) die mid-sweep: exit 1, one
    line saying the connection was lost, the finished rows in runs.csv, no traceback."""
    import signal
    import subprocess
    import sys

    script = tmp_path / "scheduler.py"
    script.write_text(SCHEDULER)
    sched = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True, start_new_session=True)
    out = tmp_path / "s"
    try:
        assert sched.stdout is not None
        address = sched.stdout.readline().strip()
        assert address.startswith("tcp://127.0.0.1:"), address
        exe = Path(sys.executable).with_name("corral")
        cmd = [str(exe), "sweep", "transport", "--seeds", "100", "--set", "duration=1", "--cluster", address]
        proc = subprocess.Popen([*cmd, "--out", str(out)], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        try:
            assert proc.stderr is not None and line_with(proc.stderr, f"on the dask cluster {address}")
            assert sched.stdout.readline().strip() == "a batch finished"
            _kill_but_the_tracker(sched.pid)
            _, err = proc.communicate(timeout=120)  # a hang guard
        finally:
            proc.kill()
            proc.wait()
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(sched.pid, signal.SIGKILL)
        sched.wait()
        if sched.stdout is not None:
            sched.stdout.close()
    assert proc.returncode == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert f"runs lost on the dask cluster: the connection to the dask scheduler at {address} was lost" in lines[0]
    rows = _read(out / "runs.csv")
    assert 1 <= len(rows) < 100 and all(r["status"] == "complete" for r in rows)
    assert f"the {len(rows)} of 100 runs that finished are in" in lines[0]
