"""Run folders: :func:`save` writes a :class:`~corral.sim.result.Result` as a
folder and :func:`load` reads one back as a Result that stands alone (the
resolved scenario and the arrays; no live problem).

The files of a run folder are a registry of writers (:class:`Writer`),
:data:`WRITERS`: each names its file, says whether a run wants it (the
pictures need at least two samples and ``pictures=True``), writes it
atomically and describes it in one line for ``corral run --help``.  Staging,
the swap, the removal of stale files and the checks of :func:`check_folder`
all read the registry, so a new file (``run.mcap``, ``animation.gif``) is one
:func:`register` call.  The built-in files are ``scenario.toml`` (the
resolved scenario: rerunning it reproduces the run), ``run.npz`` (every logged
channel), ``summary.json`` (:meth:`Result.summary`, non-finite numbers as null;
always moved in last: a folder without it is not a run folder), and
``trajectories.png`` and ``error.png`` (:mod:`corral.viz.plotting`).

A folder never mixes two runs: :func:`save` writes every file into a fresh
staging folder inside the run folder, then moves them in, ``summary.json``
last, and removes the corral outputs of an earlier run that this run does not
replace (the pictures, when it has a single sample).  Signals are held while the
files move, and a failure before that leaves the folder as it was.  Other files
in the folder (a user's notes) are left alone.  :func:`check_folder` says before
a run whether :func:`save` could write there.

Importing this module loads neither numpy nor a result (``corral --help`` lists
the registry): they are imported where they are used.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import CorralError

if TYPE_CHECKING:
    from .sim.result import Result

#: Prefix of the staging folder :func:`save` writes into (inside the run folder).
STAGING = ".corral-staging-"
#: The file that makes a folder a run folder: removed first and moved in last.
MARKER = "summary.json"
#: The built-in pictures, written only for runs with at least two samples.
PICTURES = ("trajectories.png", "error.png")
#: The files :func:`load` reads.
LOADED = ("scenario.toml", "run.npz", MARKER)


@dataclass(frozen=True)
class Options:
    """What a caller of :func:`save` asks for beyond the result (keywords of
    :func:`save`, :func:`outputs` and :func:`stale`).

    pictures : write the pictures (they need at least two samples all the same).
    """

    pictures: bool = True


def always(result: Result, options: Options) -> bool:
    """A file every run writes."""
    return True


def picture(result: Result, options: Options) -> bool:
    """A picture: with ``pictures`` on and at least two samples to draw."""
    return options.pictures and len(result.t) > 1


@dataclass(frozen=True)
class Writer:
    """One file of a run folder.

    name : the file's name in the folder; description : one line for ``corral run
    --help``; write : ``write(result, path)`` writes the file at ``path``
    atomically (through :mod:`corral.io`; an OSError is reported naming the
    file in the run folder); wants : ``wants(result, options)``, whether the run
    writes it (else an earlier run's file of that name is removed); order :
    where it comes among the files, lowest first: they are written, listed and
    moved in in this order, but for ``summary.json``, which is always moved in
    last (the built-in files are 10 to 50).
    """

    name: str
    description: str
    write: Callable[[Result, Path], None]
    wants: Callable[[Result, Options], bool] = always
    order: float = 100.0


#: The run folder's files by name; :func:`writers` gives them in order.
WRITERS: dict[str, Writer] = {}


def register(writer: Writer, *, replace: bool = False) -> Writer:
    """Add ``writer`` to :data:`WRITERS` (``replace`` one of the same name);
    returns it.  Raises ValueError for a name that is not a plain file name or is
    taken, or an order that is not a finite number."""
    name = writer.name
    if not name or name != Path(name).name or name.startswith("."):
        raise ValueError(f"writer {name!r}: the name must be a plain file name, not hidden")
    if name in WRITERS and not replace:
        raise ValueError(f"writer {name!r}: already registered (replace=True replaces it)")
    if not math.isfinite(writer.order):
        raise ValueError(f"writer {name!r}: the order must be a finite number, got {writer.order}")
    WRITERS[name] = writer
    return writer


def writers() -> tuple[Writer, ...]:
    """The registered writers in their order."""
    return tuple(sorted(WRITERS.values(), key=lambda w: w.order))


def names() -> tuple[str, ...]:
    """Every file name a run folder may hold, in order."""
    return tuple(w.name for w in writers())


def describe() -> str:
    """The files of a run folder, a line each (name and description), for ``--help``."""
    ws = writers()
    width = max(len(w.name) for w in ws) + 2
    return "".join(f"  {w.name:<{width}}{w.description}\n" for w in ws)


def outputs(result: Result, **options: Any) -> tuple[str, ...]:
    """The files :func:`save` writes for ``result`` with ``options`` (:class:`Options`),
    in order (no pictures for a single sample)."""
    opts = Options(**options)
    return tuple(w.name for w in writers() if w.wants(result, opts))


def stale(result: Result, folder: str | Path, **options: Any) -> list[str]:
    """The corral outputs of an earlier run in ``folder`` that :func:`save` would
    remove because this run does not write them."""
    d = Path(folder)
    keep = outputs(result, **options)
    return [n for n in names() if n not in keep and os.path.lexists(d / n)]


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or os.path.samefile(a, b)
    except OSError:
        return False


def _replaceable(out: Path, keep: Sequence[str | Path] = ()) -> None:
    """Every output name in ``out`` is absent or a file that may be replaced."""
    for name in names():
        p = out / name
        try:
            mode = os.lstat(p).st_mode
        except FileNotFoundError:
            continue
        except OSError as e:
            raise CorralError(f"{p}: cannot use it: {e.strerror or e}") from None
        if not (stat.S_ISREG(mode) or stat.S_ISLNK(mode)):
            what = "a folder" if stat.S_ISDIR(mode) else "not a regular file"
            raise CorralError(f"{p} is {what}: corral cannot replace it with its {name}; choose another --out")
        for k in keep:
            if _same(p, Path(k)):
                raise CorralError(
                    f"{p} is the scenario being run: writing the results into {out} would overwrite it; "
                    "choose another --out"
                )


def check_folder(folder: str | Path, keep: Sequence[str | Path] = ()) -> Path:
    """Raise :class:`CorralError` naming ``folder`` when :func:`save` could not write
    a run there (not a folder, an output name taken by a folder, read-only, or
    one of ``keep``, the input files, would be overwritten).  Creates nothing."""
    if str(folder) == "":
        raise CorralError("the output folder must not be empty (use --out . for the current folder)")
    out = Path(folder)
    try:
        st: os.stat_result | None = out.stat()
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise CorralError(f"{out}: cannot be the output folder: {e.strerror or e}") from None
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise CorralError(f"{out}: exists and is not a folder; choose another --out")
    if st is not None:
        _replaceable(out, keep)
    anc = out
    while not anc.exists() and anc != anc.parent:  # the nearest existing folder is where the first write goes
        anc = anc.parent
    try:
        fd, probe = tempfile.mkstemp(prefix=".corral-probe-", dir=anc if anc.exists() else None)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise CorralError(f"{out}: cannot write there: {e.strerror or e}") from None
    return out


def _mkdirs(out: Path) -> list[Path]:
    """Create ``out`` and its missing parents; returns the folders created, deepest first."""
    created = []
    p = out
    while not p.exists() and p != p.parent:
        created.append(p)
        p = p.parent
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        from . import io

        raise io.renamed(e, out) from None
    return created


def save(result: Result, folder: str | Path, **options: Any) -> Path:
    """Write ``result`` into ``folder`` (created if needed); returns the folder.

    options : :class:`Options` (``pictures=False`` writes none).  Every file
    :func:`outputs` names is written into a staging folder first; only when all
    are written do they replace the folder's files (``summary.json`` last), and
    corral outputs this run does not write are removed, so the folder holds one
    run, whole.  An OSError (a full disk) names the file in ``folder`` and leaves
    it as it was."""
    from . import io

    out = Path(folder)
    created = _mkdirs(out)
    wanted = outputs(result, **options)
    try:
        _replaceable(out)
        try:
            staging = Path(tempfile.mkdtemp(prefix=STAGING, dir=out))
        except OSError as e:
            raise io.renamed(e, out) from None
        try:
            for name in wanted:
                try:
                    WRITERS[name].write(result, staging / name)
                except OSError as e:
                    raise io.renamed(e, out / name) from None
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
    except BaseException:
        for d in created:  # leave no empty folder behind
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    with io.deferred_interrupt():  # the files move in whole, or not at all
        try:
            _swap(staging, out, wanted)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return out


def _swap(staging: Path, out: Path, wanted: tuple[str, ...]) -> None:
    """Move the staged files in: the old summary goes first and the new one comes
    last (a folder without ``summary.json`` is not a run folder), and corral
    outputs not in ``wanted`` are removed."""
    from . import io

    for name in (MARKER, *(n for n in names() if n not in wanted)):
        try:
            (out / name).unlink(missing_ok=True)
        except OSError as e:
            raise io.renamed(e, out / name) from None
    for name in (*(n for n in wanted if n != MARKER), MARKER):
        try:
            os.replace(staging / name, out / name)
        except OSError as e:
            raise io.renamed(e, out / name) from None


# ----------------------------------------------------------------------------- the built-in files


def _savefig(fig: Any, fh: Any) -> None:
    fig.savefig(fh, format="png", dpi=120)


def _write_scenario(result: Result, path: Path) -> None:
    from . import io
    from .scenario import dump_toml

    io.write_text(path, dump_toml(result.scenario))


def _write_arrays(result: Result, path: Path) -> None:
    from . import io

    io.write_npz(path, **dict(result.arrays))


def _write_summary(result: Result, path: Path) -> None:
    from . import io

    io.write_json(path, io.clean(result.summary()))


def _write_trajectories(result: Result, path: Path) -> None:
    from . import io
    from .viz.plotting import plot_trajectories

    io.write_with(path, partial(_savefig, plot_trajectories(result)))


def _write_error(result: Result, path: Path) -> None:
    from . import io
    from .viz.plotting import plot_error

    io.write_with(path, partial(_savefig, plot_error(result)))


for _writer in (
    Writer("scenario.toml", "the resolved scenario (rerunning it reproduces the run)", _write_scenario, order=10),
    Writer("run.npz", "the logged arrays (numpy's npz)", _write_arrays, order=20),
    Writer(MARKER, "metrics, status and warnings (moved in last)", _write_summary, order=30),
    Writer("trajectories.png", "X-Y paths (at least two samples)", _write_trajectories, wants=picture, order=40),
    Writer(
        "error.png", "|xi_i| of every follower against t (at least two samples)", _write_error, wants=picture, order=50
    ),
):
    register(_writer)


def load(folder: str | Path) -> Result:
    """Read a run folder written by :func:`save` (or ``corral run``)."""
    import numpy as np

    from .scenario import load as load_scenario
    from .sim import caging  # noqa: F401  (registers the delivery metrics of a run with boxes)
    from .sim.result import Result

    d = Path(folder)
    for name in LOADED:
        if not (d / name).is_file():
            raise CorralError(f"{d}: not a run folder ({name} is missing)")
    sc = load_scenario(d / "scenario.toml")
    with np.load(d / "run.npz") as z:
        arrays = {k: z[k] for k in z.files}
    s = json.loads((d / "summary.json").read_text())
    simulated = float(s.get("simulated_time") or 0.0)

    def num(key: str, default: float = math.inf) -> float:
        v = s.get(key)
        return default if v is None else float(v)

    return Result(
        scenario=sc,
        arrays=arrays,
        law=s["law"],
        dynamics=s["dynamics"],
        steps=int(s["steps"]),
        status=s["status"],
        error=s.get("error"),
        wall_time_s=num("wall_time_s", 0.0),
        effort=num("control_effort", 0.0),
        variation=num("chattering", 0.0) * simulated,
        saturated_steps=int(s["saturated_steps"]),
        min_distance=num("min_distance"),
        c=float(s["c"]),
        theorem2_bound=s.get("theorem2_bound"),
        engine=s.get("engine") or "reference",
        warnings=tuple(s.get("warnings") or ()),
    )
