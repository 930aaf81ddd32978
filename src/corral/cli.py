"""The ``corral`` command: ``list``, ``check``, ``run`` and ``sweep``.

Exit codes: 0 success; 2 a user's mistake (bad scenario, failed assumptions,
bad arguments), one line on stderr and nothing written; 1 a run that diverged
(what was computed is written); 130 interrupted by Ctrl-C (what was computed is
written, marked partial).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import AssumptionError, CorralError, FeasibilityError

if TYPE_CHECKING:
    from .problem import Problem
    from .scenario import Scenario

EXIT_OK, EXIT_DIVERGED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def _parser() -> argparse.ArgumentParser:
    from .law import LAWS

    p = argparse.ArgumentParser(prog="corral", description="Group coordinated control of networked mobile robots.")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the built-in scenarios")
    c = sub.add_parser("check", help="check a scenario's assumptions and show the design")
    c.add_argument("scenario", help="a scenario file or a built-in name")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field")
    r = sub.add_parser("run", help="simulate a scenario and write its results")
    r.add_argument("scenario", help="a scenario file or a built-in name")
    r.add_argument("--out", type=Path, default=None, help="output folder (default runs/NAME)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field (repeatable)")
    r.add_argument("--law", choices=LAWS, help="override controller.law")
    r.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    w = sub.add_parser("sweep", help="run a scenario over a grid of parameters and seeds")
    w.add_argument("scenario", help="a scenario file or a built-in name")
    w.add_argument("--param", action="append", default=[], metavar="KEY=START:STOP:COUNT|KEY=v1,v2,...")
    w.add_argument("--seeds", type=int, default=1, metavar="N", help="run every grid point with seeds 0..N-1")
    w.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field (repeatable)")
    w.add_argument("--out", type=Path, default=None, help="output folder (default runs/NAME-sweep)")
    w.add_argument("--workers", type=int, default=None, metavar="N", help="processes (default one per core)")
    w.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    return p


def _err(msg: str) -> None:
    print(f"corral: error: {msg}", file=sys.stderr)


def _assemble(sc: Scenario) -> Problem:
    """Assemble, naming the file when the graph itself is malformed."""
    from .problem import assemble

    try:
        return assemble(sc)
    except AssumptionError as e:
        raise CorralError(f"{sc.source}: edges: {e.problem}") from None
    except FeasibilityError as e:
        raise CorralError(f"{sc.source}: subgroups[{e.subgroup}].formation: {e}") from None


def cmd_list() -> int:
    from .scenario import builtin_names, load

    for name in builtin_names():
        sc = load(name)
        print(f"{name:16s} {sc.description}")
    return EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    from .report import check_report, format_report
    from .scenario import load

    pb = _assemble(load(args.scenario, args.set))
    from .io import clean

    rep = check_report(pb)
    if args.json:
        print(json.dumps(clean(rep), indent=2))
    else:
        print(format_report(rep))
    return EXIT_OK if rep["ok"] else EXIT_USAGE


class _Progress:
    """Prints the start line on the engine's first call (inside its Ctrl-C
    protection, so an interrupt from then on always writes partial results) and
    drives a tqdm bar when stderr is a terminal and the run lasts over a second."""

    def __init__(self, quiet: bool, banner: str) -> None:
        self.quiet, self.banner = quiet, banner
        self.bar: Any = None
        self.started = False

    def __call__(self, k: int, steps: int) -> None:
        if not self.started:
            self.started = True
            if self.quiet:
                return
            print(self.banner, file=sys.stderr, flush=True)
            if sys.stderr.isatty():
                from tqdm import tqdm

                delay = float(os.environ.get("CORRAL_PROGRESS_DELAY", "1.0"))  # tests set 0
                self.bar = tqdm(total=steps, unit="step", delay=delay, file=sys.stderr, leave=False)
        if self.bar is not None:
            self.bar.update(k - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def cmd_run(args: argparse.Namespace) -> int:
    from . import io, runs
    from .scenario import load
    from .sim.engine import simulate

    overrides = list(args.set) + ([f"controller.law={args.law}"] if args.law else [])
    sc = load(args.scenario, overrides)
    pb = _assemble(sc)
    try:
        pb.require()
    except CorralError as e:
        raise CorralError(f"{sc.source}: {e}") from None
    out: Path = args.out if args.out is not None else Path("runs") / sc.name
    out.mkdir(parents=True, exist_ok=True)  # fail before simulating, not after
    progress = _Progress(
        args.quiet, f"corral: simulating {sc.name}: {sc.steps} steps of {sc.dt:g} s, {pb.network.M} robots"
    )
    try:
        res = simulate(pb, progress=progress)
    finally:
        progress.close()

    with io.deferred_interrupt() as interrupted:  # a Ctrl-C now waits until every file is written
        runs.save(res, out)
    if interrupted[0] and res.status == "complete":
        _err(f"interrupted while writing; the complete results are in {out}")
        return EXIT_INTERRUPTED
    if not args.quiet:
        print(_paragraph(io.clean(res.summary()), out))
    if res.status == "diverged":
        _err(f"{res.error} (partial results in {out})")
        return EXIT_DIVERGED
    if res.status == "interrupted":
        _err(f"{res.error}; partial results in {out}")
        return EXIT_INTERRUPTED
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import command

    def note(msg: str) -> None:
        print(f"corral: {msg}", file=sys.stderr, flush=True)

    return command(
        args.scenario, args.param, args.seeds, args.set, args.out, workers=args.workers, quiet=args.quiet, note=note
    )


def _paragraph(s: dict[str, Any], out: Path) -> str:
    tc = s["convergence_time"]
    conv = (
        f"converged (max error below {s['tolerance']:g} m) at t = {tc:.2f} s"
        if tc is not None
        else f"did not converge to within {s['tolerance']:g} m"
    )
    state = "" if s["status"] == "complete" else f" [{s['status'].upper()}: partial]"
    md = s["min_distance"] if s["min_distance"] is not None and math.isfinite(s["min_distance"]) else None

    def g3(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3g}"

    return (
        f"{s['scenario']}{state}: {s['dynamics']} robots, {s['law']} law, c = {s['c']:.4g}; "
        f"{s['steps']} steps ({s['simulated_time']:.2f} s simulated) in {s['wall_time_s']:.2f} s. "
        f"The formation {conv}; final error {g3(s['final_error'])} m, final |xi_F| {g3(s['xi_norm_final'])}; "
        f"closest robots {'n/a' if md is None else f'{md:.3f} m'} apart; {s['saturated_steps']} saturated steps. "
        f"Results in {out}/."
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "list":
            return cmd_list()
        if args.command == "check":
            return cmd_check(args)
        if args.command == "sweep":
            return cmd_sweep(args)
        return cmd_run(args)
    except CorralError as e:
        _err(str(e))
        return EXIT_USAGE
    except BrokenPipeError:  # e.g. `corral check x | head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as e:
        _err(f"{e.filename or ''}: {e.strerror or e}")
        return EXIT_USAGE
    except KeyboardInterrupt:
        _err("interrupted")
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
