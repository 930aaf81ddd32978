"""``corral check``: plain-words report, --json, exit codes, warnings."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

import corral
import corral.errors
from conftest import ENCLOSING_TEXT, MINIMAL_TEXT, SIGNED_DISAGREE_TEXT, mutate, write_scenario
from corral.cli import main

SQ3 = np.sqrt(3.0)
# Independent of the package: eq. (6) and the Q = I, R = I gain (gcc-math.md section 3).
A = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
K = np.kron(np.eye(2), [[-1.0, -SQ3]])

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


def laplacian_from_toml(text: str) -> np.ndarray:
    """L1 straight from the file's edges, independently of corral."""
    raw = tomllib.loads(text)
    fs = [f["id"] for f in raw["followers"]]
    nodes = fs + [t["id"] for t in raw["targets"]]
    W = np.zeros((len(nodes), len(nodes)))
    for e in raw.get("edges", []):
        W[nodes.index(e["to"]), nodes.index(e["from"])] += e.get("weight", 1.0)
    L = np.diag(W.sum(axis=1)) - W
    return L[: len(fs), : len(fs)]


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
    # the numbers in the text are those of the JSON report
    rc, r = run_json(capsys, "enclosing")
    assert "subgroup order G1 -> G2" in out
    assert f"c = {r['c']['chosen']:.4g} (auto" in out
    assert f"Theorem 1 {r['c']['theorem1']:.4g}" in out and f"{r['c']['margin']:.4g}" in out
    assert f"beta = {r['beta']:.3g}" in out
    rows = {ln.split()[0]: ln.split("[", 1)[1] for ln in out.splitlines() if re.match(r"\s+R\d+ \[", ln)}
    assert list(rows) == r["followers"]
    for f, row in zip(r["followers"], r["steady_state"], strict=True):
        printed = [float(x) for x in rows[f].rstrip("]").split(",")]
        np.testing.assert_allclose(printed, row, atol=5e-5)


