"""Pictures of runs (matplotlib); reads results, knows no engine.

:mod:`corral.viz.plotting` draws a run's :class:`~corral.sim.result.Result`
(the run folder's ``trajectories.png`` and ``error.png``);
:mod:`corral.viz.sweep` draws the rows of a sweep.  Neither is imported here,
so importing the package loads no matplotlib.
"""
