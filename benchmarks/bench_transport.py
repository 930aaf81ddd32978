"""Benchmark of the rigid-body world: the built-in ``transport`` scenario (6 robots,
2 boxes, pymunk) against real time, and against the same loop without the world.

    .venv/bin/python benchmarks/bench_transport.py

Rows (each measured in this run, best of several repeats):
- transport 60 s: wall time of ``simulate`` and its ratio to the simulated time
  (the issue asks for at least 20x real time, i.e. 60 s simulated in under 3 s),
  the engine's own ``wall_time_s`` and the run's CPU time (on a machine busy with
  other work the wall clock runs ahead of the CPU time);
- the same 60 s without the world (the cage's loop on the RK4 unicycle plant, no
  boxes, the reference engine): what the physics adds;
- the world with sub-steps of 2.5 ms instead of 10 ms;
- one plant step of the world (the actuator, pymunk's step and the contact
  bookkeeping) against one RK4 unicycle step.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

import corral
from corral.sim.caging import world_plant
from corral.sim.engine import simulate
from corral.sim.plants import Unicycle


def best_of(fn: Callable[[], object], repeat: int = 3, number: int = 1) -> float:
    """Best wall time of ``number`` calls, over ``repeat`` tries (seconds per call)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def main() -> None:
    sc = corral.load("transport")
    pb = corral.assemble(sc)
    simulated = sc.steps * sc.dt
    print(f"{'benchmark':48s} {'wall (s)':>10s} {'x real time':>12s} {'vs baseline':>12s}")

    runs: list[float] = []

    def run() -> None:
        res = simulate(pb)
        runs.append(res.wall_time_s)

    t_world = best_of(run)
    cpu = float("inf")  # CPU time of one run: what a busy machine's wall clock hides
    for _ in range(3):
        c0 = time.process_time()
        simulate(pb)
        cpu = min(cpu, time.process_time() - c0)
    free = dataclasses.replace(sc, world=None, boxes=())
    pb_free = corral.assemble(free)
    t_free = best_of(lambda: simulate(pb_free, engine="reference"))
    assert sc.world is not None
    fine = corral.assemble(dataclasses.replace(sc, world=dataclasses.replace(sc.world, substep=0.0025)))
    t_fine = best_of(lambda: simulate(fine), repeat=2)

    def row(label: str, wall: float, base: float | None = t_free) -> None:
        ratio = f"{wall / base:12.2f}" if base else ""
        print(f"{label:48s} {wall:10.3f} {simulated / wall:12.1f} {ratio}")

    row("transport 60 s, world (simulate)", t_world)
    row("  engine wall_time_s (best)", min(runs), None)
    row("  CPU time of the run (process_time, best)", cpu, None)
    row("same loop without the world (RK4 unicycle)", t_free)
    row("transport 60 s, sub-steps of 2.5 ms", t_fine)

    world = world_plant(pb)
    uni = Unicycle(pb.robots)
    ws, us = world.initial_state(pb.pose0[None]), uni.initial_state(pb.pose0[None])
    wa, ua = world.actuator(), uni.actuator()
    u = np.full((1, pb.network.M, 2), 0.01)
    tw = best_of(lambda: world.step(ws, u, sc.dt, wa), number=500)
    tu = best_of(lambda: uni.step(us, u, sc.dt, ua), number=500)
    print(f"{'one plant step (us): world vs RK4 unicycle':48s} {tw * 1e6:10.1f} {'':12s} {tw / tu:12.2f}")


if __name__ == "__main__":
    main()
