"""References the robots can follow: what ``corral check`` says about ``h_i + (S x_E)_i`` over the run.

Every follower tracks its reference ``r_i(t) = h_i(t) + (S x_E(t))_i`` (eq. 19).
The theorems say the error to it vanishes; they do not say the robot can follow
it.  :func:`check_references` evaluates every reference over ``[0, duration]``
from the closed-form motions (formations and targets, vectorised, at the control
rate and at most :data:`MAX_INSTANTS` instants, S sparse) and finds, per follower:

- its peak speed ``|r_i'|`` against the robot's ``max_speed``;
- its peak acceleration along the path (``|r_i' . r_i''| / |r_i'|``, the part
  the forward force must give; the turning part needs none) against
  ``max_force / mass``: a conservative test, it refuses only what the robot
  certainly cannot do;
- whether it leaves the ``[world]`` (where the scenario has walls);
- how far it lies from the robot's start: reaching ``r_i(t)`` by time t needs at
  least ``|r_i(t) - x_i(0)| / t``; if that exceeds ``max_speed`` at every t of
  the run, the robot cannot reach its reference within the run.  That is a
  refusal where the reference also lies outside the scenario's own region (the
  box of the starts, the targets' paths and the formations, grown by its own
  size on every side: a reference no one meant, like the kilometres of a
  runaway S), else a warning (a run too short to converge, e.g. ``--set
  duration=2``).

It also reports the amplification of S, its largest absolute row sum
``||S||_inf`` (1 for non-negative weights, where every row is a convex
combination; signed inter-subgroup weights can make it huge), and the sampled
residual of the held feed-forward (:func:`feedforward_residual`).  Any of these
findings is a refusal (:attr:`ReferenceCheck.refusal`, which
:attr:`corral.problem.Problem.refusal` returns after the design's own): ``corral
check`` exits 2 and ``corral run`` refuses unless ``--force``.

Layer: just below :mod:`corral.problem`, which computes it once
(:attr:`corral.problem.Problem.references`); it reads a problem without
importing it, and the maths below it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from ._arrays import Array
from .design import zoh
from .formation import Offsets, Ring, team_reference
from .model import B as B_HEAD
from .targets import TargetMotion, compiled_motion, extent, motion_paths

#: An assembled :class:`corral.problem.Problem` (this module sits below it, so it
#: reads one without importing it).
Problem = Any

#: Most instants a reference is evaluated at over the run.
MAX_INSTANTS = 20_000
#: ``||S||_inf`` above this is warned about.
AMPLIFICATION_WARN = 10.0
#: Most follower-instants evaluated in all: a large team is sampled more coarsely
#: (at least :data:`MIN_INSTANTS`), so that ``check`` stays quick.
BUDGET = 10_000_000
#: Fewest instants of the run evaluated, whatever the team's size.
MIN_INSTANTS = 100
#: Most follower-instants evaluated at once (bounds the memory of a large team).
CHUNK = 2_000_000
#: A per-period mismatch of the feed-forward below this (relative) is rounding.
ROUNDING = 1e-14
#: Relative slack on a limit before a reference counts as needing more.
SLACK = 1e-9


@dataclass(frozen=True)
class Finding:
    """One follower's reference that the robot cannot follow.

    Attributes
    ----------
    follower : str
        Its id.
    kind : str
        ``"speed"``, ``"acceleration"``, ``"world"``, ``"reach"`` or ``"residual"``.
    text : str
        The reason, one line, naming the follower, the value and the limit.
    """

    follower: str
    kind: str
    text: str


@dataclass(frozen=True)
class ReferenceCheck:
    """What :func:`check_references` found.

    Attributes
    ----------
    instants : int
        How many instants of ``[0, duration]`` were evaluated.
    amplification : float
        ``||S||_inf``, the largest absolute row sum of S.
    amplification_follower : str
        Whose row it is.
    peak_speed, peak_acceleration : float
        The largest reference speed (m/s) and acceleration along the path (m/s^2)
        of any follower.
    peak_speed_follower, peak_acceleration_follower : str
        Whose.
    peak_speed_time, peak_acceleration_time : float
        When (s).
    farthest : float
        The largest distance (m) between a follower's start and its reference at
        the end of the run.
    residual : dict
        :func:`feedforward_residual`.
    findings : tuple of Finding
        Every follower that cannot follow its reference, the first reason each.
    warnings : tuple of str
        A large amplification.
    notes : tuple of str
        A run too short for the robots to reach references inside the
        scenario's region (``check`` prints it; not a warning).
    """

    instants: int
    amplification: float
    amplification_follower: str
    peak_speed: float
    peak_speed_follower: str
    peak_speed_time: float
    peak_acceleration: float
    peak_acceleration_follower: str
    peak_acceleration_time: float
    farthest: float
    residual: dict[str, Any] = field(repr=False)
    findings: tuple[Finding, ...] = ()
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def refusal(self) -> str | None:
        """The first finding (with how many more), or None when every reference can be followed."""
        if not self.findings:
            return None
        first = self.findings[0].text
        rest = sorted({f.follower for f in self.findings[1:]} - {self.findings[0].follower})
        if rest:
            shown = ", ".join(rest[:6]) + (f", ... ({len(rest)} in all)" if len(rest) > 6 else "")
            first += f" (also {shown})"
        return f"the references cannot be followed: {first}"


# ----------------------------------------------------------------------------- paths over time


def _ints(x: Any) -> Any:
    return np.asarray(x, dtype=np.int64)


def _pairs(x: Any) -> Array:
    return np.asarray(x, dtype=float).reshape(-1, 2)


@dataclass(frozen=True)
class _Paths:
    """What the references are evaluated from, vectorised across followers and targets.

    Rings as per-follower columns (radius, rate, phase at 0), offsets as constant
    positions, targets moving on a line (their compiled form says so: a static
    or constant-velocity target) as arrays; other formations one at a time; other
    target motions by their own ``paths`` over all the times at once
    (:func:`corral.targets.motion_paths`).
    """

    M: int
    ring: Any  # (n,) int64 follower indices
    r: Array
    w: Array
    a0: Array
    still: Any  # (n,) int64 follower indices of constant offsets
    offset: Array  # (n, 2)
    others: tuple[tuple[Array, Any], ...]
    line: Any  # (n,) int64 target indices of motions on a line
    p0: Array
    v0: Array
    moving: tuple[tuple[int, TargetMotion], ...]
    S: Any

    @classmethod
    def of(cls, pb: Problem) -> _Paths:
        assert pb.steady is not None
        ring: list[int] = []
        r: list[float] = []
        w: list[float] = []
        a0: list[float] = []
        still: list[int] = []
        offset: list[Array] = []
        others: list[tuple[Array, Any]] = []
        for idx, f in pb.formation.parts:
            if type(f) is Ring:
                ring += list(idx)
                r += [f.radius] * f.size
                w += [f.angular_speed] * f.size
                a0 += list(f.rotation + 2.0 * np.pi * np.arange(f.size) / f.size)
            elif type(f) is Offsets:
                still += list(idx)
                offset += list(np.asarray(f.h(0.0))[:, [0, 2]])
            else:
                others.append((np.asarray(idx, dtype=np.int64), f))
        line: list[int] = []
        rows: list[tuple[float, float, float, float]] = []
        moving: list[tuple[int, TargetMotion]] = []
        for k, m in enumerate(pb.targets.motions):
            form = compiled_motion(m)
            if form is not None and form.kind == "line":
                line.append(k)
                rows.append(form.row)
            else:
                moving.append((k, m))
        lines = np.asarray(rows, dtype=float).reshape(-1, 4)
        return cls(
            pb.network.M,
            _ints(ring),
            np.asarray(r, dtype=float),
            np.asarray(w, dtype=float),
            np.asarray(a0, dtype=float),
            _ints(still),
            _pairs(offset),
            tuple(others),
            _ints(line),
            lines[:, :2],
            lines[:, 2:],
            tuple(moving),
            pb.steady.S_csr,
        )

    def __call__(self, ts: Array) -> tuple[Array, Array, Array]:
        M, N = self.M, len(ts)
        pos, vel, acc = np.zeros((M, N, 2)), np.zeros((M, N, 2)), np.zeros((M, N, 2))
        if self.ring.size:
            a = self.a0[:, None] + self.w[:, None] * ts[None, :]
            c, s = np.cos(a), np.sin(a)
            r, rw, rww = self.r[:, None], (self.r * self.w)[:, None], (self.r * self.w * self.w)[:, None]
            pos[self.ring] = np.stack([r * c, r * s], axis=-1)
            vel[self.ring] = np.stack([-rw * s, rw * c], axis=-1)
            acc[self.ring] = np.stack([-rww * c, -rww * s], axis=-1)
        if self.still.size:
            pos[self.still] = self.offset[:, None, :]
        for ix, f in self.others:  # a Python formation, one call an instant
            hs = np.stack([np.asarray(f.h(float(t))) for t in ts], axis=1)
            ds = np.stack([np.asarray(f.hdot(float(t))) for t in ts], axis=1)
            pos[ix], vel[ix], acc[ix] = hs[..., [0, 2]], hs[..., [1, 3]], ds[..., [1, 3]]
        T = self.S.shape[1]
        if T:
            X = np.zeros((3, T, N, 2))
            if self.line.size:
                X[0, self.line] = self.p0[:, None, :] + ts[None, :, None] * self.v0[:, None, :]
                X[1, self.line] = self.v0[:, None, :]
            for k, m in self.moving:  # each motion's own paths over all the times at once
                X[0, k], X[1, k], X[2, k] = motion_paths(m, ts)
            for q, out in enumerate((pos, vel, acc)):
                if q < 2 or self.moving:
                    out += np.asarray(self.S @ X[q].reshape(T, -1)).reshape(out.shape)
        return pos, vel, acc


def reference_path(pb: Problem, ts: Array) -> tuple[Array, Array, Array]:
    """Every follower's reference ``h_i + (S x_E)_i`` at the times ts: (M, N, 2) position, velocity, acceleration.

    Parameters
    ----------
    pb : Problem
        An assembled problem with a steady state.
    ts : (N,) ndarray
        Times (s).

    Returns
    -------
    pos, vel, acc : (M, N, 2) ndarray
        The reference's position, its time derivative (the formation's own
        ``h_i'``, not the sampled velocity the law tracks) and its second derivative.

    Examples
    --------
    >>> from corral import assemble, load
    >>> pb = assemble(load("rendezvous"))
    >>> pos, vel, acc = reference_path(pb, np.array([0.0, 1.0]))
    >>> pos[0].tolist(), float(abs(vel).max())
    ([[1.2, 0.5], [1.2, 0.5]], 0.0)
    """
    return _Paths.of(pb)(np.asarray(ts, dtype=float))


# ----------------------------------------------------------------------------- the residual


def _k_eff(pb: Problem) -> Array:
    d = pb.design
    assert d is not None
    K = d.c * np.asarray(d.K)
    if d.law == "continuous" and d.kappa > 0:
        K = K - (d.mu / d.kappa) * (B_HEAD.T @ np.asarray(d.P))
    return np.asarray(K)


def _amplitudes(X: Array) -> Array:
    """``max over theta of |Re(x e^{i theta})|`` of every row x of a complex array X (n, k)."""
    a, b = X.real, X.imag
    aa, bb, ab = (a * a).sum(axis=-1), (b * b).sum(axis=-1), (a * b).sum(axis=-1)
    return np.asarray(np.sqrt(np.maximum(0.5 * (aa + bb) + np.hypot(0.5 * (aa - bb), ab), 0.0)))


def feedforward_residual(pb: Problem) -> dict[str, Any]:
    """The steady residual that the held feed-forward leaves on a rotating formation.

    The law is computed at ``t_k`` and held over the period T.  Over one period
    the formation the law tracks (:func:`corral.formation.team_reference`: the
    mode of ``[controller] feedforward``) moves by ``h(t_k + T)``, while the held
    input moves the double integrator to ``Ad h(t_k) + Bd gamma_k``; the mismatch
    ``d_k`` drives the sampled loop ``xi_{k+1} = (I (x) Ad + L1 (x) Bd K_eff) xi_k
    - (L1 (x) I) d_k`` (static targets; ``K_eff`` the law's gain inside the
    boundary layer, ``c K`` for the discontinuous law's linear part).  For a ring
    turning at w the mismatch rotates, ``d_k = Re(D e^{i w k T})``, and so does the
    steady state: ``xi_k = Re(X e^{i w k T})`` with ``(e^{iwT} I - A_cl) X = -(L1 (x)
    I) D``, solved here (sparse), and the position error ``(L1^-1 (x) I) xi``.
    Rings turning at different rates add up (the amplitudes are summed: a bound).
    ``"continuous"`` leaves an O(T) residual; ``"sampled"`` none: its mismatch is
    rounding, and then nothing is solved (the residual is reported as 0).

    Parameters
    ----------
    pb : Problem
        An assembled problem with a design.

    Returns
    -------
    dict
        ``mode`` (the feedforward key), ``xi`` (the steady amplitude of
        ``|xi_F|``, the stacked norm), ``position`` (the largest follower's
        position error amplitude, m), ``follower`` (whose, or None), ``tolerance``
        (the scenario's), ``computed`` (False for a Python formation, whose
        residual is not analysed: O(T^3) in position with ``"sampled"``) and
        ``note``.

    Examples
    --------
    >>> from corral import assemble, load
    >>> r = feedforward_residual(assemble(load("enclosing", ["controller.feedforward=continuous"])))
    >>> r["mode"], 1e-7 < r["xi"] < 1e-4
    ('continuous', True)
    >>> r = feedforward_residual(assemble(load("enclosing")))
    >>> r["mode"], r["xi"], r["note"].startswith("the per-period mismatch is rounding")
    ('sampled', 0.0, True)
    """
    sc, d = pb.scenario, pb.design
    assert d is not None
    out: dict[str, Any] = {
        "mode": sc.controller.feedforward,
        "xi": 0.0,
        "position": 0.0,
        "follower": None,
        "tolerance": sc.tolerance,
        "computed": True,
        "note": "",
    }
    T = float(sc.dt * sc.hold)
    rates = sorted({f.angular_speed for _, f in pb.formation.parts if type(f) is Ring and f.angular_speed != 0.0})
    if any(type(f) not in (Ring, Offsets) for _, f in pb.formation.parts):
        out["computed"] = False
        out["note"] = "a Python formation's residual is not analysed"
    if not rates:
        return out
    M = pb.network.M
    Ad, Bd = zoh(T)
    h0, g0 = team_reference(pb.formation, 0.0, pb.feedforward_period)
    h1, _ = team_reference(pb.formation, T, pb.feedforward_period)
    mismatch = h1 - h0 @ Ad.T - g0 @ Bd.T  # (M, 4), d_0 of every follower
    worst = float(np.abs(mismatch).max())
    if worst <= ROUNDING * (1.0 + float(np.abs(h0).max())):  # exact for the hold: nothing to solve
        out["note"] = f"the per-period mismatch is rounding (max |d_k| = {worst:.2g})"
        return out
    L1 = scipy.sparse.csc_array(pb.network.L1_csr)
    Acl = scipy.sparse.kron(scipy.sparse.eye(M), Ad) + scipy.sparse.kron(L1, Bd @ _k_eff(pb))
    lu = scipy.sparse.linalg.splu(L1)
    xi_amp, pos_amp = 0.0, np.zeros(M)
    for w in rates:
        rows = [i for idx, f in pb.formation.parts if type(f) is Ring and f.angular_speed == w for i in idx]
        d0 = np.zeros((M, 4))
        d0[rows] = mismatch[rows]
        zp, zv = d0[:, 0] + 1j * d0[:, 2], d0[:, 1] + 1j * d0[:, 3]
        D = np.stack([zp, zv, -1j * zp, -1j * zv], axis=1)
        rhs = -(L1 @ D).ravel()
        z = complex(np.exp(1j * w * T))
        X = scipy.sparse.linalg.spsolve((z * scipy.sparse.eye(4 * M) - Acl).tocsc(), rhs).reshape(M, 4)
        xi_amp += float(_amplitudes(X.reshape(1, -1))[0])
        E = lu.solve(np.ascontiguousarray(X.real)) + 1j * lu.solve(np.ascontiguousarray(X.imag))
        pos_amp += _amplitudes(E[:, [0, 2]])
    i = int(np.argmax(pos_amp))
    out |= {"xi": xi_amp, "position": float(pos_amp[i]), "follower": pb.network.followers[i]}
    return out


# ----------------------------------------------------------------------------- the check


def s_amplification(S: Any) -> tuple[float, int]:
    """``(||S||_inf, row)``: S's largest absolute row sum and its row (0 for an empty S).

    1 for non-negative weights (every row of S is then a convex combination of
    targets); signed inter-subgroup weights can make it large.

    Examples
    --------
    >>> s_amplification(np.array([[0.5, 0.5], [3.0, -2.0]]))
    (5.0, 1)
    """
    sums = np.asarray(abs(scipy.sparse.csr_array(S)).sum(axis=1)).ravel()
    if sums.size == 0 or S.shape[1] == 0:
        return 0.0, 0
    i = int(np.argmax(sums))
    return float(sums[i]), i


def _region(pb: Problem, start: Array) -> tuple[Array, Array]:
    """The scenario's own region, as a box ``(lo, hi)``.

    The box of the robots' starts, the targets' paths (each motion's
    :func:`~corral.targets.extent` over the run: a constant velocity's start
    and end, a waypoint path's corners, a sinusoid's box, ...) and the
    formations' reach, grown by its own size (at least 1 m) on every side.
    """
    pts = [start]
    for m in pb.targets.motions:
        pts.append(extent(m, float(pb.scenario.duration)))
    p = np.concatenate(pts)
    reach = 0.0
    for _, f in pb.formation.parts:
        if type(f) is Ring:
            reach = max(reach, abs(f.radius))
        elif type(f) is Offsets:
            reach = max(reach, float(np.abs(np.asarray(f.offsets, dtype=float)).max(initial=0.0)))
        else:
            reach = max(reach, float(np.abs(np.asarray(f.h(0.0))[:, [0, 2]]).max(initial=0.0)))
    lo, hi = p.min(axis=0) - reach, p.max(axis=0) + reach
    grow = max(float((hi - lo).max()), 1.0)
    return lo - grow, hi + grow


def instants(pb: Problem) -> Array:
    """The times references are evaluated at: the control instants of the run.

    At most :data:`MAX_INSTANTS`, and at most :data:`BUDGET` follower-instants
    (but at least :data:`MIN_INSTANTS`), equally spaced over ``[0, duration]``.
    """
    sc = pb.scenario
    T = float(sc.dt * sc.hold)
    cap = max(MIN_INSTANTS, BUDGET // max(pb.network.M, 1))
    n = min(math.floor(sc.duration / T + 1e-9) + 1, MAX_INSTANTS, cap)
    return np.linspace(0.0, sc.duration, max(n, 2))


def check_references(pb: Problem) -> ReferenceCheck | None:
    """Whether every follower can follow its reference over the run; None without a steady state.

    Parameters
    ----------
    pb : Problem
        An assembled problem.

    Returns
    -------
    ReferenceCheck or None
        The peaks, the amplification of S, the residual and the findings (see
        the module's text); None when L1 is singular (no S).

    Examples
    --------
    >>> from corral import assemble, load
    >>> rc = check_references(assemble(load("enclosing", ["subgroups.G1.formation.angular_speed=1.0"])))
    >>> print(rc.refusal)  # doctest: +ELLIPSIS
    the references cannot be followed: R1's reference moves at 0.40 m/s at t = ... s, max_speed is 0.2 m/s (also R2, R3)
    >>> check_references(assemble(load("enclosing"))).refusal is None
    True
    """
    if pb.steady is None:
        return None
    sc, net, rob = pb.scenario, pb.network, pb.robots
    M, names = net.M, net.followers
    S = pb.steady.S_csr
    amp, ia = s_amplification(S)
    ts = instants(pb)
    vmax = np.asarray(rob.max_speed, dtype=float)
    amax = np.asarray(rob.max_force, dtype=float) / np.asarray(rob.mass, dtype=float)
    start = np.asarray(pb.x0)[:, [0, 2]]
    speed, speed_t = np.zeros(M), np.zeros(M)
    accel, accel_t = np.zeros(M), np.zeros(M)
    reach = np.full(M, np.inf)  # min over t > 0 of |r(t) - start| / t
    reach_d, reach_t = np.zeros(M), np.zeros(M)
    lo_box, hi_box = _region(pb, start)
    far = np.zeros(M, dtype=bool)  # the reference leaves the region at some instant
    out_t = np.full(M, np.nan)
    out_p = np.zeros((M, 2))
    end = np.zeros(M)
    world = sc.world if sc.world is not None and sc.world.walls else None
    step = max(1, CHUNK // max(M, 1))
    paths = _Paths.of(pb)
    for lo in range(0, len(ts), step):
        tc = ts[lo : lo + step]
        pos, vel, acc = paths(tc)
        sp = np.hypot(vel[..., 0], vel[..., 1])
        full = np.hypot(acc[..., 0], acc[..., 1])
        along = np.where(sp > 1e-12, np.abs((vel * acc).sum(axis=-1)) / np.where(sp > 1e-12, sp, 1.0), full)
        for val, when, new in ((speed, speed_t, sp), (accel, accel_t, along)):
            v = new.max(axis=1)
            j = np.argmax(new >= v[:, None] * (1 - SLACK), axis=1)  # the first instant at the peak
            better = v > val
            val[better], when[better] = v[better], tc[j[better]]
        dist = np.hypot(pos[..., 0] - start[:, None, 0], pos[..., 1] - start[:, None, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(tc[None, :] > 0, dist / tc[None, :], np.inf)
        j = np.argmin(need, axis=1)
        v = need[np.arange(M), j]
        better = v < reach
        reach[better], reach_t[better], reach_d[better] = v[better], tc[j[better]], dist[better, j[better]]
        end = dist[:, -1]
        far |= ((pos < lo_box) | (pos > hi_box)).any(axis=(1, 2))
        if world is not None:
            w, h = world.size
            bad = (pos[..., 0] < 0) | (pos[..., 0] > w) | (pos[..., 1] < 0) | (pos[..., 1] > h)
            first = np.where(bad.any(axis=1) & np.isnan(out_t))[0]
            for i in first:
                k = int(np.argmax(bad[i]))
                out_t[i], out_p[i] = tc[k], pos[i, k]
    findings: list[Finding] = []
    slow: list[str] = []
    slow_text = ""
    for i in range(M):
        name = names[i]
        if speed[i] > vmax[i] * (1 + SLACK):
            findings.append(
                Finding(
                    name,
                    "speed",
                    f"{name}'s reference moves at {speed[i]:.2f} m/s at t = {speed_t[i]:.4g} s, max_speed is "
                    f"{vmax[i]:g} m/s",
                )
            )
        elif accel[i] > amax[i] * (1 + SLACK):
            findings.append(
                Finding(
                    name,
                    "acceleration",
                    f"{name}'s reference accelerates along its path at {accel[i]:.3g} m/s^2 at t = {accel_t[i]:.4g} "
                    f"s, max_force / mass is {amax[i]:.3g} m/s^2",
                )
            )
        elif not np.isnan(out_t[i]):
            assert world is not None
            findings.append(
                Finding(
                    name,
                    "world",
                    f"{name}'s reference leaves the world at t = {out_t[i]:.4g} s: ({out_p[i, 0]:.3g}, "
                    f"{out_p[i, 1]:.3g}) m is outside the {world.size[0]:g} x {world.size[1]:g} m arena",
                )
            )
        elif reach[i] > vmax[i] * (1 + SLACK):
            text = (
                f"{name}'s reference lies {reach_d[i]:.3g} m from its start at t = {reach_t[i]:.4g} s: reaching "
                f"it within the run ({sc.duration:g} s) needs at least {reach[i]:.3g} m/s, max_speed is "
                f"{vmax[i]:g} m/s"
            )
            if far[i]:
                findings.append(Finding(name, "reach", text + " (and it lies outside the scenario's region)"))
            else:
                slow.append(name)
                slow_text = slow_text or text
    residual: dict[str, Any] = {}
    if pb.design is not None:
        residual = feedforward_residual(pb)
        if residual["position"] > sc.tolerance:
            who = residual["follower"]
            findings.append(
                Finding(
                    who,
                    "residual",
                    f"the held feed-forward ({residual['mode']}) leaves {who} a steady sampled error of "
                    f"{residual['position']:.3g} m (|xi_F| {residual['xi']:.3g}), above the tolerance "
                    f'{sc.tolerance:g} m; use [controller] feedforward = "sampled" or a higher control_rate',
                )
            )
    warnings: list[str] = []
    notes: list[str] = []
    if slow:
        more = f" (also {', '.join(slow[1:6])}{', ...' if len(slow) > 6 else ''})" if len(slow) > 1 else ""
        notes.append(f"the run ends before the robots can reach their references: {slow_text}{more}")
    if amp > AMPLIFICATION_WARN:
        warnings.append(
            f"edges: S amplifies the targets by ||S||_inf = {amp:.3g} (the row of {names[ia]}; 1 for non-negative "
            "weights): references lie far from the targets, and errors upstream are amplified downstream"
        )
    accel[accel < 1e-12] = 0.0  # rounding (a turning ring needs no forward force), not an acceleration
    speed[speed < 1e-12] = 0.0
    isp, iac = (int(np.argmax(speed)), int(np.argmax(accel))) if M else (0, 0)
    return ReferenceCheck(
        instants=len(ts),
        amplification=amp,
        amplification_follower=names[ia] if M else "",
        peak_speed=float(speed[isp]) if M else 0.0,
        peak_speed_follower=names[isp] if M else "",
        peak_speed_time=float(speed_t[isp]) if M else 0.0,
        peak_acceleration=float(accel[iac]) if M else 0.0,
        peak_acceleration_follower=names[iac] if M else "",
        peak_acceleration_time=float(accel_t[iac]) if M else 0.0,
        farthest=float(end.max()) if M else 0.0,
        residual=residual,
        findings=tuple(findings),
        warnings=tuple(warnings),
        notes=tuple(notes),
    )


def check_section(pb: Problem) -> dict[str, Any] | None:
    """The ``references`` section of ``corral check`` (JSON), with its text in ``lines``; None without S.

    Keys: ``instants``, ``amplification`` (``||S||_inf``) and
    ``amplification_follower``, ``peak_speed`` / ``peak_acceleration`` (each
    ``{"value", "follower", "time"}``), ``farthest`` (m), ``residual``
    (:func:`feedforward_residual`, or None without a design), ``findings``
    (``[{"follower", "kind", "text"}]``), ``refusal``, ``warnings``, ``notes`` and ``lines``
    (what ``corral check`` prints under ``references``).
    """
    rc = pb.references
    if rc is None:
        return None
    sc = pb.scenario
    res = rc.residual or None
    lines = [
        f"  over [0, {sc.duration:g}] s at {rc.instants} instants; S amplifies the targets by ||S||_inf = "
        f"{rc.amplification:.4g} (largest absolute row sum, {rc.amplification_follower}; 1 for non-negative weights)",
        f"  fastest: {rc.peak_speed_follower} {rc.peak_speed:.3g} m/s at t = {rc.peak_speed_time:.4g} s; largest "
        f"acceleration along the path: {rc.peak_acceleration_follower} {rc.peak_acceleration:.3g} m/s^2; farthest "
        f"from its start at the end: {rc.farthest:.3g} m",
    ]
    if res is not None:
        how = "exact for the zero-order hold" if res["mode"] == "sampled" else "gamma(t_k) held over the period"
        lines.append(
            f"  held feed-forward ({res['mode']}, {how}): steady sampled residual |xi_F| {res['xi']:.3g}, position "
            f"{res['position']:.3g} m (tolerance {res['tolerance']:g} m)" + (f"; {res['note']}" if res["note"] else "")
        )
    lines += [f"  note: {n}" for n in rc.notes]
    lines += [f"  CANNOT FOLLOW: {f.text}" for f in rc.findings[:10]]
    if len(rc.findings) > 10:
        lines.append(f"  ... and {len(rc.findings) - 10} more")
    return {
        "instants": rc.instants,
        "amplification": rc.amplification,
        "amplification_follower": rc.amplification_follower,
        "peak_speed": {"value": rc.peak_speed, "follower": rc.peak_speed_follower, "time": rc.peak_speed_time},
        "peak_acceleration": {
            "value": rc.peak_acceleration,
            "follower": rc.peak_acceleration_follower,
            "time": rc.peak_acceleration_time,
        },
        "farthest": rc.farthest,
        "residual": res,
        "findings": [{"follower": f.follower, "kind": f.kind, "text": f.text} for f in rc.findings],
        "refusal": rc.refusal,
        "warnings": list(rc.warnings),
        "notes": list(rc.notes),
        "lines": lines,
    }
