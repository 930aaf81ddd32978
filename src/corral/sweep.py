"""Parameter sweeps: one scenario over a grid of swept keys times seeds.

``corral sweep SCENARIO --param KEY=START:STOP:COUNT --param KEY=v1,v2,... --seeds N``
runs every point of the grid (the product of the ``--param`` values, the first
key outermost) with the seeds ``0..N-1``.  The pieces:

- :func:`parse_param` and :func:`plan`, pure but for reading the scenario: the
  ``--param`` specs become a grid; every grid point is validated exactly as
  ``--set`` would (a bad value gets the ``--set`` message, naming the
  ``--param`` argument) and assembled once, as ``corral run`` assembles it
  (a point that ``run`` refuses refuses the sweep, unless ``force``), so a
  sweep that cannot run fails before anything runs; at most :data:`MAX_RUNS`
  runs, counted before anything is made;
- :func:`run`: the runs of one grid point differ only in their seed, so they
  share one problem and go along the batch axis of one
  :func:`~corral.sim.engine.simulate_seeds` call per chunk of seeds (copy b is
  exactly ``corral run`` with that seed); the chunks are mapped over any
  :class:`concurrent.futures.Executor` (default: one worker per core, threads of
  this process where the compiled engine runs every point, since its kernel
  releases the GIL and the threads then share the problems, the compiled code
  and the memory of the logs; a process pool otherwise; ``workers=1`` runs in
  this process; a dask.distributed ``client.get_executor()`` or a Ray executor
  runs them on a cluster, :mod:`corral.cluster` for ``--cluster``), and the
  workers send back one row per run, never arrays, each with the warnings of
  ``corral run`` of its point (:func:`run_warnings`); a point whose stages
  hold fewer copies (the rigid-body world: one, :func:`batch_limit`) is cut
  in batches of that many;
- :func:`write_csv` (``runs.csv``: ``run``, ``seed``, each swept key, then every
  metric of ``summary.json``) and :func:`write_plot` (``sweep.png``, via
  :func:`corral.viz.sweep.plot_sweep`).

Run ``r`` is grid point ``r // N`` with seed ``seeds[r % N]``.  ``wall_time_s``
of a row is the wall time of the batch it ran in.
"""

from __future__ import annotations

import csv
import io as _io
import itertools
import json
import math
import os
import re
import signal
import threading
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import io
from .errors import AssumptionError, CorralError, FeasibilityError, ScenarioError
from .scenario.dump import value as toml_value

if TYPE_CHECKING:
    from .problem import Problem
    from .sim.control import RunControl
    from .sim.result import Result

#: A row of ``runs.csv``: column name to plain value (numbers, strings, None).
Row = dict[str, Any]
ProgressFn = Callable[[int, int], None]
#: Most copies in one batch (a chunk of one grid point's seeds; 64 copies of
#: ``enclosing`` log 70 MB, and a worker's next batch reuses that memory).
MAX_BATCH = 64
#: Most robot-copies in one batch (bounds a batch's logs for large teams).
MAX_BATCH_ROBOTS = 2**15
#: Most runs in one sweep.
MAX_RUNS = 10**7
#: How often (s) a sweep under a run control looks at it while its batches run.
POLL_S = 0.1
_RANGE = re.compile(r"([^:,\[\]{}\"']+):([^:,\[\]{}\"']+):([^:,\[\]{}\"']+)")
_SYNTAX = "must look like KEY=START:STOP:COUNT or KEY=v1,v2,... (e.g. --param controller.mu=0:0.2:5)"


class SweepLost(CorralError):
    """Runs lost with a cluster's worker during :func:`run`; ``rows`` are those that finished.

    Parameters
    ----------
    rows : list of dict
        The rows of the runs that finished, in run order.
    runs : list of int
        The run numbers lost.
    reason : str
        Why, in one line (the cluster's).
    """

    def __init__(self, rows: list[Row], runs: list[int], reason: str) -> None:
        self.rows, self.runs, self.reason = rows, runs, reason
        super().__init__(f"{len(runs)} run{'s' if len(runs) != 1 else ''} lost on the dask cluster: {reason}")


class SweepInterrupted(CorralError):
    """Ctrl-C or a stop request during :func:`run`; ``rows`` are the runs that had finished.

    Parameters
    ----------
    rows : list of dict
        The rows of the runs that had finished, in run order.
    """

    def __init__(self, rows: list[Row]) -> None:
        self.rows = rows
        super().__init__(f"interrupted after {len(rows)} runs")


# ----------------------------------------------------------------------------- the grid


@dataclass(frozen=True)
class Param:
    """One swept key: its values, their texts and the ``--param`` argument.

    Attributes
    ----------
    key : str
        The dotted scenario key (``controller.mu``).
    values : tuple
        The values as TOML reads them, for the CSV and the plot.
    texts : tuple of str
        The values as ``--set`` takes them.
    spec : str
        The ``--param`` argument, for messages.
    """

    key: str
    values: tuple[Any, ...]
    texts: tuple[str, ...]
    spec: str

    @property
    def where(self) -> str:
        """How messages name the argument."""
        return where(self.spec)


def printable(s: str, limit: int = 40) -> str:
    """``s`` for a one-line message: what is not printable escaped, at most ``limit`` characters."""
    out = "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in s)
    return out if len(out) <= limit else out[: limit - 3] + "..."


def where(spec: str) -> str:
    """How messages name the ``--param`` argument ``spec``."""
    return f"--param {printable(spec, 80)}"


