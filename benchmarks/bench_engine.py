"""Benchmarks of the compiled engine (issue 9).  Prints numbers; every ratio is
measured in one run against a baseline timed in the same run.

    .venv/bin/python benchmarks/bench_engine.py            # everything (a few minutes)
    .venv/bin/python benchmarks/bench_engine.py enclosing  # Experiment 1 only
    .venv/bin/python benchmarks/bench_engine.py swarm      # the built-in swarm at 1e4 and 1e5 followers
    .venv/bin/python benchmarks/bench_engine.py scale      # cost per robot-step, N = 1e2 .. 1e6, and the plot
    .venv/bin/python benchmarks/bench_engine.py compile    # first-run compile time (fresh numba cache)

Rows:

- enclosing: Experiment 1 (``enclosing``, 60 s at dt = control period = 1 ms,
  60 000 steps) with the double integrator and with the unicycle: corral's
  compiled engine (``wall_time_s``), the reference engine, and the baseline, a
  plain per-step NumPy loop of the same closed loop written as a competent
  user would (dense Laplacian, RK4 with zero-order hold, the summary's
  measures; about 40 array calls a step for the double integrator, about 130
  for the unicycle with its limits in every RK4 stage).  Both engines are
  checked against the baseline's final state.
- swarm: the built-in ``swarm`` scenario (unicycles in subgroups of 10 on a grid,
  control at 50 Hz, plant at 100 Hz) at 10^4 and 10^5 followers, through the
  scenario and assembly path: follower-steps per second of ``wall_time_s`` and
  memory per robot besides the log (tracemalloc peak of the run, minus the log).
- scale: rings of 10 followers around their own static target (a chain from
  the informed follower, every follower also hearing its predecessor), N = 1e2
  to 1e6 followers, 60 steps: nanoseconds per robot-step and follower-steps per
  second, with both plants; memory per robot besides the log.  The problem
  arrays are built directly with :func:`corral.sim.compiled.pack_arrays` (the
  scenario and assembly path keeps dense N x N matrices); a 10-robot ring is
  assembled and designed once for its gains.  Writes
  ``benchmarks/cost_per_robot_step.png`` (log-log).
- compile: the first run after install, compilation included, with an empty
  numba cache (``NUMBA_CACHE_DIR`` set to a fresh directory), then a second
  process that loads the cache.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

import corral
from corral.formation import Ring
from corral.law import ControlLaw
from corral.model import B as B_MAT
from corral.problem import Problem
from corral.sim import compiled
from corral.sim.engine import build_loop, run_loop

HERE = Path(__file__).resolve().parent
#: the plain loop is the textbook law, gamma(t_k) held: the compiled and reference engines run
#: the same feed-forward (the default, exact for the zero-order hold, differs by ~1e-6)
EXPERIMENT_1 = ["dt=0.001", "control_rate=1000", "controller.feedforward=continuous"]


# ----------------------------------------------------------------------------- the baseline


def _rings(pb: Problem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-follower (radius, angular speed, phase at t = 0) of ring formations."""
    M = pb.network.M
    r, w, ph = np.zeros(M), np.zeros(M), np.zeros(M)
    for idx, f in pb.formation.parts:
        assert isinstance(f, Ring), "the baseline knows ring formations only"
        ix = list(idx)
        r[ix], w[ix] = f.radius, f.angular_speed
        ph[ix] = f.rotation + 2.0 * np.pi * np.arange(f.size) / f.size
    return r, w, ph


