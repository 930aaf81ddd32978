"""What a target's motion costs a run (issue 20, item 1).  Prints numbers.

    .venv/bin/python benchmarks/bench_motions.py

Experiment 1 (``enclosing``, 60 s at dt = control period = 1 ms, 60 000 steps)
with its three targets static (the baseline, timed in the same run) and with
each of them moving on the same kind of motion about its position: constant
velocity, waypoints, a circle, a figure-eight (lissajous), an open and a closed
spline.  Compiled engine, ``wall_time_s`` (the loop alone), and the reference engine
on a 6 s run of each; the best of three interleaved rounds.  Also the time of a
first ``corral.simulate`` call's warnings (``corral.cautions.cautions``, once
per problem) for each built-in, beside its run.
"""

from __future__ import annotations

import copy
import math
import time
from typing import Any

import corral
from corral.cautions import cautions
from corral.scenario import builtin_names, read_raw, resolve
from corral.scenario.sections import from_dict
from corral.sim import engine

FAST = {"dt": 0.001, "control_rate": 1000.0}


def _moving(kind: str, x: float, y: float) -> dict[str, Any]:
    """A target of motion ``kind`` about (x, y), slow enough for the robots' 0.2 m/s."""
    if kind == "static":
        return {"position": [x, y], "motion": "static"}
    if kind == "constant-velocity":
        return {"position": [x, y], "motion": "constant-velocity", "velocity": [0.005, 0.0]}
    if kind == "waypoints":
        return {
            "position": [x, y],
            "motion": "waypoints",
            "waypoints": [[x + 0.2, y], [x + 0.2, y + 0.2], [x, y]],
            "speed": 0.02,
            "max_accel": 0.01,
        }
    if kind == "circle":
        return {"motion": "circle", "center": [x, y], "radius": 0.1, "angular_speed": 0.1}
    if kind == "lissajous":
        return {"position": [x, y], "motion": "lissajous", "amplitude": [0.2, 0.1], "frequency": [0.05, 0.1]}
    pts = [[x, y], [x + 0.2, y + 0.1], [x + 0.3, y - 0.1], [x + 0.1, y - 0.2]]
    return {"motion": "spline", "waypoints": pts, "speed": 0.02, "closed": kind == "spline (closed)"}


def problem(kind: str, extra: dict[str, Any] | None = None) -> Any:
    """``enclosing`` with every target moving on ``kind``."""
    raw = copy.deepcopy(read_raw(resolve("enclosing"))) | (extra or {})
    raw["targets"] = [{"id": t["id"]} | _moving(kind, *t["position"]) for t in raw["targets"]]
    return corral.assemble(from_dict(raw, f"enclosing ({kind})"))


def best(pb: Any, n: int, eng: str) -> float:
    engine.simulate(pb, engine=eng)  # caches, compilation
    return min(engine.simulate(pb, engine=eng).wall_time_s for _ in range(n))


def main() -> None:
    kinds = ["static", "constant-velocity", "waypoints", "circle", "lissajous", "spline (open)", "spline (closed)"]
    print("enclosing, 60 000 steps at 1 ms; compiled wall_time_s and reference (6 s run), best of 3 interleaved rounds")
    print(f"{'motion':18s} {'compiled (ms)':>14s} {'x static':>9s} {'reference 6 s (s)':>18s} {'x static':>9s}")
    pbs = {k: (problem(k, FAST), problem(k, FAST | {"duration": 6.0})) for k in kinds}
    got: dict[str, list[float]] = {k: [math.inf, math.inf] for k in kinds}
    for _ in range(3):  # rounds, interleaved: a busy moment costs every motion alike
        for k, (long, short) in pbs.items():
            got[k][0] = min(got[k][0], best(long, 2, "compiled"))
            got[k][1] = min(got[k][1], best(short, 1, "reference"))
    base_c, base_r = got["static"]
    for k in kinds:
        c, r = got[k]
        print(f"{k:18s} {c * 1e3:14.1f} {c / base_c:9.2f} {r:18.2f} {r / base_r:9.2f}")
    print()
    print("warnings of a fresh problem (corral.cautions.cautions, once per problem) beside its compiled run")
    print(f"{'built-in':16s} {'cautions (ms)':>14s} {'run (ms)':>10s}")
    for name in builtin_names():
        pb = corral.assemble(corral.load(name))
        t0 = time.perf_counter()
        cautions(pb)
        w = time.perf_counter() - t0
        run = engine.simulate(pb).wall_time_s
        print(f"{name:16s} {w * 1e3:14.1f} {run * 1e3:10.1f}")


if __name__ == "__main__":
    main()
