"""Issue 18, class 2: a sweep is what ``corral run`` does at each of its points.

A row equals ``corral run`` of its point and seed (the rigid-body world too, seed
by seed), or the point is refused as ``run`` refuses it; huge plans are refused
before anything is made; a signal keeps the finished rows and says which signal;
a process pool stops at once and leaves no process.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import multiprocessing
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

import corral
from conftest import line_with
from corral import io, sweep
from corral.cli import main
from corral.errors import ScenarioError
from corral.report import check_report
from corral.sim.control import RunControl
from corral.sim.engine import simulate

#: A short transport run whose seeds start apart (the world's poses are randomized).
TRANSPORT = ["duration=0.2", "randomize.pose=[0.02,0.02,0.1]"]


def _run_summary(pb: corral.Problem) -> dict[str, Any]:
    """``corral run``'s summary.json of ``pb``, rebuilt as cmd_run builds it (check's warnings)."""
    res = dataclasses.replace(simulate(pb), warnings=tuple(check_report(pb)["warnings"]))
    return sweep.flat(io.clean(res.summary()))


def _read(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _cells(d: dict[str, Any]) -> dict[str, str]:
    return {k: sweep.cell(v) for k, v in d.items() if k != "wall_time_s"}


# ----------------------------------------------------------------------------- the rigid-body world


def test_stages_that_hold_one_copy_give_batches_of_one() -> None:
    """The world says it holds one copy; the sweep asks the stages, whatever the workers or batch asked."""
    from corral.sim.world import World

    assert World.max_batch == 1
    p = sweep.plan("transport", [], 3, TRANSPORT)
    assert [pt.max_batch for pt in p.points] == [1]
    assert [sweep.batch_size(p, w) for w in (1, 2, 8)] == [1, 1, 1]
    assert [t.seeds for t in sweep.tasks(p, 5)] == [(0,), (1,), (2,)]
    q = sweep.plan("formation", [], 3, ["duration=0.2"])
    assert q.points[0].max_batch == sweep.MAX_BATCH and sweep.batch_size(q, 1) == 3


@pytest.mark.parametrize("workers", ["1", "2"])
def test_the_transport_sweep_over_seeds_equals_single_runs(workers: str, tmp_path: Path) -> None:
    """``corral sweep transport --seeds 3`` (in this process, and on a pool): each row
    is the single run of its seed, and the seeds differ."""
    out = tmp_path / "s"
    sets = [x for s in TRANSPORT for x in ("--set", s)]
    assert main(["sweep", "transport", "--seeds", "3", *sets, "--workers", workers, "--out", str(out), "--quiet"]) == 0
    rows = _read(out / "runs.csv")
    assert [r["seed"] for r in rows] == ["0", "1", "2"]
    for seed, row in enumerate(rows):
        want = _cells(_run_summary(corral.assemble(corral.load("transport", [*TRANSPORT, f"seed={seed}"]))))
        assert {k: row[k] for k in want} == want, f"seed {seed}"
    assert len({r["final_error"] for r in rows}) == 3


def test_a_transport_grid_on_threads_of_any_executor_runs_seed_by_seed() -> None:
    """Several points on an executor with a batch asked for: still one copy per batch."""
    p = sweep.plan("transport", ["controller.mu=0.05,0.1"], 2, TRANSPORT)
    with ThreadPoolExecutor(2) as ex:
        rows = sweep.run(p, executor=ex, batch=4)
    assert [(r["controller.mu"], r["seed"], r["status"]) for r in rows] == [
        (0.05, 0, "complete"),
        (0.05, 1, "complete"),
        (0.1, 0, "complete"),
        (0.1, 1, "complete"),
    ]


# ----------------------------------------------------------------------------- refused points, warnings


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--param", "controller.kappa=0.01,0.0001"], 'controller.c: c = "auto" found no c'),
        (["--param", "controller.kappa=0.0001"], "(at the sweep point controller.kappa=0.0001; corral sweep --force"),
        (
            ["--param", "controller.kappa=0.01,0.0001"],
            "at the sweep point controller.kappa=0.0001; corral sweep --force",
        ),
        (["--param", "controller.kappa=0.0001,0.00001,0.01"], "1 more of the 3 grid points are refused too"),
        (["--set", "controller.kappa=0.0001"], 'rendezvous: controller.c: c = "auto" found no c'),
        (["--param", "duration=0.2,-1"], "--param duration=0.2,-1: duration: must be positive"),
        (["--param", "edges.0.weight=1,-1"], "at the sweep point edges.0.weight=-1"),
    ],
)
def test_points_run_refuses_refuse_the_sweep_before_anything_runs(
    args: list[str], words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    assert main(["sweep", "rendezvous", *args, "--set", "duration=0.2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("corral: error: ") and words in err[0], err
    assert not out.exists()


def test_the_refusal_is_the_one_run_gives(capsys: pytest.CaptureFixture[str]) -> None:
    """The same reason as ``corral run``'s line, with the point and the sweep's flag."""
    assert main(["run", "rendezvous", "--set", "controller.kappa=0.0001", "--out", "/nonexistent/x"]) == 2
    by_run = capsys.readouterr().err.strip()
    with pytest.raises(ScenarioError) as e:
        sweep.plan("rendezvous", ["controller.kappa=0.0001"])
    reason = by_run.removeprefix("corral: error: ").removesuffix(" (corral run --force runs it all the same)")
    assert (
        str(e.value)
        == f"{reason} (at the sweep point controller.kappa=0.0001; corral sweep --force runs it all the same)"
    )


@pytest.mark.slow
def test_warned_and_forced_rows_equal_corral_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """c below the proven bound (a warning) and a refused kappa run with --force: each
    row's warnings and forced are those of ``corral run [--force]``'s summary.json."""
    sets = ["--set", "duration=0.2"]
    out = tmp_path / "s"
    args = ["--param", "controller.c=0.5,auto", "--param", "controller.kappa=0.01,0.0001", "--force"]
    assert main(["sweep", "rendezvous", *args, *sets, "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "warning at the sweep point controller.c=0.5, controller.kappa=0.01: controller.c = 0.5 is below" in err
    rows = _read(out / "runs.csv")
    assert [(r["controller.c"], r["controller.kappa"], r["forced"]) for r in rows] == [
        ("0.5", "0.01", "false"),
        ("0.5", "0.0001", "false"),  # a c given is not refused, only warned about
        ("auto", "0.01", "false"),
        ("auto", "0.0001", "true"),
    ]
    for row in rows:
        point = [f"controller.c={row['controller.c']}", f"controller.kappa={row['controller.kappa']}"]
        run_out = tmp_path / f"run-{row['run']}"
        forced = ["--force"] if row["forced"] == "true" else []
        assert (
            main(
                [
                    "run",
                    "rendezvous",
                    *sets,
                    *[x for s in point for x in ("--set", s)],
                    *forced,
                    "--out",
                    str(run_out),
                    "--quiet",
                ]
            )
            == 0
        )
        summary = json.loads((run_out / "summary.json").read_text())
        assert row["warnings"] == sweep.cell(summary["warnings"]) and row["forced"] == sweep.cell(summary["forced"])
        want = _cells(sweep.flat(summary))
        assert {k: row[k] for k in want} == want, point
    assert rows[0]["warnings"] and not rows[2]["warnings"]
    assert rows[3]["warnings"].startswith('run with --force although check refuses it: c = "auto" found no c')


def test_a_row_carries_the_warnings_of_its_point() -> None:
    p = sweep.plan("rendezvous", ["controller.c=0.5,3"], 1, ["duration=0.2"])
    rows = sweep.run(p, workers=1)
    assert rows[0]["warnings"] == list(check_report(p.points[0].problem)["warnings"]) != []
    assert rows[1]["warnings"] == [] and [r["forced"] for r in rows] == [False, False]


# ----------------------------------------------------------------------------- huge plans


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--seeds", "1000000000000"], "--seeds: the sweep has 1000000000000 runs (1 grid point x 10000"),
        (["--param", "controller.mu=0:1:5000", "--param", "controller.c=1:2:5000"], "--param: the sweep has 25000000"),
        (["--param", "controller.mu=0:1:5000", "--seeds", "5000"], "--param x --seeds: the sweep has 25000000 runs"),
        (["--param", "controller.mu=0:1:5000", "--seeds", "5000"], "(5000 grid points x 5000 seeds); at most 10000000"),
        (["--param", "controller.mu=0:1:100000000"], "COUNT must be at most 10000000"),
    ],
)  # fmt: skip
def test_huge_plans_are_refused_before_anything_is_made(
    args: list[str], words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    assert main(["sweep", "rendezvous", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and "memory" not in err[0], err
    assert not out.exists()


def test_a_plan_at_the_limit_is_not_refused_by_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sweep, "MAX_RUNS", 6)
    assert sweep.plan("rendezvous", ["controller.mu=0.05,0.1"], 3, ["duration=0.2"]).total == 6
    with pytest.raises(ScenarioError, match=r"--param x --seeds: the sweep has 8 runs"):
        sweep.plan("rendezvous", ["controller.mu=0.05,0.1"], 4, ["duration=0.2"])


# ----------------------------------------------------------------------------- stopping a pool


def test_a_stopped_process_pool_sweep_keeps_its_rows_and_leaves_no_process() -> None:
    """A stop once the first rows are in: the running batches are told through the
    pool's event, the rest cancelled, and the workers are gone when run returns."""
    p = sweep.plan("transport", [], 12, TRANSPORT)
    assert not sweep._threaded(p, "auto")
    control = RunControl()
    before = set(multiprocessing.active_children())  # another test's processes, not this sweep's

    def progress(done: int, total: int) -> None:
        if done:
            control.request_stop()

    with pytest.raises(sweep.SweepInterrupted) as e:
        sweep.run(p, workers=2, progress=progress, control=control)
    rows = e.value.rows
    assert 1 <= len(rows) < 12 and all(r["status"] == "complete" for r in rows)
    assert set(multiprocessing.active_children()) - before == set()


