"""No nan or inf in corral check (issue 20, item 6): "none" and why, null in JSON with its reason."""

from __future__ import annotations

import json
import re

import pytest

from corral import assemble, load
from corral.io import clean
from corral.report import check_report, format_report, none_reasons
from corral.scenario import from_dict, to_dict

#: A word nan, inf or infinity (``||S||_inf`` is not one: ``_`` is a word character).
NONFINITE = re.compile(r"\b(nan|inf|infinity)\b", re.IGNORECASE)


def _signed() -> object:
    """moving-targets with a signed link from G1 to G2 (R4 -> R5, -0.5): the cascade, no Theorem 2 ball."""
    d = to_dict(load("moving-targets"))
    d["edges"].append({"from": "R4", "to": "R5", "weight": -0.5})
    return from_dict(d, "signed.toml")


CASES: list[tuple[str, list[str], str | None]] = [
    ("transport", ["controller.c=0.3"], "needs c >= the Theorem 1 bound 1.866 (c = 0.3)"),
    ("transport", ["controller.mu=0"], "needs mu > sigma (mu = 0, sigma = 0.02)"),
    (
        "enclosing",
        ["controller.law=discontinuous"],
        'needs the continuous law (law = "continuous") and all weights non-negative',
    ),
    ("enclosing", ["dynamics=double-integrator"], "needs all weights non-negative"),
    ("enclosing", ["controller.c=50"], "needs all weights non-negative"),  # the sampled loop unstable at 50 Hz
    ("rendezvous", ["controller.mu=0", "controller.c=0.1"], "needs c >= the Theorem 1 bound 2.215 (c = 0.1)"),
    ("signed", [], "needs all weights non-negative"),
]


@pytest.mark.parametrize(("name", "sets", "why"), CASES, ids=[f"{n}:{' '.join(s)}" for n, s, _ in CASES])
def test_check_prints_no_nan_and_says_what_is_missing(name: str, sets: list[str], why: str | None) -> None:
    sc = _signed() if name == "signed" else load(name, sets)
    r = check_report(assemble(sc))
    text = format_report(r)
    assert not NONFINITE.findall(text), NONFINITE.findall(text)
    json.loads(json.dumps(clean(r), allow_nan=False))  # valid JSON: every non-finite value is null
    assert r["theorem2_bound_reason"] == why
    if "the ball D of (23)" in text:  # printed where sigma > 0
        assert f"the ball D of (23) (radius: none, {why})" in text


def test_none_reasons_name_every_null() -> None:
    r = {"a": 1.0, "c": {"theorem1": float("inf"), "list": [0.0, float("nan")]}}
    assert none_reasons(r) == {"c.theorem1": "no finite value (inf)", "c.list[1]": "not a finite number (nan)"}


@pytest.mark.slow
def test_a_team_without_a_global_phi_has_a_null_theorem1_bound_with_its_reason() -> None:
    # 2500 followers: above the dense Phi limit, so Theorem 1's bound is not computed (inf inside corral)
    r = check_report(assemble(load("swarm", ["swarm.subgroups=250"])))
    back = json.loads(json.dumps(clean(r), allow_nan=False))
    assert back["c"]["theorem1"] is None
    assert back["none_reasons"]["c.theorem1"].startswith("not computed: ")
    assert not NONFINITE.findall(format_report(r))
