"""Run folders load back as results that stand alone, and batches keep one status per copy."""

from __future__ import annotations

import dataclasses
import errno
import json
import math
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import corral
from corral import io, runs
from corral.cli import main
from corral.errors import CorralError
from corral.runs import MARKER
from corral.sim.engine import simulate, simulate_batch
from corral.sim.result import SUMMARY_EXTENSIONS, Result, register_summary
from corral.viz.plotting import plot_trajectories

#: What a stub picture holds (drawing real ones would cost seconds).
PNG = b"\x89PNG\r\n\x1a\n stub"


@pytest.fixture
def fast_pictures(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(runs, "_savefig", lambda fig, fh: fh.write(PNG))


def _pb(name: str, *overrides: str) -> corral.Problem:
    return corral.assemble(corral.load(name, list(overrides)))


def test_save_then_load_gives_the_same_result(tmp_path: Path) -> None:
    res = simulate(_pb("enclosing", "duration=3"))
    back = runs.load(runs.save(res, tmp_path / "r"))
    assert set(back.arrays) == set(res.arrays) == {"t", "x", "ref", "u", "xi", "pose"}
    for k in res.arrays:
        np.testing.assert_array_equal(back.arrays[k], res.arrays[k])
    assert back.scenario == dataclasses.replace(res.scenario, source=back.scenario.source)
    m, mb = res.summary(), back.summary()
    assert m.keys() == mb.keys()
    for k, v in m.items():
        assert mb[k] == (pytest.approx(v, rel=1e-12) if isinstance(v, float) else v), k
    assert not hasattr(back, "problem")  # stands alone: no live problem
    assert plot_trajectories(back) is not None  # everything that reads runs can plot them


def test_the_cli_run_folder_loads_and_reruns_identically(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "rendezvous", "--set", "duration=2", "--out", str(tmp_path / "a"), "--quiet"]) == 0
    a = runs.load(tmp_path / "a")
    assert a.summary() | {"wall_time_s": 0} == json.loads((tmp_path / "a" / "summary.json").read_text()) | {
        "wall_time_s": 0
    }
    # the resolved scenario.toml reproduces the run, array for array
    assert main(["run", str(tmp_path / "a" / "scenario.toml"), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    b = runs.load(tmp_path / "b")
    for k in a.arrays:
        np.testing.assert_array_equal(a.arrays[k], b.arrays[k])


def test_loading_something_else_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(CorralError, match="not a run folder"):
        runs.load(tmp_path)


def test_batch_copies_equal_single_runs_and_keep_their_own_status() -> None:
    """Copy b of a batch equals a single run from copy b's poses; a copy that
    diverges stops as "diverged" while the others complete."""
    pb = _pb("formation", "duration=2", "log_every=5")
    M = pb.network.M
    rng = np.random.default_rng(3)
    poses = pb.pose0[None] + rng.uniform(-0.05, 0.05, size=(3, M, 3))
    poses[2, 1, 0] = 1e300  # overflows at once
    batch = simulate_batch(pb, poses)
    assert [r.status for r in batch] == ["complete", "complete", "diverged"]
    assert batch[2].error is not None and "robot" in batch[2].error
    assert len(batch[2].t) < len(batch[0].t)
    for b in range(2):
        one = simulate(dataclasses.replace(pb, pose0=poses[b]))
        for k in one.arrays:
            np.testing.assert_allclose(batch[b].arrays[k], one.arrays[k], rtol=0, atol=1e-12)
        assert batch[b].metrics()["control_effort"] == pytest.approx(one.metrics()["control_effort"], rel=1e-12)
        assert batch[b].min_distance == pytest.approx(one.min_distance, rel=1e-12)


# ----------------------------------------------------------------------------- the registry of writers


@pytest.fixture
def notes() -> Iterator[list[Path]]:
    """A writer of ``notes.txt`` (the number of samples), registered for one test
    and wanted only with pictures on; the paths it was asked to write."""
    asked: list[Path] = []

    def write(result: Result, path: Path) -> None:
        asked.append(path)
        io.write_text(path, f"{len(result.t)} samples\n")

    runs.register(runs.Writer("notes.txt", "how many samples the run logged", write, wants=lambda r, o: o.pictures))
    try:
        yield asked
    finally:
        del runs.WRITERS["notes.txt"]


@pytest.fixture(scope="module")
def short() -> Result:
    return simulate(_pb("rendezvous", "duration=0.5"))


def test_a_registered_writer_is_written_staged_removed_when_stale_and_listed(
    notes: list[Path],
    short: Result,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    fast_pictures: None,
) -> None:
    out = tmp_path / "r"
    assert runs.outputs(short) == (
        "scenario.toml",
        "run.npz",
        MARKER,
        "run.mcap",
        "trajectories.png",
        "error.png",
        "notes.txt",
    )
    moved: list[str] = []
    real_replace = os.replace

    def replace(src: Any, dst: Any) -> None:
        if Path(dst).parent == out:
            moved.append(Path(dst).name)
        real_replace(src, dst)

    monkeypatch.setattr(runs.os, "replace", replace)
    runs.save(short, out)
    assert moved == ["scenario.toml", "run.npz", "run.mcap", "trajectories.png", "error.png", "notes.txt", MARKER]
    assert (out / "notes.txt").read_text() == f"{len(short.t)} samples\n"
    (asked,) = notes  # written into the staging folder, then moved in
    assert asked.name == "notes.txt" and asked.parent.parent == out and asked.parent.name.startswith(runs.STAGING)
    assert not asked.parent.exists()

    assert runs.stale(short, out, pictures=False) == ["trajectories.png", "error.png", "notes.txt"]
    runs.save(short, out, pictures=False)  # a run that does not want it removes the earlier run's
    assert sorted(p.name for p in out.iterdir()) == ["run.mcap", "run.npz", "scenario.toml", "summary.json"]

    (out / "notes.txt").mkdir()  # a folder where it goes is refused before anything is written
    with pytest.raises(CorralError, match=r"notes.txt is a folder: corral cannot replace it with its notes.txt"):
        runs.check_folder(out)

    assert main(["run", "--help"]) == 0
    help_text = capsys.readouterr().out
    assert re.search(r"^  notes\.txt +how many samples the run logged$", help_text, flags=re.M), help_text


def test_a_failing_writer_leaves_the_folder_as_it_was(short: Result, tmp_path: Path, fast_pictures: None) -> None:
    out = runs.save(short, tmp_path / "r")
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def full(result: Result, path: Path) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    runs.register(runs.Writer("full.bin", "never written", full))
    try:
        with pytest.raises(OSError, match="No space left") as ei:
            runs.save(dataclasses.replace(short, steps=1), out)
    finally:
        del runs.WRITERS["full.bin"]
    assert ei.value.filename == str(out / "full.bin")  # named in the run folder, not the staging folder
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_the_registry_keeps_summary_last_and_names_plain() -> None:
    assert set(runs.LOADED) <= set(runs.names())
    assert set(runs.PICTURES) <= set(runs.names())

    def write(result: Result, path: Path) -> None:
        raise AssertionError("not called")

    for name in ("", "sub/x.txt", ".hidden", "..", "summary.json", "run.npz"):
        with pytest.raises(ValueError, match="writer"):
            runs.register(runs.Writer(name, "bad", write))
    for order in (math.inf, math.nan):
        with pytest.raises(ValueError, match="finite"):
            runs.register(runs.Writer("late.txt", "never", write, order=order))
    assert "late.txt" not in runs.WRITERS and runs.WRITERS[MARKER].write is not write


def test_every_writer_is_in_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--help"]) == 0
    text = capsys.readouterr().out
    for w in runs.writers():
        assert f"  {w.name}" in text and w.description in text, w.name


def test_run_folders_import_no_numpy_until_used() -> None:
    """``corral --help`` lists the registry: importing corral.runs must stay cheap."""
    code = (
        "import sys, corral.runs; print(sorted(m for m in ('numpy', 'matplotlib', 'corral.sim') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]"


# ----------------------------------------------------------------------------- summary extensions


def test_a_registered_summary_extension_adds_its_entries_after_the_standard_ones(short: Result) -> None:
    plain = short.summary()
    assert not any(ext.applies(short.scenario) for ext in SUMMARY_EXTENSIONS.values())  # no boxes here
    register_summary("test-laps", lambda sc: sc.name == "rendezvous", lambda r: {"laps": len(r.t) // 2})
    try:
        s = short.summary()
        other = simulate(_pb("formation", "duration=0.1")).summary()
    finally:
        del SUMMARY_EXTENSIONS["test-laps"]
    assert list(s) == [*plain, "laps"] and s["laps"] == len(short.t) // 2
    assert {k: v for k, v in s.items() if k not in ("laps", "wall_time_s")} == {
        k: v for k, v in plain.items() if k != "wall_time_s"
    }
    assert "laps" not in other  # the extension applies to the scenarios it says
    assert short.summary() == plain | {"wall_time_s": short.wall_time_s}


@pytest.mark.parametrize("command", ["run", "launch"])
def test_a_dangling_symlink_as_out_is_refused_before_simulating(command, tmp_path, capsys):
    """Issue 18, class 3: it passed the pre-check, the run simulated, then failed with "File exists"."""
    from corral.cli import main

    link = tmp_path / "out"
    link.symlink_to(tmp_path / "missing")
    assert main([command, "rendezvous", "--set", "duration=0.2", "--out", str(link), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a symbolic link to" in err[0] and "which does not exist" in err[0], err
    assert not (tmp_path / "missing").exists()  # nothing was written through it


def _corrupt_cases(good: Path, tmp: Path) -> dict[str, Path]:
    """Copies of a good run folder, each broken one way."""
    import json
    import shutil

    import numpy as np

    out = {}

    def copy(name: str) -> Path:
        d = tmp / name
        shutil.copytree(good, d)
        out[name] = d
        return d

    d = copy("truncated npz")
    data = (d / "run.npz").read_bytes()
    (d / "run.npz").write_bytes(data[: len(data) // 2])
    d = copy("bad json")
    (d / "summary.json").write_text('{"law": "continuous",')
    d = copy("json not an object")
    (d / "summary.json").write_text("[1, 2]")
    for key in ("law", "status", "steps"):
        d = copy(f"summary without {key}")
        s = json.loads((d / "summary.json").read_text())
        del s[key]
        (d / "summary.json").write_text(json.dumps(s))
    d = copy("status exploded")
    s = json.loads((d / "summary.json").read_text())
    s["status"] = "exploded"
    (d / "summary.json").write_text(json.dumps(s))
    d = copy("steps a string")
    s = json.loads((d / "summary.json").read_text())
    s["steps"] = "many"
    (d / "summary.json").write_text(json.dumps(s))
    with np.load(good / "run.npz") as z:
        arrays = {k: z[k] for k in z.files}
    d = copy("no x")
    np.savez(d / "run.npz", **{k: v for k, v in arrays.items() if k != "x"})
    d = copy("x of the wrong shape")
    np.savez(d / "run.npz", **(arrays | {"x": arrays["x"][:, :-1]}))
    d = copy("another scenario beside the arrays")
    (d / "scenario.toml").write_text(load_scenario_text("rendezvous"))
    d = copy("npz of random bytes")
    (d / "run.npz").write_bytes(np.random.default_rng(0).bytes(4000))
    return out


def load_scenario_text(name: str) -> str:
    from corral.scenario import dump_toml
    from corral.scenario import load as load_sc

    return dump_toml(load_sc(name))


def test_a_corrupted_run_folder_is_one_line_naming_the_file(tmp_path):
    """Issue 18, class 7: runs.load raised raw BadZipFile, JSONDecodeError, KeyError, or accepted mismatches."""
    from corral import assemble, simulate
    from corral import load as load_scenario
    from corral.errors import CorralError
    from corral.runs import load, save

    res = simulate(assemble(load_scenario("enclosing", ["duration=0.2"])), engine="reference")
    good = save(res, tmp_path / "good", pictures=False)
    assert load(good).status == "complete"
    cases = _corrupt_cases(good, tmp_path)
    assert len(cases) >= 12
    for name, d in cases.items():
        with pytest.raises(CorralError) as err:
            load(d)
        msg = str(err.value)
        assert "\n" not in msg and str(d) in msg, (name, msg)
