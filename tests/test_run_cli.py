"""``corral run`` end to end (issue 3, items 4 and 5): what it writes, the flags,
reruns of the resolved scenario, and every failure path.  Most runs call
:func:`corral.cli.main` in-process; the exit-code and signal paths run the real
``corral`` executable.  Nothing here times anything."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import corral.sim.engine
from corral import io
from corral.cli import main
from corral.problem import assemble
from corral.scenario import builtin_names, load
from corral.sim.engine import simulate

CORRAL = Path(sys.executable).with_name("corral")
PNG = b"\x89PNG\r\n\x1a\n"
SUMMARY_KEYS = {
    "final_error",
    "max_error_after_convergence",
    "convergence_time",
    "xi_norm_final",
    "min_distance",
    "steps",
    "wall_time_s",
    "law",
    "dynamics",
    "saturated_steps",
    "partial",
    "status",
}
OUTPUTS = {"scenario.toml", "run.npz", "summary.json", "run.mcap", "trajectories.png", "error.png"}


# ----------------------------------------------------------------------------- helpers


def cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def summary(d: Path) -> dict[str, Any]:
    return json.loads((d / "summary.json").read_text())


def arrays(d: Path) -> dict[str, np.ndarray]:
    with np.load(d / "run.npz") as z:
        return {k: z[k] for k in z.files}


def listing(d: Path) -> set[str]:
    return {p.name for p in d.iterdir()} if d.exists() else set()


def corral_cmd(*argv: str) -> list[str]:
    exe = str(CORRAL) if CORRAL.exists() else None
    return [exe, *argv] if exe else [sys.executable, "-m", "corral.cli", *argv]


def error_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.startswith("corral: error")]


# ----------------------------------------------------------------------------- outputs


def test_run_writes_every_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    code, stdout, stderr = cli(capsys, "run", "enclosing", "--set", "duration=2", "--out", str(out))
    assert code == 0
    assert listing(out) == OUTPUTS  # and no temporary files left behind
    # stderr: the start line, no progress bar (not a terminal)
    assert stderr.startswith("corral: simulating enclosing")
    assert len(stderr.strip().splitlines()) == 1
    # stdout: one summary paragraph
    assert stdout.count("\n") == 1 and "enclosing" in stdout and str(out) in stdout

    a = arrays(out)
    assert set(a) == {"t", "x", "ref", "u", "xi", "pose"}
    T = len(a["t"])
    M, N = 6, 9
    assert a["t"].shape == (T,)
    assert a["x"].shape == (T, N, 4)
    assert a["ref"].shape == (T, M, 4)
    assert a["u"].shape == (T, M, 2)
    assert a["xi"].shape == (T, M, 4)
    assert a["pose"].shape == (T, M, 3)
    assert a["t"][0] == 0.0 and a["t"][-1] == pytest.approx(2.0)
    assert T == 200 // 5 + 1  # enclosing logs every 5th step
    sc = load("enclosing")
    np.testing.assert_allclose(a["pose"][0], [f.pose for f in sc.followers])
    np.testing.assert_allclose(a["x"][0, M:, [0, 2]].T, [t.position for t in sc.targets])

    s = summary(out)
    assert set(s) >= SUMMARY_KEYS
    assert s["partial"] is False and s["status"] == "complete"
    assert s["steps"] == 200
    assert s["law"] == "continuous" and s["dynamics"] == "unicycle"
    assert s["saturated_steps"] > 0  # enclosing's 0.2 m/s limit acts in the first seconds
    assert s["wall_time_s"] >= 0
    assert s["final_error"] == pytest.approx(
        np.linalg.norm(a["x"][-1, :M][:, [0, 2]] - a["ref"][-1][:, [0, 2]], axis=1).max()
    )
    assert s["xi_norm_final"] == pytest.approx(np.sqrt((a["xi"][-1] ** 2).sum()))

    for png in ("trajectories.png", "error.png"):
        data = (out / png).read_bytes()
        assert data[:8] == PNG and len(data) > 1000

    resolved = load(out / "scenario.toml")
    assert resolved.controller.c is not None  # "auto" resolved to the number used
    assert resolved.controller.c == pytest.approx(s["c"])
    assert resolved.duration == 2.0


def test_double_integrator_run_has_no_pose(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "di"
    code, _, _ = cli(capsys, "run", "cluster", "--set", "duration=1", "--out", str(out), "--quiet")
    assert code == 0
    a = arrays(out)
    assert set(a) == {"t", "x", "ref", "u", "xi"}
    assert a["x"].shape[1:] == (8 + 3, 4)
    assert summary(out)["dynamics"] == "double-integrator"


def test_set_overrides(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "set"
    code, _, _ = cli(
        capsys,
        "run",
        "formation",
        "--out",
        str(out),
        "--quiet",
        "--set",
        "duration=0.5",
        "--set",
        "log_every=1",
        "--set",
        "followers.R2.pose=[0.4, 0.7, 1.0]",
        "--set",
        "controller.mu=0.2",
        "--set",
        "control_rate=100",  # mu/kappa = 20 needs a faster loop than 50 Hz (else check and run refuse)
        "--set",
        "dynamics=double-integrator",
        "--set",
        "edges.0.weight=3",
    )
    assert code == 0
    a, s = arrays(out), summary(out)
    assert len(a["t"]) == 51 and a["t"][-1] == pytest.approx(0.5)
    assert s["steps"] == 50 and s["dynamics"] == "double-integrator"
    resolved = load(out / "scenario.toml")
    assert resolved.followers[1].pose == (0.4, 0.7, 1.0)
    assert resolved.controller.mu == 0.2
    assert resolved.edges[0].weight == 3.0
    l = resolved.robot.head_offset
    np.testing.assert_allclose(a["x"][0, 1, [0, 2]], [0.4 + l * np.cos(1.0), 0.7 + l * np.sin(1.0)])


def test_law_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "law"
    code, stdout, _ = cli(
        capsys, "run", "rendezvous", "--set", "duration=1", "--law", "discontinuous", "--out", str(out)
    )
    assert code == 0
    assert summary(out)["law"] == "discontinuous"
    assert load(out / "scenario.toml").controller.law == "discontinuous"
    assert "discontinuous law" in stdout
    # the flag wins over --set
    out2 = tmp_path / "law2"
    code, _, _ = cli(
        capsys,
        "run",
        "rendezvous",
        "--set",
        "duration=1",
        "--set",
        "controller.law=discontinuous",
        "--law",
        "continuous",
        "--out",
        str(out2),
        "--quiet",
    )
    assert code == 0 and summary(out2)["law"] == "continuous"


def test_law_flag_rejects_unknown_law(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, stdout, stderr = cli(capsys, "run", "rendezvous", "--law", "bang-bang", "--out", str(tmp_path / "x"))
    assert code == 2 and stdout == ""
    (line,) = stderr.splitlines()  # one line, no usage block
    assert line.startswith("corral: error: argument --law: invalid choice: 'bang-bang'") and "--help" in line
    assert not (tmp_path / "x").exists()


def test_quiet_prints_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "q"
    code, stdout, stderr = cli(capsys, "run", "formation", "--set", "duration=1", "--out", str(out), "--quiet")
    assert code == 0
    assert stdout == "" and stderr == ""
    assert listing(out) == OUTPUTS


def test_default_out_is_runs_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    code, _, _ = cli(capsys, "run", "cluster", "--set", "duration=0.2", "--quiet")
    assert code == 0
    assert listing(tmp_path / "runs" / "cluster") == OUTPUTS


def test_list_and_check_every_builtin(capsys: pytest.CaptureFixture[str]) -> None:
    code, stdout, _ = cli(capsys, "list")
    assert code == 0
    lines = stdout.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == builtin_names()
    for ln, name in zip(lines, builtin_names(), strict=True):
        assert len(ln.split(maxsplit=1)) == 2, f"{name} has no description"
        assert load(name).description and "\n" not in load(name).description
    for name in builtin_names():
        code, _, _ = cli(capsys, "check", name)
        assert code == 0, name


# ----------------------------------------------------------------------------- reproducibility


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in ("swarm", "transport") else n for n in builtin_names()]
)
def test_rerun_of_resolved_scenario_gives_identical_arrays(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first, second = tmp_path / "a", tmp_path / "b"
    assert cli(capsys, "run", name, "--set", "duration=3", "--out", str(first), "--quiet")[0] == 0
    assert cli(capsys, "run", str(first / "scenario.toml"), "--out", str(second), "--quiet")[0] == 0
    a, b = arrays(first), arrays(second)
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    sa, sb = summary(first), summary(second)
    for k in ("wall_time_s",):
        sa.pop(k), sb.pop(k)
    assert sa == sb
    # the resolved file is a fixed point
    assert (first / "scenario.toml").read_text() == (second / "scenario.toml").read_text()


def test_rerun_with_other_law_reproduces_via_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    first, second = tmp_path / "a", tmp_path / "b"
    argv = ("run", "moving-targets", "--set", "duration=2", "--law", "discontinuous", "--quiet")
    assert cli(capsys, *argv, "--out", str(first))[0] == 0
    assert cli(capsys, "run", str(first / "scenario.toml"), "--out", str(second), "--quiet")[0] == 0
    assert summary(second)["law"] == "discontinuous"
    a, b = arrays(first), arrays(second)
    assert all(np.array_equal(a[k], b[k]) for k in a)


# ----------------------------------------------------------------------------- bad scenarios

BAD_FILE = """\
name = "bad"
duration = 1.0
dt = 0.01
dynamics = "unicycle"

