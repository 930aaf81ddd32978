"""Shared helpers for the corral tests.

``MINIMAL_TEXT`` is the smallest valid scenario (one subgroup, one static target,
two followers, double-integrator dynamics); tests mutate it with plain string
replacement so that each bad-input case differs from a valid file by one field.
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from corral.scenario import resolve

# A suite started as a background job of a non-interactive shell (`.ci/run &`, nohup) inherits SIGINT
# ignored, and corral deliberately keeps an ignored SIGINT ignored (cli.py, as nohup asks): the tests of
# Ctrl-C would then see nothing. They test corral as a terminal runs it, so the suite takes SIGINT back.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

#: Text of the built-in ``enclosing`` scenario.
ENCLOSING_TEXT: str = resolve("enclosing").read_text()

#: A minimal valid scenario: T1 -> R1 -> R2 in one subgroup.
MINIMAL_TEXT: str = """\
name = "minimal"
duration = 2.0
dt = 0.01
dynamics = "double-integrator"

[controller]
law = "continuous"
c = "auto"
mu = 0.1
kappa = 0.01
Q = [1.0, 1.0, 1.0, 1.0]
R = [1.0, 1.0]

[robot]
radius = 0.04
head_offset = 0.03
mass = 0.2
inertia = 1.6e-4

[[targets]]
id = "T1"
position = [0.0, 0.0]

[[subgroups]]
id = "G1"
targets = ["T1"]
formation = { shape = "circle", radius = 0.2, angular_speed = 0.1 }

[[followers]]
id = "R1"
subgroup = "G1"
pose = [0.5, 0.0, 0.0]

[[followers]]
id = "R2"
subgroup = "G1"
pose = [0.0, 0.5, 1.0]

[[edges]]
from = "T1"
to = "R1"
weight = 1.0

[[edges]]
from = "R1"
to = "R2"
weight = 1.0
"""


#: Upstream G1 (R1 hears T1, R2 hears T2: they disagree); downstream R3 listens to
#: R1 and R2 with +1 and -1: its row of S takes in T1 and T2 (with a negative weight).
SIGNED_DISAGREE_TEXT = """\
name = "signed-disagree"
duration = 1.0
dt = 0.01
dynamics = "double-integrator"

[[targets]]
id = "T1"
position = [0.0, 0.0]

[[targets]]
id = "T2"
position = [0.5, 0.0]

[[targets]]
id = "T3"
position = [2.0, 0.0]

[[subgroups]]
id = "G1"
targets = ["T1", "T2"]

[[subgroups]]
id = "G2"
targets = ["T3"]

[[followers]]
id = "R1"
subgroup = "G1"
pose = [0.0, 0.0, 0.0]

[[followers]]
id = "R2"
subgroup = "G1"
pose = [0.5, 0.0, 0.0]

[[followers]]
id = "R3"
subgroup = "G2"
pose = [2.0, 0.0, 0.0]

[[edges]]
from = "T1"
to = "R1"

[[edges]]
from = "T2"
to = "R2"

[[edges]]
from = "T3"
to = "R3"

[[edges]]
from = "R1"
to = "R3"
weight = 1.0

