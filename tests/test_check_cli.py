"""``corral check``: plain-words report, --json, exit codes, warnings."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from conftest import ENCLOSING_TEXT, MINIMAL_TEXT, mutate, write_scenario
from corral.cli import main

SQ3 = np.sqrt(3.0)

#: Two subgroups of two; information flows both ways through zero-sum pairs, so
#: Assumptions 1 and 3 hold and Assumption 2 fails.
CYCLE_TEXT = """\
name = "cycle"
duration = 1.0
dt = 0.01
dynamics = "double-integrator"

[[targets]]
id = "T1"
position = [0.0, 0.0]

[[targets]]
id = "T2"
position = [1.0, 0.0]

[[subgroups]]
id = "GA"
targets = ["T1"]

[[subgroups]]
id = "GB"
targets = ["T2"]

[[followers]]
id = "R1"
subgroup = "GA"
pose = [0.0, 0.0, 0.0]

[[followers]]
id = "R2"
subgroup = "GA"
pose = [0.1, 0.0, 0.0]

[[followers]]
id = "R3"
subgroup = "GB"
pose = [1.0, 0.0, 0.0]

[[followers]]
id = "R4"
subgroup = "GB"
pose = [1.1, 0.0, 0.0]

[[edges]]
from = "T1"
to = "R1"

[[edges]]
from = "R1"
to = "R2"

[[edges]]
from = "T2"
to = "R3"

[[edges]]
from = "R3"
to = "R4"

[[edges]]
from = "R1"
to = "R3"
weight = 1.0

[[edges]]
from = "R2"
to = "R3"
weight = -1.0

[[edges]]
from = "R3"
to = "R1"
weight = 0.5

[[edges]]
from = "R4"
to = "R1"
weight = -0.5
"""

#: One subgroup with two targets; R1 hears only T1, R2 only T2: distorted formation.
DISTORTED_TEXT = mutate(
    MINIMAL_TEXT,
    ('targets = ["T1"]', 'targets = ["T1", "T2"]'),
    ("[[subgroups]]", '[[targets]]\nid = "T2"\nposition = [1.0, 0.0]\n\n[[subgroups]]'),
    ('from = "R1"\nto = "R2"', 'from = "T2"\nto = "R2"'),
)

#: Upstream G1 (R1 hears T1, R2 hears T2: they disagree); downstream R3 listens to
#: R1 and R2 with +1 and -1: its row of S takes in T1 and T2 (with a negative weight).
SIGNED_DISAGREE_TEXT = """\
name = "signed-disagree"
duration = 1.0
dt = 0.01
dynamics = "double-integrator"

[[targets]]
id = "T1"
position = [0.0, 0.0]

[[targets]]
id = "T2"
position = [0.5, 0.0]

[[targets]]
id = "T3"
position = [2.0, 0.0]

[[subgroups]]
id = "G1"
targets = ["T1", "T2"]

[[subgroups]]
id = "G2"
targets = ["T3"]

[[followers]]
id = "R1"
subgroup = "G1"
pose = [0.0, 0.0, 0.0]

[[followers]]
id = "R2"
subgroup = "G1"
pose = [0.5, 0.0, 0.0]

[[followers]]
id = "R3"
subgroup = "G2"
pose = [2.0, 0.0, 0.0]

[[edges]]
from = "T1"
to = "R1"

[[edges]]
from = "T2"
to = "R2"

[[edges]]
from = "T3"
to = "R3"

[[edges]]
from = "R1"
to = "R3"
weight = 1.0

[[edges]]
from = "R2"
to = "R3"
weight = -1.0
"""


def steady_state_from_toml(text: str) -> tuple[list[str], list[str], np.ndarray]:
    """S = -L1^-1 L2 straight from the file's edges, independently of corral."""
    raw = tomllib.loads(text)
    fs = [f["id"] for f in raw["followers"]]
    ts = [t["id"] for t in raw["targets"]]
    nodes = fs + ts
    W = np.zeros((len(nodes), len(nodes)))
    for e in raw.get("edges", []):
        W[nodes.index(e["to"]), nodes.index(e["from"])] += e.get("weight", 1.0)
    L = np.diag(W.sum(axis=1)) - W
    M = len(fs)
    return fs, ts, -np.linalg.solve(L[:M, :M], L[:M, M:])


