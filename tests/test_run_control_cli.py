"""One run control (issue 14, item 2): a run or a sweep is stopped through
:class:`corral.sim.control.RunControl`, never by an exception corral raises from a
signal handler or a callback.  The command line's handler only records the
signal and asks the control to stop; a sweep's batches are stopped through
theirs.  The end-to-end signal guarantees (exit codes, messages, whole results)
are in ``tests/test_hardening.py`` and ``tests/test_run_cli.py``; these are the
pieces, in process."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import corral.sim.engine
from corral import sweep
from corral.cli import _Interrupted, _Signals, main
from corral.sim.control import RunControl

SHORT = ["duration=1", "randomize.pose=[0.05,0.05,0.5]"]


def test_the_handler_raises_nothing_and_what_a_signal_does_follows_the_phase() -> None:
    signals = _Signals()
    signals.control = RunControl()
    signals._handle(signal.SIGINT, None)  # before the loop: recorded, the command stops at its next check
    assert signals.received == [signal.SIGINT] and signals.control.should_stop()
    with pytest.raises(_Interrupted):
        signals.check()

    signals = _Signals()
    signals.control = RunControl()
    signals.start()
    signals.check()  # no signal: nothing to do
    signals._handle(signal.SIGTERM, None)  # while the loop runs: it is asked to stop
    assert signals.control.should_stop()
    signals.check()  # what it computed is kept: no _Interrupted
    assert signals.code == 143 and signals.what == "terminated (SIGTERM)"

    signals = _Signals()
    signals.control = RunControl()
    signals.start()
    signals.finish()
    signals._handle(signal.SIGINT, None)  # after it: only recorded
    assert signals.received == [signal.SIGINT] and not signals.control.should_stop()
    signals.check()


def test_a_signal_during_the_probe_stops_it_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The time-estimate probe runs under the command's run control: a SIGINT there
    stops it at its next poll (it does not run to its end), and the run never starts."""
    real = corral.sim.engine.simulate
    probes: list[str] = []

    def simulate(pb: Any, **kw: Any) -> Any:
        if "progress" in kw:
            raise AssertionError("the run started although a signal came during the probe")
        os.kill(os.getpid(), signal.SIGINT)
        res = real(pb, **kw)
        probes.append(res.status)
        return res

    monkeypatch.setattr(corral.sim.engine, "simulate", simulate)
    out = tmp_path / "o"
    code = main(["run", "rendezvous", "--set", "duration=1e6", "--set", "log_every=1000", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 130 and err == "corral: error: interrupted; nothing was written\n"
    assert probes == ["interrupted"]
    assert not out.exists()


def test_a_signal_before_the_loop_starts_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A SIGINT after the engine was called but before its loop started (while it
    compiles, say): the loop stops at once and nothing is kept, as before it was called."""
    real = corral.sim.engine.simulate
    statuses: list[str] = []

    def simulate(pb: Any, **kw: Any) -> Any:
        os.kill(os.getpid(), signal.SIGINT)
        res = real(pb, **kw)
        statuses.append(res.status)
        return res

    monkeypatch.setattr(corral.sim.engine, "simulate", simulate)
    out = tmp_path / "o"
    code = main(["run", "formation", "--set", "duration=2", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 130 and err == "corral: error: interrupted; nothing was written\n"  # no start line either
    assert statuses == ["interrupted"]
    assert not out.exists()


@pytest.fixture
def no_sweep_threads() -> Iterator[None]:
    yield
    assert not [t for t in threading.enumerate() if t.name.startswith("corral-sweep")]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_stop_request_ends_a_sweep_with_the_finished_rows(workers: int, no_sweep_threads: None) -> None:
    """A stop requested once a batch is done (in this process, or on threads):
    SweepInterrupted with the runs that finished, each complete and equal to its run
    in a full sweep; the rest never ran to their end."""
    p = sweep.plan("formation", [], 6, SHORT)
    control = RunControl()

    def progress(done: int, total: int) -> None:
        if done:
            control.request_stop()

    with pytest.raises(sweep.SweepInterrupted) as e:
        sweep.run(p, workers=workers, batch=1, progress=progress, control=control)
    rows = e.value.rows
    assert 1 <= len(rows) < 6 and all(r["status"] == "complete" for r in rows)
    full = {r["run"]: r for r in sweep.run(p, workers=1)}
    for r in rows:
        assert {k: v for k, v in r.items() if k != "wall_time_s"} == {
            k: v for k, v in full[r["run"]].items() if k != "wall_time_s"
        }


def test_a_stop_inside_a_batch_keeps_none_of_its_runs() -> None:
    """Stopped while its only batch runs, a sweep has no finished run (the batch's
    copies were interrupted, not finished)."""
    p = sweep.plan("formation", [], 2, SHORT)
    polls = [0]

    def should_stop() -> bool:
        polls[0] += 1
        return polls[0] > 1  # not before the batch: inside it, at the engine's first poll

    with pytest.raises(sweep.SweepInterrupted) as e:
        sweep.run(p, workers=1, control=RunControl(should_stop=should_stop))
    assert e.value.rows == []


def test_a_worker_process_stops_its_batch_on_its_own_signal() -> None:
    """In a worker process of a sweep's pool (Ctrl-C reaches the whole process
    group) a SIGINT or SIGTERM stops the batch through its run control, raising
    nothing.  Run here, as the pool's initializer would set the process up."""
    p = sweep.plan("formation", [], 2, SHORT)
    (task,) = sweep.tasks(p, 2)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        sweep._worker_init()
        assert [r["status"] for r in sweep.run_task(task)] == ["complete"] * 2
        os.kill(os.getpid(), signal.SIGTERM)  # recorded, not raised
        rows = sweep.run_task(task)
    finally:
        sweep._signalled = None
        for s, handler in before.items():
            signal.signal(s, handler)
    assert [r["status"] for r in rows] == ["interrupted"] * 2 and all(r["steps"] == 0 for r in rows)
