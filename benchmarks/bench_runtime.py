"""The distributed runtime on the wall clock: latency, throughput, agent CPU, and error against loss and delay.

    python benchmarks/bench_runtime.py [zenoh] [dds] [--duration S] [--quick]

For each transport (Zenoh on loopback; DDS inside a private network namespace,
``unshare --net``, so it runs itself there), ``corral launch enclosing``
(6 agent processes at 50 Hz) at every combination of loss 0 / 10 / 30 % and
delay 0 / 20 / 50 / 200 ms, with and without ``[runtime] predict``: the
pose-to-command latency (how late each command reaches the world after the
control instant it was computed for, p50 / p99), the age of the messages the
agents used (p50 / p99), messages per second, an agent's CPU time per control
step, and the final and peak formation error (the peak over the run's second
half, max over robots of |head - reference|), each beside the centralised run of
the same scenario (the baseline, same run) and the delay margin ``corral check``
prints.  Writes benchmarks/runtime_error_vs_delay.png.  ``--quick``: loss 0 and
30 %, delay 0 and 50 ms.  Numbers, not a test: benchmarks/README.md records them.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _errors(res) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    e = np.linalg.norm(res.x_F[..., [0, 2]] - res.ref[..., [0, 2]], axis=-1).max(-1)
    return float(e[-1]), float(e[len(e) // 2 :].max())


def one(kind: str, loss: float, delay: float, predict: bool, duration: float) -> dict[str, object]:
    import corral
    from corral.runtime.processes import launch_processes
    from corral.runtime.transport import Faults

    sets = [f"duration={duration}", f"runtime.predict={'true' if predict else 'false'}"]
    pb = corral.assemble(corral.load("enclosing", sets))
    t0 = time.perf_counter()
    res = launch_processes(pb, kind, Faults(loss=loss, delay=delay, seed=1))
    wall = time.perf_counter() - t0
    final, peak = _errors(res)
    n = dict(res.network or {})
    return {
        "transport": kind, "loss": loss, "delay_ms": 1e3 * delay, "predict": predict, "final_error": final,
        "peak_error": peak, "command_latency_ms": n.get("command_latency_ms"), "age_ms": n.get("latency_ms"),
        "messages_per_s": n.get("messages_sent", 0) / duration, "dropped": n.get("messages_dropped"),
        "stale_events": n.get("stale_events"), "agent_cpu_per_step_us": n.get("agent_cpu_per_step_us"),
        "wall_s": wall,
    }  # fmt: skip


def grid(kind: str, duration: float, quick: bool) -> list[dict[str, object]]:
    losses = (0.0, 0.3) if quick else (0.0, 0.1, 0.3)
    delays = (0.0, 0.05) if quick else (0.0, 0.02, 0.05, 0.2)
    out = []
    for loss, delay, predict in itertools.product(losses, delays, (True, False)):
        r = one(kind, loss, delay, predict, duration)
        print(json.dumps(r), flush=True)
        out.append(r)
    return out


def _in_namespace(duration: float, quick: bool) -> list[dict[str, object]]:
    """The DDS grid, run by this script again inside a private network namespace."""
    if shutil.which("unshare") is None:
        print("dds: skipped (no unshare)")
        return []
    args = [sys.executable, str(Path(__file__).resolve()), "--inner-dds", "--duration", str(duration)]
    args += ["--quick"] if quick else []
    script = "ip link set lo up && ip link set lo multicast on && " + " ".join(f"'{a}'" for a in args)
    done = subprocess.run(["unshare", "--net", "sh", "-c", script], capture_output=True, text=True)
    rows = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0:
        print("dds failed:", done.stderr[-2000:])
    return rows


def table(rows: list[dict[str, object]], base: tuple[float, float], margin: float | None) -> None:
    print(f"centralised (same scenario, corral run): final {base[0]:.3g} m, peak {base[1]:.3g} m; "
          f"check's delay margin {margin if margin is None else f'{1e3 * margin:g} ms'}")  # fmt: skip
    print("transport loss delay_ms predict  final_m   peak_m  cmd_p50 cmd_p99  age_p50 age_p99  msg/s cpu_us stale")
    for r in rows:
        c, a = r["command_latency_ms"] or {}, r["age_ms"] or {}
        print(
            f"{r['transport']:9s} {r['loss']:4.1f} {r['delay_ms']:8.0f} {r['predict']!s:7s} "
            f"{r['final_error']:8.2e} {r['peak_error']:8.2e} {c.get('p50', float('nan')):7.1f} "
            f"{c.get('p99', float('nan')):7.1f} {a.get('p50', float('nan')):8.1f} {a.get('p99', float('nan')):7.1f} "
            f"{r['messages_per_s']:6.0f} {r['agent_cpu_per_step_us'] or float('nan'):6.0f} {r['stale_events']}"
        )


def plot(rows: list[dict[str, object]], base: tuple[float, float], margin: float | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = sorted({str(r["transport"]) for r in rows})
    fig, axes = plt.subplots(1, len(kinds), figsize=(6 * len(kinds), 4), squeeze=False)
    for ax, kind in zip(axes[0], kinds, strict=True):
        for (loss, predict), mark in zip(
            itertools.product(sorted({r["loss"] for r in rows}), (True, False)), itertools.cycle("osd^v<>")
        ):
            pts = sorted((r["delay_ms"], r["final_error"]) for r in rows
                         if r["transport"] == kind and r["loss"] == loss and r["predict"] == predict)  # fmt: skip
            if pts:
                ax.plot(*zip(*pts, strict=True), marker=mark, ls="-" if predict else "--",
                        label=f"loss {loss:.0%}, {'predict' if predict else 'no prediction'}")  # fmt: skip
        ax.axhline(base[0], color="k", lw=0.8, label="centralised run")
        if margin is not None:
            ax.axvline(1e3 * margin, color="r", lw=0.8, label="check's delay margin")
        ax.set_yscale("log")
        ax.set_xlabel("added delay per message (ms)")
        ax.set_ylabel("final formation error (m)")
        ax.set_title(f"enclosing over {kind}, 6 agent processes, 50 Hz")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "runtime_error_vs_delay.png", dpi=100)


def main(argv: list[str]) -> int:
    duration = float(argv[argv.index("--duration") + 1]) if "--duration" in argv else 12.0
    quick = "--quick" in argv
    if "--inner-dds" in argv:
        grid("dds", duration, quick)
        return 0
    import corral
    from corral.report import check_report

    pb = corral.assemble(corral.load("enclosing", [f"duration={duration}"]))
    base = _errors(corral.simulate(pb))
    margin = check_report(pb)["sampled_data"]["delay_margin_s"]
    kinds = [a for a in argv if a in ("zenoh", "dds")] or ["zenoh", "dds"]
    rows: list[dict[str, object]] = []
    if "zenoh" in kinds:
        rows += grid("zenoh", duration, quick)
    if "dds" in kinds:
        rows += _in_namespace(duration, quick)
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    table(rows, base, margin)
    if rows:
        plot(rows, base, margin)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
