"""Scenario-steps per second of ``corral sweep SCENARIO --seeds N`` (issue 9, item 6).

Three figures, each a count of plant steps summed over the runs divided by wall
time (best of ``--repeat``):

- engine, one batch: one :func:`~corral.sim.engine.simulate_seeds` call of
  ``--batch`` copies in this process (one core), after a warm-up call (so the
  compiled engine's compilation or cache load is not counted);
- engine, all cores: the sweep's batches on one thread per core, the steps over
  the engine's own clock (``wall_time_s``, summed per thread; the slowest thread);
- sweep, all cores: :func:`corral.sweep.run` of the planned sweep (one thread per
  core for the compiled engine, a process pool otherwise; the engine, the per-run
  summaries and the rows);
- whole command: ``corral sweep SCENARIO --seeds N --quiet`` as a subprocess
  (interpreter start-up, imports, planning and assembly, the compilation cache,
  the runs, ``runs.csv`` and ``sweep.png``).

    .venv/bin/python benchmarks/bench_sweep.py [--scenario enclosing] [--seeds 1000]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def best(fn: object, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="enclosing")
    ap.add_argument("--seeds", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()

    from corral import sweep
    from corral.sim.engine import simulate_seeds

    plan = sweep.plan(args.scenario, [], args.seeds, args.set)
    pb = plan.points[0].problem
    steps = pb.scenario.steps
    total = plan.steps
    print(f"{args.scenario}: {args.seeds} seeds x {steps} steps = {total:.3g} scenario-steps; {os.cpu_count()} cores")

    warm = simulate_seeds(pb, [0, 1])
    print(f"engine: {warm[0].engine}")
    seeds = list(range(args.batch))
    t = best(lambda: simulate_seeds(pb, seeds), args.repeat)
    print(f"engine, one batch of {args.batch} copies, one core: {args.batch * steps / t:.3g} scenario-steps/s")

    from concurrent.futures import ThreadPoolExecutor

    work = sweep.tasks(plan, sweep.batch_size(plan, os.cpu_count() or 1))
    cores = os.cpu_count() or 1

    def engine_clock(share: list[sweep.Task]) -> float:
        return sum(simulate_seeds(t.problem, t.seeds)[0].wall_time_s for t in share)

    with ThreadPoolExecutor(cores) as ex:
        t = min(max(ex.map(engine_clock, [work[i::cores] for i in range(cores)])) for _ in range(args.repeat))
    print(f"engine, all cores ({cores} threads, engine clock): {total / t:.3g} scenario-steps/s")

    t = best(lambda: sweep.run(plan), args.repeat)
    print(f"sweep.run, all cores: {total / t:.3g} scenario-steps/s ({t:.2f} s)")

    corral = Path(sys.executable).with_name("corral")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(corral), "sweep", args.scenario, "--seeds", str(args.seeds), "--quiet", "--out", tmp]
        cmd += [x for s in args.set for x in ("--set", s)]
        t = best(lambda: subprocess.run(cmd, check=True, cwd=ROOT), args.repeat)
    print(f"whole command `{' '.join(['corral', *cmd[1:-2]])}`: {total / t:.3g} scenario-steps/s ({t:.2f} s)")


if __name__ == "__main__":
    main()