def _toml(text: str) -> Any:
    """A TOML value, or the text itself (as ``--set`` reads a bare word)."""
    try:
        doc = tomllib.loads(f"v = {text}")
    except (tomllib.TOMLDecodeError, RecursionError):
        return text
    return doc.get("v", text) if set(doc) == {"v"} else text


def _number(text: str, spec: str, key: str, what: str) -> int | float:
    v = _toml(text.strip())
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ScenarioError(where(spec), key, f"{what} must be a finite number, got {printable(text.strip())!r}")
    return v


def split_values(text: str) -> list[str]:
    """``text`` split at the commas outside brackets, braces and quotes.

    Examples
    --------
    >>> split_values("[0,0,1],[0,0,2]")  # two values
    ['[0,0,1]', '[0,0,2]']
    """
    out, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            if ch == quote and text[i - 1] != "\\":
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(text[start:i])
            start = i + 1
    out.append(text[start:])
    return out


def parse_param(spec: str) -> Param:
    """One ``--param`` argument as a :class:`Param`.

    Parameters
    ----------
    spec : str
        ``KEY=START:STOP:COUNT`` (COUNT evenly spaced numbers from START to STOP,
        whole numbers when START and STOP are and the step is) or
        ``KEY=v1,v2,...`` (TOML values, as ``--set`` takes them).

    Returns
    -------
    Param
        The key and its values.

    Raises
    ------
    ScenarioError
        For a malformed argument, naming it (a key swept by ``--seeds``, an empty
        value, a COUNT that is not a whole number >= 1 or over :data:`MAX_RUNS`).

    Examples
    --------
    >>> parse_param("robots.count=2:8:4").values
    (2, 4, 6, 8)
    >>> parse_param("controller.mu=0.05,0.1").texts
    ('0.05', '0.1')
    """
    key, sep, rest = spec.partition("=")
    key, rest = key.strip(), rest.strip()
    if not sep or not key:
        raise ScenarioError(where(spec), "", _SYNTAX)
    if not all(key.split(".")):
        raise ScenarioError(where(spec), printable(key), "the key has an empty part (keys look like controller.mu)")
    if key == "seed":
        raise ScenarioError(where(spec), key, "is swept by --seeds N (seeds 0..N-1)")
    if not rest:
        raise ScenarioError(where(spec), printable(key), f"has no values; {_SYNTAX}")
    m = _RANGE.fullmatch(rest)
    if m is not None:
        start = _number(m[1], spec, key, "START")
        stop = _number(m[2], spec, key, "STOP")
        count = _toml(m[3].strip())
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ScenarioError(where(spec), key, f"COUNT must be a whole number >= 1, got {printable(m[3].strip())!r}")
        if count > MAX_RUNS:
            raise ScenarioError(where(spec), key, f"COUNT must be at most {MAX_RUNS}, got {count}")
        values: list[Any] = [start + (stop - start) * i / (count - 1) for i in range(count)] if count > 1 else [start]
        if count > 1:
            values[-1] = stop
        if isinstance(start, int) and isinstance(stop, int) and all(float(v).is_integer() for v in values):
            values = [int(v) for v in values]
        else:
            values = [float(v) for v in values]
        return Param(key, tuple(values), tuple(toml_value(v) for v in values), spec)
    texts = [t.strip() for t in split_values(rest)]
    for i, t in enumerate(texts):
        if not t:
            raise ScenarioError(where(spec), key, f"value {i + 1} is empty; {_SYNTAX}")
    return Param(key, tuple(_toml(t) for t in texts), tuple(texts), spec)


@dataclass(frozen=True)
class Point:
    """One point of the grid: its values, the overrides that make it, and its problem.

    Attributes
    ----------
    index : int
        The point's place in the grid (the first key outermost).
    values : tuple
        One value per swept key.
    overrides : tuple of str
        The ``KEY=VALUE`` overrides that make it.
    problem : Problem
        Its assembled problem.
    max_batch : int
        The most copies one batch of it holds (:func:`batch_limit`: 1 for the
        rigid-body world).
    """

    index: int
    values: tuple[Any, ...]
    overrides: tuple[str, ...]
    problem: Problem
    max_batch: int = MAX_BATCH


@dataclass(frozen=True)
class Plan:
    """A validated sweep: every grid point assembled, the seeds of each.

    Attributes
    ----------
    source : str
        The scenario (a file or built-in name).
    name : str
        The scenario's name.
    params : tuple of Param
        The swept keys.
    seeds : tuple of int
        The seeds of every point.
    points : tuple of Point
        The grid points, in run order.
    """

    source: str
    name: str
    params: tuple[Param, ...]
    seeds: tuple[int, ...]
    points: tuple[Point, ...]

    @property
    def keys(self) -> tuple[str, ...]:
        """The swept keys, in grid order."""
        return tuple(p.key for p in self.params)

    @property
    def total(self) -> int:
        """Number of runs."""
        return len(self.points) * len(self.seeds)

    @property
    def warnings(self) -> tuple[str, ...]:
        """What is wrong with the sweep as a whole (its runs' own warnings are in their rows).

        Several seeds of a scenario that randomises nothing (no ``[randomize]``
        half-width is non-zero at any grid point) run identical copies.
        """
        n = len(self.seeds)
        if n > 1 and not any(pt.problem.scenario.randomize.active for pt in self.points):
            return (
                f"--seeds {n}: {self.name} randomises nothing (every [randomize] half-width is 0), so its {n} "
                "seeds run identical copies of every grid point; add [randomize] pose or target_position "
                "(--set randomize.pose=[0.05,0.05,0.1]), or use --seeds 1",
            )
        return ()

    @property
    def steps(self) -> int:
        """Scenario-steps of the whole sweep (plant steps summed over the runs)."""
        return sum(p.problem.scenario.steps for p in self.points) * len(self.seeds)


