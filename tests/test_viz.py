"""The pictures of a long run or a large team: every drawn line is thinned (a run
logged at 1 kHz for minutes, or a swarm, would otherwise cost matplotlib as much
memory as the log, and minutes), without losing what the picture shows: the
ends, and the error's envelope."""

from __future__ import annotations

import numpy as np
import pytest

import corral
from corral.viz.plotting import MAX_POINTS, MAX_VERTICES, envelope, per_line, plot_error, plot_trajectories, thinned


@pytest.mark.parametrize("n", [1, 7, 5000, 5001, 123_457])
def test_thinned_and_envelope_keep_the_ends_and_the_limit(n: int) -> None:
    rng = np.random.default_rng(n)
    y = rng.lognormal(size=n)
    t = thinned(n)
    assert t[0] == 0 and t[-1] == n - 1 and len(t) <= MAX_POINTS and np.all(np.diff(t) > 0)
    e = envelope(y)
    assert e[0] == 0 and e[-1] == n - 1 and len(e) <= MAX_POINTS and np.all(np.diff(e) >= 0)  # in time order
    if n <= MAX_POINTS:
        np.testing.assert_array_equal(e, np.arange(n))
    assert y[e].max() == y.max() and y[e].min() == y.min()  # the envelope is the series'


def test_envelope_of_many_series_is_each_series_envelope() -> None:
    """Columns are thinned one by one: (n, M) gives what each (n,) column gives."""
    y = np.random.default_rng(1).lognormal(size=(20_000, 5))
    e = envelope(y, 400)
    assert e.shape[1] == 5 and len(e) <= 400
    for m in range(5):
        np.testing.assert_array_equal(e[:, m], envelope(y[:, m], 400))


def test_a_one_sample_spike_survives_the_envelope() -> None:
    y = np.full(100_000, 1e-6)
    y[54_321] = 3.0
    assert 54_321 in envelope(y)


def test_many_lines_share_the_vertex_budget() -> None:
    assert per_line(6) == MAX_POINTS and per_line(10**5) * 10**5 <= MAX_VERTICES and per_line(10**9) == 4


def test_pictures_of_a_long_run_draw_thinned_lines() -> None:
    res = corral.simulate(corral.assemble(corral.load("enclosing", ["duration=120", "log_every=1"])))
    assert len(res.t) > 2 * MAX_POINTS
    fig = plot_error(res)
    (lines,) = fig.axes[0].collections
    norms = np.maximum(np.linalg.norm(res.xi, axis=2), 1e-12)
    for i, seg in enumerate(lines.get_segments()):
        assert len(seg) <= MAX_POINTS and seg[0, 0] == res.t[0] and seg[-1, 0] == res.t[-1]
        assert seg[:, 1].max() == pytest.approx(norms[:, i].max(), rel=1e-12)  # the envelope's top
    fig = plot_trajectories(res)
    paths = fig.axes[0].collections[0].get_segments()  # the robots' paths
    assert len(paths) == res.M and all(len(p) <= MAX_POINTS for p in paths)
    for i, p in enumerate(paths):  # their ends are the run's
        np.testing.assert_array_equal(p[[0, -1]], res.pose[[0, -1], i, :2])