@pytest.mark.slow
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
    assert r["assumptions"] == {"1": True, "2": True, "3": True, "1_paper": True}
    assert all(isinstance(v, bool) for v in r["assumptions"].values())
    assert r["partially_informed"] == {}

    # Q = I, R = I in the file: closed forms of P and K
    P, K = np.array(r["P"]), np.array(r["K"])
    assert P.shape == (4, 4) and K.shape == (2, 4)
    np.testing.assert_allclose(P, np.kron(np.eye(2), [[SQ3, 1], [1, SQ3]]), atol=1e-8)
    np.testing.assert_allclose(K, np.kron(np.eye(2), [[-1, -SQ3]]), atol=1e-8)

    c = r["c"]
    assert {"theorem1", "margin", "chosen"} <= set(c)
    # the bounds recomputed from the file's graph and the reported Phi
    L1 = laplacian_from_toml(ENCLOSING_TEXT)
    lams = np.linalg.eigvals(L1)
    assert c["margin"] == pytest.approx(1 / (2 * lams.real.min()), rel=1e-10)
    phi = np.array(r["phi"]["diagonal"])
    assert phi.min() > 0
    sym = np.diag(phi) @ L1 + L1.T @ np.diag(phi)
    assert np.linalg.eigvalsh(sym).min() > 0  # Phi L1 + L1' Phi positive definite
    assert c["theorem1"] == pytest.approx(phi.max() / np.linalg.eigvalsh(sym).min(), rel=1e-10)
    # enclosing couples its subgroups with signed weights: the SDP Phi, and the proven
    # bound is the cascade's (the largest subgroup bound), never above Theorem 1's
    assert r["signed_weights"] is True
    assert r["phi"]["method"] == "sdp"
    assert r["phi"]["compared"]["sdp"] <= r["phi"]["compared"]["block-scaled"]
    assert c["proof"] == "cascade"
    assert c["proven"] == c["cascade"] == max(c["subgroups"].values()) <= c["theorem1"]
    for g, members in r["subgroups"].items():
        idx = [r["followers"].index(f) for f in members]
        Lkk = L1[np.ix_(idx, idx)]
        one = np.ones(len(idx))
        pk = np.linalg.solve(Lkk.T, one) / np.linalg.solve(Lkk, one)
        formula = pk.max() / np.linalg.eigvalsh(np.diag(pk) @ Lkk + Lkk.T @ np.diag(pk)).min()
        margin_k = 1 / (2 * np.linalg.eigvals(Lkk).real.min())
        assert margin_k * (1 - 1e-9) <= c["subgroups"][g] <= formula * (1 + 1e-9)
    assert c["c_star"] <= c["margin"]
    # "auto": the stated safety factor times the proven bound, rounded up to 4 significant
    # figures (the sampled loop at 50 Hz is stable there); it stabilises every mode
    assert c["auto"] is True and c["safety_factor"] == 1.5 and c["stepped_down"] is False
    assert c["chosen"] == c["proposed"] == float(f"{1.5 * c['proven']:.4g}") or (
        1.5 * c["proven"] < c["chosen"] <= 1.5 * c["proven"] * (1 + 1e-3)
    )
    assert r["refusal"] is None and r["sampled_data"]["stable"] is True
    for lam in lams:
        closed = A.astype(complex) + c["chosen"] * lam * (B @ K)
        assert np.linalg.eigvals(closed).real.max() < 0
    assert r["beta"] == pytest.approx(1 / (1 + SQ3))
    # signed weights: the paper's Theorem 2 does not apply, so no ball is given
    assert r["theorem2_bound"] is None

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
    assert r["sigma"] == 0.05
    # by hand: L1 = [[1, 0], [-1, 1]] (T1 -> R1 -> R2), non-negative weights.  The
    # M-matrix formula, p = L1^-1 1 = (1, 2), q = L1'^-1 1 = (2, 1), Phi = diag(2, 0.5),
    # gives Phi L1 + L1' Phi = [[4, -0.5], [-0.5, 1]] and the bound 2 / lambda_min = 2.18;
    # the optimal Phi is I (Phi = diag(1, x): lambda_min = 1 + x - sqrt((1 - x)^2 + x^2)
    # is largest at x = 1), with [[2, -1], [-1, 2]] and the bound 1.
    formula = 2.0 / np.linalg.eigvalsh([[4.0, -0.5], [-0.5, 1.0]]).min()
    assert r["phi"]["compared"]["m-matrix"] == pytest.approx(formula, rel=1e-12)
    assert r["phi"]["method"] == "sdp"
    np.testing.assert_allclose(r["phi"]["diagonal"], [1.0, 1.0], rtol=1e-3)  # a flat optimum: t to 1e-9, Phi to 1e-4
    assert r["c"]["theorem1"] == pytest.approx(1.0, rel=1e-6)
    # sum_i phi_i sum_k w_ik = 1; beta = 1 / (sqrt3 + 1), lambda_min(P) = sqrt3 - 1.
    sigma, kappa = 0.05, 0.01
    phi = r["phi"]["diagonal"]
    hand = 2 * sigma * kappa * phi[0] / ((1 / (SQ3 + 1)) * min(phi) * (SQ3 - 1))
    assert r["theorem2_bound"] == pytest.approx(hand, rel=1e-10)
    assert r["theorem2_bound"] == pytest.approx(2 * sigma * kappa * (SQ3 + 1) / (SQ3 - 1), rel=1e-3)
    assert r["c"]["margin"] == pytest.approx(0.5)
    (g,) = [g for g in r["guarantees"] if g["basis"] == "theorem"]
    assert g["holds"] and g["statement"].startswith("Theorem 2:") and f"{r['theorem2_bound']:.3g}" in g["statement"]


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
    assert r["assumptions"] == {"1": True, "2": False, "3": True, "1_paper": True}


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
    assert r["assumptions"] == {"1": True, "2": True, "3": True, "1_paper": True}


#: Issue 7's design failures (then scipy's words, RuntimeWarnings, "L1 is numerically
#: singular" for a fine graph): each is now refused when the file is read, naming the
#: field, what is wrong and what would work.
BAD_DESIGN_INPUTS = [
    ("controller.R=[1e-300,1]", "controller.R", "between 1e-6 and 1e6"),
    ("controller.kappa=1e-320", "controller.kappa", "between 1e-9 and 1e6"),
    ("controller.Q=[1e300,1,1,1]", "controller.Q", "between 1e-6 and 1e6"),
    ("edges.0.weight=1e300", "edges[0].weight", "between 1e-6 and 1e6 in magnitude"),
    ("edges.0.weight=1e308", "edges[0].weight", "between 1e-6 and 1e6 in magnitude"),
    ("controller.R=[1e-300,1e-300]", "controller.R", "between 1e-6 and 1e6"),
    ("controller.R=[1e-3,1e6]", "controller.R", "together span a factor 1e+09; at most 1e8"),
    ("controller.R=[[1,0],[0,1e-7]]", "controller.R", "has eigenvalue 1e-07"),
    ("controller.mu=1e300", "controller.mu", "between 0 and 1e6"),
    ("edges.1.weight=1e-7", "edges[1].weight", "between 1e-6 and 1e6 in magnitude"),
]
SCIPY_WORDS = ("numerically singular", "Matrix", "LinAlg", "Reordering", "scipy", "Traceback")


