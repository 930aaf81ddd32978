"""A run's log kept in files (``RunControl(log_dir=...)``, issue 14 item 2): the
recorder's buffers are ``.npy`` memmaps the engines write as they write memory,
released after every block, so a long run's log is not held in memory.  The
results are bit-identical to a run in memory.  Nothing here times anything."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from corral import runs
from corral.problem import Problem, assemble
from corral.scenario import load
from corral.sim import compiled
from corral.sim.control import RunControl
from corral.sim.engine import build_loop, run_loop, simulate, simulate_batch
from corral.sim.record import BLOCK_BYTES, Recorder
from corral.sim.result import Result

ROOT = Path(__file__).resolve().parents[1]


def problem(name: str, *overrides: str) -> Problem:
    return assemble(load(name, list(overrides)))


def diverging_batch() -> tuple[Problem, np.ndarray]:
    """Three copies of a short run, copy 1 overflowing at once."""
    pb = problem("enclosing", "duration=2", "dynamics=double-integrator", "divergence.growth=1e300", "log_every=3")
    pose0 = np.stack([pb.pose0, pb.pose0 + 0.05, pb.pose0 - 0.03])
    pose0[1, 2, :2] = 1e308
    return pb, pose0


def same_summary(a: Result, b: Result) -> None:
    sa, sb = a.summary(), b.summary()
    sa.pop("wall_time_s"), sb.pop("wall_time_s")
    np.testing.assert_equal(sa, sb)


def logs(folder: Path) -> list[Path]:
    """The recorders' folders made inside ``folder``."""
    return sorted(folder.glob("log-*"))


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_a_batch_logged_to_files_equals_the_batch_in_memory(
    engine: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Exactly the same arrays and summaries, a copy that diverged at once
    included, over several blocks; the files hold what the results show."""
    monkeypatch.setattr(compiled, "CHUNK_WORK", 6 * 25)  # several chunks
    pb, pose0 = diverging_batch()
    mem = simulate_batch(pb, pose0, engine=engine)
    disk = simulate_batch(pb, pose0, engine=engine, control=RunControl(log_dir=tmp_path))
    assert [r.status for r in disk] == [r.status for r in mem] == ["complete", "diverged", "complete"]
    (folder,) = logs(tmp_path)
    for b, (m, d) in enumerate(zip(mem, disk, strict=True)):
        assert d.engine == m.engine == engine
        assert set(d.arrays) == set(m.arrays)
        for name, a in m.arrays.items():
            np.testing.assert_array_equal(d.arrays[name], a, err_msg=f"copy {b} {name}")
            stored = np.load(folder / f"{name}.npy", mmap_mode="r")[b, : len(a)]
            np.testing.assert_array_equal(stored, a, err_msg=f"copy {b} {name} in its file")
            assert np.shares_memory(d.arrays[name], d.arrays[name]) and not d.arrays[name].flags.owndata
        same_summary(d, m)
        # the series metrics computed again, now over the file-backed arrays
        np.testing.assert_equal(
            replace(d, series=None).metrics() | {"wall_time_s": 0}, m.metrics() | {"wall_time_s": 0}
        )


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_a_unicycle_run_logged_to_files_equals_the_run_in_memory(engine: str, tmp_path: Path) -> None:
    pb = problem("formation", "duration=2")
    mem = simulate(pb, engine=engine)
    disk = simulate(pb, engine=engine, control=RunControl(log_dir=tmp_path))
    assert "pose" in disk.arrays
    for name, a in mem.arrays.items():
        np.testing.assert_array_equal(disk.arrays[name], a, err_msg=name)
    same_summary(disk, mem)


def test_runs_share_a_log_dir_without_overwriting(tmp_path: Path) -> None:
    """Each recorder makes its own folder: a second run leaves the first's arrays intact."""
    control = RunControl(log_dir=tmp_path)
    first = simulate(problem("cluster", "duration=2"), control=control)
    kept = {name: np.array(a) for name, a in first.arrays.items()}
    simulate(problem("cluster", "duration=3", "seed=4"), control=RunControl(log_dir=tmp_path))
    assert len(logs(tmp_path)) == 2
    for name, a in kept.items():
        np.testing.assert_array_equal(first.arrays[name], a, err_msg=name)


def test_a_result_on_files_saves_and_loads_back(tmp_path: Path) -> None:
    (tmp_path / "logs").mkdir()
    res = simulate(problem("rendezvous", "duration=3"), control=RunControl(log_dir=tmp_path / "logs"))
    folder = runs.save(res, tmp_path / "run", pictures=False)
    back = runs.load(folder)
    assert set(back.arrays) == set(res.arrays)
    for name, a in res.arrays.items():
        np.testing.assert_array_equal(back.arrays[name], a, err_msg=name)


def test_the_reference_loop_takes_the_log_dir_of_its_control(tmp_path: Path) -> None:
    pb = problem("cluster", "duration=1")
    out = run_loop(build_loop(pb), pb.pose0[None], control=RunControl(log_dir=tmp_path))
    (folder,) = logs(tmp_path)
    assert out.recorder.folder == folder
    assert {p.stem for p in folder.glob("*.npy")} == set(out.recorder.channels)


def test_a_log_dir_that_is_not_a_folder_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="log_dir"):
        RunControl(log_dir=tmp_path / "missing")


