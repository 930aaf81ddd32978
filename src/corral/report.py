"""The ``corral check`` report: the assumptions, the gains, the bounds and what is guaranteed.

Each guarantee comes with its basis.  :func:`check_report` builds plain data
(the JSON form); :func:`format_report` turns it into words.

A guarantee's ``basis`` is ``"theorem"`` (the paper's theorem, all of whose
conditions are listed), ``"corral-proof"`` (an extension proven in the README,
section "Signed inter-subgroup weights: why the cascade converges") or
``"numerical"`` (a matrix computation or a numerical search, not a proof about the
nonlinear loop).  Its ``scope`` is ``"run"`` (a statement about the simulated run:
sampled at the control rate, the input held between samples, with the robots'
limits; :func:`run_guarantees`) or ``"continuous-time"`` (the paper's idealised
loop, without sampling or limits; printed apart and never as holding for the run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .cautions import cautions
from .design import Design
from .formation import Offsets, Ring
from .graph import check_assumption1_paper
from .model import B as B_HEAD
from .problem import Problem
from .sampled import DENSE_MAX, Envelope, envelope, not_computed, own_rate

ASSUMPTION_TITLES = {
    "1": "every subgroup has a target, and every follower is reached from one that sees it",
    "2": "the subgroup partition is acyclic",
    "3": "every inter-subgroup block of L1 has zero row sums",
}
#: The paper's wording of Assumption 1, reported next to corral's weaker reading.
PAPER_ASSUMPTION1 = (
    "the paper's reading: every follower is well-informed (hears all its subgroup's targets) or uninformed"
)
#: The note on the paper's own Theorem 2 (its Case III is the same step).
CASE_III_PAPER = (
    "its Case III, (31), is asserted in the paper and proven in the README "
    '("Signed inter-subgroup weights: why the cascade converges", "Case III")'
)
CASCADE_REF = 'README, "Signed inter-subgroup weights: why the cascade converges"'
BASES = ("theorem", "corral-proof", "numerical")
#: The boundary-layer cascade's step 2 needs the paper's Case III, which the README proves.
CASE_III = (
    "with the boundary layer its step 2 needs the paper's Case III inequality (31) (followers on both sides "
    'of the layer), which the paper asserts and the README proves ("Case III")'
)
#: A guarantee is about the simulated run (sampled, held, limited: ``"run"``) or about
#: the paper's idealised loop (continuous time, no input limits: ``"continuous-time"``).
SCOPES = ("run", "continuous-time")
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


def _guarantee(
    statement: str, basis: str, reference: str, conditions: list[dict[str, Any]], scope: str = "continuous-time"
) -> dict[str, Any]:
    assert basis in BASES and scope in SCOPES
    return {
        "statement": statement,
        "basis": basis,
        "reference": reference,
        "conditions": conditions,
        "holds": all(c["holds"] for c in conditions),
        "scope": scope,
    }


def theorem2_missing(pb: Problem) -> str | None:
    """Which condition of the Theorem 2 ball (23) is missing, in words; None when its radius is computed.

    Examples
    --------
    >>> from corral import assemble, load
    >>> print(theorem2_missing(assemble(load("transport", ["controller.c=0.3"]))))
    needs c >= the Theorem 1 bound 1.866 (c = 0.3)
    """
    d = pb.design
    if d is None:
        return "needs a design (the assumptions fail)"
    if d.theorem2 is not None:
        return None
    b = d.bounds
    missing = []
    if d.law != "continuous":
        missing.append('the continuous law (law = "continuous")')
    if b.signed:
        missing.append("all weights non-negative")
    elif not d.c_satisfies_theorem1:
        missing.append(f"c >= the Theorem 1 bound {_num(b.theorem1, '.4g', 'not computed')} (c = {d.c:.4g})")
    if not d.mu_exceeds_sigma:
        missing.append(f"mu > sigma (mu = {d.mu:g}, sigma = {d.sigma:g})")
    if d.kappa <= 0:
        missing.append("kappa > 0")
    return "needs " + " and ".join(missing) if missing else "not computed"


def _num(x: float | None, fmt: str, why: str) -> str:
    """``x`` formatted, or ``none (why)`` where it is not a finite number (never ``nan`` or ``inf``).

    Examples
    --------
    >>> _num(1.23456, ".3g", "unbounded"), _num(float("nan"), ".3g", "not computed")
    ('1.23', 'none (not computed)')
    """
    return f"{x:{fmt}}" if x is not None and math.isfinite(x) else f"none ({why})"


def none_reasons(report: Any, path: str = "") -> dict[str, str]:
    """Every value of a report that is not a finite number (JSON writes it as null), with why.

    Parameters
    ----------
    report : dict
        A :func:`check_report`.
    path : str, optional
        The prefix of the keys (dotted, ``[i]`` for list entries).

    Returns
    -------
    dict of str to str
        The dotted key to ``"no finite value (inf)"`` or ``"not a finite number
        (nan)"`` (:func:`check_report` says more where it knows more, e.g. for
        ``c.theorem1`` the ``phi`` note).

    Examples
    --------
    >>> none_reasons({"c": {"theorem1": float("inf")}, "beta": 1.0})
    {'c.theorem1': 'no finite value (inf)'}
    """
    out: dict[str, str] = {}
    if isinstance(report, float) and not math.isfinite(report):
        out[path] = "not a finite number (nan)" if math.isnan(report) else "no finite value (inf)"
    elif isinstance(report, dict):
        for k, v in report.items():
            out |= none_reasons(v, f"{path}.{k}" if path else str(k))
    elif isinstance(report, list | tuple):
        for i, v in enumerate(report):
            out |= none_reasons(v, f"{path}[{i}]")
    return out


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
        (a list of ``{"text": str, "holds": bool}``), ``holds`` (all the
        conditions hold) and ``scope`` (one of :data:`SCOPES`); the run-scope
        lines (:func:`run_guarantees`) also carry ``envelope``.  Empty when
        there is no design.

    Examples
    --------
    >>> from corral import assemble, load
    >>> [(g["scope"], g["basis"], g["holds"]) for g in guarantees(assemble(load("rendezvous")))]
    [('continuous-time', 'theorem', True), ('run', 'numerical', True), ('run', 'numerical', True)]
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
    rate = f"|xi_F(t)| <= {_num(d.decay_constant, '.3g', 'not computed')} |xi_F(0)| exp(-{d.beta / 2:.3g} t)"
    limit = "every follower converges to h_i(t) + (S x_E(t))_i"
    out: list[dict[str, Any]] = []
    if d.law == "discontinuous":
        paper = ("Theorem 1", "Theorem 1, proof (14)-(18); the rate from V' <= -xi'(Phi (x) Q)xi <= -beta V")
        claim = f"xi_F -> 0 and {rate} (V decays as exp(-{d.beta:.3g} t)); {limit}"
    elif d.sigma == 0.0:
        paper = ("Theorem 2 with sigma = 0", "Theorem 2, (35)-(36) with sigma = 0; " + CASE_III_PAPER)
        claim = f"xi_F -> 0 and {rate} (V decays as exp(-{d.beta:.3g} t)); {limit}"
    else:
        paper = ("Theorem 2", "Theorem 2, (23) and (35)-(36); " + CASE_III_PAPER)
        ball = (
            f"|xi_F|^2 <= {d.theorem2:.3g} (|xi_F| <= {math.sqrt(d.theorem2):.3g})"
            if d.theorem2 is not None
            else f"|xi_F|^2 <= the ball D of (23) (radius: none, {theorem2_missing(pb)})"
        )
        claim = (
            f"{ball} for all large t, entered at rate "
            f"exp(-{d.beta:.3g} t) in V (exp(-{d.beta / 2:.3g} t) in |xi_F|); "
            "every follower stays near h_i(t) + (S x_E(t))_i"
        )
    nonneg = _cond("all weights non-negative (the paper's (15)/(26))", not b.signed)
    t1 = _num(b.theorem1, ".4g", "not computed for this team: see the note on Phi")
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
            f"c >= the per-subgroup (cascade) bound {_num(b.cascade, '.4g', 'not computed')} (c = {d.c:.4g})",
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
        ref = f"{CASCADE_REF}; {CASE_III}" if d.law == "continuous" else CASCADE_REF
        out.append(_guarantee(stmt, "corral-proof", ref, [assumptions, mu, c_casc]))
    for g in out:
        g["scope"] = "continuous-time"
    out += run_guarantees(pb)
    return out


RUN_REF = (
    "corral.sampled: matrix powers of the held loop I (x) Ad + L1 (x) Bd K_eff with the intersample maximum "
    'over [0, T] (README, "What check guarantees for the run")'
)


@dataclass(frozen=True)
class _Motion:
    """What the references demand over the run, from the closed-form motions (sampled on a grid)."""

    accel: float  #: largest |gamma_i(t)| (m/s^2)
    jerk: float  #: sqrt(sum_i sup |gamma_i'|^2) (m/s^3)
    speed: float  #: largest reference speed of a follower (m/s)
    target_input: float  #: bound on |u_E| (m/s^2)


def _motion(pb: Problem) -> _Motion:
    sc = pb.scenario
    ts = np.linspace(0.0, float(sc.duration), 401)
    dt = ts[1] - ts[0]
    acc = np.stack([pb.formation.hdot(float(t))[:, [1, 3]] for t in ts])  # (n, M, 2): gamma
    hv = np.stack([pb.formation.h(float(t))[:, [1, 3]] for t in ts])
    jerk_i = np.zeros(pb.formation.M)
    exact = np.zeros(pb.formation.M, dtype=bool)
    for idx, f in pb.formation.parts:
        if isinstance(f, Ring):  # |gamma'| = r w^3, exactly
            jerk_i[list(idx)] = abs(f.radius) * abs(f.angular_speed) ** 3
            exact[list(idx)] = True
        elif isinstance(f, Offsets):
            exact[list(idx)] = True
    if not exact.all() and len(ts) > 1:  # finite differences, with a margin
        fd = np.linalg.norm(np.diff(acc, axis=0), axis=2).max(axis=0) / dt * 1.25
        jerk_i = np.where(exact, jerk_i, fd)
    vt = np.zeros(len(pb.targets.motions))
    for k, m in enumerate(pb.targets.motions):
        vt[k] = float(getattr(m, "speed", 0.0))
    if len(vt):
        states = np.stack([pb.targets.states(float(t)) for t in ts])
        vt = np.maximum(vt, np.linalg.norm(states[:, :, [1, 3]], axis=2).max(axis=0))
    ref_speed = float(np.linalg.norm(hv, axis=2).max(initial=0.0))
    if pb.steady is not None and len(vt):
        ref_speed += float((abs(pb.steady.S_csr) @ vt).max(initial=0.0))
    sig = np.array([m.sigma for m in pb.targets.motions])
    return _Motion(
        accel=float(np.linalg.norm(acc, axis=2).max(initial=0.0)),
        jerk=float(np.linalg.norm(jerk_i)),
        speed=ref_speed,
        target_input=float(np.linalg.norm(sig)),
    )


def _xi0(pb: Problem) -> float:
    net = pb.network
    e = np.asarray(pb.x0) - pb.formation.h(0.0)
    xi = net.L1_csr @ e + net.L2_csr @ pb.targets.states(0.0)
    return float(np.linalg.norm(xi))


def _limits(pb: Problem, d: Design, peak_xi: float, mo: _Motion, L1: np.ndarray) -> tuple[bool, str]:
    """Whether the run's input limits can act along an envelope of peak |xi_F| ``peak_xi``.

    Returns (cannot act, the condition's words).
    """
    rb = pb.robots
    if pb.scenario.dynamics != "unicycle":
        return True, "no input limit acting (the double integrator has none)"
    lims = [rb.max_speed, rb.max_angular_speed, rb.max_force, rb.max_torque]
    if not any(np.isfinite(x).any() for x in lims):
        return True, "no input limit acting (the robots have none)"
    if not math.isfinite(peak_xi):
        return False, "no input limit acting (not shown: no envelope of |xi_F| is computed)"
    Kn = float(np.linalg.norm(d.K, 2))
    u = d.c * Kn * peak_xi + mo.accel + d.mu  # |u_i| <= c |K| |xi_i| + |gamma_i| + mu
    hv = mo.speed + float(np.linalg.norm(np.linalg.inv(L1), 2)) * peak_xi  # head speed
    l = np.asarray(rb.head_offset, dtype=float)
    v = np.full_like(l, hv)
    w = hv / l  # |hdot|^2 = v^2 + l^2 w^2
    force = np.asarray(rb.mass) * (u + l * w**2)
    torque = np.asarray(rb.inertia) * (u + v * w) / l
    over = []
    for name, demand, lim, unit in (
        ("speed", v, rb.max_speed, "m/s"),
        ("angular_speed", w, rb.max_angular_speed, "rad/s"),
        ("force", force, rb.max_force, "N"),
        ("torque", torque, rb.max_torque, "N m"),
    ):
        k = int(np.argmax(demand - lim))
        if demand[k] > lim[k]:
            over.append(f"peak {name} demand {demand[k]:.3g} {unit} > max_{name} {lim[k]:.3g}")
    base = f"no input limit acting (from the design's peak input: |u_i| <= {u:.3g} m/s^2, head speed <= {hv:.3g} m/s)"
    if over:
        return False, base + ": " + "; ".join(over)
    return True, base


def run_guarantees(pb: Problem) -> list[dict[str, Any]]:
    """The run-scope guarantees: the sampled loop's rate and the chattering band.

    Both bound ``|xi_F(t)|`` at every time of the run (not only at the samples,
    see :mod:`corral.sampled`), for the law held over the control period, and
    only while no input limit acts and nothing pushes the robots (a ``[world]``).

    Parameters
    ----------
    pb : Problem
        The assembled scenario.

    Returns
    -------
    list of dict
        As :func:`guarantees`, each with ``scope`` ``"run"`` and the numbers in
        ``envelope`` (``C``, ``rate``, ``offset``, ``own_rate``, ``radius``; None
        where not computed).
    """
    d = pb.design
    if d is None:
        return []
    M = len(pb.network.followers)
    T = d.period
    rate_hz = f"{1 / T:g} Hz" if T > 0 else "(not sampled)"
    assumptions = _cond("Assumptions 1-3 (corral's reading)", pb.assumptions_hold)
    no_world = _cond("nothing pushing the robots (no [world] bodies)", pb.scenario.world is None)
    sampler_K = np.asarray(d.K)
    BtP = np.asarray(B_HEAD.T @ d.P)
    K_layer = d.c * sampler_K - ((d.mu / d.kappa) * BtP if d.law == "continuous" and d.kappa > 0 else 0.0)
    dense = T > 0 and M <= DENSE_MAX
    if dense:
        L1 = np.asarray(pb.network.L1, dtype=float)
        nL1 = float(np.linalg.norm(L1, 2))
        nL2 = float(np.linalg.norm(np.asarray(pb.network.L2, dtype=float), 2)) if pb.network.n_targets else 0.0
        reach = T * math.sqrt(1.0 + T * T)  # int_0^T |e^{A s} B| ds
        mo = _motion(pb)
        W = reach * (nL1 * mo.jerk * T + nL2 * mo.target_input)
        rate_env = envelope(L1, K_layer, T, d.beta / 2, disturbance=W)
        band_env = envelope(L1, d.c * sampler_K, T, d.beta / 2, switching=d.mu * math.sqrt(M), disturbance=W)
    else:
        why = "not sampled" if T <= 0 else f"not computed for more than {DENSE_MAX} followers"
        L1 = np.zeros((0, 0))
        rate_env = not_computed(d.sampled_radius, T if T > 0 else 1.0, why)
        band_env = rate_env
    xi0 = _xi0(pb)
    peak = band_env.peak(xi0)
    if dense:
        ok_lim, lim_text = _limits(pb, d, peak, mo, L1)
    else:
        ok_lim, lim_text = False, "no input limit acting (not shown: no envelope is computed)"
    limits = _cond(lim_text, ok_lim)
    out = []
    # the rate line
    if rate_env.computed:
        C = max(d.decay_constant, rate_env.C or 0.0)
        plus = f" + {rate_env.offset:.3g}" if rate_env.offset else ""
        rate_stmt = (
            f"the run at {rate_hz}: |xi_F(t)| <= {C:.3g} |xi_F(0)| exp(-{rate_env.rate:.3g} t){plus} at every time "
            f"(the sampled loop's own rate -ln({rate_env.radius:.5g}) x {1 / T:g} = {rate_env.own_rate:.3g}/s beside "
            f"beta/2 = {d.beta / 2:.3g}/s; promised: the slower, at most {RATE_MARGIN_TEXT} of the sampled rate)"
        )
    else:
        C = None
        rate_stmt = f"the run at {rate_hz}: an exponential rate for |xi_F(t)|: none ({rate_env.why})"
    rate_conds = [
        assumptions,
        _cond(f"c >= the proven bound {_num(d.bounds.proven, '.4g', 'not computed')} (c = {d.c:.4g})", d.c_proven),
        _cond(
            f"mu > sigma (mu = {d.mu:g}, sigma = {d.sigma:g})" if d.sigma > 0 else "mu >= 0 with sigma = 0",
            d.mu_exceeds_sigma,
        ),
        _cond(
            f"a stable sampled loop (spectral radius {rate_env.radius:.4g} < 1)"
            if rate_env.radius < 1
            else f"a stable sampled loop (spectral radius {rate_env.radius:.4g} >= 1)",
            rate_env.radius < 1.0,
        ),
        _cond(
            "the law is continuous (boundary layer)"
            if d.law == "continuous"
            else "needs the continuous (boundary-layer) law: the sampled discontinuous law chatters",
            d.law == "continuous",
        ),
        limits,
        no_world,
    ]
    if not rate_env.computed and rate_env.radius < 1:
        rate_conds.append(_cond(f"an envelope computed ({rate_env.why})", False))
    g = _guarantee(
        rate_stmt,
        "numerical",
        RUN_REF + "; inside the boundary layer the held loop is exactly this linear one, with K_eff = cK - "
        "(mu/kappa) B'P; outside it C is at least the continuous-time constant of Theorem 1/2 "
        "(the sampled nonlinear loop there is not proven, only checked on runs: tests/test_guarantees_hold.py)",
        rate_conds,
        scope="run",
    )
    g["envelope"] = _env_json(rate_env, C)
    out.append(g)
    # the band line
    if band_env.computed:
        band_stmt = (
            f"the run at {rate_hz}, either law: |xi_F(t)| <= {band_env.C:.3g} |xi_F(0)| exp(-{band_env.rate:.3g} t)"
            f" + {band_env.offset:.3g} at every time (the switching term as an input of size <= mu per robot: "
            f"the chattering band {band_env.offset:.3g})"
        )
    else:
        band_stmt = f"the run at {rate_hz}, either law: a chattering band: none ({band_env.why})"
    g = _guarantee(
        band_stmt,
        "numerical",
        RUN_REF + "; with K_eff = cK and the switching term mu f (|f_i| <= 1 for both laws), the targets' inputs "
        "(<= sigma) and the held feed-forward as bounded inputs: a bound for the linear held loop, no theorem needed",
        [
            assumptions,
            _cond(
                f"a stable sampled loop at gain c (spectral radius {band_env.radius:.4g} < 1)"
                if band_env.radius < 1
                else f"a stable sampled loop at gain c (spectral radius {band_env.radius:.4g} >= 1)",
                band_env.radius < 1.0,
            ),
            limits,
            no_world,
        ]
        + (
            [_cond(f"an envelope computed ({band_env.why})", False)]
            if not band_env.computed and band_env.radius < 1
            else []
        ),
        scope="run",
    )
    g["envelope"] = _env_json(band_env, band_env.C)
    out.append(g)
    return out


RATE_MARGIN_TEXT = "0.95"


def _env_json(e: Envelope, C: float | None) -> dict[str, Any]:
    def fin(x: float | None) -> float | None:
        return None if x is None or not math.isfinite(x) else float(x)

    return {
        "C": fin(C),
        "rate": fin(e.rate) if e.computed else None,
        "offset": fin(e.offset),
        "own_rate": fin(e.own_rate),
        "radius": fin(e.radius),
    }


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
        (:func:`guarantees`), ``guarantee`` (the first run-scope one that holds,
        in words, or None), ``refusal`` (the design's, else that a robot cannot
        follow its reference), ``design_refusal`` (the design's alone),
        ``warnings``, and ``steady_state`` (S as rows,
        followers by targets; None without a steady state, and also above
        :data:`S_REPORT_MAX` entries, where ``steady_state_entries`` holds its
        shape, non-zero count and ``[follower, target, weight]`` entries).  With a
        subgroup order, ``subgroup_order``; with a ``[world]``, ``transport``
        (the lines of :func:`corral.cage.transport_check`, whose cautions join
        the warnings); with ``[[obstacles]]`` or a ``[safety]`` method,
        ``avoidance`` (:func:`corral.avoidance_check.avoidance_check`: the
        references that pass through obstacles and what the filter promises).
        With a design, ``P`` and ``K`` (matrices as rows),
        ``are_residual``, ``c`` (its bounds and how it was chosen), ``phi``,
        ``signed_weights``, ``beta``, ``theorem2_bound``, ``mu_exceeds_sigma``
        and ``sampled_data`` (control period and rate, spectral radius, whether
        stable, its own decay rate ``-ln(radius) / period``, the required rate,
        the largest stable c, the delay margin ``delay_margin_s`` and
        ``delay_margin_periods`` (None where not computed or where even no delay
        is stable; ``delay_margin_status`` says which, see
        :class:`corral.design.Design`), ``[runtime] max_delay`` as
        ``max_delay_s`` and ``max_delay_periods``, and with a refusal for it
        ``max_tolerated_delay_periods`` and ``delay_required_rate``); without one, ``P``,
        ``K``, ``c``, ``phi``, ``beta`` and ``theorem2_bound`` are None.  With a
        design and the assumptions holding, ``references``
        (:func:`corral.references.check_section`: the references' peaks,
        ``||S||_inf``, the held feed-forward's residual and what cannot be
        followed; its warnings join ``warnings``).  With a steady state,
        ``geometry`` (:func:`corral.geometry_check.geometry_section`: slots
        closer than the bodies, inside boxes or obstacles, cages too loose or too
        tight, box goals through walls; its warnings join ``warnings``, its
        refusal is ``refusal``'s when nothing comes before it).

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
    found = cautions(pb)  # the warnings check, run, sweep and Result share, and their sections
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
        "warnings": list(found.warnings),
    }
    if pb.assumptions_hold and d is not None:  # what the robots can follow (corral.references)
        out["references"] = found.references
    if found.geometry is not None:  # slots, bodies, boxes, cages, walls (corral.geometry_check)
        out["geometry"] = found.geometry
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
    if found.avoidance is not None:  # references through obstacles; the filter's promise
        out["avoidance"] = found.avoidance
    if found.transport is not None:  # the world, the force budget, hold-back and sigma (corral.cage)
        out["transport"] = found.transport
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
            "theorem2_bound_reason": theorem2_missing(pb),
            "mu_exceeds_sigma": d.mu_exceeds_sigma,
            "sampled_data": {
                "control_period": d.period,
                "control_rate": 1.0 / d.period if d.period > 0 else None,
                "spectral_radius": d.sampled_radius,
                "stable": d.sampled_radius < 1.0,
                "decay_rate": own_rate(d.sampled_radius, d.period) if d.period > 0 else None,
                "required_rate": d.required_rate,
                "max_stable_c": d.max_sampled_c,
                "delay_margin_s": d.delay_margin_s,
                "delay_margin_periods": d.delay_margin,
                "delay_margin_status": d.delay_status,
                "delay_margin_note": d.delay_note or None,
                "max_delay_s": d.max_delay,
                "max_delay_periods": d.max_delay_periods,
                "max_tolerated_delay_periods": d.max_tolerated_delay,
                "delay_required_rate": d.delay_required_rate,
            },
        }
        main = [g for g in out["guarantees"] if g.get("scope") == "run" and g["holds"]]
        if out["ok"] and main:
            g = main[0]
            out["guarantee"] = f"[{g['basis']}] {g['statement']}"
    out["none_reasons"] = none_reasons(out)  # --json writes these values as null
    if "c.theorem1" in out["none_reasons"]:
        out["none_reasons"]["c.theorem1"] = "not computed: " + ((out["phi"] or {}).get("note") or "no global Phi")
    return out


#: The headings of the held guarantees, by scope, in the order printed.
SCOPE_TITLES = {
    "run": "guarantees for this run (sampled, held and limited as configured)",
    "continuous-time": "the continuous-time loop (the paper's theorems; not this sampled run)",
}


def _needs(text: str) -> str:
    return text if text.startswith("needs ") else "needs " + text


def _fmt_row(vals: list[float]) -> str:
    return "[" + ", ".join(f"{v + 0.0:8.4f}" if abs(v) >= 5e-5 else f"{0.0:8.4f}" for v in vals) + "]"


def _g(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.4g}"


def _radius_text(x: float) -> str:
    """A spectral radius for reading: 4 decimals near 1, 4 significant digits far from it (never 300 digits)."""
    return f"{x:.4f}" if abs(x) < 1e4 else f"{x:.4g}"


def _delay_line(sd: dict[str, Any]) -> str:
    """The text report's line for the delay margin (``sampled_data``'s ``delay_margin_*`` keys)."""
    status, n, T = sd["delay_margin_status"], sd["delay_margin_periods"], sd["control_period"]
    basis = "[numerical: the delayed sampled loop's spectral radius]"
    if status == "not computed":
        return f"  delay margin: {sd.get('delay_margin_note') or 'not computed'}"
    if status == "unstable":
        text = "none: the sampled loop is unstable even when every state is fresh " + basis
    else:
        unit = "control period" if n == 1 else "control periods"
        least = "at least " if status == "at least" else ""
        text = (
            f"{least}{n} {unit} ({n * T:.3g} s at {1 / T:g} Hz): the loop stays stable when every state the law "
            "uses is up to that old " + basis
        )
    need = sd.get("max_delay_periods")
    if need is not None:
        held = n is not None and n >= need
        text += f"; [runtime] max_delay {sd['max_delay_s']:g} s = {need} period{'' if need == 1 else 's'}: " + (
            "covered" if held else "NOT covered"
        )
    return "  delay margin: " + text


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
            lines.append(
                f"    Theorem 1 {_num(c['theorem1'], '.4g', 'not computed')}  (Phi by {phi['method']}; "
                f"compared: {compared})"
            )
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
        lines.append(
            f"    gain margin 1/(2 min Re lambda(L1)) {_num(c['margin'], '.4g', 'not computed')}  (linear part only)"
        )
        windows = "".join(f", and on ({lo:.4g}, {hi:.4g})" for lo, hi in c["c_star_windows"])
        lines.append(
            f"    c* {_num(c['c_star'], '.4g', 'no c makes every mode Hurwitz')}  (exact threshold of the linear "
            "part: every mode is Hurwitz for all "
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
            rate = sd.get("decay_rate")
            lines.append(
                f"  sampled loop at {sd['control_rate']:g} Hz: spectral radius {_radius_text(sd['spectral_radius'])} "
                f"({'stable' if sd['stable'] else 'UNSTABLE'}"
                + (f"; decays at {rate:.3g}/s beside beta/2 = {r['beta'] / 2:.3g}/s" if sd["stable"] and rate else "")
                + ")"
            )
            if "delay_margin_status" in sd:
                lines.append(_delay_line(sd))
        if r["theorem2_bound"] is not None:
            lines.append(f"  Theorem 2 bound on |xi_F|^2: {_num(r['theorem2_bound'], '.4g', 'not computed')}")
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
    for scope, title in SCOPE_TITLES.items():
        mine = [g for g in held if g.get("scope", "continuous-time") == scope]
        if mine:
            lines.append(title)
            lines += [f"  [{g['basis']}] {g['statement']}" for g in mine]
    if missed:
        lines.append("not guaranteed")
        for g in missed:
            refused = "the design is refused" if r.get("design_refusal", r["refusal"]) else "check refuses the run"
            fails = "; ".join(_needs(c["text"]) for c in g["conditions"] if not c["holds"]) or refused
            where = "" if g.get("scope", "continuous-time") == "run" else " (continuous time)"
            lines.append(f"  [{g['basis']}]{where} {g['statement']}")
            lines.append(f"      does not apply: {fails}")
    if r.get("references"):
        lines.append("references h_i + (S x_E)_i (what each robot must follow)")
        lines += r["references"]["lines"]
    if r.get("geometry"):
        lines.append("geometry (slots h_i + (S x_E)_i, the robots' bodies, boxes and walls)")
        lines += r["geometry"]["lines"]
    if r.get("avoidance"):
        lines.append("avoidance")
        lines += [f"  {n}" for n in r["avoidance"]["lines"]]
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
            else "result: the assumptions hold, but the geometry cannot work (slots, boxes or walls)"
            if r["refusal"] and r["refusal"] == (r.get("geometry") or {}).get("refusal")
            else "result: the assumptions hold, but the robots cannot follow their references"
            if r["refusal"]
            else "result: the assumptions hold, but no controller could be designed"
        )
    else:
        lines.append("result: the assumptions do not hold")
    return "\n".join(lines)
