"""``corral sweep`` (issue 9, item 6): the ``--param`` grid and its errors, the rows
of ``runs.csv`` (each equal to ``corral run`` of its point and seed), any
Executor, and a dask.distributed cluster."""

from __future__ import annotations

import csv
import dataclasses
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

import corral
from conftest import line_with
from corral import sweep
from corral.cli import main
from corral.errors import CorralError, ScenarioError
from corral.sim.engine import simulate

SHORT = ["duration=1", "randomize.pose=[0.05,0.05,0.5]"]


# ----------------------------------------------------------------------------- --param


def test_ranges_and_lists() -> None:
    p = sweep.parse_param("controller.mu=0:0.2:5")
    assert p.key == "controller.mu" and p.values == (0.0, 0.05, 0.1, 0.15000000000000002, 0.2)
    assert sweep.parse_param("swarm.size=2:10:5").values == (2, 4, 6, 8, 10)  # whole numbers stay whole
    assert sweep.parse_param("duration=1:2:3").values == (1.0, 1.5, 2.0)
    assert sweep.parse_param("c=3:3:1").values == (3,)
    p = sweep.parse_param("randomize.pose=[0,0,0], [0.05,0.05,3.14]")
    assert p.values == ([0, 0, 0], [0.05, 0.05, 3.14]) and p.texts == ("[0,0,0]", "[0.05,0.05,3.14]")
    p = sweep.parse_param("controller.law=continuous,discontinuous")
    assert p.values == ("continuous", "discontinuous")
    assert sweep.parse_param('description="a, b",c').values == ("a, b", "c")


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("controller.mu", "--param controller.mu: must look like KEY=START:STOP:COUNT or KEY=v1,v2,..."),
        ("=1,2", "--param =1,2: must look like KEY=START:STOP:COUNT"),
        ("controller.=1", "--param controller.=1: controller.: the key has an empty part"),
        ("controller.mu=", "--param controller.mu=: controller.mu: has no values"),
        ("controller.mu=0:1:0", "--param controller.mu=0:1:0: controller.mu: COUNT must be a whole number >= 1"),
        ("controller.mu=0:1:2.5", "COUNT must be a whole number >= 1, got '2.5'"),
        ("controller.mu=a:1:3", "--param controller.mu=a:1:3: controller.mu: START must be a finite number"),
        ("controller.mu=0:inf:3", "STOP must be a finite number, got 'inf'"),
        ("controller.mu=0.1,,0.2", "--param controller.mu=0.1,,0.2: controller.mu: value 2 is empty"),
        ("seed=0:9:10", "--param seed=0:9:10: seed: is swept by --seeds N"),
    ],
)
def test_malformed_params_are_one_line_errors(spec: str, message: str) -> None:
    with pytest.raises(ScenarioError) as e:
        sweep.parse_param(spec)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_a_bad_value_gets_the_set_message_naming_the_param() -> None:
    """The value is checked exactly as ``--set`` checks it; the message names the argument."""
    with pytest.raises(ScenarioError) as by_set:
        corral.load("enclosing", ["controller.mu=abc"])
    with pytest.raises(ScenarioError) as by_param:
        sweep.plan("enclosing", ["controller.mu=0.1,abc"])
    assert str(by_param.value) == f"--param controller.mu=0.1,abc: {by_set.value.field}: {by_set.value.problem}"
    assert "controller.mu: must be a number, got a string" in str(by_param.value)
    with pytest.raises(ScenarioError, match=r"^--param randomize\.pose=\[1,2\]: randomize\.pose: must be an array"):
        sweep.plan("enclosing", ["randomize.pose=[1,2]"])
    with pytest.raises(ScenarioError, match="is swept twice"):
        sweep.plan("enclosing", ["controller.mu=0.1", "controller.mu=0.2"])
    with pytest.raises(ScenarioError, match="--seeds: must be a whole number >= 1, got 0"):
        sweep.plan("enclosing", [], 0)


def test_a_point_that_cannot_run_fails_before_anything_runs() -> None:
    with pytest.raises(CorralError, match=r"at the sweep point edges\.0\.weight=-1"):
        sweep.plan("rendezvous", ["edges.0.weight=1,-1"])


def test_a_rule_between_fields_names_the_sweep_point() -> None:
    """dt = 0.1 is a valid dt, but not with the 50 Hz control rate: the error is
    ``--set``'s (on control_rate), with the point that broke it."""
    with pytest.raises(ScenarioError) as by_set:
        corral.load("enclosing", ["dt=0.1"])
    with pytest.raises(ScenarioError) as by_param:
        sweep.plan("enclosing", ["dt=0.01,0.1"])
    assert str(by_param.value) == f"{by_set.value} (at the sweep point dt=0.1)"


