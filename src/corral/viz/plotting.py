"""Pictures of a run (matplotlib, Agg-safe).  Knows results, not engines."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..sim.result import Result


def _axes(ax: Any, size: tuple[float, float]) -> tuple[Figure, Any]:
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.add_subplot()


def plot_trajectories(res: Result, ax: Any = None) -> Figure:
    """X-Y paths of the robots (head points; centres for the unicycle), start o,
    end diamond, targets as red stars (as the paper's Fig. 3a)."""
    fig, ax = _axes(ax, (7.0, 5.0))
    groups = list(res.subgroups)
    cmap = [
        "tab:blue",
        "tab:orange",
        "tab:green",
        "tab:purple",
        "tab:brown",
        "tab:pink",
        "tab:olive",
        "tab:cyan",
    ]
    paths = res.pose[:, :, :2] if res.pose is not None else res.x_F[:, :, [0, 2]]
    for i, fid in enumerate(res.followers):
        col = cmap[groups.index(res.follower_groups[i]) % len(cmap)]
        p = paths[:, i]
        ax.plot(p[:, 0], p[:, 1], color=col, lw=1.0, alpha=0.9)
        ax.plot(p[0, 0], p[0, 1], "o", mfc="none", color=col, ms=7)
        ax.plot(p[-1, 0], p[-1, 1], "D", color=col, ms=6)
        ax.annotate(fid, p[-1], textcoords="offset points", xytext=(4, 4), fontsize=8, color=col)
    xe = res.x_E
    for k, tid in enumerate(res.targets):
        ax.plot(xe[:, k, 0], xe[:, k, 2], ":", color="red", lw=1.0)
        ax.plot(xe[-1, k, 0], xe[-1, k, 2], "*", color="red", ms=12)
        ax.annotate(
            tid,
            (xe[-1, k, 0], xe[-1, k, 2]),
            textcoords="offset points",
            xytext=(5, -10),
            fontsize=8,
            color="red",
        )
    for g in groups:
        col = cmap[groups.index(g) % len(cmap)]
        ax.plot([], [], color=col, label=f"subgroup {g}")
    ax.plot([], [], "o", mfc="none", color="k", label="start")
    ax.plot([], [], "D", color="k", label="end")
    ax.plot([], [], "*", color="red", label="target")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{res.scenario.name}: trajectories ({res.dynamics}, {res.law} law)")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    return fig


def plot_error(res: Result, ax: Any = None) -> Figure:
    """|xi_i(t)| of every follower against time (the paper's Fig. 3b), log scale."""
    fig, ax = _axes(ax, (7.0, 4.0))
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged run is drawn, not warned about
        norms = np.sqrt((res.xi**2).sum(axis=2))
    for i, fid in enumerate(res.followers):
        ax.semilogy(res.t, np.maximum(norms[:, i], 1e-12), lw=1.0, label=fid)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|xi_i| (local tracking error)")
    ax.set_title(f"{res.scenario.name}: group formation tracking error")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8, ncol=2)
    return fig