[[targets]]
id = "T"
position = [0.5, 0.5]

[[subgroups]]
id = "G"
targets = ["T"]

[[followers]]
id = "R1"
subgroup = "G"
pose = [0.0, 0.0]

[[edges]]
from = "T"
to = "R1"
"""


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (("run", "{file}"), ("{file}", "followers[R1].pose")),
        (("run", "enclosing", "--set", "dt=-1"), ("--set dt=-1: dt: must be positive",)),
        (("run", "enclosing", "--set", "controller.kappa=abc"), ("--set controller.kappa=abc: controller.kappa",)),
        (("run", "enclosing", "--set", "followers.R9.pose=[0,0,0]"), ("enclosing", "followers.R9.pose")),
        (("run", "enclosing", "--set", "colour=red"), ("--set colour=red: colour: unknown key",)),
        (("run", "no-such-scenario"), ("no-such-scenario",)),
        (("run", "enclosing", "--set", "edges.0.weight=-1"), ("T1", "R1")),
        (("run", "rendezvous", "--set", "edges.0.from=R4"), ("Assumption 1", "G")),
    ],
)
def test_bad_scenario_exits_2_with_one_line_and_writes_nothing(
    argv: Sequence[str], names: Sequence[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD_FILE)
    out = tmp_path / "out"
    args = [a.format(file=bad) for a in argv]
    code, stdout, stderr = cli(capsys, *args, "--out", str(out))
    assert code == 2
    assert stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("corral: error: ")
    for n in names:
        assert n.format(file=bad) in lines[0]
    assert not out.exists()


def test_bad_scenario_leaves_existing_out_untouched(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    code, _, _ = cli(capsys, "run", "enclosing", "--set", "duration=-3", "--out", str(out))
    assert code == 2
    assert listing(out) == {"keep.txt"}


# ----------------------------------------------------------------------------- divergence


@pytest.mark.slow
def test_diverging_run_exits_1_names_time_and_robot_and_writes_partial(tmp_path: Path) -> None:
    out = tmp_path / "div"
    p = subprocess.run(
        corral_cmd(
            "run", "enclosing", *OVERFLOW, "--set", "controller.c=1e200", "--set", "duration=5", "--out", str(out)
        ),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 1, p.stderr
    errs = error_lines(p.stderr)
    assert len(errs) == 1, p.stderr
    assert "t = " in errs[0] and "robot R" in errs[0] and str(out) in errs[0]
    assert {"scenario.toml", "run.npz", "summary.json", "run.mcap"} <= listing(out)
    assert not any(n.endswith(".tmp") for n in listing(out))
    s = summary(out)
    assert s["partial"] is True and s["status"] == "diverged"
    assert "robot R" in s["error"]
    a = arrays(out)
    assert 1 <= len(a["t"]) < 101
    assert "DIVERGED" in p.stdout
    # what was written is what was computed: the same run in-process
    res = simulate(
        assemble(
            load(
                "enclosing",
                ["dynamics=double-integrator", "divergence.growth=1e308", "controller.c=1e200", "duration=5"],
            )
        )
    )
    assert res.status == "diverged" and s["error"] == res.error
    assert set(a) == set(res.arrays)
    for k in res.arrays:
        assert np.array_equal(a[k], res.arrays[k], equal_nan=True), k


@pytest.mark.slow
def test_diverging_run_slow_loop_huge_gain(tmp_path: Path) -> None:
    """A huge gain with a slow control loop blows up over several updates."""
    out = tmp_path / "div2"
    p = subprocess.run(
        corral_cmd(
            "run",
            "cluster",
            "--set",
            "controller.c=1e5",
            "--set",
            "control_rate=10",
            "--set",
            "duration=20",
            "--out",
            str(out),
            "--quiet",
        ),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 1, p.stderr
    assert p.stdout == ""
    (line,) = error_lines(p.stderr)
    assert "t = " in line and "robot R" in line
    s = summary(out)
    assert s["partial"] is True and s["status"] == "diverged"
    assert 0 < s["steps"] < 2000
    assert len(arrays(out)["t"]) >= 1


# ----------------------------------------------------------------------------- Ctrl-C


@pytest.fixture
def child() -> Iterator[list[subprocess.Popen[str]]]:
    """Processes started by a test; killed and reaped whatever happens."""
    procs: list[subprocess.Popen[str]] = []
    try:
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=30)


def _start_long_run(out: Path, procs: list[subprocess.Popen[str]]) -> subprocess.Popen[str]:
    p = subprocess.Popen(
        corral_cmd("run", "enclosing", "--set", "duration=100000", "--out", str(out)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    procs.append(p)
    assert p.stderr is not None
    line = p.stderr.readline()
    if line.startswith("corral: about "):  # the estimate of a long run comes first
        line = p.stderr.readline()
    assert line.startswith("corral: simulating enclosing"), line
    return p


def _check_interrupted(p: subprocess.Popen[str], out: Path) -> None:
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 130, stderr
    s = summary(out)
    assert s["partial"] is True
    assert s["status"] == "interrupted"
    a = arrays(out)
    assert len(a["t"]) == 0 or a["t"][0] == 0.0  # nothing may be computed yet
    assert len(a["t"]) == len(a["x"]) == len(a["u"]) == len(a["xi"]) == len(a["pose"])
    assert s["steps"] < 10_000_000
    assert (out / "scenario.toml").exists()
    assert not any(n.endswith(".tmp") for n in listing(out))
    if len(a["t"]) > 1:  # the samples written are those of the trajectory, up to the stop
        T = float(a["t"][-1])
        res = simulate(assemble(load("enclosing", [f"duration={T!r}"])))
        assert len(res.t) == len(a["t"])
        for k in ("t", "x", "xi", "pose"):
            assert np.array_equal(a[k], getattr(res, k)), k
        # u is the input held at each sample; the complete run computes none at its final step
        assert np.array_equal(a["u"][:-1], res.u[:-1])


@pytest.mark.slow
def test_ctrl_c_right_after_start_writes_partial_results(tmp_path: Path, child: list[subprocess.Popen[str]]) -> None:
    """SIGINT as soon as the run announces itself."""
    out = tmp_path / "int"
    p = _start_long_run(out, child)
    p.send_signal(signal.SIGINT)
    _check_interrupted(p, out)


@pytest.mark.slow
def test_ctrl_c_during_the_loop_writes_partial_results(tmp_path: Path, child: list[subprocess.Popen[str]]) -> None:
    """SIGINT once the loop has been running a while.  The start line is printed
    from inside the loop, so after reading it any pause lets a few steps run (5000
    steps take about a second; 5 are needed); the pause is a delay, not a measurement."""
    out = tmp_path / "int2"
    p = _start_long_run(out, child)
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    _check_interrupted(p, out)
    assert len(arrays(out)["t"]) > 1
    assert {"trajectories.png", "error.png"} <= listing(out)


def test_interrupt_before_first_sample_still_writes_partial(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C in the first control call: still exit 130 with a partial summary, the
    start logged (the state the run stopped at)."""
    real = corral.sim.engine.simulate

    def interrupted(pb: Any, **kw: Any) -> Any:
        def ctrl(obs: Any) -> Any:
            raise KeyboardInterrupt

        return real(pb, controller=ctrl, **{k: v for k, v in kw.items() if k != "controller"})

    monkeypatch.setattr(corral.sim.engine, "simulate", interrupted)
    out = tmp_path / "early"
    code, _, stderr = cli(capsys, "run", "formation", "--out", str(out))
    assert code == 130, stderr
    s = summary(out)
    assert s["partial"] is True and s["status"] == "interrupted"
    assert arrays(out)["t"].tolist() == [0.0] and s["simulated_time"] == 0.0


