"""The picture of a sweep (matplotlib, Agg-safe).

The convergence time and the final error of every run against the first swept
key, the seeds of each point as a spread.  Reads the rows of :mod:`corral.sweep`
(plain dicts), knows no engine.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: The two measures drawn, with their axis labels.
MEASURES = (("convergence_time", "convergence time (s)"), ("final_error", "final error (m)"))
#: Most series (combinations of the other swept keys) drawn with a legend entry each.
MAX_SERIES = 10


def _number(v: Any) -> float:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


def _label(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def plot_sweep(rows: Sequence[Mapping[str, Any]], keys: Sequence[str], title: str = "") -> Figure:
    """Two panels, convergence time and final error (log scale), against the first swept key.

    The x axis is the seed when nothing is swept, and categories in order of
    appearance when the key's values are not all numbers.  Each run is a dot;
    each point's median over its seeds is a line and the range of its seeds a
    band; every combination of the other swept keys is a series of its own.  Runs
    that never converged have no convergence time and are counted in the panel.

    Parameters
    ----------
    rows : sequence of mapping
        One row per run (:mod:`corral.sweep`): the swept keys, ``seed``,
        ``convergence_time`` (s, None if never) and ``final_error`` (m).
    keys : sequence of str
        The swept keys, in order; the first is the x axis.
    title : str, optional
        The figure's title; ``"N runs"`` by default.

    Returns
    -------
    matplotlib.figure.Figure
        Not attached to pyplot (save it with ``fig.savefig``).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 4.0), layout="constrained")
    axes = fig.subplots(1, 2, sharex=True)
    xkey = keys[0] if keys else "seed"
    raw_x = [r.get(xkey) for r in rows]
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in raw_x)
    cats: dict[str, int] = {}
    if not numeric:
        for v in raw_x:
            cats.setdefault(_label(v), len(cats))
    xs = np.array([_number(v) if numeric else cats[_label(v)] for v in raw_x], dtype=float)
    series: dict[tuple[Any, ...], list[int]] = {}
    for i, r in enumerate(rows):
        series.setdefault(tuple(repr(r.get(k)) for k in keys[1:]), []).append(i)
    colours = [f"C{i % 10}" for i in range(len(series))]
    for ax, (measure, label) in zip(axes, MEASURES, strict=True):
        ys = np.array([_number(r.get(measure)) for r in rows], dtype=float)
        for (combo, idx), colour in zip(series.items(), colours, strict=True):
            name = ", ".join(f"{k}={_label(rows[idx[0]].get(k))}" for k in keys[1:]) if combo else None
            sx, sy = xs[idx], ys[idx]
            ok = np.isfinite(sy)
            ax.plot(sx[ok], sy[ok], ".", color=colour, alpha=0.35, ms=4)
            ux = np.unique(sx)
            groups = [sy[(sx == x) & ok] for x in ux]
            have = np.array([g.size > 0 for g in groups])
            if have.any():
                med = np.array([np.median(g) for g in groups if g.size])
                lo = np.array([g.min() for g in groups if g.size])
                hi = np.array([g.max() for g in groups if g.size])
                shown = name if len(series) <= MAX_SERIES else None
                ax.plot(ux[have], med, "-o", color=colour, ms=3, lw=1.2, label=shown)
                ax.fill_between(ux[have], lo, hi, color=colour, alpha=0.15, lw=0)
        missing = int((~np.isfinite(ys)).sum())
        if missing:
            what = "never converged" if measure == "convergence_time" else "have no value"
            ax.text(0.02, 0.97, f"{missing} of {len(rows)} runs {what}", transform=ax.transAxes, va="top", fontsize=8)
        if measure == "final_error" and np.any(np.isfinite(ys) & (ys > 0)):
            ax.set_yscale("log")
        ax.set_xlabel(xkey)
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        if cats:
            ax.set_xticks(range(len(cats)), list(cats), rotation=30 if len(cats) > 4 else 0)
        if 1 < len(series) <= MAX_SERIES and ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=7)
    fig.suptitle(title or f"{len(rows)} runs")
    return fig
