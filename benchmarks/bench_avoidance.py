"""Speed of the safety filter (issue 16, item 8): the compiled filter against its baselines, same run.

    python benchmarks/bench_avoidance.py [swap] [swarm] [scale]

- ``swap``: the built-in ``swap`` (12 unicycles, 20 s, every plant step logged) with
  ``cbf``: compiled engine against the reference engine and against the same
  scenario without a filter; the target is 100x faster than real time.
- ``swarm``: the built-in ``swarm`` at 10^4 followers with ``cbf``, against the same
  swarm without the filter; the target is 5e6 follower-steps/s.
- ``scale``: the cost per robot-step of the ``swarm`` from 10^2 to 10^5 followers
  with and without ``cbf``, plotted into ``benchmarks/cost_per_robot_step_cbf.png``.

Best of 3 (wall time of the loop, ``Result.wall_time_s``); numba's cache is loaded
before anything is timed.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

import corral
from corral.sim import avoidance, compiled
from corral.sim.loop import build_loop

HERE = Path(__file__).resolve().parent


def _best(pb: corral.Problem, engine: str, repeat: int = 3) -> tuple[float, corral.Result]:
    res = corral.simulate(pb, engine=engine)
    best = res.wall_time_s
    for _ in range(repeat - 1):
        best = min(best, corral.simulate(pb, engine=engine).wall_time_s)
    return best, res


def bench_swap() -> None:
    print("swap (12 unicycles, 20 s simulated, every plant step logged); best of 3")
    print(f"{'method':8s} {'engine':10s} {'wall s':>8s} {'x real time':>12s} {'collisions':>11s}")
    base = None
    for method, engine in (("none", "compiled"), ("cbf", "reference"), ("cbf", "compiled"), ("apf", "compiled")):
        pb = corral.assemble(corral.load("swap", [f"safety.method={method}"]))
        wall, res = _best(pb, engine, 1 if engine == "reference" else 3)
        hits = avoidance.avoidance_summary(res)["collisions"]
        print(f"{method:8s} {res.engine:10s} {wall:8.4f} {pb.scenario.duration / wall:12.0f} {hits:11d}")
        if method == "cbf" and engine == "reference":
            base = wall
        if method == "cbf" and engine == "compiled" and base is not None:
            print(f"  cbf: compiled / reference speed-up {base / wall:.0f}x (target: 100x faster than real time)")


def _swarm(N: int, method: str, duration: float) -> corral.Problem:
    return corral.assemble(
        corral.load(
            "swarm",
            [f"swarm.subgroups={N // 10}", "swarm.size=10", f"duration={duration}", f"safety.method={method}"],
        )
    )


def _rate(pb: corral.Problem) -> tuple[float, float]:
    """(follower-steps/s, wall s) of the compiled loop, best of 3."""
    loop = build_loop(pb)
    best = np.inf
    for _ in range(3):
        out = compiled.run_compiled(pb, pb.pose0[None], loop=loop)
        assert out.status == ["complete"], out.status
        best = min(best, out.wall_time_s)
    return len(pb.scenario.followers) * pb.scenario.steps / best, best


def bench_swarm(N: int = 10_000, duration: float = 2.0) -> None:
    print(f"swarm (built-in, unicycles, 10 per subgroup) at {N} followers, {duration:g} s simulated; best of 3")
    print(f"{'method':8s} {'wall s':>8s} {'follower-steps/s':>17s}")
    rates = {}
    for method in ("none", "cbf"):
        rates[method], wall = _rate(_swarm(N, method, duration))
        print(f"{method:8s} {wall:8.3f} {rates[method]:17.3g}")
    print(f"  cbf / none: {rates['cbf'] / rates['none']:.2f} (target: cbf >= 5e6 follower-steps/s)")


def bench_scale(sizes: tuple[int, ...] = (100, 1000, 10_000, 100_000), duration: float = 1.0) -> None:
    print(f"scale: the swarm with and without cbf, {duration:g} s simulated (control every 2nd step)")
    print(f"{'N':>9s} {'method':8s} {'ns/robot-step':>14s} {'follower-steps/s':>17s}")
    table: dict[str, list[tuple[int, float]]] = {}
    for method in ("none", "cbf"):
        for N in sizes:
            rate, _ = _rate(_swarm(N, method, duration))
            table.setdefault(method, []).append((N, 1.0 / rate))
            print(f"{N:9d} {method:8s} {1e9 / rate:14.1f} {rate:17.3g}")
    plot(table)


def plot(table: dict[str, list[tuple[int, float]]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for method, rows in table.items():
        n, c = np.array(rows).T
        ax.loglog(n, c * 1e9, "o-", label={"none": "no filter", "cbf": "cbf filter"}[method])
    ax.set_xlabel("followers N")
    ax.set_ylabel("ns per robot-step")
    ax.set_title("compiled engine: swarm, with and without the safety filter")
    ax.set_ylim(10, 2000)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    out = HERE / "cost_per_robot_step_cbf.png"
    fig.savefig(out, dpi=120)
    print(f"wrote {out.relative_to(HERE.parent)}")


def main() -> None:
    what = sys.argv[1:] or ["swap", "swarm", "scale"]
    print(f"machine: {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}")
    t0 = time.perf_counter()
    warm = corral.assemble(corral.load("swap", ["safety.method=cbf", "duration=0.1"]))
    corral.simulate(warm, engine="compiled")  # numba's cache loaded, not measured
    print(f"(cache loaded in {time.perf_counter() - t0:.1f} s)")
    if "swap" in what:
        bench_swap()
    if "swarm" in what:
        bench_swarm()
    if "scale" in what:
        bench_scale()


if __name__ == "__main__":
    main()
