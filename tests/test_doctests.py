"""The Examples sections of the converted modules run and give what they show.

Each module's docstrings are the API reference; their examples are run here so they
cannot rot.  A module listed in ``WITH_EXAMPLES`` must keep at least one example.
"""

from __future__ import annotations

import doctest
import importlib

import pytest

#: modules whose docstrings are numpydoc (issue 14) and carry runnable Examples
WITH_EXAMPLES = [
    "corral.errors",
    "corral.model",
    "corral.formation",
    "corral.targets",
    "corral.law",
    "corral.graph",
    "corral.problem",
    "corral.design",
    "corral.scenario.files",
    "corral.scenario.dump",
    "corral.scenario.fields",
    "corral.scenario.overrides",
    "corral.sim.metrics",
    "corral.sim.starts",
]


@pytest.mark.parametrize("name", WITH_EXAMPLES)
def test_examples_run(name: str) -> None:
    module = importlib.import_module(name)
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    result = doctest.testmod(module, optionflags=flags, report=True, verbose=False)
    assert result.attempted > 0, f"{name} has no examples left"
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {name} failed (see the output)"


def test_a_wrong_example_fails() -> None:
    """The check is live: an example whose output is wrong is counted as failed."""

    def f() -> None:
        """>>> 1 + 1
        3
        """

    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(verbose=False)
    for test in finder.find(f, "f", globs={}):
        runner.run(test, out=lambda _s: None)
    assert runner.summarize(verbose=False).failed == 1