def _assemble(source: str, overrides: Sequence[str], params: Sequence[Param], items: Sequence[str]) -> Problem:
    """Load and assemble one grid point, as ``corral run`` does (its refusal aside: :func:`plan`).

    ``items`` are its ``KEY=VALUE`` overrides, one per param; errors are as
    ``corral run`` gives them, naming the ``--param`` or the point.
    """
    from .problem import assemble
    from .scenario import load

    at = f" (at the sweep point {', '.join(items)})" if params else ""
    try:
        sc = load(source, [*overrides, *items])
    except ScenarioError as e:
        culprit = getattr(e, "override", None)  # the --set argument a validation error names
        for p, item in zip(params, items, strict=True):
            named = culprit == item if culprit is not None else _inside(e.field, p.key)
            if named:
                raise ScenarioError(p.where, e.field, e.problem) from None
        if not at:
            raise
        raise ScenarioError(e.source, e.field, e.problem + at) from None  # a rule between fields: say which point
    try:
        pb = assemble(sc)
    except AssumptionError as e:
        raise CorralError(f"{sc.source}: edges: {e.problem}{at}") from None
    except FeasibilityError as e:
        raise CorralError(f"{sc.source}: subgroups[{e.subgroup}].formation: {e}{at}") from None
    try:
        pb.require()
    except CorralError as e:
        raise CorralError(f"{sc.source}: {e}{at}") from None
    return pb


def batch_limit(pb: Problem) -> int:
    """The most copies of ``pb`` one batch may hold: the least ``max_batch`` its stages declare.

    Every stage of its loop (:func:`~corral.sim.loop.build_loop`) is asked, as
    :func:`corral.sim.compiled.supports` asks each for its compiled form; a
    stage without ``max_batch`` takes any batch (:data:`MAX_BATCH`).

    Parameters
    ----------
    pb : Problem
        An assembled problem.

    Returns
    -------
    int
        At least 1.

    Examples
    --------
    >>> from corral import assemble, load
    >>> batch_limit(assemble(load("rendezvous"))), batch_limit(assemble(load("transport")))
    (64, 1)
    """
    from dataclasses import fields

    from .sim.loop import build_loop

    loop = build_loop(pb)
    limit = MAX_BATCH
    for f in fields(loop):
        v = getattr(loop, f.name)
        for stage in v if isinstance(v, tuple) else (v,):
            n = getattr(stage, "max_batch", None)
            if isinstance(n, int) and not isinstance(n, bool):
                limit = min(limit, max(1, n))
    return limit


def _refused(pb: Problem, items: Sequence[str], refused: int, of: int) -> CorralError:
    """``corral run``'s refusal of a point (c or the references), naming the point and the flag that runs it."""
    sc = pb.scenario
    field = "controller.c" if pb.design is not None and pb.design.refusal else ""  # else: the references
    at = f"at the sweep point {', '.join(items)}; " if items else ""
    more = f"; {refused - 1} more of the {of} grid points are refused too" if refused > 1 else ""
    return ScenarioError(sc.source, field, f"{pb.refusal} ({at}corral sweep --force runs it all the same{more})")


def _inside(field: str, key: str) -> bool:
    """Whether a validation error on ``field`` is about the value ``key`` set."""
    return field == key or field.startswith((f"{key}.", f"{key}["))


