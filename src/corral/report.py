"""The ``corral check`` report: the assumptions, the gains, the bounds and what is guaranteed.

Each guarantee comes with its basis.  :func:`check_report` builds plain data
(the JSON form); :func:`format_report` turns it into words.

A guarantee's ``basis`` is ``"theorem"`` (the paper's theorem, all of whose
conditions are listed), ``"corral-proof"`` (an extension proven in the README,
section "Signed inter-subgroup weights: why the cascade converges") or
``"numerical"`` (an eigenvalue computation, not a proof about the nonlinear loop).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .cage import transport_check
from .design import Design
from .graph import check_assumption1_paper
from .problem import Problem
from .references import check_section

ASSUMPTION_TITLES = {
    "1": "every subgroup has a target, and every follower is reached from one that sees it",
    "2": "the subgroup partition is acyclic",
    "3": "every inter-subgroup block of L1 has zero row sums",
}
#: The paper's wording of Assumption 1, reported next to corral's weaker reading.
PAPER_ASSUMPTION1 = (
    "the paper's reading: every follower is well-informed (hears all its subgroup's targets) or uninformed"
)
CASCADE_REF = 'README, "Signed inter-subgroup weights: why the cascade converges"'
BASES = ("theorem", "corral-proof", "numerical")
#: Largest S (entries, followers x targets) reported as a matrix; a larger one is
#: reported by its non-zero entries (``steady_state_entries``) and summarised in text.
S_REPORT_MAX = 10**5
#: Up to this many subgroups the text names each (order, bounds); beyond it, it
#: summarises them (the JSON always lists them all).
SUBGROUPS_LISTED = 32


def order_text(order: list[str] | tuple[str, ...]) -> str:
    """A subgroup order as text, ``G1 -> G2 -> ...``.

    Parameters
    ----------
    order : list or tuple of str
        Subgroup ids, upstream first.

    Returns
    -------
    str
        Every subgroup up to :data:`SUBGROUPS_LISTED` of them, else the first
        four, the last and how many.

    Examples
    --------
    >>> order_text(["G1", "G2", "G3"])
    'G1 -> G2 -> G3'
    >>> order_text([f"G{k}" for k in range(100)])
    'G0 -> G1 -> G2 -> G3 -> ... -> G99 (100 subgroups)'
    """
    if len(order) <= SUBGROUPS_LISTED:
        return " -> ".join(order)
    return " -> ".join(order[:4]) + f" -> ... -> {order[-1]} ({len(order)} subgroups)"


def _mat(a: Any) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.asarray(a)]


def _cond(text: str, holds: bool) -> dict[str, Any]:
    return {"text": text, "holds": bool(holds)}


def _guarantee(statement: str, basis: str, reference: str, conditions: list[dict[str, Any]]) -> dict[str, Any]:
    assert basis in BASES
    return {
        "statement": statement,
        "basis": basis,
        "reference": reference,
        "conditions": conditions,
        "holds": all(c["holds"] for c in conditions),
    }


def guarantees(pb: Problem) -> list[dict[str, Any]]:
    """What is guaranteed for this problem, each with its basis and conditions.

    Entries whose ``holds`` is false say which theorem does *not* cover the problem
    and which of its conditions fails.

    Parameters
    ----------
    pb : Problem
        The assembled scenario (its design, bounds and network).

    Returns
    -------
    list of dict
        One entry per statement: ``statement`` (str), ``basis`` (one of
        :data:`BASES`), ``reference`` (where it is proven, str), ``conditions``
        (a list of ``{"text": str, "holds": bool}``) and ``holds`` (all the
        conditions hold).  Empty when there is no design.

    Examples
    --------
    >>> from corral import assemble, load
    >>> [(g["basis"], g["holds"]) for g in guarantees(assemble(load("rendezvous")))]
    [('theorem', True), ('numerical', True)]
    """
    d = pb.design
    if d is None:
        return []
    b = d.bounds
    order = order_text(pb.order) if pb.order else ""
    assumptions = _cond("Assumptions 1-3 (corral's reading)", pb.assumptions_hold)
    mu = _cond(
        f"mu > sigma (mu = {d.mu:g}, sigma = {d.sigma:g})"
        if d.sigma > 0
        else f"mu >= 0 with sigma = 0 (mu = {d.mu:g})",
        d.mu_exceeds_sigma,
    )
    rate = f"|xi_F(t)| <= {d.decay_constant:.3g} |xi_F(0)| exp(-{d.beta / 2:.3g} t)"
    limit = "every follower converges to h_i(t) + (S x_E(t))_i"
    out: list[dict[str, Any]] = []
    if d.law == "discontinuous":
        paper = ("Theorem 1", "Theorem 1, proof (14)-(18); the rate from V' <= -xi'(Phi (x) Q)xi <= -beta V")
        claim = f"xi_F -> 0 and {rate} (V decays as exp(-{d.beta:.3g} t)); {limit}"
    elif d.sigma == 0.0:
        paper = ("Theorem 2 with sigma = 0", "Theorem 2, (35)-(36) with sigma = 0")
        claim = f"xi_F -> 0 and {rate} (V decays as exp(-{d.beta:.3g} t)); {limit}"
    else:
        paper = ("Theorem 2", "Theorem 2, (23) and (35)-(36)")
        r2 = d.theorem2 if d.theorem2 is not None else float("nan")
        claim = (
            f"|xi_F|^2 <= {r2:.3g} (|xi_F| <= {math.sqrt(r2):.3g}) for all large t, entered at rate "
            f"exp(-{d.beta:.3g} t) in V (exp(-{d.beta / 2:.3g} t) in |xi_F|); "
            "every follower stays near h_i(t) + (S x_E(t))_i"
        )
    nonneg = _cond("all weights non-negative (the paper's (15)/(26))", not b.signed)
    t1 = f"{b.theorem1:.4g}" if math.isfinite(b.theorem1) else "(not computed, see phi.note)"
    c_t1 = _cond(f"c >= the Theorem 1 bound {t1} (c = {d.c:.4g})", d.c_satisfies_theorem1)
    partial = pb.partially_informed
    paper1 = _cond("the paper's Assumption 1 (no partially informed follower)", not partial)
    if not b.signed:
        if not partial:
            out.append(_guarantee(f"{paper[0]}: {claim}", "theorem", paper[1], [nonneg, assumptions, mu, c_t1]))
        else:
            out.append(_guarantee(f"{paper[0]}: {claim}", "theorem", paper[1], [paper1, nonneg, assumptions, mu, c_t1]))
            out.append(
                _guarantee(
                    f"{paper[0]} with corral's Assumption 1: {claim}, with corral's S (eq. 19), not eq. (20)",
                    "corral-proof",
                    f"{paper[1]}; the proof uses Assumption 1 only for L1 being a nonsingular M-matrix, "
                    "which corral's reading ensures",
                    [nonneg, assumptions, mu, c_t1],
                )
            )
    else:
        out.append(_guarantee(f"{paper[0]}: {claim}", "theorem", paper[1], [nonneg, assumptions, mu, c_t1]))
        c_casc = _cond(
            f"c >= the per-subgroup (cascade) bound {b.cascade:.4g} (c = {d.c:.4g})",
            d.c >= b.cascade * (1 - 1e-12),
        )
        flow = f"over the subgroup order {order}" if order else "over the subgroup order"
        if d.law == "continuous" and d.sigma == 0.0:
            stmt = (
                f"xi_F -> 0 by a cascade {flow}: each subgroup's error converges once those it hears have "
                f"(exponentially once inside the boundary layer; no overall rate is proven); {limit}"
            )
        elif d.law == "continuous":
            stmt = (
                f"cascade {flow}: the errors of subgroups that hear no other enter their own Theorem 2 ball; "
                "every downstream error is ultimately bounded (no radius is computed)"
            )
        else:
            stmt = (
                f"cascade {flow}: the errors of subgroups that hear no other converge to 0 (Theorem 1 on their "
                "block); downstream errors are ultimately bounded (their convergence to 0 is not proven: the "
                "upstream switching term does not vanish)"
            )
        out.append(_guarantee(stmt, "corral-proof", CASCADE_REF, [assumptions, mu, c_casc]))
    if d.period > 0:
        what = (
            "inside the boundary layer the sampled errors obey this linear loop (driven by the targets' "
            "inputs), so they decay there exponentially"
            if d.law == "continuous"
            else "the switching term, held between samples, leaves a chattering band this does not analyse"
        )
        out.append(
            _guarantee(
                f"the sampled linear loop at {1 / d.period:g} Hz (zero-order hold"
                + (", the law's gain inside the boundary layer" if d.law == "continuous" else ", the linear part")
                + f") is stable: spectral radius {d.sampled_radius:.4g} < 1; {what}; the theorems above are "
                "continuous-time results",
                "numerical",
                "eigenvalues of Ad + lambda Bd K_eff for every eigenvalue lambda of L1",
                [_cond(f"spectral radius {d.sampled_radius:.4g} < 1", d.sampled_radius < 1.0)],
            )
        )
    return out


def _c_section(d: Design, net_groups: list[str], blocks_in_order: list[str]) -> dict[str, Any]:
    b = d.bounds
    return {
        "theorem1": b.theorem1,
        "margin": b.margin,
        "c_star": b.c_star,
        "c_star_windows": [list(w) for w in b.c_star_windows],
        "subgroups": dict(zip(blocks_in_order, b.subgroups, strict=True)),
        "cascade": b.cascade if b.signed else None,
        "proven": b.proven,
        "proof": b.proof,
        "chosen": d.c,
        "auto": d.c_auto,
        "safety_factor": d.c_safety if d.c_auto else None,
        "proposed": d.c_proposed,
        "stepped_down": d.c_stepped,
    }


def check_report(pb: Problem) -> dict[str, Any]:
    """The ``corral check`` report of a problem as plain data (``corral check --json``).

    Parameters
    ----------
    pb : Problem
        The assembled scenario (:func:`corral.assemble`); a problem whose
        assumptions fail or whose design is refused is reported, not raised.

    Returns
    -------
    dict
        JSON-ready but for non-finite floats.  Always: ``scenario``, ``source``,
        ``ok`` (the assumptions hold and a design that is not refused exists),
        ``assumptions`` (``"1"``, ``"2"``, ``"3"`` and ``"1_paper"``, the paper's
        reading of Assumption 1, to whether it holds), ``violations`` (the same
        keys to messages), ``partially_informed`` (follower to the targets it
        ``hears`` and ``misses``), ``followers``, ``targets``, ``subgroups`` (id
        to members), ``law``, ``sigma``, ``mu``, ``kappa``, ``guarantees``
        (:func:`guarantees`), ``guarantee`` (the main one that holds, in words,
        or None), ``refusal`` (the design's, else that a robot cannot follow its
        reference), ``design_refusal`` (the design's alone), ``warnings``, and
        ``steady_state`` (S as rows,
        followers by targets; None without a steady state, and also above
        :data:`S_REPORT_MAX` entries, where ``steady_state_entries`` holds its
        shape, non-zero count and ``[follower, target, weight]`` entries).  With a
        subgroup order, ``subgroup_order``; with a ``[world]``, ``transport``
        (the lines of :func:`corral.cage.transport_check`, whose cautions join
        the warnings).  With a design, ``P`` and ``K`` (matrices as rows),
        ``are_residual``, ``c`` (its bounds and how it was chosen), ``phi``,
        ``signed_weights``, ``beta``, ``theorem2_bound``, ``mu_exceeds_sigma``
        and ``sampled_data`` (control period and rate, spectral radius, whether
        stable, the required rate, the largest stable c); without one, ``P``,
        ``K``, ``c``, ``phi``, ``beta`` and ``theorem2_bound`` are None.  With a
        design and the assumptions holding, ``references``
        (:func:`corral.references.check_section`: the references' peaks,
        ``||S||_inf``, the held feed-forward's residual and what cannot be
        followed; its warnings join ``warnings``).

    Examples
    --------
    >>> from corral import assemble, load
    >>> r = check_report(assemble(load("rendezvous")))
    >>> r["ok"], r["assumptions"], r["steady_state"]
    (True, {'1': True, '2': True, '3': True, '1_paper': True}, [[1.0], [1.0], [1.0], [1.0]])
    >>> r["c"]["auto"], r["sampled_data"]["stable"]  # c = "auto": chosen from the proven bound
    (True, True)
    """
    net, d, sc = pb.network, pb.design, pb.scenario
    partial = pb.partially_informed
    paper1 = check_assumption1_paper(net)
    out: dict[str, Any] = {
        "scenario": sc.name,
        "source": sc.source,
        "ok": pb.assumptions_hold and d is not None and pb.refusal is None,
        "assumptions": {k: not v for k, v in pb.violations.items()} | {"1_paper": not paper1},
        "violations": {k: [str(e) for e in v] for k, v in pb.violations.items()} | {"1_paper": paper1},
        "partially_informed": {f: {"hears": list(h), "misses": list(m)} for f, (h, m) in partial.items()},
        "followers": list(net.followers),
        "targets": list(net.targets),
        "subgroups": {g: [net.followers[i] for i in net.members(g)] for g in net.groups},
        "law": sc.controller.law,
        "sigma": pb.targets.sigma,
        "P": None,
        "K": None,
        "c": None,
        "phi": None,
        "mu": sc.controller.mu,
        "kappa": sc.controller.kappa,
        "beta": None,
        "theorem2_bound": None,
        "steady_state": None,
        "guarantee": None,
        "guarantees": guarantees(pb),
        "refusal": pb.refusal,
        "design_refusal": None if d is None else d.refusal,
        "warnings": list(pb.warnings),
    }
    if pb.assumptions_hold and d is not None:  # what the robots can follow (corral.references)
        out["references"] = check_section(pb)
        out["warnings"] += out["references"]["warnings"] if out["references"] else []
    if pb.order is not None:
        out["subgroup_order"] = list(pb.order)
    if pb.steady is not None:
        S = pb.steady.S_csr
        if S.shape[0] * S.shape[1] <= S_REPORT_MAX:
            out["steady_state"] = _mat(S.toarray())
        else:
            C = S.tocoo()
            o = np.lexsort((C.col, C.row))
            out["steady_state_entries"] = {
                "shape": list(S.shape),
                "nonzeros": int(S.nnz),
                "entries": [
                    [net.followers[int(i)], net.targets[int(k)], float(v)]
                    for i, k, v in zip(C.row[o], C.col[o], C.data[o], strict=True)
                ],
            }
    if sc.world is not None:  # the world, the force budget, hold-back and sigma (corral.cage)
        out["transport"], cautions = transport_check(pb)
        out["warnings"] += cautions
    if d is not None:
        groups = list(pb.order or net.groups)
        out |= {
            "P": _mat(d.P),
            "K": _mat(d.K),
            "are_residual": d.riccati.residual,
            "c": _c_section(d, list(net.groups), groups),
            "phi": {
                "method": d.phi.method,
                "diagonal": [float(x) for x in d.phi.phi],
                "compared": dict(d.phi.compared),
                "level_scales": list(d.phi.level_scales),
                "subgroup_methods": dict(zip(groups, d.subgroup_methods, strict=True)),
                "note": d.phi.note or None,
            },
            "signed_weights": d.bounds.signed,
            "beta": d.beta,
            "theorem2_bound": d.theorem2,
            "mu_exceeds_sigma": d.mu_exceeds_sigma,
            "sampled_data": {
                "control_period": d.period,
                "control_rate": 1.0 / d.period if d.period > 0 else None,
                "spectral_radius": d.sampled_radius,
                "stable": d.sampled_radius < 1.0,
                "required_rate": d.required_rate,
                "max_stable_c": d.max_sampled_c,
            },
        }
        main = [g for g in out["guarantees"] if g["basis"] != "numerical" and g["holds"]]
        if out["ok"] and main:
            g = main[-1]
            out["guarantee"] = f"[{g['basis']}] {g['statement']}" + (
                " (a continuous-time result; the sampled loop is stable)"
                if d.sampled_radius < 1.0
                else " (in continuous time only: the sampled loop is UNSTABLE)"
            )
    return out


def _fmt_row(vals: list[float]) -> str:
    return "[" + ", ".join(f"{v + 0.0:8.4f}" if abs(v) >= 5e-5 else f"{0.0:8.4f}" for v in vals) + "]"


def _g(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.4g}"


def format_report(r: dict[str, Any]) -> str:
    """The words of a :func:`check_report`, as ``corral check`` prints them.

    Parameters
    ----------
    r : dict
        A report built by :func:`check_report` (or read back from its JSON).

    Returns
    -------
    str
        The lines (no final newline): the scenario, each assumption and why it
        fails, the gains and the bounds on c, the steady state, what is
        guaranteed and what is not (with the conditions that fail), the
        transport notes, the warnings, a refusal and a one-line result.

    Examples
    --------
    >>> from corral import assemble, load
    >>> text = format_report(check_report(assemble(load("rendezvous"))))
    >>> print(text.splitlines()[0])
    scenario rendezvous (rendezvous)
    >>> print(text.splitlines()[-1])
    result: all assumptions hold
    """
    lines = [f"scenario {r['scenario']} ({r['source']})"]
    lines.append(
        f"  {len(r['followers'])} followers, {len(r['targets'])} targets, {len(r['subgroups'])} subgroups"
        + (f"; subgroup order {order_text(r['subgroup_order'])}" if "subgroup_order" in r else "")
    )
    lines.append("assumptions")
    for k, ok in r["assumptions"].items():
        if k == "1_paper":
            continue
        lines.append(f"  {k}: {'holds' if ok else 'FAILS'} - {ASSUMPTION_TITLES[k]}")
        for msg in r["violations"][k]:
            lines.append(f"     {msg}")
        if k == "1":
            paper = r["assumptions"]["1_paper"]
            lines.append(f"     {PAPER_ASSUMPTION1}: {'holds' if paper else 'FAILS'}")
            for f, p in r["partially_informed"].items():
                lines.append(
                    f"       {f} hears {', '.join(p['hears'])} but not {', '.join(p['misses'])} (partially "
                    "informed); corral guarantees it tracks its row of S below"
                )
    if r["P"] is not None:
        c, phi = r["c"], r["phi"]
        lines.append("gains")
        lines.append("  P (ARE solution):")
        lines += [f"    {_fmt_row(row)}" for row in r["P"]]
        lines.append("  K = -R^-1 B'P:")
        lines += [f"    {_fmt_row(row)}" for row in r["K"]]
        lines.append("  lower bounds on c:")
        compared = ", ".join(f"{k} {_g(v)}" for k, v in phi["compared"].items())
        if phi["method"] == "per-subgroup":
            lines.append("    Theorem 1 not computed" + (f"  (compared: {compared})" if compared else ""))
        else:
            lines.append(f"    Theorem 1 {c['theorem1']:.4g}  (Phi by {phi['method']}; compared: {compared})")
        if phi["note"]:
            lines.append(f"      {phi['note']}")
        if r["signed_weights"]:
            per = ", ".join(f"{g} {_g(v)}" for g, v in c["subgroups"].items())
            if len(c["subgroups"]) > SUBGROUPS_LISTED:
                lo = min(c["subgroups"], key=c["subgroups"].get)
                hi = max(c["subgroups"], key=c["subgroups"].get)
                per = f"({len(c['subgroups'])}) from {lo} {_g(c['subgroups'][lo])} to {hi} {_g(c['subgroups'][hi])}"
            lines.append(
                f"    per subgroup {per}: cascade {_g(c['cascade'])}  (what the proof for signed weights needs)"
            )
        lines.append(f"    gain margin 1/(2 min Re lambda(L1)) {c['margin']:.4g}  (linear part only)")
        windows = "".join(f", and on ({lo:.4g}, {hi:.4g})" for lo, hi in c["c_star_windows"])
        lines.append(
            f"    c* {c['c_star']:.4g}  (exact threshold of the linear part: every mode is Hurwitz for all "
            f"c >= c*{windows})"
        )
        proof = "cascade" if c["proof"] == "cascade" else "Theorem 1"
        if c["auto"]:
            how = f"auto: {c['safety_factor']:g} x the proven bound {c['proven']:.4g} ({proof}), rounded up"
            if c["stepped_down"]:
                how = (
                    f"auto: stepped down from {c['proposed']:.4g} = {c['safety_factor']:g} x the proven bound "
                    f"{c['proven']:.4g} ({proof}) for the control rate"
                )
            if r.get("design_refusal", r["refusal"]):
                how = f"auto, REFUSED: {c['safety_factor']:g} x the proven bound {c['proven']:.4g} ({proof})"
        else:
            how = "given"
        lines.append(f"  c = {c['chosen']:.4g} ({how})")
        lines.append(
            f"  law {r['law']}, mu = {r['mu']:g}, sigma = {r['sigma']:g} (largest target acceleration)"
            + (f", kappa = {r['kappa']:g}" if r["law"] == "continuous" else "")
        )
        lines.append(f"  beta = {r['beta']:.4g} (V decays as exp(-beta t), |xi_F| as exp(-beta t / 2))")
        sd = r["sampled_data"]
        if sd["control_rate"] is not None:
            lines.append(
                f"  sampled loop at {sd['control_rate']:g} Hz: spectral radius {sd['spectral_radius']:.4f} "
                f"({'stable' if sd['stable'] else 'UNSTABLE'})"
            )
        if r["theorem2_bound"] is not None:
            lines.append(f"  Theorem 2 bound on |xi_F|^2: {r['theorem2_bound']:.4g}")
    if r["steady_state"] is not None:
        lines.append("steady state S = -L1^-1 L2 (rows followers, columns targets " + ", ".join(r["targets"]) + ")")
        for fid, row in zip(r["followers"], r["steady_state"], strict=True):
            lines.append(f"  {fid:>8} {_fmt_row(row)}")
    elif r.get("steady_state_entries"):
        e = r["steady_state_entries"]
        lines.append(
            f"steady state S = -L1^-1 L2: {e['shape'][0]} x {e['shape'][1]} with {e['nonzeros']} non-zero entries "
            "(too large to print; --json lists them as steady_state_entries)"
        )
    held = [g for g in r["guarantees"] if g["holds"]] if r["ok"] else []
    missed = [g for g in r["guarantees"] if g not in held]
    if held:
        lines.append("guarantees")
        lines += [f"  [{g['basis']}] {g['statement']}" for g in held]
    if missed:
        lines.append("not guaranteed")
        for g in missed:
            refused = "the design is refused" if r.get("design_refusal", r["refusal"]) else "check refuses the run"
            fails = "; ".join(c["text"] for c in g["conditions"] if not c["holds"]) or refused
            lines.append(f"  [{g['basis']}] {g['statement']}")
            lines.append(f"      does not apply: {fails}")
    if r.get("references"):
        lines.append("references h_i + (S x_E)_i (what each robot must follow)")
        lines += r["references"]["lines"]
    if r.get("transport"):
        lines.append("transport")
        lines += [f"  {n}" for n in r["transport"]]
    for w in r["warnings"]:
        lines.append(f"warning: {w}")
    if r["refusal"]:
        lines.append(f"refused: {r['refusal']}")
    if r["ok"]:
        lines.append("result: all assumptions hold")
    elif all(v for k, v in r["assumptions"].items() if k != "1_paper"):
        lines.append(
            "result: the assumptions hold, but the design is refused"
            if r.get("design_refusal", r["refusal"])
            else "result: the assumptions hold, but the robots cannot follow their references"
            if r["refusal"]
            else "result: the assumptions hold, but no controller could be designed"
        )
    else:
        lines.append("result: the assumptions do not hold")
    return "\n".join(lines)
