"""Shared helpers for the corral tests.

``MINIMAL_TEXT`` is the smallest valid scenario (one subgroup, one static target,
two followers, double-integrator dynamics); tests mutate it with plain string
replacement so that each bad-input case differs from a valid file by one field.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from corral.scenario import resolve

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