[[edges]]
from = "R2"
to = "R3"
weight = -1.0
"""


def minimal_scenario(*pairs: tuple[str, str]) -> str:
    """``MINIMAL_TEXT`` with each ``(old, new)`` text replacement applied (see :func:`mutate`)."""
    return mutate(MINIMAL_TEXT, *pairs)


def mutate(text: str, *pairs: tuple[str, str]) -> str:
    """Replace each ``(old, new)`` in ``text`` exactly once; fails loudly if ``old`` is absent."""
    for old, new in pairs:
        assert old in text, f"test bug: {old!r} not in scenario text"
        text = text.replace(old, new, 1)
    return text


def write_scenario(tmp_path: Path, text: str, name: str = "scenario.toml") -> Path:
    """Write ``text`` to ``tmp_path / name`` and return the path."""
    p = tmp_path / name
    p.write_text(text)
    return p


def line_with(stream: Any, needle: str, most: int = 5) -> str:
    """The first of the next ``most`` lines of ``stream`` that holds ``needle`` ("" if none does).

    A command's first line of progress may come after its warnings (``--seeds N`` of
    a scenario that randomises nothing says so first).
    """
    for _ in range(most):
        line = stream.readline()
        if needle in line or not line:
            return line
    return ""


def is_hurwitz(a: np.ndarray, margin: float = 1e-9) -> bool:
    """All eigenvalues strictly in the open left half-plane."""
    return bool(np.linalg.eigvals(a).real.max() < -margin)


def is_pd(a: np.ndarray, margin: float = 1e-10) -> bool:
    """Symmetric positive definite (symmetric part checked)."""
    s = 0.5 * (a + a.T)
    return bool(np.linalg.eigvalsh(s).min() > margin)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240607)


#: Tests run only in the slow pass (``-m slow``, which ``.ci/run`` runs after the quick
#: suite) to keep the quick suite near a minute on 2 cores: each is a longer end-to-end
#: run or one more parametrisation of a property a quick test already checks.  A name
#: without brackets takes every parametrisation.
SLOW_IN_QUICK: frozenset[str] = frozenset(
    {
        "test_kernel_cache.py::test_an_edit_of_what_a_kernel_compiles_in_is_never_served_from_the_cache",
        "test_contacts.py::test_every_step_logged_equals_the_tracker[reference-text2-escort 104 (unicycle)]",
        "test_contacts.py::test_every_step_logged_equals_the_tracker[reference-text3-escort 105 (double integrator)]",
        "test_contacts.py::test_every_step_logged_equals_the_tracker[compiled-text2-escort 104 (unicycle)]",
        "test_contacts.py::test_compiled_equals_reference[escort-106]",
        "test_contacts.py::test_compiled_equals_reference[escort-107]",
        "test_contacts.py::test_compiled_equals_reference[swap-10]",
        "test_hardening.py::test_a_second_ctrl_c_a_few_ms_later_loses_nothing",
        "test_hardening.py::test_fuzzed_builtins_exit_cleanly",
        "test_scenario_roundtrip.py::test_every_section_is_written_read_back_and_generated",
        "test_scenario_roundtrip.py::test_generated_round_trip",
        "test_swarm.py::test_a_randomised_run_folder_reruns_the_same",
        "test_log_files.py::test_a_long_run_on_files_holds_far_less_than_its_log",
        "test_escape.py::test_a_robot_in_a_pocket_escapes_round_it[reference]",
        "test_check_cli.py::test_c_below_the_bounds_is_warned",
        "test_progress.py::test_progress_bar_on_a_terminal_only_without_quiet[False]",
        # the full Experiment 2 run the module's fixtures make (test_transport's own quick tests stay)
        "test_transport.py::test_transport_delivers_both_boxes_within_5_cm",
        "test_transport.py::test_bodies_do_not_pass_through_each_other",
        "test_transport.py::test_robots_stay_nonholonomic_and_within_their_limits",
        "test_transport.py::test_hold_back_holds_the_targets_until_the_cage_forms",
        "test_transport.py::test_hold_back_on_and_off_both_measured",
        "test_transport.py::test_a_box_that_leaves_the_cage_is_reported",
        "test_transport.py::test_trajectories_draw_the_boxes",
        "test_transport.py::test_boxes_too_heavy_to_push_are_not_delivered[False]",
        "test_transport.py::test_max_contact_force_is_over_every_plant_step_not_only_the_logged_ones",
        "test_safety.py::test_swap_collides_without_filter_and_not_with_cbf_quick[double-integrator]",
        "test_guarantees_hold.py::test_envelope_bounds_the_held_transition_everywhere[0.01]",
        "test_run_cli.py::test_rerun_of_resolved_scenario_gives_identical_arrays[moving-targets]",
        "test_run_cli.py::test_rerun_of_resolved_scenario_gives_identical_arrays[swap]",
        "test_run_cli.py::test_rerun_of_resolved_scenario_gives_identical_arrays[rendezvous]",
        "test_run_cli.py::test_rerun_of_resolved_scenario_gives_identical_arrays[cluster]",
        "test_run_cli.py::test_rerun_of_resolved_scenario_gives_identical_arrays[formation]",
        "test_run_cli.py::test_rerun_with_other_law_reproduces_via_file",
        "test_view.py::test_each_robots_controller_equals_its_row_of_the_team_step[discontinuous]",
        "test_view.py::test_views_of_ten_thousand_followers_are_built_in_one_pass",
        "test_safety_compiled.py::test_filter_row_equals_filter_one[False-cbf]",
        "test_safety_compiled.py::test_filter_row_equals_filter_one[True-apf]",
        "test_safety_compiled.py::test_compiled_equals_reference_on_the_builtins[apf-obstacles]",
        "test_compiled.py::test_experiment_1_at_1_ms_equals_reference",
        "test_convergence.py::test_converging_runs_still_converge_at_the_same_order_of_time[enclosing-sets1]",
        "test_convergence.py::test_converging_runs_still_converge_at_the_same_order_of_time[rendezvous-sets0]",
    }
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark :data:`SLOW_IN_QUICK` slow; fail on a name that no longer matches a test."""
    found: set[str] = set()
    for item in items:
        name = f"{Path(str(item.fspath)).name}::{item.name}"
        base = name.split("[", 1)[0]
        for key in (name, base):
            if key in SLOW_IN_QUICK:
                item.add_marker(pytest.mark.slow)
                found.add(key)
    collected_all = (
        not config.getoption("keyword")
        and not config.args[1:]
        and all(Path(a).is_dir() or a == "tests" for a in config.args)
    )
    missing = SLOW_IN_QUICK - found
    if collected_all and missing:
        raise pytest.UsageError(f"tests/conftest.py SLOW_IN_QUICK names no test: {sorted(missing)}")