def plan(
    scenario: str | Path,
    params: Iterable[str | Param] = (),
    seeds: int | Sequence[int] = 1,
    overrides: Sequence[str] = (),
    *,
    force: bool = False,
) -> Plan:
    """Parse, validate and assemble a sweep of ``scenario`` (a file or built-in name).

    Every point is assembled as ``corral run`` assembles it, with the same
    refusals: a point whose assumptions fail, or that ``corral check`` refuses
    (no c both proven and sampled-stable, references the robots cannot follow),
    refuses the whole sweep before anything runs, naming the point, unless
    ``force`` (``corral run --force``): its rows then say ``forced``.  A plan
    of more than :data:`MAX_RUNS` runs is refused before anything is made.

    Parameters
    ----------
    scenario : str or Path
        A scenario file or built-in name.
    params : iterable of str or Param
        ``--param`` specs (:func:`parse_param`).
    seeds : int or sequence of int
        N (seeds 0..N-1) or the seeds themselves.
    overrides : sequence of str
        ``--set`` strings applied to every point before its swept values.
    force : bool
        Run the points that ``corral check`` refuses (``--force``).

    Returns
    -------
    Plan
        Every grid point assembled.

    Raises
    ------
    ScenarioError
        A bad argument or value (the ``--set`` message, naming the ``--param``);
        over :data:`MAX_RUNS` runs; a refused point without ``force``.
    CorralError
        A point that cannot run (failed assumptions, no design), naming the point.

    Examples
    --------
    >>> p = plan("rendezvous", ["controller.mu=0.05,0.1"], seeds=2, overrides=["duration=0.2"])
    >>> p.keys, p.seeds, p.total, [pt.overrides for pt in p.points]
    (('controller.mu',), (0, 1), 4, [('controller.mu=0.05',), ('controller.mu=0.1',)])
    """
    ps = tuple(p if isinstance(p, Param) else parse_param(p) for p in params)
    seen: set[str] = set()
    for p in ps:
        if p.key in seen:
            raise ScenarioError(p.where, p.key, "is swept twice (by two --param arguments)")
        seen.add(p.key)
    if isinstance(seeds, int):
        if isinstance(seeds, bool) or seeds < 1:
            raise ScenarioError("--seeds", "", f"must be a whole number >= 1, got {seeds}")
        n_seeds = seeds
    else:
        seeds = tuple(seeds)
        n_seeds = len(seeds)
        if not n_seeds:
            raise ScenarioError("--seeds", "", "needs at least one seed")
    grid = math.prod(len(p.values) for p in ps)
    total = grid * n_seeds
    if total > MAX_RUNS:  # before anything is made: the seeds are a range until here
        by = "--seeds" if n_seeds > MAX_RUNS else "--param" if grid > MAX_RUNS else "--param x --seeds"
        shape = f"{grid} grid point{'s' if grid > 1 else ''} x {n_seeds} seed{'s' if n_seeds > 1 else ''}"
        raise ScenarioError(by, "", f"the sweep has {total} runs ({shape}); at most {MAX_RUNS}")
    seed_list = tuple(range(n_seeds)) if isinstance(seeds, int) else tuple(int(s) for s in seeds)
    points = []
    refused: list[tuple[Problem, tuple[str, ...]]] = []
    for i, at in enumerate(itertools.product(*(range(len(p.values)) for p in ps))):
        items = tuple(f"{p.key}={p.texts[j]}" for p, j in zip(ps, at, strict=True))
        values = tuple(p.values[j] for p, j in zip(ps, at, strict=True))
        pb = _assemble(str(scenario), overrides, ps, items)
        if pb.refusal is not None and not force:
            refused.append((pb, items))
        points.append(Point(i, values, items, pb, batch_limit(pb)))
    if refused:
        raise _refused(*refused[0], len(refused), len(points))
    from .sim.starts import validate

    for pt in points:  # every seed's randomised start, before anything runs
        validate(pt.problem, seed_list)
    name = points[0].problem.scenario.name
    return Plan(str(scenario), name, ps, seed_list, tuple(points))


# ----------------------------------------------------------------------------- running


@dataclass(frozen=True)
class Task:
    """One batch: a grid point's problem and a chunk of its seeds (what a worker runs).

    Attributes
    ----------
    problem : Problem
        The grid point's assembled problem.
    keys, values : tuple
        The swept keys and the point's values (columns of its rows).
    seeds : tuple of int
        The seeds of the batch, a copy each.
    runs : tuple of int
        Their run numbers.
    engine : str
        The engine asked for (:data:`corral.sim.engine.ENGINES`).
    """

    problem: Problem
    keys: tuple[str, ...]
    values: tuple[Any, ...]
    seeds: tuple[int, ...]
    runs: tuple[int, ...]
    engine: str = "auto"


def run_task(task: Task, stop: threading.Event | None = None, control: RunControl | None = None) -> list[Row]:
    """Run one task (in a worker): one :func:`~corral.sim.engine.simulate_seeds` batch.

    Parameters
    ----------
    task : Task
        The batch.
    stop : threading.Event, optional
        A worker thread's event: the batch runs under a control whose
        :meth:`~corral.sim.control.RunControl.should_stop` reads it.
    control : RunControl, optional
        The batch's run control (over ``stop``).  With neither, in a worker
        process of :func:`run`'s pool, it is one that the pool's stop event, or a
        SIGINT or SIGTERM of that process, sets.  Once it says stop, the batch is
        interrupted at the engine's next chunk (a fraction of a second) and its
        copies still running say ``"interrupted"``.

    Returns
    -------
    list of dict
        One row per copy: the ``summary.json`` of ``corral run`` of its point
        and seed, ``warnings`` and ``forced`` included (:func:`run_warnings`).
    """
    from .sim.control import RunControl
    from .sim.engine import simulate_seeds

    if control is None and stop is not None:
        control = RunControl(should_stop=stop.is_set)
    elif control is None and _signalled is not None:
        pool_stop = _pool_stop
        control = RunControl(should_stop=lambda: bool(_signalled) or (pool_stop is not None and pool_stop.is_set()))
    results = simulate_seeds(task.problem, task.seeds, engine=task.engine, control=control)  # warnings included
    return [_row(r, s, task.keys, task.values, res) for r, s, res in zip(task.runs, task.seeds, results, strict=True)]


def run_warnings(pb: Problem) -> tuple[str, ...]:
    """What ``corral run`` of ``pb`` warns about, each row's ``warnings``: :func:`corral.cautions.run_warnings`.

    Examples
    --------
    >>> from corral import assemble, load
    >>> run_warnings(assemble(load("rendezvous", ["controller.c=0.5"])))
    ('controller.c = 0.5 is below the proven Theorem 1 bound 2.215: no theorem covers this c',)
    """
    from .cautions import run_warnings as warnings_of

    return warnings_of(pb)


#: In a worker process of :func:`run`'s pool: the signals it received, and the
#: pool's stop event (see :func:`_worker_init`).
_signalled: list[int] | None = None
_pool_stop: Any = None


