"""Limits are checked before the work they limit; long work is announced first (issue 18, class 5).

The order is shown by peak memory, not by a clock: each refusal runs ``corral``
in a fresh subprocess that reports its own peak RSS (``VmHWM``), which stays
far below what the refused work would allocate (a dense 12000 x 12000 float
matrix is 1.15 GB).  The subprocess timeouts are only hang guards.  The log-size
guard's estimate (:func:`corral.scenario.log_bytes`) is compared with the
``nbytes`` of a real run's logs, and the run probe with what it was asked to
simulate.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import tomli_w

import corral
import corral.cli
import corral.design
import corral.scenario
import corral.sim.engine
from corral import assemble
from corral.cli import main
from corral.scenario import MAX_LOG_BYTES, SUBGROUP_MAX, load, log_bytes, read_raw, resolve
from corral.scenario.sections import log_samples

#: A peak RSS above this means the refused work was (at least partly) done: a dense
#: 12000 x 12000 matrix alone is 1.15 GB; python, numpy, scipy and corral take ~100 MB.
PEAK_BOUND_MB = 400
#: What the subprocess runs: ``corral.cli.main(argv)``, then its exit code and peak RSS into a file.
#: The peak is the process's own ``VmHWM`` (its memory map's high-water mark, new at
#: exec), not ``ru_maxrss``, which Linux keeps across ``execve``: a child of a large
#: pytest worker would report the worker's size.
WRAPPER = """
import json, sys
from corral.cli import main
code = main(sys.argv[2:])
with open("/proc/self/status") as fh:
    peak = next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:"))
with open(sys.argv[1], "w") as fh:
    json.dump({"code": code, "peak_kb": peak}, fh)
"""
SRC = str(Path(corral.__file__).resolve().parent.parent)


def corral_peak(tmp_path: Path, *argv: str) -> tuple[int, str, float]:
    """``corral ARGV`` in a fresh process: its exit code, stderr and peak RSS (MB)."""
    report = tmp_path / "peak.json"
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run(
        [sys.executable, "-c", WRAPPER, str(report), *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,  # a hang guard, not a measurement
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr  # the wrapper itself ended normally
    got = json.loads(report.read_text())
    return int(got["code"]), proc.stderr, got["peak_kb"] / 1024


def one_error(err: str) -> str:
    """The single line on stderr, which must be a corral error."""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("corral: error: "), err
    return lines[0]


def one_subgroup_file(tmp_path: Path, n: int) -> Path:
    """A scenario listing ``n`` followers in one subgroup (no [swarm]: the lists as a user writes them)."""
    data = {
        "name": "big",
        "duration": 1.0,
        "dt": 0.01,
        "dynamics": "double-integrator",
        "controller": {"c": 1.0, "mu": 0.1, "kappa": 0.1},
        "targets": [{"id": "T", "position": [0.0, 0.0]}],
        "subgroups": [{"id": "G", "targets": ["T"]}],
        "followers": [{"id": f"R{i}", "subgroup": "G", "pose": [0.01 * i, 0.0, 0.0]} for i in range(n)],
        "edges": [{"from": "T", "to": "R0"}] + [{"from": f"R{i}", "to": f"R{i + 1}"} for i in range(n - 1)],
    }
    path = tmp_path / "big.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def many_boxes_file(tmp_path: Path, n_boxes: int, duration: float) -> Path:
    """``transport`` with ``n_boxes`` small boxes on a grid of a larger arena, run for ``duration``."""
    data = read_raw(resolve("transport"))
    cols = 30
    data["world"]["size"] = [9.0, 1.0 + 0.2 * math.ceil(n_boxes / cols)]
    extra = [
        {
            "id": f"X{k}",
            "size": [0.05, 0.05],
            "position": [2.2 + 0.2 * (k % cols), 0.2 + 0.2 * (k // cols)],
            "mass": 0.05,
            "friction": 0.3,
            "goal": [2.2 + 0.2 * (k % cols), 0.2 + 0.2 * (k // cols)],
        }
        for k in range(n_boxes - len(data["boxes"]))
    ]
    data["boxes"] = data["boxes"] + extra
    data["duration"] = duration
    path = tmp_path / "boxes.toml"
    path.write_text(tomli_w.dumps(data))
    return path


# ----------------------------------------------------------------------------- the subgroup limit


def test_the_scenario_limit_is_the_designs() -> None:
    """The reader's limit (scenario imports no maths) is the one the design enforces."""
    assert SUBGROUP_MAX == corral.design.BLOCK_MAX