def run_json(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict]:
    rc = main(["check", *args, "--json"])
    out = capsys.readouterr().out
    return rc, json.loads(out)


# --------------------------------------------------------------------------- enclosing


def test_check_enclosing_text(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["check", "enclosing"])
    cap = capsys.readouterr()
    assert rc == 0
    assert cap.err == ""
    out = cap.out
    for k in ("1", "2", "3"):
        assert f"{k}: holds" in out
    assert "FAILS" not in out
    assert "all assumptions hold" in out
    for word in ("P", "K", "c =", "beta", "Theorem 2", "S ="):
        assert word in out


def test_check_enclosing_subprocess() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "corral.cli", "check", "enclosing"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "holds" in proc.stdout
    assert "Traceback" not in proc.stderr + proc.stdout


def test_check_enclosing_json(capsys: pytest.CaptureFixture[str]) -> None:
    rc, r = run_json(capsys, "enclosing")
    assert rc == 0
    assert r["assumptions"] == {"1": True, "2": True, "3": True}
    assert all(isinstance(v, bool) for v in r["assumptions"].values())

    # Q = I, R = I in the file: closed forms of P and K
    P, K = np.array(r["P"]), np.array(r["K"])
    assert P.shape == (4, 4) and K.shape == (2, 4)
    np.testing.assert_allclose(P, np.kron(np.eye(2), [[SQ3, 1], [1, SQ3]]), atol=1e-8)
    np.testing.assert_allclose(K, np.kron(np.eye(2), [[-1, -SQ3]]), atol=1e-8)

    c = r["c"]
    assert {"theorem1", "margin", "chosen"} <= set(c)
    assert c["chosen"] >= c["theorem1"] > 0
    assert c["chosen"] >= c["margin"] > 0
    assert r["beta"] == pytest.approx(1 / (1 + SQ3))
    # static targets: sigma = 0, so the Theorem 2 ball shrinks to a point
    assert r["theorem2_bound"] == pytest.approx(0.0, abs=1e-15)

    fs, ts, S = steady_state_from_toml(ENCLOSING_TEXT)
    assert r["followers"] == fs == ["R1", "R2", "R3", "R4", "R5", "R6"]
    assert r["targets"] == ts == ["T1", "T2", "T3"]
    got = np.array(r["steady_state"])
    assert got.shape == (len(fs), len(ts))
    np.testing.assert_allclose(got, S, atol=1e-12)
    np.testing.assert_allclose(got.sum(axis=1), 1.0)
    assert isinstance(r["warnings"], list)
    assert not [w for w in r["warnings"] if "distort" in w or "another subgroup" in w]


def test_json_null_bound_for_discontinuous(capsys: pytest.CaptureFixture[str]) -> None:
    rc, r = run_json(capsys, "enclosing", "--set", "controller.law=discontinuous")
    assert rc == 0
    assert r["theorem2_bound"] is None