def _worker_init(stop: Any = None) -> None:
    """Start a worker process of :func:`run`'s pool.

    Its batches stop (through their run controls, at the engine's next chunk)
    once the pool's ``stop`` event (a :class:`multiprocessing.Event`) is set,
    which the sweep does when it ends early, or on a SIGINT or SIGTERM of this
    process (Ctrl-C reaches the whole process group); it raises nothing.
    """
    global _signalled, _pool_stop
    _signalled = []
    _pool_stop = stop
    received = _signalled

    def handle(signum: int, frame: object) -> None:
        received.append(signum)

    for s in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(s) != signal.SIG_IGN:
            signal.signal(s, handle)


def _row(run: int, seed: int, keys: Sequence[str], values: Sequence[Any], res: Result) -> Row:
    row: Row = {"run": run, "seed": seed}
    row |= dict(zip(keys, values, strict=True))
    for k, v in flat(io.clean(res.summary())).items():
        row.setdefault(k, v)
    return row


def flat(summary: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A summary with its tables as columns of their own (``enclosed_fraction.T1``)."""
    out: dict[str, Any] = {}
    for k, v in summary.items():
        if isinstance(v, Mapping):
            out |= flat(v, f"{prefix}{k}.")
        else:
            out[f"{prefix}{k}"] = v
    return out


def batch_size(plan: Plan, workers: int) -> int:
    """Copies per batch, small enough that every worker gets a batch.

    At most :data:`MAX_BATCH` (and :data:`MAX_BATCH_ROBOTS` robot-copies), and
    at most what every point's stages hold (:attr:`Point.max_batch`: 1 for the
    rigid-body world).

    Parameters
    ----------
    plan : Plan
        The sweep.
    workers : int
        Workers that share the batches.

    Returns
    -------
    int
        Copies per batch, at least 1.
    """
    n, points = len(plan.seeds), len(plan.points)
    robots = max(p.problem.network.M for p in plan.points)
    cap = max(1, min(MAX_BATCH, MAX_BATCH_ROBOTS // max(1, robots), *(p.max_batch for p in plan.points)))
    chunks = max(math.ceil(n / cap), math.ceil(workers / points))
    return max(1, math.ceil(n / min(n, chunks)))


def tasks(plan: Plan, batch: int, engine: str = "auto") -> list[Task]:
    """The batches of a plan: each grid point's seeds in chunks of ``batch``.

    A point whose stages hold fewer copies (:attr:`Point.max_batch`) is cut in
    chunks of that many.

    Parameters
    ----------
    plan : Plan
        The sweep.
    batch : int
        Copies per batch (:func:`batch_size`), at least 1.
    engine : str
        The engine of every batch.

    Returns
    -------
    list of Task
        In run order.
    """
    out = []
    n = len(plan.seeds)
    for p in plan.points:
        size = max(1, min(batch, p.max_batch))
        for lo in range(0, n, size):
            seeds = plan.seeds[lo : lo + size]
            runs = tuple(p.index * n + j for j in range(lo, lo + len(seeds)))
            out.append(Task(p.problem, plan.keys, p.values, seeds, runs, engine))
    return out


def run(
    plan: Plan,
    *,
    executor: Executor | None = None,
    workers: int | None = None,
    batch: int | None = None,
    progress: ProgressFn | None = None,
    engine: str = "auto",
    control: RunControl | None = None,
    lost: Callable[[BaseException], str | None] | None = None,
) -> list[Row]:
    """Run a plan; returns one row per run, in run order.

    Parameters
    ----------
    plan : Plan
        The validated sweep (:func:`plan`).
    executor : concurrent.futures.Executor, optional
        Any executor (a dask.distributed ``client.get_executor()``, a Ray or MPI
        executor); without one, ``workers`` threads of this process where the
        compiled engine runs every point (:func:`~corral.sim.engine.engine_for`),
        else a pool of ``workers`` processes; this process alone for
        ``workers=1`` or a single batch.
    workers : int, optional
        Workers; default one per core.
    batch : int, optional
        Copies per batch; default :func:`batch_size`.
    progress : callable, optional
        Called with (runs done, runs in all).
    engine : {"auto", "compiled", "reference"}
        The engine of every run (:func:`corral.sim.engine.simulate`).
    control : RunControl, optional
        The command line's (set by its signal handler); once it says stop, the
        running batches are stopped (threads and a pool's processes at the
        engine's next chunk; a pool's stragglers are ended after
        :data:`GRACE_S`) and the others cancelled.
    lost : callable, optional
        With ``executor``: ``lost(exception)`` says why a batch that raised was
        lost with the cluster (a one-line reason), or None for a batch that
        failed by itself (then the sweep fails with it); ``gone()`` (the
        callable's attribute, when it has one) is asked every :data:`POLL_S`
        and gives a reason when the cluster can run nothing more.  Lost runs
        end the sweep with :class:`SweepLost` once the others are done.

    Returns
    -------
    list of dict
        One row per run (``run``, ``seed``, each swept key, then every metric of
        ``summary.json``), in run order.

    Raises
    ------
    SweepInterrupted
        On a stop through ``control`` or a KeyboardInterrupt, with the rows that
        finished.
    SweepLost
        Runs lost with a cluster's worker (``lost``), with the rows that finished.
    Exception
        What a failing batch raised (the rest are cancelled).

    Examples
    --------
    >>> p = plan("rendezvous", ["controller.mu=0.05,0.1"], seeds=2, overrides=["duration=0.2"])
    >>> rows = run(p, workers=1, engine="reference")
    >>> [(r["run"], r["controller.mu"], r["seed"], r["status"]) for r in rows]
    [(0, 0.05, 0, 'complete'), (1, 0.05, 1, 'complete'), (2, 0.1, 0, 'complete'), (3, 0.1, 1, 'complete')]
    """
    n_workers = workers or os.cpu_count() or 1
    work = tasks(plan, batch or batch_size(plan, n_workers), engine)
    total = plan.total
    if progress is not None:
        progress(0, total)
    if executor is not None:
        return _mapped(executor, work, total, progress, control=control, lost=lost)
    if n_workers <= 1 or len(work) <= 1:
        return _here(work, total, progress, control)
    if _threaded(plan, engine):
        with ThreadPoolExecutor(min(n_workers, len(work)), thread_name_prefix="corral-sweep") as threads:
            stop = threading.Event()
            return _mapped(threads, work, total, progress, control=control, stop=stop, halt=stop.set)
    return _pooled(min(n_workers, len(work)), work, total, progress, control)


#: Seconds a pool's workers have, once told to stop, before they are terminated.
GRACE_S = 5.0


def _pooled(
    n: int, work: Sequence[Task], total: int, progress: ProgressFn | None, control: RunControl | None
) -> list[Row]:
    """Map the tasks over a pool of ``n`` processes, which stop promptly when the sweep ends early.

    On a stop, a failure or a KeyboardInterrupt the pool's stop event is set (the
    running batches stop at the engine's next chunk), the pending batches are
    cancelled, and the workers are joined; one still running after
    :data:`GRACE_S` is terminated (then killed), so that no process is left.
    """
    import multiprocessing

    ctx = multiprocessing.get_context()
    event = ctx.Event()
    pool = ProcessPoolExecutor(n, mp_context=ctx, initializer=_worker_init, initargs=(event,))
    whole = False
    try:
        rows = _mapped(pool, work, total, progress, control=control, halt=event.set)
        whole = True
        return rows
    finally:
        if whole:
            pool.shutdown(wait=True)
        else:
            event.set()
            _end_pool(pool)


def _end_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel what a pool has not started, and end its processes (the stop event is set)."""
    import time

    procs = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)  # it joins every worker it started, as it ends
    pool.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + GRACE_S
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(1.0)
        if p.is_alive():
            p.kill()
            p.join()
    if manager is not None:
        manager.join(GRACE_S)


