"""The avoidance campaign on seeds the filter's settings were not chosen on (issue 16).

    python benchmarks/bench_avoidance_campaign.py [heldout|tests|all] [--set KEY=VALUE ...]

tests/test_avoidance_cases.py asserts, on 52 seeded cases (swaps 0-25,
escorts 100-125), that ``cbf`` keeps every plant step collision-free and that
every formation recovers.  ``[safety] deadlock_distance`` was chosen on those
52; this measures the same on 100 further seeds of the same generators
(``heldout``: swaps 26-75, escorts 126-175), and prints one line per case and
the tallies (contacts, recovered).  ``--set`` changes the ``[safety]`` table
(e.g. ``--set deadlock_distance=0.05``) to compare settings on both sets.
Two processes; about two minutes here.  Not a timing benchmark: the figures
are counts (benchmarks/README.md records them).
"""

from __future__ import annotations

import sys
import time
from multiprocessing import Pool
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

import test_avoidance_cases as cases  # noqa: E402  (the campaign's generators)
from corral import assemble, simulate  # noqa: E402
from corral.scenario import loads  # noqa: E402
from corral.sim import avoidance  # noqa: E402

SETS = {
    "heldout": [("swap", s) for s in range(26, 76)] + [("escort", s) for s in range(126, 176)],
    "tests": [("swap", s) for s in cases.SWAPS] + [("escort", s) for s in cases.ESCORTS],
}


def one(arg: tuple[str, int, tuple[str, ...]]) -> dict[str, object]:
    kind, seed, extra = arg
    text = (cases.swap_text if kind == "swap" else cases.escort_text)(seed, "cbf")
    if extra:
        text = text.replace("range = 0.5\n", "range = 0.5\n" + "".join(f"{e}\n" for e in extra))
    t0 = time.perf_counter()
    res = simulate(assemble(loads(text, f"{kind}-{seed}.toml")), engine="compiled")
    s = res.summary() | dict(avoidance.avoidance_summary(res))
    return dict(
        kind=kind, seed=seed, M=res.M, dynamics=res.dynamics, collisions=s["collisions"], min_gap=s["min_gap"],
        min_obstacle_gap=s["min_obstacle_gap"], infeasible=s["infeasible_steps"], final_error=s["final_error"],
        tolerance=res.scenario.tolerance, wall=time.perf_counter() - t0,
    )  # fmt: skip


def main(argv: list[str]) -> int:
    which = argv[0] if argv and not argv[0].startswith("--") else "heldout"
    extra = tuple(argv[i + 1].replace("=", " = ", 1) for i, a in enumerate(argv) if a == "--set")
    todo = SETS["heldout"] + SETS["tests"] if which == "all" else SETS[which]
    one(("swap", 1, extra))  # numba's cache, loaded once before the pool
    with Pool(2) as pool:
        out = sorted(pool.map(one, [(k, s, extra) for k, s in todo], chunksize=1), key=lambda r: (r["kind"], r["seed"]))
    contacts = recovered = 0
    for r in out:
        ok = r["final_error"] < r["tolerance"]
        contacts += bool(r["collisions"])
        recovered += ok
        og = "-" if r["min_obstacle_gap"] is None else f"{r['min_obstacle_gap']:.4f}"
        print(
            f"{r['kind']:6s} {r['seed']:3d} {r['M']:2d} robots {r['dynamics']:17s} contacts {r['collisions']:2d} "
            f"min_gap {r['min_gap']:.4f} min_obstacle_gap {og} infeasible {r['infeasible']:5d} "
            f"final_error {r['final_error']:.3g} {'recovered' if ok else 'NOT RECOVERED'}"
        )
    print(f"{which} {' '.join(extra)}: {len(out)} cases, {contacts} with contacts, {recovered} recovered")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