def test_in_memory_the_recorder_has_no_block_limit_and_releases_nothing() -> None:
    rec = Recorder(100, 1, 2)
    assert rec.folder is None and rec.block_steps() == sys.maxsize
    rec.release()


def test_on_files_a_block_logs_about_block_bytes(tmp_path: Path) -> None:
    rec = Recorder(10_000_000, 2, 3, tmp_path)
    rec.declare({"x": np.zeros((3, 7, 4))})
    per_slot = 3 * 8 * (1 + 7 * 4)  # t and x, of 3 copies, float64
    assert rec.block_steps() == BLOCK_BYTES // per_slot * 2


PEAK = textwrap.dedent(
    """
    import json, sys, tempfile
    from corral.problem import assemble
    from corral.scenario import load
    from corral.sim import compiled
    from corral.sim.control import RunControl
    from corral.sim.engine import build_loop

    def peak():
        # this process's own peak (VmHWM, bytes), reset below: getrusage's ru_maxrss
        # also counts the parent's peak inherited at exec and the numba compile's
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmHWM"))

    fine = ["dt=0.001", "control_rate=1000", "log_every=1"]
    warm = assemble(load("enclosing", ["duration=1", *fine]))
    compiled.run_compiled(warm, warm.pose0[None], loop=build_loop(warm))
    pb = assemble(load("enclosing", ["duration=60", *fine]))
    loop = build_loop(pb)
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # reset the peak resident set size to the current one
    before = peak()
    with tempfile.TemporaryDirectory() as folder:
        control = RunControl(log_dir=folder) if sys.argv[1] == "files" else None
        out = compiled.run_compiled(pb, pb.pose0[None], loop=loop, control=control)
        grew = peak() - before
        size = sum(a.nbytes for a in out.recorder.channels.values())
        print(json.dumps({"grew": grew, "size": size, "status": out.status}))
    """
)


def peak_growth(where: str) -> dict[str, float]:
    proc = subprocess.run(
        [sys.executable, "-c", PEAK, where],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT / "src")},
    )
    return json.loads(proc.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmHWM, clear_refs and madvise as on Linux")
def test_a_long_run_on_files_holds_far_less_than_its_log() -> None:
    """The peak resident memory of a 55 MB log's run grows by most of the log in
    memory and by well under half of it in files (blocks of ~16 MB released)."""
    mem, files = peak_growth("memory"), peak_growth("files")
    assert mem["status"] == files["status"] == ["complete"]
    assert files["size"] == mem["size"] > 50e6
    assert mem["grew"] > 0.8 * mem["size"]
    assert files["grew"] < 0.5 * files["size"]
