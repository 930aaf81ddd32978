"""Wall time and peak memory of ``corral run`` with a long log, against the same
command with a short one, both as subprocesses in this run.

The long run is Experiment 1 for 180 s at dt = control period = 1 ms, logged at
every step (180 001 samples, 166 MB of logs); the short one is 1 s of it.  The
difference of the two peaks (resident set, from ``wait4``) is what the log costs
over the interpreter, the imports and the compiled engine; the write of
``run.npz`` and the two pictures are included.

    .venv/bin/python benchmarks/bench_long_run.py [--duration 180]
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


def measure(args: list[str], out: str) -> tuple[float, float]:
    """(wall s, peak RSS MB) of ``corral run ARGS --out OUT --quiet``."""
    corral = Path(sys.executable).with_name("corral")
    t0 = time.perf_counter()
    proc = subprocess.Popen([str(corral), "run", *args, "--out", out, "--quiet"], cwd=ROOT)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"corral run {' '.join(args)} failed")
    return wall, usage.ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    fine = ["--set", "dt=0.001", "--set", "control_rate=1000", "--set", "log_every=1"]
    long = ["enclosing", "--set", f"duration={a.duration:g}", *fine]
    short = ["enclosing", "--set", "duration=1", *fine]
    with tempfile.TemporaryDirectory() as tmp:
        rows = {}
        for name, args in (("short", short), ("long", long)):
            runs = [measure(args, str(Path(tmp) / name)) for _ in range(a.repeat)]
            rows[name] = (min(w for w, _ in runs), min(m for _, m in runs))
        log_mb = (Path(tmp) / "long" / "run.npz").stat().st_size / 1e6
    (ws, ms), (wl, ml) = rows["short"], rows["long"]
    print(f"short run (1 s):      {ws:.2f} s, peak {ms:.0f} MB")
    print(f"long run ({a.duration:g} s):   {wl:.2f} s, peak {ml:.0f} MB; run.npz {log_mb:.0f} MB")
    print(f"the log costs {ml - ms:.0f} MB of peak memory: {(ml - ms) / log_mb:.2f} x its size")


if __name__ == "__main__":
    main()