def test_cli_errors_exit_2_and_write_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s"
    assert main(["sweep", "enclosing", "--param", "controller.mu=0:1:x", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("corral: error: --param controller.mu=0:1:x: controller.mu: COUNT must be")
    assert len(err.strip().splitlines()) == 1
    assert main(["sweep", "enclosing", "--param", "duration=-1", "--out", str(out)]) == 2
    assert "--param duration=-1: duration: must be positive" in capsys.readouterr().err
    assert not out.exists()


# ----------------------------------------------------------------------------- the runs


def _summary(pb: corral.Problem) -> dict[str, Any]:
    """``corral run``'s summary.json of ``pb``: the run, with check's warnings (as cmd_run gives it)."""
    from corral import io
    from corral.report import check_report

    res = dataclasses.replace(simulate(pb), warnings=tuple(check_report(pb)["warnings"]))
    return sweep.flat(io.clean(res.summary()))


def test_a_2x2x3_sweep_writes_12_rows_each_equal_to_corral_run(tmp_path: Path) -> None:
    out = tmp_path / "s"
    args = ["--param", "controller.mu=0.05,0.1", "--param", "controller.c=3:6:2", "--seeds", "3"]
    sets = [x for s in SHORT for x in ("--set", s)]
    assert main(["sweep", "formation", *args, *sets, "--out", str(out), "--workers", "2", "--quiet"]) == 0
    with (out / "runs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 12
    header = list(rows[0])
    assert header[:4] == ["run", "seed", "controller.mu", "controller.c"]
    summary = _summary(corral.assemble(corral.load("formation", SHORT)))
    assert header[4:] == list(summary)
    grid = [(mu, c) for mu in ("0.05", "0.1") for c in ("3", "6")]
    for r, row in enumerate(rows):
        mu, c = grid[r // 3]
        assert (row["run"], row["seed"], row["controller.mu"], row["controller.c"]) == (str(r), str(r % 3), mu, c)
        sc = corral.load("formation", [*SHORT, f"controller.mu={mu}", f"controller.c={c}", f"seed={r % 3}"])
        want = {k: sweep.cell(v) for k, v in _summary(corral.assemble(sc)).items()}
        got = {k: row[k] for k in want}
        assert got | {"wall_time_s": ""} == want | {"wall_time_s": ""}, f"run {r}"
    assert len({row["final_error"] for row in rows}) == 12  # every run differs
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _rows_without_times(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r | {"wall_time_s": None} for r in rows]


def test_any_executor_gives_the_same_rows_as_this_process() -> None:
    p = sweep.plan("formation", ["controller.mu=0.05,0.1"], 2, SHORT)
    here = sweep.run(p, workers=1)
    assert [r["run"] for r in here] == [0, 1, 2, 3] and [r["seed"] for r in here] == [0, 1, 0, 1]
    with ThreadPoolExecutor(2) as ex:
        threaded = sweep.run(p, executor=ex, batch=1)
    assert _rows_without_times(threaded) == _rows_without_times(here)


def test_seeds_of_a_point_share_batches() -> None:
    p = sweep.plan("formation", ["controller.mu=0.05,0.1"], 5, SHORT)
    assert sweep.batch_size(p, 1) == 5 and sweep.batch_size(p, 4) == 3
    work = sweep.tasks(p, 3)
    assert [t.seeds for t in work] == [(0, 1, 2), (3, 4), (0, 1, 2), (3, 4)]
    assert [t.runs for t in work] == [(0, 1, 2), (3, 4), (5, 6, 7), (8, 9)]


def test_a_dask_cluster_runs_a_sweep() -> None:
    """A 2x2 sweep through ``client.get_executor()`` on a LocalCluster (threads and
    dask's in-process transport: no socket, no dashboard) gives the rows of an
    in-process run; the cluster is shut down whatever happens."""
    from distributed import Client, LocalCluster

    p = sweep.plan("formation", ["controller.mu=0.05,0.1"], 2, SHORT)
    here = sweep.run(p, workers=1)
    cluster = LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None)
    try:
        client = Client(cluster)
        try:
            rows = sweep.run(p, executor=client.get_executor(), batch=1)
        finally:
            client.close()
    finally:
        cluster.close()
    assert _rows_without_times(rows) == _rows_without_times(here)


def test_result_scenarios_of_a_batch_say_their_seed() -> None:
    from corral.sim.engine import simulate_seeds

    pb = corral.assemble(corral.load("formation", SHORT))
    out = simulate_seeds(pb, [4, 9])
    assert [r.scenario.seed for r in out] == [4, 9]
    assert dataclasses.replace(out[1].scenario, seed=0) == dataclasses.replace(out[0].scenario, seed=0)


# ----------------------------------------------------------------------------- threads


def test_compiled_sweeps_run_on_threads_and_the_others_on_processes() -> None:
    """The compiled kernel releases the GIL, so a sweep it runs goes on threads of
    this process; a rigid-body world (the reference engine) goes on processes."""
    assert sweep._threaded(sweep.plan("formation", [], 2, SHORT), "auto")
    assert not sweep._threaded(sweep.plan("formation", [], 2, SHORT), "reference")
    assert not sweep._threaded(sweep.plan("transport", [], 1, ["duration=0.1"]), "auto")


def test_a_set_stop_event_interrupts_a_running_batch() -> None:
    """run_task with its stop event set: the engine stops at its first chunk and says so."""
    import threading

    p = sweep.plan("formation", [], 3, SHORT)
    (task,) = sweep.tasks(p, 3)
    stop = threading.Event()
    stop.set()
    rows = sweep.run_task(task, stop)
    assert [r["status"] for r in rows] == ["interrupted"] * 3 and all(r["steps"] == 0 for r in rows)
    assert [r["status"] for r in sweep.run_task(task, threading.Event())] == ["complete"] * 3


def test_ctrl_c_during_a_threaded_sweep_keeps_the_finished_rows_and_leaves_no_thread() -> None:
    """Ctrl-C (here raised by the progress callback, in the main thread, once a batch
    is done) gives the rows that finished; the worker threads are gone afterwards."""
    import threading

    p = sweep.plan("formation", [], 8, SHORT)
    assert sweep._threaded(p, "auto")
    calls = []

    def progress(done: int, total: int) -> None:
        calls.append(done)
        if done:
            raise KeyboardInterrupt

    with pytest.raises(sweep.SweepInterrupted) as e:
        sweep.run(p, workers=2, batch=1, progress=progress)
    rows = e.value.rows
    assert 1 <= len(rows) < 8 and all(r["status"] == "complete" for r in rows)
    here = {r["run"]: r for r in sweep.run(p, workers=1)}
    assert _rows_without_times(rows) == _rows_without_times([here[r["run"]] for r in rows])
    assert not [t for t in threading.enumerate() if t.name.startswith("corral-sweep")]


@pytest.mark.slow
def test_ctrl_c_stops_corral_sweep_and_writes_the_finished_runs(tmp_path: Path) -> None:
    """SIGINT to a running ``corral sweep`` (threads): exit 130, the finished runs in
    runs.csv, each complete, and the process gone (its threads stopped)."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "s"
    corral_exe = Path(sys.executable).with_name("corral")
    cmd = [str(corral_exe), "sweep", "enclosing", "--seeds", "2000", "--out", str(out)]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None and line_with(proc.stderr, "sweeping enclosing")
        time.sleep(1.0)  # into the runs (not a measurement)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 130, err
    assert "runs finished and are in" in err and "Traceback" not in err
    with (out / "runs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) < 2000 and all(r["status"] == "complete" for r in rows)


def test_a_failing_batch_stops_the_running_ones_and_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    """A batch that raises ends a threaded sweep with its error; the batches running
    beside it are told to stop (they would otherwise run to their end)."""
    p = sweep.plan("formation", [], 4, SHORT)
    assert sweep._threaded(p, "auto")
    real = sweep.run_task
    told: list[bool] = []

    def task(t: sweep.Task, stop: Any = None) -> list[dict[str, Any]]:
        if t.seeds[0] == 0:
            raise RuntimeError("boom")
        told.append(stop.wait(timeout=60))  # released only by the sweep's stop event
        return real(t, stop)

    monkeypatch.setattr(sweep, "run_task", task)
    with pytest.raises(RuntimeError, match="boom"):
        sweep.run(p, workers=2, batch=1)
    assert told and all(told)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--out", ""], "--out must not be empty"),
        (["--workers", "0"], "--workers must be a positive number of processes, got 0"),
        (["--workers", "-2"], "--workers must be a positive number of processes, got -2"),
        (["--seeds", "0"], "--seeds: must be a whole number >= 1, got 0"),
    ],
)
def test_sweep_arguments_run_refuses_are_refused_in_one_line(args, words, capsys):
    """Issue 18, class 2: what corral run refuses, and worker counts that mean nothing, before any work."""
    from corral.cli import main

    assert main(["sweep", "rendezvous", "--param", "controller.mu=0.05,0.1", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
