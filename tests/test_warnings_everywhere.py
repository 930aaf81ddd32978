"""A problem's warnings reach every result: Result (Python), summary.json, runs.csv and sweep's stderr.

Issue 20, item 5: with ``controller.c`` below its bound ``corral run`` warned, but
in Python ``Result.warnings`` was empty while ``Problem.warnings`` held the warning.
Every warning names the field it is about, and ``--seeds N`` of a scenario that
randomises nothing says so once.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import corral
from corral.cautions import cautions, run_warnings
from corral.cli import main
from corral.report import check_report
from corral.scenario.sections import scenario_fields
from corral.sim.engine import simulate_seeds

LOW_C = ["controller.c=0.5", "duration=0.3"]  # below rendezvous' proven bound 2.215


def _problem(name: str, overrides: list[str]) -> corral.Problem:
    return corral.assemble(corral.load(name, overrides))


def test_python_results_carry_the_warnings_check_prints() -> None:
    """simulate, simulate_batch and simulate_seeds: every Result holds check's warnings, word for word."""
    pb = _problem("rendezvous", LOW_C)
    want = tuple(check_report(pb)["warnings"])
    assert want and want[0].startswith("controller.c = 0.5 is below the proven")
    assert corral.simulate(pb).warnings == want
    pose = np.stack([pb.pose0, pb.pose0])
    assert [r.warnings for r in corral.simulate_batch(pb, pose)] == [want, want]
    assert [r.warnings for r in simulate_seeds(pb, [0, 1])] == [want, want]
    assert corral.simulate(pb).summary()["warnings"] == list(want)
    assert not corral.simulate(_problem("rendezvous", ["duration=0.3"])).warnings  # none where check has none


def test_a_forced_problem_says_so_in_python_too() -> None:
    """A problem check refuses, simulated from Python anyway: the Result says it ran forced."""
    pb = _problem("enclosing", ["robot.max_speed=0.001", "duration=0.1"])
    assert pb.refusal is not None
    res = corral.simulate(pb)
    assert res.warnings == run_warnings(pb)
    assert res.warnings[-1] == "run with --force although check refuses it: " + pb.refusal
    assert res.summary()["forced"] is True


def test_summary_json_and_runs_csv_hold_the_same_warnings(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """corral run's summary.json, corral sweep's every row, and sweep's stderr once."""
    pb = _problem("rendezvous", LOW_C)
    want = list(check_report(pb)["warnings"])
    sets = [a for kv in LOW_C for a in ("--set", kv)]
    assert main(["run", "rendezvous", *sets, "--out", str(tmp_path / "r"), "--quiet", "--no-mcap"]) == 0
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["warnings"] == want
    capsys.readouterr()
    assert main(["sweep", "rendezvous", *sets, "--seeds", "2", "--out", str(tmp_path / "s"), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    with (tmp_path / "s" / "runs.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["warnings"] for r in rows] == ["; ".join(want)] * 2
    assert err.count(want[0]) == 1, err  # printed once, not once per run


def test_seeds_of_a_scenario_that_randomises_nothing_warn_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--seeds 3 of rendezvous (no [randomize]) warns once, naming --seeds; with a [randomize] it does not."""
    args = ["sweep", "rendezvous", "--set", "duration=0.2", "--seeds", "3", "--workers", "1", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err
    assert err.count("randomises nothing") == 1, err
    assert "--seeds 3: rendezvous randomises nothing" in err
    with (tmp_path / "a" / "runs.csv").open() as f:
        finals = {r["final_error"] for r in csv.DictReader(f)}
    assert len(finals) == 1  # what the warning says: the three runs are identical
    assert main([*args, "--set", "randomize.pose=[0.05,0.05,0.1]", "--out", str(tmp_path / "b")]) == 0
    assert "randomises nothing" not in capsys.readouterr().err
    assert main([*args[:-3], "--seeds", "1", "--workers", "1", "--quiet", "--out", str(tmp_path / "c")]) == 0
    assert "randomises nothing" not in capsys.readouterr().err


#: Scenarios with at least one warning each, from every producer of warnings.
WARNED = [
    ("rendezvous", ["controller.c=0.5"], "controller.c"),
    ("moving-targets", ["controller.mu=0"], "controller.mu"),
    ("obstacles", ["safety.method=none"], "safety.method"),
    ("transport", ["robot.max_force=0.05"], "robot.max_force"),
    ("transport", ["controller.Q=[1,1,1,1]"], "controller.Q"),
    ("transport", ["transport.hold_ramp=0.1"], "controller.mu"),
    ("transport", ["world.substep=1e-5"], "world.substep"),
    ("enclosing", ["controller.c=0.5", "control_rate=5", "dt=0.2"], "control_rate"),
]


@pytest.mark.parametrize(("name", "overrides", "field"), WARNED)
def test_every_warning_names_its_field(name: str, overrides: list[str], field: str) -> None:
    """Each warning starts with a scenario field (``controller.c = ...``, ``edges: ...``)."""
    warned = cautions(_problem(name, overrides)).warnings
    assert any(w.startswith(field) for w in warned), warned
    known = scenario_fields()
    for w in warned:
        head = w.split(":")[0].split(" = ")[0].split(" ")[0]
        assert head.split(".")[0].split("[")[0] in known, w