def _here(work: Sequence[Task], total: int, progress: ProgressFn | None, control: RunControl | None) -> list[Row]:
    """Run the tasks one after the other in this process, each under ``control``."""
    rows: list[Row] = []
    try:
        for t in work:
            if control is not None and control.should_stop():
                break
            done = run_task(t, control=control)
            if control is not None and control.should_stop() and any(r["status"] == "interrupted" for r in done):
                break  # stopped inside the batch: its runs did not finish
            rows += done
            if progress is not None:
                progress(len(rows), total)
    except KeyboardInterrupt:
        raise SweepInterrupted(sorted(rows, key=lambda r: r["run"])) from None
    if control is not None and control.should_stop():
        raise SweepInterrupted(rows)
    return rows


def _threaded(plan: Plan, engine: str) -> bool:
    """Whether every point runs on the compiled engine (whose kernel releases the GIL)."""
    from .sim.engine import engine_for

    return all(engine_for(p.problem, engine) == "compiled" for p in plan.points)


def _mapped(
    executor: Executor,
    work: Sequence[Task],
    total: int,
    progress: ProgressFn | None,
    *,
    control: RunControl | None = None,
    stop: threading.Event | None = None,
    halt: Callable[[], None] | None = None,
    lost: Callable[[BaseException], str | None] | None = None,
) -> list[Row]:
    """Map the tasks over ``executor``.

    ``stop`` (threads of this process only) is passed to every batch; ``halt`` is
    called when the sweep ends early, so that running batches stop at their next
    chunk.  ``control`` (and ``lost``'s ``gone``) is looked at every
    :data:`POLL_S` while the batches run.  A batch whose exception ``lost``
    explains is lost; the others go on.
    """
    gone: Callable[[], str | None] | None = getattr(lost, "gone", None)
    futures: list[Future[list[Row]]] = [
        executor.submit(run_task, t, stop) if stop is not None else executor.submit(run_task, t) for t in work
    ]
    order = {f: i for i, f in enumerate(futures)}
    pending = set(futures)
    rows: list[Row] = []
    missing: list[int] = []
    why: str | None = None

    def ordered() -> list[Row]:
        return sorted(rows, key=lambda r: r["run"])

    polled = control is not None or gone is not None
    try:
        while pending:
            done, pending = wait(pending, timeout=POLL_S if polled else None, return_when=FIRST_COMPLETED)
            for f in sorted(done, key=order.__getitem__):
                try:
                    rows += f.result()
                except Exception as e:
                    reason = lost(e) if lost is not None else None
                    if reason is None:
                        raise
                    missing += work[order[f]].runs
                    why = why or reason
                if progress is not None:
                    progress(len(rows), total)
            if control is not None and control.should_stop():
                _cancel(futures, halt)
                raise SweepInterrupted(ordered())
            reason = gone() if gone is not None and pending else None
            if reason is not None:
                _cancel(futures, halt)
                missing += [r for f in pending for r in work[order[f]].runs]
                why, pending = why or reason, set()
    except KeyboardInterrupt:
        _cancel(futures, halt)
        raise SweepInterrupted(ordered()) from None
    except SweepInterrupted:
        raise
    except BaseException:
        _cancel(futures, halt)
        raise
    if missing:
        raise SweepLost(ordered(), sorted(missing), why or "lost")
    return ordered()


