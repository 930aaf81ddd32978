"""What the MCAP log costs a ``corral run`` (issue 19, item 1).

``corral run enclosing --set dt=0.001`` (the plant at 1 ms; 60 000 steps, 12 001
logged samples) with and without ``--no-mcap``, in the same run, best of
``--repeat`` runs each (wall clock of the whole command, a fresh process each
time), and the same at the built-in 10 ms; then the writer alone, in process:
its cost per logged sample and per message.

Usage::

    python benchmarks/bench_mcap.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from corral.problem import assemble
from corral.records import McapStream
from corral.scenario import load
from corral.sim.engine import simulate


def corral_run(out: Path, *extra: str) -> float:
    """Wall-clock seconds of one ``corral run`` in a fresh process."""
    argv = [sys.executable, "-m", "corral.cli", "run", "enclosing", "--quiet", "--out", str(out), *extra]
    t0 = time.perf_counter()
    subprocess.run(argv, check=True)
    return time.perf_counter() - t0


def cli_rows(repeat: int) -> None:
    """The command with and without the log, interleaved, best of ``repeat``."""
    for sets in (["--set", "dt=0.001"], []):
        with tempfile.TemporaryDirectory() as d:
            on, off = [], []
            for _ in range(repeat):
                off.append(corral_run(Path(d) / "off", *sets, "--no-mcap"))
                on.append(corral_run(Path(d) / "on", *sets))
            size = (Path(d) / "on" / "run.mcap").stat().st_size
        label = " ".join(sets) or "(dt=0.01)"
        b_on, b_off = min(on), min(off)
        print(
            f"corral run enclosing {label}: --no-mcap {b_off:.2f} s, with run.mcap {b_on:.2f} s "
            f"({size / 1e6:.1f} MB): MCAP adds {b_on - b_off:.2f} s = {100 * (b_on / b_off - 1):.0f} %"
        )


def writer_rows() -> None:
    """The stream alone on a finished run's samples: per sample, per message."""
    sc = load("enclosing", ["dt=0.001"])
    res = simulate(assemble(sc))
    n = len(res.t)
    with tempfile.TemporaryDirectory() as d:
        stream = McapStream(Path(d) / "run.mcap", res.scenario)
        t0 = time.perf_counter()
        stream.write_samples(res.arrays)
        stream.finish(res)
        dt = time.perf_counter() - t0
        from mcap.reader import make_reader

        with (Path(d) / "run.mcap").open("rb") as fh:
            stats = make_reader(fh).get_summary().statistics
        count = stats.message_count if stats else 0
        per_topic = Counter()
        with (Path(d) / "run.mcap").open("rb") as fh:
            for _s, ch, _m in make_reader(fh).iter_messages():
                per_topic[ch.topic.split("/")[-1]] += 1
    print(
        f"the writer alone: {n} samples, {count} messages ({count / n:.0f} a sample) in {dt:.2f} s: "
        f"{1e6 * dt / n:.0f} us a sample, {1e6 * dt / max(count, 1):.1f} us a message "
        f"(the engine: {res.wall_time_s:.3f} s for the run)"
    )
    print("  messages by topic kind:", dict(per_topic))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cli_rows(args.repeat)
    writer_rows()


if __name__ == "__main__":
    main()