def test_check_theorem2_bound_moving_targets(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """Waypoint target: sigma = max_accel and the bound is positive."""
    text = mutate(
        MINIMAL_TEXT,
        (
            "position = [0.0, 0.0]",
            'position = [0.0, 0.0]\nmotion = "waypoints"\nwaypoints = [[1, 0]]\nspeed = 0.1\nmax_accel = 0.05',
        ),
    )
    rc, r = run_json(capsys, str(write_scenario(tmp_path, text)))
    assert rc == 0
    assert r["theorem2_bound"] > 0
    assert r["sigma"] == 0.05


# --------------------------------------------------------------------------- failures


def test_assumption2_failure_exits_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = write_scenario(tmp_path, CYCLE_TEXT)
    rc = main(["check", str(path)])
    out = capsys.readouterr().out
    assert rc == 2
    assert "2: FAILS" in out
    assert "1: holds" in out and "3: holds" in out
    assert "cycle" in out and "GA" in out and "GB" in out
    rc, r = run_json(capsys, str(path))
    assert rc == 2
    assert r["assumptions"] == {"1": True, "2": False, "3": True}


def test_assumption3_failure_exits_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    text = mutate(ENCLOSING_TEXT, ("weight = -0.5", "weight = -0.25"))
    rc, r = run_json(capsys, str(write_scenario(tmp_path, text)))
    assert rc == 2
    assert r["assumptions"]["3"] is False
    assert any("R4" in v for v in r["violations"]["3"])


@pytest.mark.parametrize(
    "pairs",
    [
        [("mu = 0.1", "muu = 0.1")],  # unknown key
        [('name = "minimal"', "name = minimal")],  # not TOML
        [("duration = 2.0", "duration = nan")],
        [('from = "R1"', 'from = "R1"\nweight = -1.0')],  # negative intra-subgroup weight
    ],
    ids=["unknown-key", "not-toml", "nan", "negative-intra"],
)
def test_bad_file_exits_2_with_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path, pairs) -> None:
    path = write_scenario(tmp_path, mutate(MINIMAL_TEXT, *pairs))
    rc = main(["check", str(path)])
    cap = capsys.readouterr()
    assert rc == 2
    assert cap.out == ""
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1, cap.err
    assert "Traceback" not in cap.err


