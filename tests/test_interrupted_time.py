"""An interrupted run logs the state it stopped at (issue 18, class 8).

Its last logged sample's t, the summary's ``simulated_time``, ``steps * dt`` and
the "interrupted at t = ..." message agree, in both engines, and that last
sample's state is the state of an uninterrupted run of exactly that duration
(the independent oracle) -- wherever the stop falls against ``log_every``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import corral
import corral.runs
from corral.sim import compiled
from corral.sim.control import LogBlock, RunControl

SRC = str(Path(__file__).resolve().parents[1] / "src")


def stopped_run(name: str, engine: str, blocks: int, log_every: int, *extra: str) -> tuple[corral.Result, list[str]]:
    """A run a sink stops at its ``blocks``-th block (an arbitrary step, chunks of 37 robot-steps)."""
    over = ["duration=3", f"log_every={log_every}", *extra]
    pb = corral.assemble(corral.load(name, over))
    seen: list[int] = []

    def sink(block: LogBlock) -> None:
        seen.append(block.size)
        if len(seen) >= blocks:
            control.request_stop()

    control = RunControl(on_block=sink)
    return corral.simulate(pb, engine=engine, control=control), over


@pytest.mark.parametrize("engine", ["reference", "compiled"])
@pytest.mark.parametrize(
    ("name", "blocks", "log_every"), [("rendezvous", 3, 7), ("obstacles", 2, 4), ("formation", 3, 3)]
)
def test_the_last_logged_sample_is_the_state_it_stopped_at(
    engine: str, name: str, blocks: int, log_every: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(compiled, "CHUNK_WORK", 37)  # chunks that end between logged steps
    res, over = stopped_run(name, engine, blocks, log_every)
    assert res.status == "interrupted" and res.engine == engine
    s = res.summary()
    dt = res.scenario.dt
    k = s["steps"]
    assert 0 < k < res.scenario.steps
    assert float(res.t[-1]) == s["simulated_time"] == k * dt
    assert res.error == f"interrupted at t = {k * dt:.6g} s"
    # an uninterrupted run of exactly that duration ends in the same state
    ref = corral.simulate(corral.assemble(corral.load(name, [*over, f"duration={k * dt!r}"])), engine=engine)
    assert ref.status == "complete" and float(ref.t[-1]) == k * dt
    np.testing.assert_array_equal(res.x[-1], ref.x[-1])
    np.testing.assert_array_equal(res.xi[-1], ref.xi[-1])
    np.testing.assert_array_equal(res.u[-1], ref.u[-1])  # the input held at that step
    n = min(len(res.t), len(ref.t)) - 1  # the earlier samples are the same steps'
    np.testing.assert_array_equal(res.t[:n], ref.t[:n])
    np.testing.assert_array_equal(res.x[:n], ref.x[:n])


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_a_completed_run_logs_its_final_time_whatever_log_every(engine: str) -> None:
    """300 steps logged every 7th: the final step 300 is logged too."""
    res = corral.simulate(corral.assemble(corral.load("rendezvous", ["duration=3", "log_every=7"])), engine=engine)
    assert res.status == "complete"
    assert res.t.tolist()[-2:] == [pytest.approx(2.94), 3.0] and res.summary()["simulated_time"] == 3.0


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signalled_corral_run_logs_its_final_time(sig: signal.Signals, tmp_path: Path) -> None:
    """The issue's report: ``steps`` and "interrupted at t" agree with ``simulated_time``
    and the last logged t (log_every 1000 of 1e7 steps)."""
    out = tmp_path / "o"
    cmd = [sys.executable, "-c", "import sys; from corral.cli import main; sys.argv[0] = 'corral'; sys.exit(main())"]
    p = subprocess.Popen(
        [*cmd, "run", "rendezvous", "--set", "duration=100000", "--set", "log_every=1000", "--out", str(out)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "PYTHONPATH": SRC, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert p.stderr is not None
        line = ""
        for _ in range(5):
            line = p.stderr.readline()
            if line.startswith("corral: simulating") or not line:
                break
        assert line.startswith("corral: simulating"), line
        p.send_signal(sig)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == (130 if sig == signal.SIGINT else 143), err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["engine"] == "compiled"  # the compiled loop sees the signal
    assert s["steps"] < 10_000_000
    t = corral.runs.load(out).t
    dt = 0.01
    assert float(t[-1]) == s["simulated_time"] == s["steps"] * dt
    assert f"at t = {s['steps'] * dt:.6g} s" in s["error"]