def test_a_swarm_subgroup_over_the_limit_is_refused_before_anything_large(tmp_path: Path) -> None:
    """12000 followers in one subgroup: refused in one line naming swarm.size, at a small peak RSS
    (it took 92 s and 3.5 GB before: the graph's dense block was built first)."""
    code, err, peak = corral_peak(tmp_path, "check", "swarm", "--set", "swarm.subgroups=1", "--set", "swarm.size=12000")
    line = one_error(err)
    assert code == 2 and "swarm.size: 12000 followers in a subgroup; at most 4000 per subgroup" in line, err
    assert peak < PEAK_BOUND_MB, f"{peak:.0f} MB"


@pytest.mark.slow
@pytest.mark.parametrize(
    ("sets", "words"),
    [
        (["swarm.subgroups=1", "swarm.size=100000"], "swarm.size: 100000 followers in a subgroup"),
        (["swarm.subgroups=3", "swarm.size=4001"], "swarm.size: 4001 followers in a subgroup"),
        (["swarm.subgroups=2000", "swarm.size=1000"], "swarm.subgroups: 2000 subgroups of 1000 make 2000000"),
    ],
)
def test_other_swarm_sizes_over_a_limit_are_refused_before_anything_large(
    tmp_path: Path, sets: list[str], words: str
) -> None:
    argv = [a for s in sets for a in ("--set", s)]
    code, err, peak = corral_peak(tmp_path, "check", "swarm", *argv)
    assert code == 2 and words in one_error(err), err
    assert peak < PEAK_BOUND_MB, f"{peak:.0f} MB"


@pytest.mark.slow
def test_a_listed_subgroup_over_the_limit_is_refused_when_read(tmp_path: Path) -> None:
    """The same limit for a file that lists its followers (run and check alike)."""
    path = one_subgroup_file(tmp_path, SUBGROUP_MAX + 1)
    for cmd in (["check"], ["run", "--out", str(tmp_path / "o")]):
        code, err, peak = corral_peak(tmp_path, *cmd, str(path))
        line = one_error(err)
        assert code == 2 and "].id: subgroup 'G' has" in line, err
        assert f"subgroup 'G' has {SUBGROUP_MAX + 1} followers; at most {SUBGROUP_MAX} per subgroup" in line
        assert peak < PEAK_BOUND_MB, f"{peak:.0f} MB"
    assert not (tmp_path / "o").exists()


def test_a_listed_subgroup_at_the_limit_is_read(tmp_path: Path) -> None:
    """At the limit the file is read (the limit is not off by one)."""
    sc = load(str(one_subgroup_file(tmp_path, SUBGROUP_MAX)))
    assert len(sc.followers) == SUBGROUP_MAX