def _cancel(futures: Sequence[Future[list[Row]]], halt: Callable[[], None] | None) -> None:
    for f in futures:
        f.cancel()
    if halt is not None:
        halt()


def sweep(
    scenario: str | Path,
    params: Iterable[str | Param] = (),
    seeds: int | Sequence[int] = 1,
    overrides: Sequence[str] = (),
    *,
    executor: Executor | None = None,
    workers: int | None = None,
    progress: ProgressFn | None = None,
    engine: str = "auto",
    force: bool = False,
) -> list[Row]:
    """:func:`plan` then :func:`run`: the rows of a sweep of ``scenario``.

    Parameters
    ----------
    scenario, params, seeds, overrides, force
        As for :func:`plan`.
    executor, workers, progress, engine
        As for :func:`run`.

    Returns
    -------
    list of dict
        One row per run, in run order.

    Raises
    ------
    ScenarioError, CorralError, SweepInterrupted
        As :func:`plan` and :func:`run` raise them.

    Examples
    --------
    >>> rows = sweep(
    ...     "rendezvous", ["controller.mu=0.05,0.1"], seeds=2, overrides=["duration=0.2"], workers=1, engine="reference"
    ... )
    >>> [(r["controller.mu"], r["seed"], r["status"]) for r in rows]
    [(0.05, 0, 'complete'), (0.05, 1, 'complete'), (0.1, 0, 'complete'), (0.1, 1, 'complete')]
    """
    return run(
        plan(scenario, params, seeds, overrides, force=force),
        executor=executor,
        workers=workers,
        progress=progress,
        engine=engine,
    )


# ----------------------------------------------------------------------------- writing


def columns(rows: Sequence[Row]) -> list[str]:
    """Every column of ``rows``, in first-seen order."""
    out: dict[str, None] = {}
    for r in rows:
        out |= dict.fromkeys(r)
    return list(out)


def cell(v: Any) -> str:
    """One CSV cell of the value ``v``.

    Numbers as Python writes them (floats read back exactly), booleans as
    true/false, None as empty, a list of texts (warnings) joined by "; ", other
    arrays as TOML (JSON when TOML cannot hold them).

    Examples
    --------
    >>> [cell(v) for v in (None, True, 0.1, 3, ["a", "b"])]
    ['', 'true', '0.1', '3', 'a; b']
    """
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return v
    if isinstance(v, list | tuple) and all(isinstance(x, str) for x in v):
        return "; ".join(v)
    try:
        return toml_value(v)
    except TypeError:
        return json.dumps(v, default=str)


def csv_text(rows: Sequence[Row]) -> str:
    """``runs.csv`` of ``rows``: a header line, then one line per run."""
    cols = columns(rows)
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([cell(r.get(c)) for c in cols])
    return buf.getvalue()


def write_csv(path: str | Path, rows: Sequence[Row]) -> None:
    """Write ``runs.csv`` atomically."""
    io.write_text(path, csv_text(rows))


def write_plot(path: str | Path, plan: Plan, rows: Sequence[Row]) -> None:
    """Write ``sweep.png`` atomically (:func:`corral.viz.sweep.plot_sweep`).

    Parameters
    ----------
    path : str or Path
        The destination.
    plan : Plan
        The sweep (its keys and name).
    rows : sequence of dict
        The rows of its runs.
    """
    from .viz.sweep import plot_sweep

    fig = plot_sweep(rows, plan.keys, title=f"{plan.name}: {len(rows)} runs")
    io.write_with(path, lambda fh: fig.savefig(fh, format="png", dpi=120))


# ----------------------------------------------------------------------------- the command