@pytest.mark.parametrize(("override", "field", "words"), BAD_DESIGN_INPUTS)
def test_design_inputs_out_of_range_are_refused_naming_the_field(
    override: str, field: str, words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Exit 2 with one line naming the file and the field, what is wrong and what
    works; no scipy wording, and no RuntimeWarning on the way (loading and
    assembling directly too: pytest turns warnings into errors)."""
    path = write_scenario(tmp_path, MINIMAL_TEXT)
    for source in ("enclosing", str(path)):
        assert main(["check", source, "--set", override]) == 2
        cap = capsys.readouterr()
        err = cap.err.strip().splitlines()
        assert cap.out == "" and len(err) == 1, err
        assert err[0].startswith(f"corral: error: --set {override}: {field}: "), err[0]
        assert words in err[0], err[0]
        assert not any(w in err[0] for w in SCIPY_WORDS), err[0]
        with pytest.raises(corral.errors.ScenarioError) as ei:
            corral.assemble(corral.load(source, [override]))
        assert ei.value.field == field
        code, rep = run_json(capsys, source, "--set", override)
        assert code == 2 and rep["error"]["field"] == field


@pytest.mark.parametrize(
    "override",
    ["controller.Q=[1e-6,1e-6,1e-6,1e-6]", "controller.R=[1e2,1e2]", "edges.0.weight=1e-6", "controller.kappa=1e-9"],
)
def test_design_inputs_at_the_limits_are_designed(override: str) -> None:
    """Right at the limits the design works: finite gains and bounds, no warning."""
    pb = corral.assemble(corral.load("enclosing", [override]))
    d = pb.require()
    assert np.isfinite(d.P).all() and np.isfinite(d.K).all() and np.isfinite([d.c, d.bounds.proven, d.beta]).all()
    assert d.riccati.residual <= 1e-6 * max(1.0, float(np.abs(d.P).max()))


def test_weights_too_far_apart_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Each weight within its range, but the largest over 1e6 times the smallest."""
    path = write_scenario(tmp_path, MINIMAL_TEXT)
    assert main(["check", str(path), "--set", "edges.0.weight=1e-6", "--set", "edges.1.weight=2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "edges[0].weight" in err[0] and "at most 1e6 times the smallest" in err[0], err
    assert "edges[1].weight = 2" in err[0]


@pytest.mark.parametrize(
    ("where", "exc", "field"),
    [
        ("riccati_gain", ValueError("Matrix r is numerically singular."), "controller.R"),
        ("_spectrum", np.linalg.LinAlgError("Eigenvalues did not converge"), "controller"),
        ("linear_threshold", ValueError("array must not contain infs or NaNs"), "controller"),
    ],
)
def test_a_design_that_still_fails_is_one_line_naming_a_field(
    where: str, exc: Exception, field: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Whatever the limits miss: a solver's failure inside the design is one line
    naming the field most likely at fault and what would work, not the solver's words."""
    import corral.design

    def fail(*args: object, **kw: object) -> None:
        raise exc

    monkeypatch.setattr(corral.design, where, fail)
    assert main(["check", "enclosing"]) == 2
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert cap.out == "" and len(err) == 1, err
    assert err[0].startswith(f"corral: error: enclosing: {field}: the gain design failed"), err[0]
    assert "1e-6" in err[0] and not any(w in err[0] for w in SCIPY_WORDS), err[0]
    assert main(["run", "enclosing", "--out", "unused-never-written"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not Path("unused-never-written").exists()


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


def test_absurd_formation_speed_names_the_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Built-in formations are feasible by construction (eq. 7 holds in closed form);
    an absurd angular speed is refused by the scenario validation, in one line
    naming the field."""
    path = write_scenario(tmp_path, ENCLOSING_TEXT)
    assert main(["check", str(path), "--set", "subgroups.G2.formation.angular_speed=1e300"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "subgroups[G2].formation.angular_speed" in err[0]


# --------------------------------------------------------------------------- design warnings


def test_c_below_the_bounds_is_warned(capsys: pytest.CaptureFixture[str]) -> None:
    """A given c below the proven bound (for enclosing, with signed weights, the
    cascade's) is a warning, not a refusal; no guarantee holds."""
    rc, r = run_json(capsys, "enclosing", "--set", "controller.c=0.01")
    assert rc == 0
    assert r["c"]["chosen"] == 0.01 and r["c"]["auto"] is False
    (hit,) = [w for w in r["warnings"] if "below the proven per-subgroup (cascade) bound" in w]
    assert f"{r['c']['proven']:.4g}" in hit and f"gain-margin bound {r['c']['margin']:.4g}" in hit
    assert r["guarantee"] is None  # no theorem applies
    assert not [g for g in r["guarantees"] if g["holds"] and g["basis"] != "numerical"]
    # above the margin but below the cascade bound: only the proven bound is named
    rc, r = run_json(capsys, "enclosing", "--set", "controller.c=1.0")
    (hit,) = [w for w in r["warnings"] if "below the proven" in w]
    assert "gain-margin" not in hit
    # between the cascade and the Theorem 1 bound: proven, so nothing is said
    c = 0.5 * (r["c"]["cascade"] + r["c"]["theorem1"])
    rc, r = run_json(capsys, "enclosing", "--set", f"controller.c={c}")
    assert not [w for w in r["warnings"] if "below the" in w]
    casc = [g for g in r["guarantees"] if g["holds"] and "cascade" in g["statement"]]
    assert casc and casc[0]["scope"] == "continuous-time"
    # enclosing's speed limits can act: no run-scope line, hence no headline
    assert r["guarantee"] is None
    assert all(any("> max_speed" in c["text"] for c in g["conditions"]) for g in r["guarantees"] if g["scope"] == "run")
    # at the auto value nothing is said
    rc, r = run_json(capsys, "enclosing")
    assert not [w for w in r["warnings"] if "below the" in w]
    assert [g for g in r["guarantees"] if g["holds"] and "cascade" in g["statement"]]


def test_mu_not_above_sigma_is_warned(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """Theorem 1 asks mu > sigma (sigma = max_accel of the waypoint target, 0.05)."""
    text = mutate(
        MINIMAL_TEXT,
        (
            "position = [0.0, 0.0]",
            'position = [0.0, 0.0]\nmotion = "waypoints"\nwaypoints = [[1, 0]]\nspeed = 0.1\nmax_accel = 0.05',
        ),
    )
    path = write_scenario(tmp_path, text)
    for mu, warned in ((0.05, True), (0.01, True), (0.06, False)):
        rc, r = run_json(capsys, str(path), "--set", f"controller.mu={mu}")
        assert rc == 0
        assert r["mu_exceeds_sigma"] is (not warned)
        hits = [w for w in r["warnings"] if "does not exceed sigma" in w]
        assert len(hits) == int(warned), (mu, r["warnings"])
        (rate,) = [g for g in r["guarantees"] if g["scope"] == "run" and "either law" not in g["statement"]]
        assert rate["holds"] is (not warned)  # the rate needs mu > sigma; the chattering band does not
        assert r["guarantee"] is not None and ("either law" in r["guarantee"]) is warned


def sampled_radius(L1: np.ndarray, c: float, mu: float, kappa: float, rate: float) -> float:
    """Spectral radius of ``I (x) Ad + L1 (x) Bd (c K - (mu / kappa) B'P)``, by hand."""
    P = np.kron(np.eye(2), [[SQ3, 1.0], [1.0, SQ3]])
    T = 1.0 / rate
    Ad = np.kron(np.eye(2), [[1.0, T], [0.0, 1.0]])
    Bd = np.kron(np.eye(2), [[T * T / 2], [T]])
    F = np.kron(np.eye(len(L1)), Ad) + np.kron(L1, Bd @ (c * K - (mu / kappa) * (B.T @ P)))
    return float(np.abs(np.linalg.eigvals(F)).max())


def test_auto_c_refused_where_the_sampled_loop_is_unstable(capsys: pytest.CaptureFixture[str]) -> None:
    """At 10 Hz no c between the proven bound and 1.5 x it keeps enclosing's sampled
    loop stable: check refuses (exit 2), naming the control rate that would work,
    and at that rate it accepts."""
    L1 = laplacian_from_toml(ENCLOSING_TEXT)
    rc, r = run_json(capsys, "enclosing", "--set", "control_rate=10")
    assert rc == 2 and r["ok"] is False
    assert all(v for k, v in r["assumptions"].items())
    sd, c = r["sampled_data"], r["c"]
    low = float(f"{c['proven']:.4g}")
    low = low if low >= c["proven"] else low + 10 ** (np.floor(np.log10(c["proven"])) - 3)
    assert sampled_radius(L1, c["proven"], r["mu"], r["kappa"], 10) >= 1
    assert sampled_radius(L1, c["proposed"], r["mu"], r["kappa"], 10) >= 1
    need = sd["required_rate"]
    assert need is not None and need > 10
    assert f"at least {need:g} Hz" in r["refusal"] and "10 Hz" in r["refusal"]
    assert sampled_radius(L1, low, r["mu"], r["kappa"], need) < 1
    assert sampled_radius(L1, low, r["mu"], r["kappa"], need * 0.99) >= 1  # the smallest, to 1 %
    assert r["guarantee"] is None
    assert main(["check", "enclosing", "--set", "control_rate=10"]) == 2
    out = capsys.readouterr().out
    assert "refused: " in out and "the design is refused" in out
    # the rate it names works (dt made to divide the control period)
    rc, r2 = run_json(capsys, "enclosing", "--set", f"control_rate={need}", "--set", f"dt={1 / need}")
    assert rc == 0 and r2["refusal"] is None and r2["sampled_data"]["stable"]


def test_auto_c_steps_down_for_the_control_rate(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """Where 1.5 x the bound is sampled-unstable but a smaller c down to the bound
    is not, auto takes the largest such c from its descending sequence."""
    L1 = laplacian_from_toml(ENCLOSING_TEXT)
    rc, r = run_json(capsys, "enclosing", "--set", "control_rate=10")
    need = r["sampled_data"]["required_rate"]
    for rate in np.linspace(need, 3 * need, 25):
        rc, r = run_json(
            capsys, "enclosing", "--set", f"control_rate={rate:.6g}", "--set", f"dt={1 / float(f'{rate:.6g}')}"
        )
        if r["c"]["stepped_down"]:
            break
    else:
        pytest.fail("no rate where auto c steps down")
    assert rc == 0
    c = r["c"]
    assert c["proven"] <= c["chosen"] < c["proposed"]
    assert sampled_radius(L1, c["chosen"], r["mu"], r["kappa"], rate) < 1
    assert sampled_radius(L1, c["proposed"], r["mu"], r["kappa"], rate) >= 1
    assert (
        main(["check", "enclosing", "--set", f"control_rate={rate:.6g}", "--set", f"dt={1 / float(f'{rate:.6g}')}"])
        == 0
    )
    assert "stepped down" in capsys.readouterr().out


def test_unstable_sampled_loop_is_reported(capsys: pytest.CaptureFixture[str]) -> None:
    """The reported spectral radius is that of the stacked sampled loop
    ``I (x) Ad + L1 (x) Bd (c K - (mu / kappa) B'P)`` built here from the file's
    graph; with a given c at 10 Hz it exceeds 1 for enclosing: a warning, not a refusal."""
    L1 = laplacian_from_toml(ENCLOSING_TEXT)
    P = np.kron(np.eye(2), [[SQ3, 1.0], [1.0, SQ3]])
    for rate, stable in ((10, False), (50, True)):
        rc, r = run_json(capsys, "enclosing", "--set", f"control_rate={rate}", "--set", "controller.c=2.5")
        assert rc == 0 and r["refusal"] is None
        T = 1.0 / rate
        Ad = np.kron(np.eye(2), [[1.0, T], [0.0, 1.0]])
        Bd = np.kron(np.eye(2), [[T * T / 2], [T]])
        K_eff = r["c"]["chosen"] * K - (r["mu"] / r["kappa"]) * (B.T @ P)
        F = np.kron(np.eye(len(L1)), Ad) + np.kron(L1, Bd @ K_eff)
        rho = float(np.abs(np.linalg.eigvals(F)).max())
        sd = r["sampled_data"]
        assert sd["control_period"] == pytest.approx(T)
        assert sd["spectral_radius"] == pytest.approx(rho, rel=1e-9)
        assert sd["stable"] is stable and (rho < 1) is stable
        hits = [w for w in r["warnings"] if "sampled loop is unstable" in w]
        assert len(hits) == int(not stable)


# --------------------------------------------------------------------------- subgroup order


def chain3_text(file_order: list[int], w: float = 2.0) -> str:
    """Three subgroups G1 -> G2 -> G3 (two followers each, a chain inside, one target
    each) coupled by strong zero-sum pairs, listed in ``file_order``.  The plain
    per-block Phi is not enough here; each downstream block must be scaled down."""
    parts = ['name = "chain3"\nduration = 1.0\ndt = 0.01\ndynamics = "double-integrator"\n']
    parts += [f'[[targets]]\nid = "T{g}"\nposition = [{g - 1}.0, 0.0]\n' for g in (1, 2, 3)]
    parts += [f'[[subgroups]]\nid = "G{g}"\ntargets = ["T{g}"]\n' for g in file_order]
    for g in file_order:
        for j in (1, 2):
            parts.append(f'[[followers]]\nid = "R{2 * g - 2 + j}"\nsubgroup = "G{g}"\npose = [{g}.0, {j}.0, 0.0]\n')
    edges = [("T1", "R1", 1), ("R1", "R2", 1), ("T2", "R3", 1), ("R3", "R4", 1), ("T3", "R5", 1), ("R5", "R6", 1)]
    edges += [("R1", "R3", w), ("R2", "R3", -w), ("R3", "R5", w), ("R4", "R5", -w)]
    parts += [f'[[edges]]\nfrom = "{a}"\nto = "{b}"\nweight = {x}\n' for a, b, x in edges]
    return "\n".join(parts)


@pytest.mark.parametrize("file_order", [[3, 2, 1], [2, 3, 1]])
def test_design_uses_the_derived_subgroup_order_not_the_file_order(
    file_order: list[int], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """Listing the subgroups against the information flow changes nothing: the
    order is derived from the graph and the design is, bit for bit, the one of the
    file listed in flow order."""
    rc, ref = run_json(capsys, str(write_scenario(tmp_path, chain3_text([1, 2, 3]), "flow.toml")))
    assert rc == 0
    text = chain3_text(file_order)
    rc, r = run_json(capsys, str(write_scenario(tmp_path, text, "shuffled.toml")))
    assert rc == 0, r.get("design_error")
    assert r["subgroup_order"] == ["G1", "G2", "G3"]
    assert r["phi"]["method"] == ref["phi"]["method"] == "sdp"
    assert r["phi"]["compared"] == ref["phi"]["compared"]
    phi = dict(zip(r["followers"], r["phi"]["diagonal"], strict=True))
    phi_ref = dict(zip(ref["followers"], ref["phi"]["diagonal"], strict=True))
    assert phi == phi_ref
    for k in ("theorem1", "margin", "c_star", "cascade", "proven", "chosen"):
        assert r["c"][k] == ref["c"][k]
    assert r["c"]["subgroups"] == ref["c"]["subgroups"]
    # and the reported Phi really works for this file's L1
    L1 = laplacian_from_toml(text)
    p = np.array(r["phi"]["diagonal"])
    assert np.linalg.eigvalsh(np.diag(p) @ L1 + L1.T @ np.diag(p)).min() > 0


def test_a_huge_spectral_radius_is_printed_short(capsys):
    """Issue 18, class 8: an unstable loop's radius in four significant digits, never as a 300-digit number."""
    from corral.report import _radius_text

    assert _radius_text(6.968e298) == "6.968e+298" and _radius_text(0.98765) == "0.9877"
    sets = ["--set", "control_rate=0.01", "--set", "controller.c=1e6", "--set", "duration=200"]
    assert main(["check", "enclosing", *sets]) in (0, 2)
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if "sampled loop at 0.01 Hz" in x)
    assert "e+" in line and "(UNSTABLE)" in line and len(line) < 120, line
