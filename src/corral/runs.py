"""Run folders: :func:`save` writes a :class:`~corral.sim.result.Result` as a
folder and :func:`load` reads one back as a Result that stands alone (the
resolved scenario and the arrays; no live problem).

A run folder holds ``scenario.toml`` (the resolved scenario: rerunning it
reproduces the run), ``run.npz`` (every logged channel), ``summary.json``
(:meth:`Result.summary`, non-finite numbers as null) and, when there are at
least two samples, ``trajectories.png`` and ``error.png``.

A folder never mixes two runs: :func:`save` writes every file into a fresh
staging folder inside the run folder, then moves them in, ``summary.json``
last, and removes the corral outputs of an earlier run that this run does not
replace (the pictures, when it has a single sample).  Signals are held while the
files move, and a failure before that leaves the folder as it was.  Other files
in the folder (a user's notes) are left alone.  :func:`check_folder` says before
a run whether :func:`save` could write there.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import stat
import tempfile
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from . import io
from .errors import CorralError
from .sim.result import Result

#: The files of a run folder, in the order they are written.
FILES = ("scenario.toml", "run.npz", "summary.json", "trajectories.png", "error.png")
#: The pictures, written only for runs with at least two samples.
PICTURES = FILES[3:]
#: Prefix of the staging folder :func:`save` writes into (inside the run folder).
STAGING = ".corral-staging-"


def outputs(result: Result, pictures: bool = True) -> tuple[str, ...]:
    """The files :func:`save` writes for ``result`` (no pictures for a single sample)."""
    return FILES if pictures and len(result.t) > 1 else FILES[:3]


def stale(result: Result, folder: str | Path, pictures: bool = True) -> list[str]:
    """The corral outputs of an earlier run in ``folder`` that :func:`save` would
    remove because this run does not write them."""
    d = Path(folder)
    keep = outputs(result, pictures)
    return [n for n in FILES if n not in keep and os.path.lexists(d / n)]


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or os.path.samefile(a, b)
    except OSError:
        return False


def _replaceable(out: Path, keep: Sequence[str | Path] = ()) -> None:
    """Every output name in ``out`` is absent or a file that may be replaced."""
    for name in FILES:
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


def _write(name: str, result: Result, path: Path) -> None:
    from .scenario import dump_toml

    if name == "scenario.toml":
        io.write_text(path, dump_toml(result.scenario))
    elif name == "run.npz":
        io.write_npz(path, **dict(result.arrays))
    elif name == "summary.json":
        io.write_json(path, io.clean(result.summary()))
    else:
        fig = result.plot_trajectories() if name == "trajectories.png" else result.plot_error()
        io.write_with(path, partial(_savefig, fig))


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
        raise io.renamed(e, out) from None
    return created


def save(result: Result, folder: str | Path, *, pictures: bool = True) -> Path:
    """Write ``result`` into ``folder`` (created if needed); returns the folder.

    Every file is written into a staging folder first; only when all are written
    do they replace the folder's files (``summary.json`` last), and corral outputs
    this run does not write are removed, so the folder holds one run, whole.  An
    OSError (a full disk) names the file in ``folder`` and leaves it as it was."""
    out = Path(folder)
    created = _mkdirs(out)
    names = outputs(result, pictures)
    try:
        _replaceable(out)
        try:
            staging = Path(tempfile.mkdtemp(prefix=STAGING, dir=out))
        except OSError as e:
            raise io.renamed(e, out) from None
        try:
            for name in names:
                try:
                    _write(name, result, staging / name)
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
            _swap(staging, out, names)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return out


def _swap(staging: Path, out: Path, names: tuple[str, ...]) -> None:
    """Move the staged files in: the old summary goes first and the new one comes
    last (a folder without ``summary.json`` is not a run folder), and corral
    outputs not in ``names`` are removed."""
    for name in ("summary.json", *(n for n in FILES if n not in names)):
        try:
            (out / name).unlink(missing_ok=True)
        except OSError as e:
            raise io.renamed(e, out / name) from None
    for name in (*(n for n in names if n != "summary.json"), "summary.json"):
        try:
            os.replace(staging / name, out / name)
        except OSError as e:
            raise io.renamed(e, out / name) from None


def _savefig(fig: Any, fh: Any) -> None:
    fig.savefig(fh, format="png", dpi=120)


def load(folder: str | Path) -> Result:
    """Read a run folder written by :func:`save` (or ``corral run``)."""
    from .scenario import load as load_scenario

    d = Path(folder)
    for name in FILES[:3]:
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