def _children(pid: int) -> list[Any]:
    import psutil

    try:
        return [c for c in psutil.Process(pid).children(recursive=True) if c.status() != psutil.STATUS_ZOMBIE]
    except psutil.NoSuchProcess:
        return []


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "code", "words"), [(15, 143, "terminated (SIGTERM)"), (2, 130, "interrupted")])
def test_a_signal_to_a_process_pool_sweep(signum: int, code: int, words: str, tmp_path: Path) -> None:
    """SIGTERM (or SIGINT) to ``corral sweep`` alone, not its process group, while a
    pool runs transport batches: the signal's exit code and line, the finished rows
    in runs.csv, and no process left (the workers were told through the pool)."""
    import subprocess
    import sys
    import time

    import psutil

    out = tmp_path / "s"
    exe = Path(sys.executable).with_name("corral")
    cmd = [
        str(exe),
        "sweep",
        "transport",
        "--seeds",
        "200",
        "--set",
        "duration=0.5",
        "--workers",
        "2",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    workers: list[Any] = []
    try:
        assert proc.stderr is not None and line_with(proc.stderr, "sweeping transport: 200 runs")
        for _ in range(300):  # the pool is up (a hang guard, not a measurement)
            workers = _children(proc.pid)
            if len(workers) >= 2:
                break
            time.sleep(0.1)
        time.sleep(3.0)  # some rows finish (not a measurement)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=30)  # a hang guard
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == code, err
    lines = err.strip().splitlines()
    assert lines[-1].startswith(f"corral: error: {words}: ") and "runs finished and are in" in lines[-1], err
    assert "Traceback" not in err
    rows = _read(out / "runs.csv")
    assert 1 <= len(rows) < 200 and all(r["status"] == "complete" for r in rows)
    assert workers and not [w for w in workers if w.is_running() and w.status() != psutil.STATUS_ZOMBIE]