def plain_loop(pb: Problem) -> dict[str, Any]:
    """The closed loop of ``pb`` as a plain per-step NumPy loop (static targets, ring
    formations): what a user would write without corral.  Returns its final state,
    measures and logs."""
    sc, d = pb.scenario, pb.require()
    M = pb.network.M
    L1, L2, S = np.asarray(pb.network.L1), np.asarray(pb.network.L2), pb.steady.S  # type: ignore[union-attr]
    K, BtP, c, mu, kappa = d.K, B_MAT.T @ d.P, d.c, d.mu, d.kappa
    r, w, ph = _rings(pb)
    xE = pb.targets.states(0.0)  # static targets
    dt, hold, steps, every = sc.dt, sc.hold, sc.steps, sc.log_every
    rob = pb.robots
    l, m, J = rob.head_offset, rob.mass, rob.inertia
    vmax, wmax, fmax, tmax = rob.max_speed, rob.max_angular_speed, rob.max_force, rob.max_torque
    unicycle = sc.dynamics == "unicycle"
    A = np.array([[0.0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]])
    n_log = steps // every + 2
    log_x, log_u, log_xi, log_ref = (np.zeros((n_log, M, 4)), np.zeros((n_log, M, 2)), np.zeros((n_log, M, 4)),
                                     np.zeros((n_log, M, 4)))  # fmt: skip
    s = np.zeros((M, 5))
    s[:, :3] = pb.pose0
    x = pb.x0.copy()
    u = np.zeros((M, 2))
    effort = variation = 0.0
    saturated, closest, n = 0, np.inf, 0
    sat = False

    def uni_f(q: np.ndarray) -> np.ndarray:
        nonlocal sat
        v, om = q[:, 3], q[:, 4]
        vc, wc = np.clip(v, -vmax, vmax), np.clip(om, -wmax, wmax)
        co, si = np.cos(q[:, 2]), np.sin(q[:, 2])
        f = m * (u[:, 0] * co + u[:, 1] * si + l * wc * wc)
        tau = J * ((u[:, 1] * co - u[:, 0] * si - vc * wc) / l)
        fc, tc = np.clip(f, -fmax, fmax), np.clip(tau, -tmax, tmax)
        sat = sat or bool((vc != v).any() or (wc != om).any() or (fc != f).any() or (tc != tau).any())
        return np.column_stack((vc * co, vc * si, wc, fc / m, tc / J))

    for k in range(steps + 1):
        t = k * dt
        update = k % hold == 0 and k < steps
        log = k % every == 0 or k == steps
        if update or log:
            if unicycle:
                co, si = np.cos(s[:, 2]), np.sin(s[:, 2])
                x = np.column_stack(
                    (
                        s[:, 0] + l * co,
                        s[:, 3] * co - l * s[:, 4] * si,
                        s[:, 1] + l * si,
                        s[:, 3] * si + l * s[:, 4] * co,
                    )
                )
            a = ph + w * t
            ca, sa = np.cos(a), np.sin(a)
            h = np.column_stack((r * ca, -r * w * sa, r * sa, r * w * ca))
            xi = L1 @ (x - h) + L2 @ xE
        if update:
            sw = xi @ BtP.T
            nrm = np.hypot(sw[:, 0], sw[:, 1])[:, None]
            u_new = (
                c * (xi @ K.T) + np.column_stack((-r * w * w * ca, -r * w * w * sa)) - mu * sw / np.maximum(nrm, kappa)
            )
            if k > 0:
                variation += np.sqrt(((u_new - u) ** 2).sum(axis=1)).sum()
            u = u_new
        if log:
            log_x[n], log_u[n], log_xi[n], log_ref[n] = x, u, xi, h + S @ xE
            n += 1
        if k == steps:
            break
        if unicycle:  # RK4, the actuator and the limits inside every stage, the speeds clipped after
            sat = False
            k1 = uni_f(s)
            k2 = uni_f(s + 0.5 * dt * k1)
            k3 = uni_f(s + 0.5 * dt * k2)
            k4 = uni_f(s + dt * k3)
            s = s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            vw = np.clip(s[:, 3:], -np.column_stack((vmax, wmax)), np.column_stack((vmax, wmax)))
            saturated += sat or bool((vw != s[:, 3:]).any())
            s[:, 3:] = vw
            centres = s[:, :2]
        else:  # RK4 of x' = A x + B u with u held
            bu = u @ B_MAT.T
            k1 = x @ A.T + bu
            k2 = (x + 0.5 * dt * k1) @ A.T + bu
            k3 = (x + 0.5 * dt * k2) @ A.T + bu
            k4 = (x + dt * k3) @ A.T + bu
            x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            centres = x[:, [0, 2]]
        effort += (u * u).sum() * dt
        diff = centres[:, None, :] - centres[None, :, :]
        dist = np.sqrt((diff * diff).sum(axis=-1)) + np.diag(np.full(M, np.inf))
        closest = min(closest, dist.min())
    return {
        "x": log_x[:n],
        "u": log_u[:n],
        "xi": log_xi[:n],
        "ref": log_ref[:n],
        "effort": effort,
        "variation": variation,
        "saturated": saturated,
        "min_distance": closest,
    }


