"""Run folders: :func:`save` writes a :class:`~corral.sim.result.Result` as a
folder and :func:`load` reads one back as a Result that stands alone (the
resolved scenario and the arrays; no live problem).

A run folder holds ``scenario.toml`` (the resolved scenario: rerunning it
reproduces the run), ``run.npz`` (every logged channel), ``summary.json``
(:meth:`Result.summary`, non-finite numbers as null) and, when there are at
least two samples, ``trajectories.png`` and ``error.png``.  Every file is
written atomically.
"""

from __future__ import annotations

import json
import math
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from . import io
from .errors import CorralError
from .sim.result import Result

#: The files of a run folder, in the order they are written.
FILES = ("scenario.toml", "run.npz", "summary.json", "trajectories.png", "error.png")


def save(result: Result, folder: str | Path, *, pictures: bool = True) -> Path:
    """Write ``result`` into ``folder`` (created if needed); returns the folder."""
    from .scenario import dump_toml

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    io.write_text(out / "scenario.toml", dump_toml(result.scenario))
    io.write_npz(out / "run.npz", **dict(result.arrays))
    io.write_json(out / "summary.json", io.clean(result.summary()))
    if pictures and len(result.t) > 1:
        for name, fig in (("trajectories.png", result.plot_trajectories()), ("error.png", result.plot_error())):
            io.write_with(out / name, partial(_savefig, fig))
    return out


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
        engine=s.get("engine", "reference"),
    )
