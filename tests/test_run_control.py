"""One run control for both engines (issue 14, item 2): a stop asked through
:class:`~corral.sim.control.RunControl` ends every running copy as "interrupted"
with what was computed, and the log blocks handed to a sink add up to exactly the
final arrays (in memory and written to files as they come).  Nothing here times
anything."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from corral.problem import Problem, assemble
from corral.scenario import load
from corral.sim import compiled
from corral.sim.control import LogBlock, RunControl
from corral.sim.engine import Copies, build_loop, run_loop, simulate, simulate_batch


def problem(name: str, *overrides: str) -> Problem:
    return assemble(load(name, list(overrides)))


def run(engine: str, pb: Problem, pose0: np.ndarray, control: RunControl | None = None) -> Copies:
    loop = build_loop(pb)
    if engine == "compiled":
        return compiled.run_compiled(pb, pose0, loop=loop, control=control)
    return run_loop(loop, pose0, control=control)


def stop_at_poll(n: int) -> Callable[[], bool]:
    """A should_stop that says yes from its n-th call (0-based) on."""
    calls = itertools.count()
    return lambda: next(calls) >= n


def diverging_batch() -> tuple[Problem, np.ndarray]:
    """Three copies of a short run, copy 1 overflowing at once."""
    pb = problem("enclosing", "duration=2", "dynamics=double-integrator", "divergence.growth=1e300", "log_every=3")
    pose0 = np.stack([pb.pose0, pb.pose0 + 0.05, pb.pose0 - 0.03])
    pose0[1, 2, :2] = 1e308
    return pb, pose0


class Concatenate:
    """A sink that keeps a copy of every block's samples, per copy and channel."""

    def __init__(self, batch: int) -> None:
        self.parts: list[dict[str, list[np.ndarray]]] = [{} for _ in range(batch)]
        self.blocks = 0

    def __call__(self, block: LogBlock) -> None:
        self.blocks += 1
        for b in range(block.batch):
            for name, a in block.samples(b).items():
                self.parts[b].setdefault(name, []).append(a.copy())

    def arrays(self, b: int, like: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {
            name: np.concatenate(self.parts[b][name]) if name in self.parts[b] else a[:0] for name, a in like.items()
        }


# ----------------------------------------------------------------------------- stopping


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_a_stop_before_the_run_gives_interrupted_copies_of_the_start(engine: str) -> None:
    """A stop before the first step: "interrupted" at t = 0, the start logged (its final state)."""
    pb = problem("formation", "duration=1")
    control = RunControl()
    control.request_stop()
    out = run(engine, pb, pb.pose0[None], control)
    assert out.status == ["interrupted"] and int(out.steps[0]) == 0
    assert out.error == ["interrupted at t = 0 s"]
    assert out.recorder.arrays(0)["t"].tolist() == [0.0]


def test_reference_stops_at_the_step_it_is_asked_to() -> None:
    """Polled before every step: asked at the 37th poll, steps 0 .. 37 are logged (37: the
    state it stopped at, with the input held from step 36)."""
    pb = problem("formation", "duration=10", "log_every=1")
    got = run("reference", pb, pb.pose0[None], RunControl(should_stop=stop_at_poll(37)))
    assert got.status == ["interrupted"] and int(got.steps[0]) == 37
    assert got.error == [f"interrupted at t = {37 * pb.scenario.dt:.6g} s"]
    ref = run("reference", pb, pb.pose0[None]).recorder.arrays(0)
    arrays = got.recorder.arrays(0)
    assert len(arrays["t"]) == 38
    for name, a in arrays.items():
        np.testing.assert_array_equal(a[:37], ref[name][:37], err_msg=name)
    np.testing.assert_array_equal(arrays["x"][37], ref["x"][37])


def test_compiled_stops_between_chunks_and_keeps_what_was_computed(monkeypatch: pytest.MonkeyPatch) -> None:
    """Asked after three chunks: "interrupted" at the step reached, and the samples
    logged so far equal the reference run's."""
    monkeypatch.setattr(compiled, "CHUNK_WORK", 6 * 40)  # 40 steps in the first chunk
    pb = problem("enclosing", "duration=10", "log_every=1")
    got = run("compiled", pb, pb.pose0[None], RunControl(should_stop=stop_at_poll(3)))
    k = int(got.steps[0])
    assert got.status == ["interrupted"]
    assert 40 * 3 <= k < pb.scenario.steps
    assert got.error == [f"interrupted at t = {k * pb.scenario.dt:.6g} s"]
    arrays = got.recorder.arrays(0)
    assert len(arrays["t"]) == k + 1  # steps 0 .. k, every one logged (k: the state it stopped at)
    ref = run("reference", pb, pb.pose0[None]).recorder.arrays(0)
    for name, a in arrays.items():
        np.testing.assert_allclose(a[:k], ref[name][:k], rtol=1e-9, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(arrays["x"][k], ref["x"][k], rtol=1e-9, atol=1e-9)


def test_the_first_compiled_chunk_is_short() -> None:
    """A stop is seen at the first poll after a chunk of at most CHUNK_WORK robot-steps."""
    pb = problem("swarm", "swarm.subgroups=4", "swarm.size=10", "duration=100")
    got = run("compiled", pb, pb.pose0[None], RunControl(should_stop=stop_at_poll(1)))
    assert got.status == ["interrupted"]
    assert int(got.steps[0]) == compiled.CHUNK_WORK // pb.network.M


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_simulate_takes_a_control_and_a_progress_together(engine: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A sink that asks for a stop ends the run at the engine's next poll; the
    progress callback given beside the control is still called."""
    monkeypatch.setattr(compiled, "CHUNK_WORK", 8 * 50)  # several chunks
    pb = problem("cluster", "duration=20")
    control = RunControl(on_block=lambda block: control.request_stop())
    seen: list[int] = []
    res = simulate(pb, engine=engine, control=control, progress=lambda k, n: seen.append(k))
    assert res.status == "interrupted" and res.engine == engine
    assert 0 < res.steps < pb.scenario.steps
    assert seen and seen[0] == 0


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_a_batch_stop_interrupts_the_running_copies_only(engine: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(compiled, "CHUNK_WORK", 6 * 25)  # several chunks
    pb, pose0 = diverging_batch()
    control = RunControl(should_stop=stop_at_poll(60 if engine == "reference" else 2))
    out = simulate_batch(pb, pose0, engine=engine, control=control)
    assert [r.status for r in out] == ["interrupted", "diverged", "interrupted"]
    assert out[0].steps == out[2].steps > out[1].steps


# ----------------------------------------------------------------------------- watching


@pytest.mark.parametrize("engine", ["compiled", "reference"])
@pytest.mark.parametrize("stop", [None, 2])
def test_blocks_add_up_to_the_final_arrays(engine: str, stop: int | None, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every copy's blocks, concatenated, are exactly its final log, a copy that
    diverged at once and a run stopped part way included."""
    monkeypatch.setattr(compiled, "CHUNK_WORK", 6 * 25)  # several chunks
    pb, pose0 = diverging_batch()
    sink = Concatenate(len(pose0))
    poll = None if stop is None else stop_at_poll(stop if engine == "compiled" else 40 * stop)
    out = run(engine, pb, pose0, RunControl(should_stop=poll, on_block=sink))
    assert out.status[1] == "diverged"
    assert out.status[0] == ("complete" if stop is None else "interrupted")
    assert sink.blocks >= 2
    for b in range(len(pose0)):
        final = out.recorder.arrays(b)
        got = sink.arrays(b, final)
        assert set(got) == set(final)
        for name, a in final.items():
            np.testing.assert_array_equal(got[name], a, err_msg=f"copy {b} {name}")


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_a_sink_writing_files_as_blocks_come_reads_back_equal(engine: str, tmp_path: Path) -> None:
    pb = problem("rendezvous", "duration=3", "log_every=2")
    shapes: dict[str, tuple[int, ...]] = {}

    def write(block: LogBlock) -> None:
        for name, a in block.samples(0).items():
            shapes[name] = a.shape[1:]
            with open(tmp_path / f"{name}.bin", "ab") as f:
                f.write(np.ascontiguousarray(a).tobytes())

    out = run(engine, pb, pb.pose0[None], RunControl(on_block=write))
    final = out.recorder.arrays(0)
    assert set(shapes) == set(final)
    for name, a in final.items():
        back = np.fromfile(tmp_path / f"{name}.bin").reshape(-1, *shapes[name])
        np.testing.assert_array_equal(back, a, err_msg=name)


def test_an_unwatched_run_builds_no_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    built: list[int] = []
    real = LogBlock.__init__

    def counting(self: LogBlock, *args: object, **kw: object) -> None:
        built.append(1)
        real(self, *args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(LogBlock, "__init__", counting)
    pb = problem("cluster", "duration=1")
    for engine in ("compiled", "reference"):
        run(engine, pb, pb.pose0[None], RunControl(progress=lambda k, n: None))
    assert built == []