def test_bad_file_subprocess_no_traceback(tmp_path: Path) -> None:
    path = write_scenario(tmp_path, mutate(MINIMAL_TEXT, ("mu = 0.1", "muu = 0.1")))
    proc = subprocess.run(
        [sys.executable, "-m", "corral.cli", "check", str(path)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert str(path) in lines[0] and "controller.muu" in lines[0]


def test_missing_scenario_exits_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc = main(["check", str(tmp_path / "nope.toml")])
    cap = capsys.readouterr()
    assert rc == 2
    assert len(cap.err.strip().splitlines()) == 1


def test_bad_override_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["check", "enclosing", "--set", "followers.R9.pose=[0,0,0]"])
    cap = capsys.readouterr()
    assert rc == 2
    assert len(cap.err.strip().splitlines()) == 1
    assert "R9" in cap.err


def test_graph_error_exits_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """A structural graph error (here a self-loop) is a user's mistake too: one line, exit 2."""
    text = mutate(MINIMAL_TEXT, ('from = "R1"\nto = "R2"', 'from = "R2"\nto = "R2"'))
    rc = main(["check", str(write_scenario(tmp_path, text))])
    cap = capsys.readouterr()
    assert rc == 2
    assert len(cap.err.strip().splitlines()) == 1
    assert "self-loop" in cap.err


# --------------------------------------------------------------------------- warnings


def test_distortion_warning(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = write_scenario(tmp_path, DISTORTED_TEXT)
    rc, r = run_json(capsys, str(path))
    assert rc == 0
    _, _, S = steady_state_from_toml(DISTORTED_TEXT)
    assert not np.allclose(S[0], S[1])  # the rows really differ
    hits = [w for w in r["warnings"] if "distorted" in w]
    assert len(hits) == 1
    assert "G1" in hits[0] and "R1" in hits[0] and "R2" in hits[0]
    assert main(["check", str(path)]) == 0
    assert "warning:" in capsys.readouterr().out


def test_another_subgroup_warning(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = write_scenario(tmp_path, SIGNED_DISAGREE_TEXT)
    rc, r = run_json(capsys, str(path))
    assert rc == 0
    fs, _, S = steady_state_from_toml(SIGNED_DISAGREE_TEXT)
    np.testing.assert_allclose(np.array(r["steady_state"]), S, atol=1e-12)
    # R3 = T3 + R1 - R2 in steady state: it takes in T1 (+1) and T2 (-1)
    np.testing.assert_allclose(S[fs.index("R3")], [1.0, -1.0, 1.0], atol=1e-12)
    hits = [w for w in r["warnings"] if "another subgroup" in w]
    assert len(hits) == 1
    assert "R3" in hits[0] and "T1" in hits[0] and "T2" in hits[0] and "negative" in hits[0]


def test_no_spurious_warnings_when_upstream_agrees(capsys: pytest.CaptureFixture[str]) -> None:
    """Enclosing: R1 and R2 share a reference, so the signed coupling into R4 cancels."""
    _, _, S = steady_state_from_toml(ENCLOSING_TEXT)
    assert np.allclose(S[3:, :2], 0.0)
    rc, r = run_json(capsys, "enclosing")
    assert rc == 0
    assert not [w for w in r["warnings"] if "another subgroup" in w]


def test_rows_follow_file_order_and_order_is_derived(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """Followers interleaved across subgroups and the downstream subgroup listed first:
    S rows are still in file order, and the subgroup order comes from the graph."""
    raw = tomllib.loads(ENCLOSING_TEXT)
    by_id = {f["id"]: f for f in raw["followers"]}
    raw["followers"] = [by_id[i] for i in ("R5", "R1", "R6", "R3", "R4", "R2")]
    raw["subgroups"] = raw["subgroups"][::-1]
    raw["targets"] = raw["targets"][::-1]
    text = tomli_w.dumps(raw)
    rc, r = run_json(capsys, str(write_scenario(tmp_path, text)))
    assert rc == 0
    fs, ts, S = steady_state_from_toml(text)
    assert r["followers"] == fs == ["R5", "R1", "R6", "R3", "R4", "R2"]
    assert r["targets"] == ts == ["T3", "T2", "T1"]
    np.testing.assert_allclose(np.array(r["steady_state"]), S, atol=1e-12)
    assert r["subgroup_order"] == ["G1", "G2"]
    assert r["assumptions"] == {"1": True, "2": True, "3": True}


def test_failed_design_is_reported_as_such_not_as_an_assumption(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A badly scaled R makes scipy's ARE solver fail: check says the assumptions
    hold but no controller could be designed (exit 2), run names the controller."""
    path = write_scenario(tmp_path, MINIMAL_TEXT)
    code, rep = run_json(capsys, str(path), "--set", "controller.R=[1e-300,1e-300]")
    assert code == 2
    assert rep["assumptions"] == {"1": True, "2": True, "3": True}
    assert "design failed" in rep["design_error"]
    assert main(["check", str(path), "--set", "controller.R=[1e-300,1e-300]"]) == 2
    assert "no controller could be designed" in capsys.readouterr().out
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--set", "controller.R=[1e-300,1e-300]"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "controller: the gain design failed" in err[0]
    assert not out.exists()


def test_unheard_target_is_warned(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = mutate(
        MINIMAL_TEXT,
        ('[[subgroups]]\nid = "G1"\ntargets = ["T1"]', '[[subgroups]]\nid = "G1"\ntargets = ["T1", "T9"]'),
        ("[[subgroups]]", '[[targets]]\nid = "T9"\nposition = [3.0, 3.0]\n\n[[subgroups]]'),
    )
    code, rep = run_json(capsys, str(write_scenario(tmp_path, text)))
    assert code == 0
    assert any("T9" in w and "heard by no follower" in w for w in rep["warnings"])
    # and its column of S is indeed zero
    assert all(row[1] == 0.0 for row in rep["steady_state"])


def test_infeasible_formation_names_file_and_subgroup(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_scenario(tmp_path, ENCLOSING_TEXT)
    assert main(["check", str(path), "--set", "subgroups.G2.formation.angular_speed=1e300"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert f"{path}: subgroups[G2].formation:" in err[0] and "infeasible" in err[0] and "R4" in err[0]