#: A run that overflows: no speed limits (a limited unicycle stays finite) and no growth test first.
OVERFLOW = ("--set", "dynamics=double-integrator", "--set", "divergence.growth=1e308")


# ----------------------------------------------------------------------------- atomic writes


class Boom(Exception):
    pass


def test_atomic_open_leaves_no_file_when_the_body_raises(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "f.bin"
    with pytest.raises(Boom), io.atomic_open(target) as fh:
        fh.write(b"half")
        raise Boom
    assert not target.exists()
    assert listing(target.parent) == set()


def test_atomic_open_keeps_the_old_file_when_the_body_raises(tmp_path: Path) -> None:
    target = tmp_path / "f.txt"
    target.write_text("old")
    with pytest.raises(Boom), io.atomic_open(target, "w") as fh:
        fh.write("new, half written")
        raise Boom
    assert target.read_text() == "old"
    assert listing(tmp_path) == {"f.txt"}


def test_atomic_writers_replace_and_leave_no_temporaries(tmp_path: Path) -> None:
    io.write_npz(tmp_path / "a.npz", t=np.arange(3.0))
    io.write_json(tmp_path / "s.json", {"x": 1.5})
    io.write_text(tmp_path / "s.toml", "a = 1\n")
    io.write_npz(tmp_path / "a.npz", t=np.arange(4.0))
    assert listing(tmp_path) == {"a.npz", "s.json", "s.toml"}
    with np.load(tmp_path / "a.npz") as z:
        assert np.array_equal(z["t"], np.arange(4.0))
    assert json.loads((tmp_path / "s.json").read_text()) == {"x": 1.5}


def test_failed_npz_write_keeps_previous_results(tmp_path: Path) -> None:
    io.write_npz(tmp_path / "run.npz", t=np.arange(3.0))

    def broken(fh: Any) -> None:
        fh.write(b"PK\x03\x04 partial zip")
        raise Boom

    with pytest.raises(Boom):
        io.write_with(tmp_path / "run.npz", broken)
    with np.load(tmp_path / "run.npz") as z:
        assert np.array_equal(z["t"], np.arange(3.0))
    assert listing(tmp_path) == {"run.npz"}


def test_deferred_interrupt_holds_sigint_until_the_block_ends() -> None:
    """A SIGINT inside the block is recorded, not raised; the old handler returns
    after, and the held signal is delivered to it then."""
    import os
    import signal

    from corral import io

    before = signal.getsignal(signal.SIGINT)
    reached = False
    with pytest.raises(KeyboardInterrupt), io.deferred_interrupt() as got:  # raised when the block ends
        os.kill(os.getpid(), signal.SIGINT)
        reached = True  # no KeyboardInterrupt was raised at the kill
    assert reached and got == [True]
    assert signal.getsignal(signal.SIGINT) is before
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)  # the default handler again: raises at once


def test_run_refuses_what_check_refuses_unless_forced(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """At 10 Hz no automatic c is both proven and sampled-stable on enclosing: check
    exits 2, so run does too (writing nothing) and says --force; forced, it runs and
    summary.json records it."""
    args = ["enclosing", "--set", "control_rate=10", "--set", "duration=2"]
    out = tmp_path / "refused"
    assert main(["run", *args, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "controller.c" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())
    code = main(["run", *args, "--out", str(out), "--quiet", "--force"])
    assert code in (0, 1)  # forced: it runs, whatever the outcome
    s = summary(out)
    assert s["forced"] is True
    assert any(w.startswith("run with --force although check refuses it") for w in s["warnings"])
    assert main(["run", "enclosing", "--set", "duration=2", "--out", str(tmp_path / "ok"), "--quiet"]) == 0
    assert summary(tmp_path / "ok")["forced"] is False