def command(
    scenario: str,
    params: Sequence[str],
    seeds: int,
    overrides: Sequence[str],
    out: str | Path | None,
    *,
    workers: int | None = None,
    quiet: bool = False,
    note: Callable[[str], None] = print,
    say: Callable[[str], None] = print,
    control: RunControl | None = None,
    started: Callable[[], None] | None = None,
    finished: Callable[[], None] | None = None,
    force: bool = False,
    cluster: str | None = None,
    stopped: Callable[[], str] | None = None,
) -> int:
    """``corral sweep``: plan, run, write ``runs.csv`` and ``sweep.png``, say what was done.

    A progress bar over the runs is shown on a terminal.

    Parameters
    ----------
    scenario, params, seeds, overrides
        As for :func:`plan`.
    out : str or Path, optional
        The output folder; default ``runs/NAME-sweep``.
    workers : int, optional
        As for :func:`run` (with ``cluster="local"``: its processes).
    quiet : bool
        Say nothing but warnings and errors.
    note, say : callable
        Print a line on stderr and on stdout.
    control : RunControl, optional
        Stops the runs (:func:`run`).
    started : callable, optional
        Called once the sweep is planned and its folder made, just before the runs
        start.
    finished : callable, optional
        Called once they are over (before anything is written).
    force : bool
        Run the points that ``corral check`` refuses (:func:`plan`).
    cluster : str, optional
        Run on a dask.distributed cluster: a scheduler's address, or ``"local"``
        (:func:`corral.cluster.connect`).
    stopped : callable, optional
        What stopped the runs, for the line that says so (default
        ``"interrupted"``; the command line's ``"terminated by SIGTERM"``).

    Returns
    -------
    int
        The exit code: 0 when every run was computed (diverged runs are rows that
        say so), 1 when runs were lost with a cluster's worker, 130 when
        interrupted (the runs that had finished are written in both cases).

    Raises
    ------
    ScenarioError, CorralError
        As :func:`plan` raises them, for an output folder that cannot be made, or a
        cluster that cannot be reached.
    """
    import sys
    import time
    from contextlib import nullcontext

    from . import runs

    start = time.perf_counter()
    p = plan(scenario, params, seeds, overrides, force=force)
    if cluster is not None:
        from .cluster import connect, reachable

        reachable(cluster)  # a wrong address fails before the folder is made
    folder = Path(out) if out is not None else Path("runs") / f"{p.name}-sweep"
    try:  # one sweep writes a folder at a time: another one into it is refused now, not after running
        lock = runs.claim(folder, wait=False)  # (and it makes the folder: fail before running, not after)
    except OSError as e:
        raise CorralError(f"{folder}: cannot be the output folder: {e.strerror or e}") from None
    try:
        lock.clean(("runs.csv", "sweep.png"))  # the temporary files of a sweep killed while writing them
        if lock.unlocked is not None:
            note(f"warning: {lock.unlocked}: another corral writing it at the same time would not be noticed")
        for w in p.warnings:  # before the runs (quiet or not): a warning is never silenced
            note(f"warning: {w}")
        if cluster is not None:
            on: Any = connect(cluster, workers)
        else:
            on = nullcontext()
        with on as where:
            if started is not None:
                started()
            n_workers = where.workers if where is not None else workers or os.cpu_count() or 1
            bar: Any = None
            if not quiet:
                on_what = f" on the dask cluster {cluster}" if cluster is not None else ""
                note(
                    f"sweeping {p.name}: {p.total} runs ({len(p.points)} grid points x {len(p.seeds)} seeds) "
                    f"of {p.points[0].problem.scenario.steps} steps, {n_workers} worker{'s' if n_workers > 1 else ''}"
                    + on_what
                )
                if sys.stderr.isatty():
                    from tqdm import tqdm

                    delay = float(os.environ.get("CORRAL_PROGRESS_DELAY", "1.0"))
                    bar = tqdm(total=p.total, unit="run", delay=delay, file=sys.stderr, leave=False)

            def progress(done: int, total: int) -> None:
                if bar is not None:
                    bar.update(done - bar.n)

            code, lost = 0, None
            try:
                rows = run(
                    p,
                    workers=n_workers,
                    progress=progress,
                    control=control,
                    executor=where.executor() if where is not None else None,
                    lost=where.watch if where is not None else None,
                )
            except SweepInterrupted as e:
                rows, code = e.rows, 130
            except SweepLost as e:
                rows, code, lost = e.rows, 1, e
            finally:
                if bar is not None:
                    bar.close()
                if finished is not None:
                    finished()
        write_csv(folder / "runs.csv", rows)
        _say_warnings(p, rows, note)
        if code == 130:
            what = stopped() if stopped is not None else "interrupted"
            note(f"error: {what}: {len(rows)} of {p.total} runs finished and are in {folder / 'runs.csv'}")
            return code
        if lost is not None:
            note(f"error: {lost}; the {len(rows)} of {p.total} runs that finished are in {folder / 'runs.csv'}")
            return code
        write_plot(folder / "sweep.png", p, rows)
        wall = time.perf_counter() - start
        if not quiet:
            say(summary_line(p, rows, wall, folder))
        return code
    finally:
        lock.release()


#: Most grid points whose warnings ``corral sweep`` prints (the rest are counted).
SHOWN_WARNINGS = 5


def _say_warnings(p: Plan, rows: Sequence[Row], note: Callable[[str], None]) -> None:
    """Each grid point's warnings on stderr, once (as ``corral run`` prints them), the first few points."""
    seen: dict[int, list[str]] = {}
    n = len(p.seeds)
    for r in rows:
        w = r.get("warnings")
        if w and r["run"] // n not in seen:
            seen[r["run"] // n] = list(w)
    for i, (point, warned) in enumerate(sorted(seen.items())):
        if i == SHOWN_WARNINGS:
            note(f"warning: {len(seen) - i} more grid points have warnings (the warnings column of runs.csv)")
            break
        at = f" at the sweep point {', '.join(p.points[point].overrides)}" if p.params else ""
        note(f"warning{at}: {'; '.join(warned)}")


def summary_line(p: Plan, rows: Sequence[Row], wall: float, folder: Path) -> str:
    """What ``corral sweep`` says when it is done.

    Parameters
    ----------
    p : Plan
        The sweep.
    rows : sequence of dict
        The rows of its runs.
    wall : float
        Wall time of the sweep (s).
    folder : Path
        Where its files are.

    Returns
    -------
    str
        One line: the runs, scenario-steps per second, how many completed, diverged
        and converged, and the folder.
    """
    status = [r.get("status") for r in rows]
    converged = sum(r.get("convergence_time") is not None for r in rows)
    steps = sum(int(r.get("steps") or 0) for r in rows)
    diverged = status.count("diverged")
    return (
        f"{p.name}: {len(rows)} runs ({len(p.points)} grid points x {len(p.seeds)} seeds), "
        f"{steps:.3g} scenario-steps in {wall:.1f} s ({steps / max(wall, 1e-9):.3g} per second); "
        f"{status.count('complete')} complete, {diverged} diverged, {converged} converged. "
        f"Results in {folder}/."
    )
