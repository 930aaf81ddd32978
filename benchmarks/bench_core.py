"""Benchmarks of the core loop.  Prints numbers; each row is set against a baseline
measured in the same run, so the ratio means something on any machine.

    .venv/bin/python benchmarks/bench_core.py

Rows:
- law: the vectorised ControlLaw over M followers vs the baseline of calling it
  one robot at a time (what M separate agents would do in one process);
- plant: one RK4 step of the unicycle plant vs the double-integrator baseline;
- engine: closed-loop robot-steps per second on the built-in enclosing scenario
  (unicycle) vs the same scenario as double integrators;
- assemble: checks and design (dense eigenvalue problems) on a ring of M followers;
- scale: engine cost per robot-step on a ring of M followers around one target.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

import corral
from corral.law import ControlLaw, local_error, local_errors
from corral.sim.plants import DoubleIntegrator, Unicycle


def best_of(fn: Callable[[], object], repeat: int = 5, number: int = 1) -> float:
    """Best wall time of ``number`` calls, over ``repeat`` tries (seconds per call)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def ring_scenario(M: int, duration: float = 2.0) -> str:
    lines = [
        'name = "ring"',
        f"duration = {duration}",
        "dt = 0.01",
        "control_rate = 50.0",
        'dynamics = "unicycle"',
        "log_every = 10",
        "[[targets]]",
        'id = "T"',
        "position = [0.0, 0.0]",
        "[[subgroups]]",
        'id = "G"',
        'targets = ["T"]',
        'formation = { shape = "circle", radius = 1.0, angular_speed = 0.1 }',
    ]
    rng = np.random.default_rng(0)
    for i in range(M):
        x, y = rng.uniform(-2, 2, 2)
        lines += ["[[followers]]", f'id = "R{i}"', 'subgroup = "G"', f"pose = [{x}, {y}, 0.0]"]
    for i in range(M):  # every robot hears the target and its predecessor
        lines += ["[[edges]]", 'from = "T"', f'to = "R{i}"']
        if i:
            lines += ["[[edges]]", f'from = "R{i - 1}"', f'to = "R{i}"']
    return "\n".join(lines) + "\n"


def main() -> None:
    pb = corral.assemble(corral.load("enclosing"))
    d = pb.require()
    law = ControlLaw.from_design(d)
    rng = np.random.default_rng(1)
    print(f"{'benchmark':44s} {'corral':>12s} {'baseline':>12s} {'ratio':>8s}")

    for M in (6, 100, 1000):
        xi = rng.normal(size=(M, 4))
        gam = rng.normal(size=(M, 2))
        vec = best_of(lambda xi=xi, gam=gam: law(xi, gam), number=200)
        one = best_of(lambda xi=xi, gam=gam: [law(xi[i : i + 1], gam[i : i + 1]) for i in range(len(xi))], number=3)
        print(f"{'law, M=' + str(M) + ' (us per call)':44s} {vec * 1e6:12.2f} {one * 1e6:12.2f} {one / vec:8.1f}")

    net = pb.network
    z = rng.normal(size=(net.M, 4))
    xe = rng.normal(size=(net.n_targets, 4))
    vec = best_of(lambda: local_errors(net.L1, net.L2, z, xe), number=2000)

    def per_robot() -> None:
        for i in range(net.M):
            nb = np.flatnonzero(net.W[i, : net.M])
            tg = np.flatnonzero(net.W[i, net.M :])
            local_error(z[i], z[nb], net.W[i, nb], xe[tg], net.W[i, net.M + tg])

    one = best_of(per_robot, number=200)
    print(f"{'xi, enclosing M=6 (us per call)':44s} {vec * 1e6:12.2f} {one * 1e6:12.2f} {one / vec:8.1f}")

    uni, di = Unicycle(pb.robots), DoubleIntegrator(pb.robots)
    su, sd = uni.initial_state(pb.pose0[None]), di.initial_state(pb.pose0[None])
    au, ad = uni.actuator(), di.actuator()
    u = rng.normal(size=(1, net.M, 2)) * 0.01
    tu = best_of(lambda: uni.step(su, u, 0.01, au), number=2000)
    td = best_of(lambda: di.step(sd, u, 0.01, ad), number=2000)
    print(f"{'plant RK4 step, M=6 (us): unicycle vs DI':44s} {tu * 1e6:12.2f} {td * 1e6:12.2f} {tu / td:8.1f}")

    steps = pb.scenario.steps
    tu = best_of(lambda: corral.simulate(pb), repeat=3)
    pb_di = corral.assemble(corral.load("enclosing", ["dynamics=double-integrator"]))
    td = best_of(lambda: corral.simulate(pb_di), repeat=3)
    rs = steps * net.M
    print(
        f"{'engine enclosing 60 s (us/robot-step): uni vs DI':44s} {tu / rs * 1e6:12.2f} {td / rs * 1e6:12.2f} "
        f"{tu / td:8.1f}"
    )
    print(f"{'engine enclosing 60 s, unicycle (s per run)':44s} {tu:12.3f}")

    base = None
    for M in (10, 100, 1000):
        sc = corral.loads(ring_scenario(M))
        t = best_of(lambda sc=sc: corral.assemble(sc), repeat=2)
        base = t if base is None else base
        label = f"assemble ring M={M} (ms) vs M=10"
        print(f"{label:44s} {t * 1e3:12.2f} {base * 1e3:12.2f} {t / base:8.1f}")

    base = None
    for M in (10, 100, 1000):
        pbr = corral.assemble(corral.loads(ring_scenario(M)))
        t = best_of(lambda pbr=pbr: corral.simulate(pbr), repeat=2)
        per = t / (pbr.scenario.steps * M) * 1e6
        base = per if base is None else base
        label = f"engine ring M={M} (us/robot-step) vs M=10"
        print(f"{label:44s} {per:12.3f} {base:12.3f} {per / base:8.2f}")


if __name__ == "__main__":
    main()