def test_a_large_check_is_announced_on_stderr_with_its_stages(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A check estimated long says so first (the size, an estimate) and after each stage, on stderr only."""
    monkeypatch.setattr(corral.cli, "LONG_CHECK_S", 0.0)  # any check is "long"
    code = main(["check", "swarm", "--json"])
    out, err = capsys.readouterr()
    json.loads(out)  # stdout stays JSON
    lines = err.splitlines()
    assert code in (0, 2) and len(lines) == 3, err
    assert lines[0].startswith("corral: generating a swarm of 300 followers: about 0 s and 0.0013 GB to read"), err
    second = r"corral: checking 300 followers, 10 in the largest subgroup: about \d+ s with a core to itself.*"
    assert re.fullmatch(second, lines[1]), err
    assert re.fullmatch(r"corral: check: the network and the design took \d+ s; now the report", lines[2])
    monkeypatch.setattr(corral.cli, "LONG_CHECK_S", 5.0)
    main(["check", "rendezvous"])
    assert capsys.readouterr().err == ""  # a quick check says nothing


def test_the_check_estimate_grows_as_the_cube_of_the_largest_subgroup() -> None:
    small = load("swarm", ["swarm.subgroups=1", "swarm.size=100"])
    assert corral.cli._check_estimate(small) is None
    for n, words in ((2000, "about 16 s"), (4000, "about 2 min")):
        sc = dataclasses.replace(small, followers=small.followers * (n // 100))  # only the counts matter
        line = corral.cli._check_estimate(sc)
        assert line is not None and line.startswith(f"checking {n} followers, {n} in the largest subgroup: {words}")
    many = load("swarm", ["swarm.subgroups=1000", "swarm.size=10"])  # 10^4 followers: quick
    assert corral.cli._check_estimate(many) is None
    line = corral.cli._check_estimate(dataclasses.replace(many, followers=many.followers * 40))
    assert line is not None and line.startswith("checking 400000 followers, 400 in the largest subgroup: about 20 s")


def test_a_large_swarm_is_announced_before_it_is_generated() -> None:
    """10^6 generated followers take tens of seconds and gigabytes to read: said before the read starts,
    from the file and its overrides alone (a bad override is left to the read itself)."""
    line = corral.cli._swarm_estimate("swarm", ["swarm.subgroups=250", "swarm.size=4000"])
    assert line == "generating a swarm of 1000000 followers: about 45 s and 4.3 GB to read before it is checked"
    assert corral.cli._swarm_estimate("swarm", []) is None
    assert corral.cli._swarm_estimate("swarm", ["swarm.size=x"]) is None
    assert corral.cli._swarm_estimate("swarm", ["swarm.subgroups=2000", "swarm.size=1000"]) is None  # refused
    assert corral.cli._swarm_estimate("swarm", ["swarm.subgroups=30", "swarm.size=5000"]) is None  # refused
    assert corral.cli._swarm_estimate("rendezvous", []) is None


# ----------------------------------------------------------------------------- world sub-steps


@pytest.mark.parametrize(
    ("substep", "words"),
    [
        ("1e-9", "splits each plant step (dt = 0.01 s) into 1e+07 rigid-body sub-steps"),
        ("1e-7", "splits each plant step (dt = 0.01 s) into 1e+05 rigid-body sub-steps"),
    ],
)
def test_a_tiny_world_substep_is_refused_in_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, substep: str, words: str
) -> None:
    """``check`` said ok and ``run`` made 0 steps in 57 s; now both refuse it at once, naming world.substep."""
    for cmd in (["check"], ["run", "--out", str(tmp_path / "o")]):
        code = main([*cmd, "transport", "--set", f"world.substep={substep}"])
        line = one_error(capsys.readouterr().err)
        assert code == 2 and "world.substep:" in line and words in line and "raise substep" in line, line
    assert not (tmp_path / "o").exists()


def test_the_run_substeps_are_bounded_too(capsys: pytest.CaptureFixture[str]) -> None:
    """1e3 sub-steps a step are allowed, but not over 1e8 sub-steps in the run."""
    code = main(["check", "transport", "--set", "world.substep=1e-5", "--set", "duration=2e3"])
    line = one_error(capsys.readouterr().err)
    assert code == 2 and "world.substep:" in line and "2e+08 over the run" in line, line


def test_a_tiny_world_substep_exits_promptly_in_a_subprocess(tmp_path: Path) -> None:
    """The order as a user sees it: the refusal before any simulation (the timeout is a hang guard)."""
    code, err, peak = corral_peak(tmp_path, "run", "transport", "--set", "world.substep=1e-9", "--out", "o")
    assert code == 2 and "world.substep:" in one_error(err)
    assert not (tmp_path / "o").exists() and peak < PEAK_BOUND_MB


# ----------------------------------------------------------------------------- the run probe


@dataclasses.dataclass(frozen=True)
class _Pb:
    scenario: Any


@dataclasses.dataclass
class _Res:
    steps: int
    wall_time_s: float
    status: str = "complete"


def probes_of(sc: Any, per_step_s: float) -> tuple[list[int], float | None]:
    """What :func:`corral.cli._estimate` asks to simulate when a plant step takes ``per_step_s``."""
    asked: list[int] = []

    def simulate(pb: Any, **kw: Any) -> _Res:
        asked.append(pb.scenario.steps)
        return _Res(pb.scenario.steps, pb.scenario.steps * per_step_s)

    return asked, corral.cli._estimate(_Pb(sc), simulate)  # type: ignore[arg-type]


def test_a_run_of_few_heavy_steps_is_probed_from_one_step() -> None:
    """Transport at substep 1e-6 is 6000 steps (under the 50 000 that used to be probed), each of
    1e4 sub-steps: it is probed, the first probe one step long (bounded by its work)."""
    sc = load("transport", ["world.substep=1e-6"])
    asked, est = probes_of(sc, 2.0)
    assert asked == [1] and est == pytest.approx(2.0 * sc.steps)
    asked, est = probes_of(load("transport"), 1e-3)  # the default: too little work to probe
    assert asked == [] and est is None


def test_a_run_of_many_robots_is_probed_whatever_its_steps() -> None:
    """10^4 followers for 3000 steps: probed, from one control period (4 x longer until one takes
    PROBE_SECONDS)."""
    sc = load("swarm", ["swarm.subgroups=1000", "swarm.size=10", "log_every=100"])
    assert sc.steps < corral.cli.PROBE_FROM_STEPS and sc.hold == 2
    asked, est = probes_of(sc, 1e-3)
    assert asked == [2 * 4**k for k in range(len(asked))]
    assert asked[-1] * 1e-3 >= corral.cli.PROBE_SECONDS and est == pytest.approx(1e-3 * sc.steps)


def test_a_small_run_keeps_its_probes_of_400_steps() -> None:
    """A long run of a few robots is probed as before (400 steps, then 4 x longer)."""
    sc = load("rendezvous", ["duration=1e4", "log_every=100"])
    asked, _ = probes_of(sc, 1e-5)
    assert asked[:2] == [400, 1600]


def test_a_long_world_run_is_announced_from_its_probe(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The announcement line names the sub-steps; the run itself is stopped at once.  The default
    transport (1 sub-step a step) has no such warning (the snapshot of the built-ins is unchanged)."""
    real = corral.sim.engine.simulate
    probes: list[int] = []

    def simulate(pb: Any, **kw: Any) -> Any:
        if "progress" not in kw:  # a probe
            probes.append(pb.scenario.steps)
            return _Res(pb.scenario.steps, 1.0 * pb.scenario.steps)
        kw["control"].request_stop()
        return real(pb, **kw)

    monkeypatch.setattr(corral.sim.engine, "simulate", simulate)
    code = main(["run", "transport", "--set", "world.substep=1e-5", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert probes == [1], probes
    warned, about = err.splitlines()[:2]  # check's warning (a check says it too), then the estimate
    assert warned == (
        "corral: warning: world.substep = 1e-05 s makes 1000 rigid-body sub-steps a control step (6e+06 over the "
        "run): the run is about 1000 times slower than at substep = dt"
    )
    assert about == (
        "corral: about 100 min for 6000 steps of 1000 rigid-body sub-steps each; Ctrl-C keeps what was computed"
    )
    assert code != 0


# ----------------------------------------------------------------------------- the log-size guard


@pytest.mark.parametrize(
    ("name", "sets"),
    [
        ("enclosing", []),
        ("transport", []),  # boxes, contact_force, contact_force_peak
        ("obstacles", ["safety.method=cbf"]),  # u_nominal, filter_active, infeasible
        ("swarm", ["swarm.subgroups=2", "swarm.size=5"]),
        ("rendezvous", ["dynamics=double-integrator"]),  # no pose
    ],
)
def test_the_log_estimate_is_the_logs_of_a_real_run(name: str, sets: list[str]) -> None:
    """:func:`log_bytes` equals the nbytes of every array a short run logs (both engines' channels)."""
    sc = load(name, [*sets, "duration=0.3", "log_every=4"])
    res = corral.sim.engine.simulate(assemble(sc))
    real = sum(a.nbytes for a in res.arrays.values())
    assert log_bytes(sc) == real, sorted(res.arrays)
    assert len(res.t) == log_samples(sc)


def test_many_boxes_count_in_the_log_guard(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """600 boxes for 4000 s at log_every = 1: 6 GB of logs (the old guard counted 0.35 GB), refused
    in one line naming log_every; 400 s is read."""
    ok = load(str(many_boxes_file(tmp_path, 600, 400.0)))
    assert len(ok.boxes) == 600 and log_bytes(ok) < MAX_LOG_BYTES
    boxes = 8 * log_samples(ok) * (3 * 600 + 2 * 6)  # boxes, contact_force and contact_force_peak
    assert log_bytes(ok) > 10 * (log_bytes(ok) - boxes)  # the boxes are most of it
    code = main(["check", str(many_boxes_file(tmp_path, 600, 4000.0))])
    line = one_error(capsys.readouterr().err)
    assert code == 2 and "log_every: 1 keeps 400001 samples of every channel" in line and "raise log_every" in line


@pytest.mark.slow
def test_the_log_guard_refuses_before_any_large_allocation(tmp_path: Path) -> None:
    code, err, peak = corral_peak(tmp_path, "run", str(many_boxes_file(tmp_path, 600, 4000.0)), "--out", "o")
    assert code == 2 and "log_every:" in one_error(err)
    assert peak < PEAK_BOUND_MB, f"{peak:.0f} MB"