def best_of(fn: Any, repeat: int) -> tuple[float, Any]:
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


# ----------------------------------------------------------------------------- Experiment 1


def bench_enclosing(repeat: int = 3) -> None:
    print("Experiment 1 (enclosing, 60 s at dt = control period = 1 ms, 60 000 steps); best of", repeat)
    print(f"{'plant':18s} {'plain loop s':>13s} {'reference s':>12s} {'compiled s':>11s} {'plain/compiled':>15s}")
    for dyn in ("double-integrator", "unicycle"):
        pb = corral.assemble(corral.load("enclosing", [*EXPERIMENT_1, f"dynamics={dyn}"]))
        t_plain, base = best_of(lambda pb=pb: plain_loop(pb), repeat)
        loop = build_loop(pb)
        comp = min(
            (compiled.run_compiled(pb, pb.pose0[None], loop=loop) for _ in range(repeat + 2)),
            key=lambda o: o.wall_time_s,
        )
        ref = run_loop(loop, pb.pose0[None])  # once: it is the slow one
        for name, out in (("compiled", comp), ("reference", ref)):
            got = out.recorder.arrays(0)
            err = max(float(np.abs(got[k] - base[k]).max()) for k in ("u", "xi", "ref"))
            err = max(err, float(np.abs(got["x"][:, : pb.network.M] - base["x"]).max()))
            assert err < 1e-6, f"{name} differs from the baseline by {err:g}"
            assert abs(float(out.min_distance[0]) - base["min_distance"]) < 1e-9
            assert int(out.saturated[0]) == base["saturated"], (name, int(out.saturated[0]), base["saturated"])
        w = comp.wall_time_s
        print(f"{dyn:18s} {t_plain:13.3f} {ref.wall_time_s:12.3f} {w:11.4f} {t_plain / w:15.0f}")
        per = w / (pb.scenario.steps * pb.network.M) * 1e9
        print(f"{'':18s} reference/compiled {ref.wall_time_s / w:.0f}; compiled {per:.0f} ns per robot-step")


# ----------------------------------------------------------------------------- scale


def ring_gains(dynamics: str) -> tuple[Problem, ControlLaw]:
    """A 10-robot ring around one target, assembled and designed (its law serves every ring)."""
    lines = [
        'name = "ring10"',
        "duration = 1.0",
        "dt = 0.01",
        "control_rate = 50.0",
        f'dynamics = "{dynamics}"',
        "[controller]",
        "mu = 0.05",
        "[[targets]]",
        'id = "T"',
        "position = [0.0, 0.0]",
        "[[subgroups]]",
        'id = "G"',
        'targets = ["T"]',
        'formation = { shape = "circle", radius = 0.5, angular_speed = 0.1 }',
    ]
    for i in range(10):
        a = 2 * np.pi * i / 10
        lines += ["[[followers]]", f'id = "R{i}"', 'subgroup = "G"', f"pose = [{np.cos(a):.3f}, {np.sin(a):.3f}, 0.0]"]
    lines += ["[[edges]]", 'from = "T"', 'to = "R0"']
    for i in range(1, 10):
        lines += ["[[edges]]", f'from = "R{i - 1}"', f'to = "R{i}"']
    path = Path(tempfile.mkdtemp()) / "ring10.toml"
    path.write_text("\n".join(lines) + "\n")
    pb = corral.assemble(corral.load(str(path)))
    return pb, ControlLaw.from_design(pb.require())


