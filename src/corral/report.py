"""The ``corral check`` report: which assumptions hold, the gains, the bounds and
what the theory guarantees.  :func:`check_report` builds plain data (the JSON
form); :func:`format_report` turns it into words."""

from __future__ import annotations

from typing import Any

import numpy as np

from .problem import Problem

ASSUMPTION_TITLES = {
    "1": "every subgroup has a target, and every follower is reached from one that sees it",
    "2": "the subgroup partition is acyclic",
    "3": "every inter-subgroup block of L1 has zero row sums",
}


def _mat(a: Any) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.asarray(a)]


def check_report(pb: Problem) -> dict[str, Any]:
    net, d, sc = pb.network, pb.design, pb.scenario
    warnings: list[str] = []
    if pb.steady is not None:
        warnings += list(pb.steady.warnings)
    out: dict[str, Any] = {
        "scenario": sc.name,
        "source": sc.source,
        "ok": pb.assumptions_hold and d is not None,
        "assumptions": {k: not v for k, v in pb.violations.items()},
        "violations": {k: [str(e) for e in v] for k, v in pb.violations.items()},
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
        "steady_state": None if pb.steady is None else _mat(pb.steady.S),
        "guarantee": None,
        "warnings": warnings,
    }
    if pb.order is not None:
        out["subgroup_order"] = list(pb.order)
    if pb.design_error is not None:
        out["design_error"] = pb.design_error
    unheard = [tid for k, tid in enumerate(net.targets) if not np.any(net.W[: net.M, net.M + k])]
    if unheard:
        warnings.append(f"target(s) {', '.join(unheard)} are heard by no follower: they have no effect")
    if d is not None:
        out |= {
            "P": _mat(d.P),
            "K": _mat(d.K),
            "are_residual": d.riccati.residual,
            "c": {
                "theorem1": d.bounds.theorem1,
                "margin": d.bounds.margin,
                "chosen": d.c,
                "auto": d.c_auto,
                "safety_factor": d.c_safety if d.c_auto else None,
            },
            "phi": {"method": d.phi.method, "eps": d.phi.eps, "diagonal": [float(x) for x in d.phi.phi]},
            "beta": d.beta,
            "theorem2_bound": d.theorem2,
            "mu_exceeds_sigma": d.mu_exceeds_sigma,
            "sampled_data": {
                "control_period": d.period,
                "spectral_radius": d.sampled_radius,
                "stable": d.sampled_radius < 1.0,
            },
        }
        if d.sampled_radius >= 1.0:
            warnings.append(
                f"the sampled loop is unstable at control_rate {1 / d.period:g} Hz (spectral radius "
                f"{d.sampled_radius:.3g} >= 1 for c = {d.c:.4g}): raise control_rate or lower c"
                + (" or mu/kappa" if d.law == "continuous" else "")
            )
        if not d.mu_exceeds_sigma:
            warnings.append(
                f"mu = {d.mu:g} does not exceed sigma = {d.sigma:g} (the largest target acceleration): "
                "the theorems do not apply"
            )
        if not d.c_satisfies_theorem1:
            warnings.append(
                f"c = {d.c:g} is below the Theorem 1 bound {d.bounds.theorem1:.4g}"
                + ("" if d.c >= d.bounds.margin else f" and the gain-margin bound {d.bounds.margin:.4g}")
            )
        if out["ok"] and d.mu_exceeds_sigma and d.c_satisfies_theorem1:
            sampled = (
                " (a continuous-time result; the sampled loop above is stable)"
                if d.sampled_radius < 1.0
                else " (in continuous time only: the sampled loop above is UNSTABLE)"
            )
            if d.law == "discontinuous":
                out["guarantee"] = (
                    "Theorem 1: xi_F -> 0, so every follower converges to h_i(t) + (S x_E(t))_i" + sampled
                )
            elif d.sigma == 0.0:
                out["guarantee"] = (
                    "Theorem 2 with static targets (sigma = 0): xi_F -> 0 exponentially, rate at least "
                    f"exp(-{d.beta:.3g} t); every follower converges to h_i(t) + (S x_E(t))_i" + sampled
                )
            else:
                out["guarantee"] = (
                    f"Theorem 2: |xi_F|^2 <= {d.theorem2:.3g} (|xi_F| <= {np.sqrt(d.theorem2 or 0):.3g}) "
                    f"for all large t, approached at rate exp(-{d.beta:.3g} t)" + sampled
                )
    return out


def _fmt_row(vals: list[float]) -> str:
    return "[" + ", ".join(f"{v + 0.0:8.4f}" if abs(v) >= 5e-5 else f"{0.0:8.4f}" for v in vals) + "]"


def format_report(r: dict[str, Any]) -> str:
    lines = [f"scenario {r['scenario']} ({r['source']})"]
    lines.append(
        f"  {len(r['followers'])} followers, {len(r['targets'])} targets, {len(r['subgroups'])} subgroups"
        + (f"; subgroup order {' -> '.join(r['subgroup_order'])}" if "subgroup_order" in r else "")
    )
    lines.append("assumptions")
    for k, ok in r["assumptions"].items():
        lines.append(f"  {k}: {'holds' if ok else 'FAILS'} - {ASSUMPTION_TITLES[k]}")
        for msg in r["violations"][k]:
            lines.append(f"     {msg}")
    if r["P"] is not None:
        c = r["c"]
        lines.append("gains")
        lines.append("  P (ARE solution):")
        lines += [f"    {_fmt_row(row)}" for row in r["P"]]
        lines.append("  K = -R^-1 B'P:")
        lines += [f"    {_fmt_row(row)}" for row in r["K"]]
        lines.append(
            f"  c bounds: Theorem 1 {c['theorem1']:.4g} (Phi by {r['phi']['method']}), "
            f"gain margin 1/(2 min Re lambda(L1)) {c['margin']:.4g}"
        )
        how = f"auto: {c['safety_factor']:g} x the larger bound" if c["auto"] else "given"
        lines.append(f"  c = {c['chosen']:.4g} ({how})")
        lines.append(
            f"  law {r['law']}, mu = {r['mu']:g}, sigma = {r['sigma']:g} (largest target acceleration)"
            + (f", kappa = {r['kappa']:g}" if r["law"] == "continuous" else "")
        )
        lines.append(f"  beta = {r['beta']:.4g}")
        sd = r["sampled_data"]
        lines.append(
            f"  sampled loop at {1 / sd['control_period']:g} Hz: spectral radius {sd['spectral_radius']:.4f} "
            f"({'stable' if sd['stable'] else 'UNSTABLE'})"
        )
        if r["theorem2_bound"] is not None:
            lines.append(f"  Theorem 2 bound on |xi_F|^2: {r['theorem2_bound']:.4g}")
    if r["steady_state"] is not None:
        lines.append("steady state S = -L1^-1 L2 (rows followers, columns targets " + ", ".join(r["targets"]) + ")")
        for fid, row in zip(r["followers"], r["steady_state"], strict=True):
            lines.append(f"  {fid:>8} {_fmt_row(row)}")
    if r["guarantee"]:
        lines.append("guarantee")
        lines.append(f"  {r['guarantee']}")
    for w in r["warnings"]:
        lines.append(f"warning: {w}")
    if "design_error" in r:
        lines.append(f"design: {r['design_error']}")
    if r["ok"]:
        lines.append("result: all assumptions hold")
    elif all(r["assumptions"].values()):
        lines.append("result: the assumptions hold, but no controller could be designed")
    else:
        lines.append("result: the assumptions do not hold")
    return "\n".join(lines)
