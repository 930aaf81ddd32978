"""Run folders load back as results that stand alone, and batches keep one status per copy."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import corral
from corral import runs
from corral.cli import main
from corral.errors import CorralError
from corral.sim.engine import simulate, simulate_batch
from corral.viz.plotting import plot_trajectories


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