def ring_problem(N: int, dynamics: str, steps: int) -> tuple[compiled.Packed, np.ndarray]:
    """N followers in rings of 10 on a square grid of targets 2 m apart, as packed arrays."""
    import scipy.sparse

    _, law = ring_gains(dynamics)
    g = N // 10
    side = int(np.ceil(np.sqrt(g)))
    centres = 2.0 * np.stack([np.arange(g) % side, np.arange(g) // side], axis=1).astype(float)
    i = np.arange(N)
    j = i % 10
    rows = np.concatenate([i[j > 0]])
    W_F = scipy.sparse.csr_array((np.ones(rows.size), (rows, rows - 1)), shape=(N, N))
    first = i[j == 0]
    W_T = scipy.sparse.csr_array((np.ones(first.size), (first, first // 10)), shape=(N, g))
    S = scipy.sparse.csr_array((np.ones(N), (i, i // 10)), shape=(N, g))
    formation = np.tile(compiled.ring_rows(10, 0.5, 0.1), (g, 1))
    target = np.zeros((g, 7))
    target[:, 1:3] = centres
    inf = np.inf
    robot = np.tile([0.03, 0.2, 1.6e-4, inf, inf, inf, inf], (N, 1))
    pk = compiled.pack_arrays(
        robot=robot,
        formation=formation,
        target=target,
        legs=np.zeros((0, 9)),
        W_F=W_F,
        W_T=W_T,
        S=S,
        law=law,
        steps=steps,
        dt=0.01,
        hold=2,
        log_every=steps,
        unicycle=dynamics == "unicycle",
        names=tuple(f"R{k}" for k in range(N)),
        growth=1000.0,
        min_error=1.0,
    )
    rng = np.random.default_rng(0)
    a = 2 * np.pi * j / 10
    pose = np.zeros((1, N, 3))
    pose[0, :, 0] = centres[i // 10, 0] + 0.7 * np.cos(a) + rng.uniform(-0.05, 0.05, N)
    pose[0, :, 1] = centres[i // 10, 1] + 0.7 * np.sin(a) + rng.uniform(-0.05, 0.05, N)
    pose[0, :, 2] = rng.uniform(-np.pi, np.pi, N)
    return pk, pose


def bench_swarm(sizes: tuple[int, ...] = (10_000, 100_000), duration: float = 2.0) -> None:
    """The built-in ``swarm`` (unicycles, control every 2nd step, log every 10th) at N followers,
    through the scenario and assembly path, on the compiled engine."""
    print(f"swarm (built-in, unicycles, 10 per subgroup), {duration:g} s simulated; best of 3")
    print(f"{'N':>9s} {'assemble s':>11s} {'wall_time_s':>12s} {'follower-steps/s':>17s} {'bytes/robot':>12s}")
    small = corral.assemble(corral.load("swarm", ["duration=0.1"]))
    compiled.run_compiled(small, small.pose0[None], loop=build_loop(small))  # numba's cache loaded, not measured
    for N in sizes:
        t0 = time.perf_counter()
        pb = corral.assemble(
            corral.load("swarm", [f"swarm.subgroups={N // 10}", "swarm.size=10", f"duration={duration}"])
        )
        t_asm = time.perf_counter() - t0
        loop = build_loop(pb)
        steps = pb.scenario.steps
        tracemalloc.start()
        out = compiled.run_compiled(pb, pb.pose0[None], loop=loop)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        assert out.status == ["complete"], out.status
        best = min(
            [out.wall_time_s] + [compiled.run_compiled(pb, pb.pose0[None], loop=loop).wall_time_s for _ in range(2)]
        )
        log = sum(a.nbytes for a in out.recorder.channels.values())
        print(f"{N:9d} {t_asm:11.2f} {best:12.3f} {N * steps / best:17.3g} {(peak - log) / N:12.0f}")


def bench_scale(sizes: tuple[int, ...] = (100, 1000, 10_000, 100_000, 1_000_000), steps: int = 60) -> None:
    print(f"scale: rings of 10 followers, {steps} steps (control every 2nd step, logged at the first and last)")
    print(f"{'N':>9s} {'plant':18s} {'ns/robot-step':>14s} {'follower-steps/s':>17s} {'bytes/robot':>12s}")
    table: dict[str, list[tuple[int, float]]] = {}
    for dyn in ("double-integrator", "unicycle"):
        for N in sizes:
            pk, pose = ring_problem(N, dyn, steps)
            compiled.run_packed(pk, pose)  # warm caches
            tracemalloc.start()
            out = compiled.run_packed(pk, pose)
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            best = min([out.wall_time_s] + [compiled.run_packed(pk, pose).wall_time_s for _ in range(2)])
            assert out.status == ["complete"], out.status
            log = sum(a.nbytes for a in out.recorder.channels.values())
            per = best / (N * steps)
            table.setdefault(dyn, []).append((N, per))
            print(f"{N:9d} {dyn:18s} {per * 1e9:14.1f} {1 / per:17.3g} {(peak - log) / N:12.0f}")
    plot(table)


def plot(table: dict[str, list[tuple[int, float]]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for dyn, rows in table.items():
        n, c = np.array(rows).T
        ax.loglog(n, c * 1e9, "o-", label=dyn)
    ax.set_xlabel("followers N")
    ax.set_ylabel("ns per robot-step")
    ax.set_title("compiled engine: cost per robot-step (rings of 10)")
    ax.set_ylim(1, 1000)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    out = HERE / "cost_per_robot_step.png"
    fig.savefig(out, dpi=120)
    print(f"wrote {out.relative_to(HERE.parent)}")


# ----------------------------------------------------------------------------- compile time

_FIRST_RUN = """
import time
t0 = time.perf_counter()
import corral
from corral.sim import compiled
from corral.sim.engine import build_loop
pb = corral.assemble(corral.load("enclosing", ["duration=1"]))
out = compiled.run_compiled(pb, pb.pose0[None], loop=build_loop(pb))
assert out.status == ["complete"]
print(time.perf_counter() - t0)
"""


def bench_compile() -> None:
    with tempfile.TemporaryDirectory() as cache:
        env = os.environ | {"NUMBA_CACHE_DIR": cache}
        times = []
        for _ in range(2):
            done = subprocess.run(
                [sys.executable, "-c", _FIRST_RUN], env=env, capture_output=True, text=True, check=True
            )
            times.append(float(done.stdout.strip().splitlines()[-1]))
    print(f"first run with an empty numba cache (import, compile, 1 s of enclosing): {times[0]:.1f} s")
    print(f"second run (the cache loaded): {times[1]:.2f} s")


def main() -> None:
    what = sys.argv[1:] or ["enclosing", "swarm", "scale", "compile"]
    print(f"machine: {os.cpu_count()} cores, {_cpu()}; Python {sys.version.split()[0]}, numpy {np.__version__}, "
          f"numba {_numba_version()}")  # fmt: skip
    if "enclosing" in what:
        bench_enclosing()
    if "swarm" in what:
        bench_swarm()
    if "scale" in what:
        bench_scale()
    if "compile" in what:
        bench_compile()


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def _numba_version() -> str:
    import numba

    return str(numba.__version__)


if __name__ == "__main__":
    main()
