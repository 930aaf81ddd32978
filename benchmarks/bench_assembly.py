"""Sparse assembly and checks (issue 9, item 3): the built-in ``swarm`` (subgroups of
10 followers, a directed ring and one informed follower in each, one target per
subgroup, signed zero-sum links to the next) at 10^3, 10^4 and 10^5 followers.

    .venv/bin/python benchmarks/bench_assembly.py [--sizes 1000,10000,100000] [--dense 100,300,1000]

Rows:
- dense vs sparse: the maths of the assembly (W and L, Assumptions 1-3, S, the
  design) on the same swarm, by the dense path it replaced (``tests/dense_ref``,
  frozen) and by corral now, in this process (best of 3);
- stages: loading (generation and validation), assembly and the report at each
  size, in this process;
- command: ``corral check swarm --set swarm.subgroups=K --set swarm.size=10`` as a
  subprocess, wall time and peak memory (max RSS), imports included.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import corral
from corral.design import design
from corral.graph import check_assumptions, steady_state, subgroup_order
from corral.report import check_report, format_report

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from dense_ref import dense_design, dense_network  # noqa: E402
from dense_ref import graph as dense_graph  # noqa: E402


def best_of(fn: Callable[[], object], repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def swarm(M: int) -> Any:
    return corral.load("swarm", [f"swarm.subgroups={M // 10}", "swarm.size=10"])


def sparse_maths(pb: Any) -> None:
    net = pb.network
    check_assumptions(net)
    order = subgroup_order(net)
    steady_state(net)
    c = pb.scenario.controller
    design(
        np.array(c.Q), np.array(c.R), net.L1_csr, tuple(net.members(g) for g in order), net.target_weights(),
        c=c.c, mu=c.mu, kappa=c.kappa, law=c.law, sigma=0.0, period=1.0 / pb.scenario.control_rate,
        labels=net.followers,
    )  # fmt: skip


def dense_maths(pb: Any) -> None:
    ref = dense_network(pb.network)
    dense_graph.check_assumptions(ref)
    order = dense_graph.subgroup_order(ref)
    dense_graph.steady_state(ref)
    c = pb.scenario.controller
    dense_design(ref, mu=c.mu, kappa=c.kappa, period=1.0 / pb.scenario.control_rate, order=order)


def command(M: int) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MB) of ``corral check`` on the swarm of M followers."""
    argv = [sys.executable, "-m", "corral.cli", "check", "swarm", "--set", f"swarm.subgroups={M // 10}"]
    argv += ["--set", "swarm.size=10"]
    t0 = time.perf_counter()
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise RuntimeError(f"corral check failed ({p.returncode}): {p.stderr.read().decode() if p.stderr else ''}")
    return wall, usage.ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--dense", default="100,300,1000")
    args = ap.parse_args()
    sizes = [int(x) for x in args.sizes.split(",") if x]
    small = [int(x) for x in args.dense.split(",") if x]
    corral.assemble(swarm(100))  # imports and the SDP's first compile out of the way

    print("| followers | dense path (s) | sparse (s) | ratio |")
    print("|---:|---:|---:|---:|")
    for M in small:
        pb = corral.assemble(swarm(M))
        t_dense = best_of(lambda pb=pb: dense_maths(pb), repeat=1 if M > 500 else 3)
        t_sparse = best_of(lambda pb=pb: sparse_maths(pb))
        print(f"| {M} | {t_dense:.3g} | {t_sparse:.3g} | {t_dense / t_sparse:.3g} |", flush=True)

    print()
    print("| followers | load (s) | assemble (s) | report (s) | `corral check` wall (s) | peak RSS (MB) |")
    print("|---:|---:|---:|---:|---:|---:|")
    for M in sizes:
        t0 = time.perf_counter()
        sc = swarm(M)
        t1 = time.perf_counter()
        pb = corral.assemble(sc)
        t2 = time.perf_counter()
        format_report(check_report(pb))
        t3 = time.perf_counter()
        del pb, sc
        wall, rss = command(M)
        print(f"| {M} | {t1 - t0:.3g} | {t2 - t1:.3g} | {t3 - t2:.3g} | {wall:.3g} | {rss:.0f} |", flush=True)


if __name__ == "__main__":
    main()
