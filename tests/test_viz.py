"""The pictures of a long run: every drawn line is thinned (a run logged at 1 kHz
for minutes would otherwise cost matplotlib as much memory as the log), without
losing what the picture shows: the ends, and the error's envelope."""

from __future__ import annotations

import numpy as np
import pytest

import corral
from corral.viz.plotting import MAX_POINTS, envelope, plot_error, plot_trajectories, thinned


@pytest.mark.parametrize("n", [1, 7, 5000, 5001, 123_457])
def test_thinned_and_envelope_keep_the_ends_and_the_limit(n: int) -> None:
    rng = np.random.default_rng(n)
    y = rng.lognormal(size=n)
    for idx in (thinned(n), envelope(y)):
        assert idx[0] == 0 and idx[-1] == n - 1 and len(idx) <= MAX_POINTS
        assert np.all(np.diff(idx) > 0)  # in time order, no repeats
    if n <= MAX_POINTS:
        np.testing.assert_array_equal(envelope(y), np.arange(n))
    e = envelope(y)
    assert y[e].max() == y.max() and y[e].min() == y.min()  # the envelope is the series'


def test_a_one_sample_spike_survives_the_envelope() -> None:
    y = np.full(100_000, 1e-6)
    y[54_321] = 3.0
    assert 54_321 in envelope(y)


def test_pictures_of_a_long_run_draw_thinned_lines() -> None:
    res = corral.simulate(corral.assemble(corral.load("enclosing", ["duration=120", "log_every=1"])))
    T = len(res.t)
    assert T > 2 * MAX_POINTS
    fig = plot_error(res)
    norms = np.sqrt(np.einsum("tmk,tmk->tm", res.xi, res.xi))
    for i, line in enumerate(fig.axes[0].get_lines()):
        x, y = line.get_xdata(), line.get_ydata()
        assert len(x) <= MAX_POINTS and x[0] == res.t[0] and x[-1] == res.t[-1]
        assert y.max() == np.maximum(norms[:, i], 1e-12).max()  # the envelope's top is the series'
        assert y.max() == pytest.approx(np.linalg.norm(res.xi[:, i], axis=1).max(), rel=1e-12)
    fig = plot_trajectories(res)
    long = [ln for ln in fig.axes[0].get_lines() if len(ln.get_xdata()) > 1]
    assert long and all(len(ln.get_xdata()) <= MAX_POINTS for ln in long)
    first = long[0]  # follower 0's path: its ends are the run's
    np.testing.assert_array_equal(first.get_xydata()[[0, -1]], res.pose[[0, -1], 0, :2])
