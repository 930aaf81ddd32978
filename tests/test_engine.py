"""The closed-loop simulator (issue 3, Tests): closed forms, plant equivalence,
convergence of every built-in scenario, the two laws, logging, saturation and the
ways a run can stop early.  Nothing here times anything."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from conftest import MINIMAL_TEXT, SIGNED_DISAGREE_TEXT, mutate, write_scenario
from corral.formation import team_reference
from corral.law import ControlLaw, team_step
from corral.problem import Problem, Robots, assemble
from corral.scenario import Scenario, builtin_names, load
from corral.sim.control import RunControl
from corral.sim.engine import simulate
from corral.sim.gcc import GroupController
from corral.sim.plants import DoubleIntegrator, Unicycle
from corral.sim.result import Result
from corral.sim.stages import Observation

# Independent of the package: eq. (6) and the Q = I, R = I Riccati gain of
# gcc-math.md section 3 (per axis K = -[1, sqrt 3]).
A = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
K = -np.array([[1.0, np.sqrt(3.0), 0.0, 0.0], [0.0, 0.0, 1.0, np.sqrt(3.0)]])


# ----------------------------------------------------------------------------- helpers


def problem(name: str, *overrides: str) -> Problem:
    return assemble(load(name, list(overrides)))


def run(name: str, *overrides: str, law: str | None = None) -> Result:
    return simulate(problem(name, *overrides), law=law)


def laplacian(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """L1, L2 built straight from the scenario's edges (followers, then targets)."""
    ids = [f.id for f in sc.followers] + [t.id for t in sc.targets]
    W = np.zeros((len(ids), len(ids)))
    for e in sc.edges:
        W[ids.index(e.sink), ids.index(e.source)] = e.weight
    L = np.diag(W.sum(axis=1)) - W
    M = len(sc.followers)
    return L[:M, :M], L[:M, M:]


def constant_formation(sc: Scenario) -> np.ndarray:
    """(M, 4) h for the constant shapes ("none" and "offsets")."""
    h = np.zeros((len(sc.followers), 4))
    for g in sc.subgroups:
        idx = [i for i, f in enumerate(sc.followers) if f.subgroup == g.id]
        assert g.formation.shape in ("none", "offsets")
        for j, i in enumerate(idx):
            if g.formation.shape == "offsets":
                h[i, [0, 2]] = g.formation.offsets[j]
    return h


def static_targets(sc: Scenario) -> np.ndarray:
    assert all(t.motion == "static" for t in sc.targets)
    return np.array([[t.position[0], 0.0, t.position[1], 0.0] for t in sc.targets])


def zoh(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of (A, B) over dt."""
    aug = np.zeros((6, 6))
    aug[:4, :4] = A
    aug[:4, 4:] = B
    E = scipy.linalg.expm(aug * dt)
    return E[:4, :4], E[:4, 4:]


def entry_time(t: np.ndarray, inside: np.ndarray) -> float | None:
    """First time after which ``inside`` holds at every later sample."""
    out = np.flatnonzero(~inside)
    if out.size == 0:
        return float(t[0])
    k = int(out[-1]) + 1
    return float(t[k]) if k < len(t) else None


# ----------------------------------------------------------------------------- closed forms

LINEAR = ["dynamics=double-integrator", "controller.mu=0", "log_every=1"]

#: One subgroup, two targets, constant offsets: R1 hears T1 only, R2 hears T2 and R1.
#: S = [[1, 0], [0.5, 0.5]], whereas the paper's (20) gives [0.5, 0.5] to both.
DISTORTED_OFFSETS_TEXT = mutate(
    MINIMAL_TEXT,
    ('targets = ["T1"]', 'targets = ["T1", "T2"]'),
    ("[[subgroups]]", '[[targets]]\nid = "T2"\nposition = [1.0, 0.4]\n\n[[subgroups]]'),
    (
        'formation = { shape = "circle", radius = 0.2, angular_speed = 0.1 }',
        'formation = { shape = "offsets", offsets = [[0.1, 0.0], [-0.1, 0.05]] }',
    ),
    (
        'from = "R1"\nto = "R2"\nweight = 1.0',
        'from = "R1"\nto = "R2"\nweight = 1.0\n\n[[edges]]\nfrom = "T2"\nto = "R2"',
    ),
)
#: Scenarios given as text (not built in) for the closed-form test.
TEXT_SCENARIOS = {"distorted": DISTORTED_OFFSETS_TEXT, "signed-disagree": SIGNED_DISAGREE_TEXT}


def eq20_weights(sc: Scenario) -> np.ndarray:
    """The paper's (20): every follower of a subgroup gets ``b_k / sum b`` over the
    target weights of the whole subgroup (wrong in general; see gcc-math.md section 4)."""
    ids = [t.id for t in sc.targets]
    out = np.zeros((len(sc.followers), len(ids)))
    for g in sc.subgroups:
        b = np.zeros(len(ids))
        for e in sc.edges:
            if e.source in ids and any(f.id == e.sink and f.subgroup == g.id for f in sc.followers):
                b[ids.index(e.source)] += e.weight
        for i, f in enumerate(sc.followers):
            if f.subgroup == g.id:
                out[i] = b / b.sum()
    return out


@pytest.mark.parametrize(
    ("name", "rate"),
    [
        ("rendezvous", 20.0),
        ("formation", 25.0),
        ("cluster", 20.0),
        ("cluster", 100.0),
        ("distorted", 20.0),
        ("signed-disagree", 20.0),
    ],
)
def test_double_integrator_consensus_matches_sampled_data_closed_form(name: str, rate: float, tmp_path: Path) -> None:
    """With mu = 0, static targets and a constant formation, z = x_F - h - S x_E obeys
    a linear sampled-data loop: per control period Tc,
    ``z+ = (I (x) Ad + c L1 (x) Bd K) z`` with ``[Ad Bd] = expm([[A, B], [0, 0]] Tc)``;
    in between, the held input drives ``expm`` sub-steps.  The engine (RK4 is exact
    for this nilpotent A) must agree to round-off at every logged step.  The two text
    scenarios have S different from the paper's (20): the logged reference and the
    trajectory must follow S (eq. 19)."""
    source = str(write_scenario(tmp_path, TEXT_SCENARIOS[name])) if name in TEXT_SCENARIOS else name
    pb = problem(source, *LINEAR, f"control_rate={rate:g}", "duration=6")
    sc = pb.scenario
    res = simulate(pb)
    assert res.status == "complete"
    M = len(sc.followers)
    L1, L2 = laplacian(sc)
    S = -np.linalg.solve(L1, L2)
    ref = constant_formation(sc) + S @ static_targets(sc)
    np.testing.assert_allclose(res.ref, np.broadcast_to(ref, res.ref.shape), rtol=0, atol=1e-12)
    if name in TEXT_SCENARIOS:  # not vacuous: (20) would put some follower elsewhere
        ref20 = constant_formation(sc) + eq20_weights(sc) @ static_targets(sc)
        assert np.abs(ref20 - ref)[:, [0, 2]].max() > 0.1
    c = pb.require().c

    # one control period as a single matrix on the stacked (row-major) state
    Tc = sc.hold * sc.dt
    Ad, Bd = zoh(Tc)
    F = np.kron(np.eye(M), Ad) + c * np.kron(L1, Bd @ K)
    z0 = (res.x[0, :M] - ref).ravel()
    np.testing.assert_allclose(z0.reshape(M, 4), pb.x0 - ref, rtol=0, atol=1e-15)
    scale = max(1.0, float(np.abs(z0).max()))
    for j, k in enumerate(range(0, sc.steps + 1, sc.hold)):
        zj = np.linalg.matrix_power(F, j) @ z0
        np.testing.assert_allclose(res.x[k, :M].ravel() - ref.ravel(), zj, rtol=0, atol=1e-9 * scale)

    # every step, inputs included: u is what the controller holds (sampled at the
    # last control instant, none at the final step), xi is the error as it is now
    ad, bd = zoh(sc.dt)
    z = res.x[0, :M] - ref
    for k in range(len(res.t)):
        if k % sc.hold == 0 and k < sc.steps:
            U = c * (L1 @ z) @ K.T
        np.testing.assert_allclose(res.x[k, :M] - ref, z, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(res.u[k], U, rtol=0, atol=1e-9 * scale * c)
        np.testing.assert_allclose(res.xi[k], L1 @ z, rtol=0, atol=1e-9 * scale)
        z = z @ ad.T + U @ bd.T
    # targets stay put and the loop converges
    np.testing.assert_array_equal(res.x[:, M:], np.broadcast_to(static_targets(sc), res.x[:, M:].shape))
    assert np.abs(res.x[-1, :M] - ref).max() < np.abs(z0).max()


def test_fast_sampling_approaches_continuous_closed_form() -> None:
    """With control_rate = 1/dt the sampled loop tends to the continuous one,
    ``z(t) = expm((I (x) A + c L1 (x) B K) t) z0``, at first order in the period."""
    errs = []
    for rate in (100.0, 200.0):
        pb = problem("rendezvous", *LINEAR, f"dt={1 / rate!r}", f"control_rate={rate:g}", "duration=3")
        sc, res = pb.scenario, simulate(pb)
        assert sc.hold == 1
        M = len(sc.followers)
        L1, L2 = laplacian(sc)
        ref = -np.linalg.solve(L1, L2) @ static_targets(sc)
        Acl = np.kron(np.eye(M), A) + pb.require().c * np.kron(L1, B @ K)
        z0 = (res.x[0, :M] - ref).ravel()
        assert np.allclose(np.diff(res.t), res.t[1])  # uniform samples: z(t_k) = expm(Acl t_1)^k z0
        step = scipy.linalg.expm(Acl * res.t[1])
        exact, err = z0, 0.0
        for k in range(len(res.t)):
            err = max(err, float(np.abs(exact - (res.x[k, :M] - ref).ravel()).max()))
            exact = step @ exact
        errs.append(err)
    assert errs[0] < 0.05 * np.abs(z0).max()
    assert 1.6 < errs[0] / errs[1] < 2.4  # first order in the control period


# ----------------------------------------------------------------------------- plants


def _robots(l: Sequence[float]) -> Robots:
    M = len(l)
    inf = np.full(M, np.inf)
    return Robots(
        radius=np.full(M, 0.04),
        head_offset=np.asarray(l, dtype=float),
        mass=np.array([0.2, 0.3, 0.25])[:M],
        inertia=np.array([1.6e-4, 2.0e-4, 1.0e-4])[:M],
        max_speed=inf,
        max_angular_speed=inf,
        max_force=inf,
        max_torque=inf,
    )


def test_unicycle_head_point_equals_double_integrator_under_same_inputs() -> None:
    """The corrected inverse input map makes the head point a double integrator:
    the same input sequence drives both plants to the same head states within
    1e-8 over 20 s (inputs of lab-robot size, held over each step)."""
    rob = _robots([0.03, 0.05, 0.02])
    uni, di = Unicycle(rob), DoubleIntegrator(rob)
    dt, T = 0.005, 20.0
    s = np.zeros((3, 5))
    s[:, :3] = [[0.1, 0.2, 0.3], [1.0, 0.5, -2.0], [0.5, 0.9, 2.5]]
    s[:, 3:] = [[0.05, 0.0], [0.0, 0.5], [-0.03, -0.2]]  # moving at t = 0 too
    x = uni.sense(s).heads.copy()
    x_start = x.copy()
    i = np.arange(3)
    worst = 0.0
    for k in range(round(T / dt)):
        t = k * dt
        u = 0.08 * np.stack([np.sin(0.7 * t + i), np.cos(0.5 * t + 2 * i) * np.sign(np.sin(0.3 * t + i))], axis=1)
        s, sat_u = uni.step(s, u, dt, uni.actuator())
        x, sat_d = di.step(x, u, dt, di.actuator())
        assert not sat_u and not sat_d
        worst = max(worst, float(np.abs(uni.sense(s).heads - x).max()))
    assert worst < 1e-8
    # the robots did move and turn
    assert np.abs(x[:, [0, 2]] - x_start[:, [0, 2]]).max() > 0.1
    assert np.ptp(s[:, 2]) > 1.0


def test_unicycle_and_double_integrator_closed_loops_agree() -> None:
    """The same scenario run with either plant gives the same head-point trajectories
    (to RK4 truncation of the unicycle's fast initial turns, here < 1e-6 m)."""
    no_limits = ("robot.max_speed=1e6", "robot.max_angular_speed=1e6")  # the linearisation is exact only unlimited
    a = run("enclosing", "duration=20", "dynamics=unicycle", *no_limits)
    assert a.saturated_steps == 0
    b = run("enclosing", "duration=20", "dynamics=double-integrator")
    assert a.x.shape == b.x.shape
    assert np.abs(a.x - b.x).max() < 1e-6
    assert b.pose is None and a.pose is not None
    # the pose is the robot centre, l behind the head point along the heading
    l = problem("enclosing").robots.head_offset
    hx = a.pose[:, :, 0] + l * np.cos(a.pose[:, :, 2])
    hy = a.pose[:, :, 1] + l * np.sin(a.pose[:, :, 2])
    np.testing.assert_allclose(hx, a.x_F[:, :, 0], atol=1e-12)
    np.testing.assert_allclose(hy, a.x_F[:, :, 2], atol=1e-12)


# ----------------------------------------------------------------------------- built-in scenarios


def test_builtin_scenarios_are_the_five_of_issue_3() -> None:
    assert {"enclosing", "rendezvous", "formation", "cluster", "moving-targets"} <= set(builtin_names())


@pytest.mark.slow
@pytest.mark.parametrize("name", builtin_names())
def test_builtin_scenario_converges(name: str) -> None:
    """Static targets: final error below 1e-3 m.  Moving targets with the continuous
    law: |xi_F|^2 enters the Theorem 2 ball while the targets still move, and stays."""
    pb = problem(name)
    sc, d = pb.scenario, pb.require()
    assert pb.assumptions_hold
    res = simulate(pb)
    m = res.metrics()
    assert res.status == "complete", res.error
    assert res.steps == sc.steps
    assert res.t[0] == 0.0
    assert res.t[-1] == pytest.approx(sc.duration)
    assert np.isfinite(res.x).all() and np.isfinite(res.u).all()
    assert m["convergence_time"] is not None
    if pb.obstacles or pb.safety.method != "none":  # avoidance: the formation recovers once past them
        assert m["converged"] and m["final_error"] < sc.tolerance
        return  # (the filter, not the law, shapes the run while it acts: no Theorem 2 claim)
    assert m["convergence_time"] < sc.duration / 2
    sigma = pb.targets.sigma
    if sigma == 0.0:
        assert m["final_error"] < 1e-3
        assert m["xi_norm_final"] < 1e-3
    else:
        assert sc.controller.law == "continuous"
        assert d.mu > sigma
        assert d.theorem2 is not None and d.theorem2 > 0
        inside = res.xi_norm**2 <= d.theorem2
        t_in = entry_time(res.t, inside)
        assert t_in is not None, "never settles inside the Theorem 2 ball"
        late = res.t >= m["convergence_time"]
        assert inside[late].all()
        # the claim is not vacuous: targets are still moving after entry
        speeds = np.hypot(res.x_E[:, :, 1], res.x_E[:, :, 3])
        assert speeds[res.t >= t_in].max() > 0.01
        # (convergence is judged on |xi_i| at every control step: in transport a single
        # control step as the held targets stop, at 27.94 s, sets it after their motion)


# ----------------------------------------------------------------------------- the two laws


def _band(res: Result, t_from: float) -> float:
    """Largest |xi_i| of any follower at t >= t_from."""
    return float(np.sqrt((res.xi**2).sum(axis=2))[res.t >= t_from].max())


def test_discontinuous_law_converges_to_a_band_and_chatters_more() -> None:
    """eq. (10) under a zero-order hold: xi stays in a band of order mu Tc (it does
    not vanish, and it scales with mu); the boundary layer (22) chatters less."""
    base = ("formation", "duration=20")
    cont = run(*base, law="continuous")
    disc = run(*base, law="discontinuous")
    disc2 = run(*base, "controller.mu=0.1", law="discontinuous")
    sc = disc.scenario
    mu, Tc = sc.controller.mu, 1.0 / sc.control_rate
    assert (cont.law, disc.law) == ("continuous", "discontinuous")
    for r in (cont, disc, disc2):
        assert r.status == "complete"
        assert r.metrics()["final_error"] < 1e-3
    band = _band(disc, 15.0)
    assert 0.5 * mu * Tc < band < 20 * mu * Tc
    assert 1.5 < _band(disc2, 15.0) / band < 2.5  # proportional to mu
    assert _band(cont, 15.0) < band
    mc, md = cont.metrics()["chattering"], disc.metrics()["chattering"]
    assert md > 5 * mc
    assert disc2.metrics()["chattering"] > md


def test_law_argument_overrides_scenario_law() -> None:
    pb = problem("rendezvous", "duration=0.5")
    assert simulate(pb).law == pb.scenario.controller.law == "continuous"
    assert simulate(pb, law="discontinuous").law == "discontinuous"


# ----------------------------------------------------------------------------- logging


@pytest.mark.parametrize(("every", "duration"), [(1, 2.0), (5, 2.0), (7, 2.0), (10, 1.23), (2000, 1.0)])
def test_log_every_bounds_the_number_of_samples(every: int, duration: float) -> None:
    res = run("cluster", f"log_every={every}", f"duration={duration}")
    steps = res.scenario.steps
    assert res.steps == steps
    T = steps // every + (1 if steps % every == 0 else 2)
    assert len(res.t) == T
    for a in (res.x, res.ref, res.u, res.xi):
        assert a.shape[0] == T
    assert res.t[0] == 0.0
    assert res.t[-1] == pytest.approx(steps * res.scenario.dt)
    assert np.all(np.diff(res.t) > 0)
    np.testing.assert_allclose(res.t[: steps // every + 1], np.arange(steps // every + 1) * every * 0.01)


def test_logged_arrays_have_documented_shapes() -> None:
    res = run("enclosing", "duration=1", "log_every=10")
    M, n_t = 6, 3
    T = len(res.t)
    assert res.x.shape == (T, M + n_t, 4)
    assert res.ref.shape == (T, M, 4)
    assert res.u.shape == (T, M, 2)
    assert res.xi.shape == (T, M, 4)
    assert res.pose is not None and res.pose.shape == (T, M, 3)
    np.testing.assert_allclose(res.pose[0], problem("enclosing").pose0)
    np.testing.assert_allclose(res.x[0, :M], problem("enclosing").x0)


# ----------------------------------------------------------------------------- saturation


def test_low_speed_limit_is_counted_as_saturation() -> None:
    res = run("formation", "duration=3", "robot.max_speed=0.05")
    assert res.status == "complete"
    assert res.saturated_steps > 0
    assert res.metrics()["saturated_steps"] == res.saturated_steps
    free = run("formation", "duration=3")
    assert free.saturated_steps == 0


def test_force_limit_is_counted_as_saturation() -> None:
    res = run("rendezvous", "duration=2", "robot.max_force=0.05", "robot.max_torque=1e-4")
    assert res.status == "complete"
    assert res.saturated_steps > 0


def _limited(**limits: float) -> Robots:
    """Two robots (l = 0.03 m, m = 0.2 kg, J = 1.6e-4 kg m^2) with the given limits."""
    base = _robots([0.03, 0.03])
    two = {k: np.full(2, v) for k, v in limits.items()}
    return Robots(**{**base.__dict__, "mass": np.full(2, 0.2), "inertia": np.full(2, 1.6e-4), **two})


def test_unicycle_speed_limits_are_enforced_not_only_counted() -> None:
    """With max_speed and max_angular_speed the robot's v and w never leave the
    limits, a step is reported saturated exactly when a limit would be exceeded,
    and the limits are reached (the check is not vacuous)."""
    vmax, wmax = 0.1, 2.0
    plant = Unicycle(_limited(max_speed=vmax, max_angular_speed=wmax))
    s = np.zeros((2, 5))
    s[1, 2] = 1.0
    u = np.array([[1.0, 0.5], [-0.3, 1.0]])  # large head-point accelerations
    free = Unicycle(_robots([0.03, 0.03]))
    hit = []
    for _ in range(200):
        unclipped, _ = free.step(s.copy(), u, 0.01, free.actuator())
        s, sat = plant.step(s, u, 0.01, plant.actuator())
        exceeds = bool(np.any(np.abs(unclipped[:, 3]) > vmax) or np.any(np.abs(unclipped[:, 4]) > wmax))
        assert sat == exceeds
        assert np.all(np.abs(s[:, 3]) <= vmax) and np.all(np.abs(s[:, 4]) <= wmax)
        hit.append(sat)
    assert any(hit)
    assert np.abs(s[:, 3]).max() == pytest.approx(vmax)


def test_unicycle_force_and_torque_limits_bound_the_accelerations() -> None:
    """|f| <= max_force and |tau| <= max_torque inside every RK4 stage, so over one
    step |dv| <= dt max_force / m and |dw| <= dt max_torque / J (the RK4 weights
    sum to 1); a large input drives dv to that bound."""
    fmax, tmax, m, J, dt = 0.02, 1e-5, 0.2, 1.6e-4, 0.01
    plant = Unicycle(_limited(max_force=fmax, max_torque=tmax))
    s = np.zeros((2, 5))
    s[1, 2] = -2.0
    u = np.array([[2.0, 0.0], [0.5, -3.0]])
    dvs = []
    for _ in range(50):
        s1, sat = plant.step(s, u, dt, plant.actuator())
        assert sat
        dv, dw = np.abs(s1[:, 3] - s[:, 3]), np.abs(s1[:, 4] - s[:, 4])
        assert np.all(dv <= dt * fmax / m * (1 + 1e-12))
        assert np.all(dw <= dt * tmax / J * (1 + 1e-12))
        dvs.append(dv.max())
        s = s1
    assert max(dvs) == pytest.approx(dt * fmax / m, rel=1e-9)


def test_logged_headings_are_wrapped() -> None:
    """The logged pose heading is the robot's heading wrapped to [-pi, pi): a robot
    that starts at 7 rad is logged at 7 - 2 pi, and no heading leaves the range."""
    res = run("enclosing", "duration=2", "log_every=1", "followers.R1.pose=[0.8, 0.95, 7.0]")
    assert res.pose is not None
    assert res.pose[0, 0, 2] == pytest.approx(7.0 - 2 * np.pi, abs=1e-12)
    assert np.all(res.pose[:, :, 2] >= -np.pi) and np.all(res.pose[:, :, 2] < np.pi)
    # the heading is unchanged as an angle: the head point is l ahead along it
    l = problem("enclosing").robots.head_offset
    np.testing.assert_allclose(res.pose[:, :, 0] + l * np.cos(res.pose[:, :, 2]), res.x_F[:, :, 0], atol=1e-12)
    np.testing.assert_allclose(res.pose[:, :, 1] + l * np.sin(res.pose[:, :, 2]), res.x_F[:, :, 2], atol=1e-12)


def test_double_integrator_never_saturates() -> None:
    assert run("formation", "duration=2", "dynamics=double-integrator", "robot.max_speed=0.01").saturated_steps == 0


# ----------------------------------------------------------------------------- early stops


#: Reach a non-finite state: robots without speed limits (a limited unicycle stays
#: finite under any force) and no growth test before the overflow.
OVERFLOW = ("dynamics=double-integrator", "divergence.growth=1e308")


def test_non_finite_state_stops_the_run_with_partial_result() -> None:
    """A huge gain overflows; simulate returns (never raises) what it computed,
    naming the time and the robot."""
    res = run("enclosing", *OVERFLOW, "controller.c=1e200", "duration=5", "log_every=1")
    assert res.status == "diverged"
    assert res.partial
    assert res.error is not None and "t = " in res.error and "robot R" in res.error
    assert 1 <= len(res.t) < 501
    assert np.isfinite(res.t).all()
    m = res.metrics()
    assert m["partial"] is True and m["status"] == "diverged"


def test_divergence_names_the_first_bad_time_and_robot() -> None:
    """The error names the first time and the first robot (file order) at which
    something turned non-finite.  A non-finite input is logged with the state it
    came from; a non-finite state is the one after the last logged step."""
    res = run("cluster", *OVERFLOW, "controller.c=1e6", "control_rate=20", "duration=20", "log_every=1")
    assert res.status == "diverged" and res.error is not None
    assert np.isfinite(res.x).all() and np.isfinite(res.u[:-1]).all()
    bad = np.flatnonzero(~np.isfinite(res.u[-1]).all(axis=1))
    assert bad.size > 1  # several robots at once: the first in file order is named
    robot = res.followers[int(bad[0])]
    assert f"control input of robot {robot} at t = {res.t[-1]:.6g} s" in res.error
    assert res.steps == round(res.t[-1] / res.scenario.dt)

    # unicycles without speed limits: the state overflows before the input does
    res = run("rendezvous", "divergence.growth=1e308", "controller.c=1e200", "duration=5", "log_every=1")
    assert res.status == "diverged" and res.error is not None
    assert np.isfinite(res.x).all()
    dt = res.scenario.dt
    assert "non-finite state of robot R" in res.error
    assert f"at t = {res.t[-1] + dt:.6g} s" in res.error


class _InterruptAfter:
    """A controller that behaves like the real one, then raises KeyboardInterrupt (as
    Python does at a Ctrl-C when no handler of corral's is installed)."""

    def __init__(self, inner: GroupController, calls: int) -> None:
        self.inner, self.calls = inner, calls
        self.law = inner.law

    def __call__(self, obs: Observation) -> np.ndarray:
        if self.calls == 0:
            raise KeyboardInterrupt
        self.calls -= 1
        return self.inner(obs)


def test_keyboard_interrupt_returns_what_was_computed() -> None:
    pb = problem("formation", "duration=10", "log_every=1")
    ctrl = _InterruptAfter(GroupController.for_problem(pb), calls=30)
    res = simulate(pb, controller=ctrl)
    assert res.status == "interrupted"
    assert res.partial
    hold = pb.scenario.hold
    # 30 control updates done, the 31st interrupted: samples 0 .. 30*hold logged, the last
    # the state it stopped at, as a run of that duration ends
    assert len(res.t) == 30 * hold + 1
    ref = simulate(problem("formation", f"duration={30 * hold * pb.scenario.dt!r}", "log_every=1"), engine="reference")
    np.testing.assert_array_equal(res.x, ref.x)
    np.testing.assert_array_equal(res.u, ref.u)


def test_stop_before_the_first_step_gives_the_start_as_a_partial_result() -> None:
    pb = problem("formation", "duration=1")
    control = RunControl()
    control.request_stop()
    res = simulate(pb, control=control, engine="reference")
    assert res.status == "interrupted"
    assert res.t.tolist() == [0.0]
    np.testing.assert_array_equal(res.x[0], simulate(problem("formation", "duration=0.02"), engine="reference").x[0])
    m = res.metrics()
    assert m["partial"] is True and m["simulated_time"] == 0.0
    assert m["convergence_time"] is None


def test_progress_callback_reaches_the_end() -> None:
    seen: list[tuple[int, int]] = []
    simulate(problem("cluster", "duration=1"), progress=lambda k, n: seen.append((k, n)))
    assert seen and seen[-1] == (100, 100)
    assert [k for k, _ in seen] == sorted(k for k, _ in seen)


def test_logged_xi_is_the_error_at_the_logged_time() -> None:
    """With a hold of 2 and log_every 5, half the logged samples fall between
    control instants: xi must still be eq. (11) of the logged states, and u the
    input held since the last instant."""
    pb = problem("enclosing", "duration=3")
    sc = pb.scenario
    assert sc.hold == 2 and sc.log_every == 5
    res = simulate(pb)
    L1, L2 = np.asarray(pb.network.L1), np.asarray(pb.network.L2)
    for k, t in enumerate(res.t):
        h = team_reference(pb.formation, float(t), pb.feedforward_period)[0]  # what the law tracks
        xi = L1 @ (res.x_F[k] - h) + L2 @ res.x_E[k]
        np.testing.assert_allclose(res.xi[k], xi, rtol=0, atol=1e-12)
    # u changes only at control instants: logged samples at odd plant steps repeat the held value
    law = ControlLaw.from_design(pb.require())
    k5 = 5  # plant step 5 is between the instants 4 and 6; the logged u is the one sampled at step 4
    assert res.t[1] == k5 * sc.dt
    t5 = float(res.t[1])
    h5, g5 = team_reference(pb.formation, t5, pb.feedforward_period)
    _, u_now = team_step(law, L1, L2, res.x_F[1], h5, g5, res.x_E[1])
    assert not np.array_equal(res.u[1], u_now)


def test_non_finite_input_at_t0_still_logs_the_initial_state() -> None:
    res = run("enclosing", *OVERFLOW, "controller.c=1e308", "controller.mu=0", "duration=1", "log_every=1")
    assert res.status == "diverged"
    assert len(res.t) >= 1 and res.t[0] == 0.0
    np.testing.assert_array_equal(res.x[0, : res.M], problem("enclosing").x0)


def test_a_growing_error_is_divergence() -> None:
    """An unstable sampled loop (huge c, slow control) grows without overflowing
    for a while: past 1000 x each robot's initial error and 1 m it stops as
    diverged, naming the robot, with the state at that time logged."""
    res = run("rendezvous", "dynamics=double-integrator", "dt=0.1", "control_rate=10", "controller.c=50")
    assert res.status == "diverged" and res.error is not None
    assert "formation error of robot" in res.error and "[divergence]" in res.error
    assert np.isfinite(res.x).all()
    e = res.error_norms
    assert e[-1].max() > max(1.0, 1000 * e[0][np.argmax(e[-1])]) and e[-2].max() < e[-1].max()
    assert res.t[-1] == pytest.approx(res.steps * res.scenario.dt)
    # a wider bound lets the same run go on longer
    later = run(
        "rendezvous",
        "dynamics=double-integrator",
        "dt=0.1",
        "control_rate=10",
        "controller.c=50",
        "divergence.min_error=1e6",
    )
    assert later.status == "diverged" and later.steps > res.steps


def test_a_diverged_run_logs_its_last_finite_state_at_its_time() -> None:
    """Logging every 5th step, a state that overflows between logged steps still
    leaves the last finite state in the log, at its time; steps and the simulated
    time agree with the error's time."""
    res = run("rendezvous", *OVERFLOW, "dt=0.1", "control_rate=10", "controller.c=1000", "log_every=5")
    assert res.status == "diverged" and res.error is not None
    assert np.isfinite(res.x).all()
    t_err = float(res.error.split("t = ")[1].split(" s")[0])
    assert res.t[-1] == pytest.approx(t_err - 0.1)
    assert res.steps == round(res.t[-1] / 0.1)
    assert res.t[-1] not in res.t[:-1] and res.t[-1] % 0.5 != 0  # an off-grid sample, forced


@pytest.mark.parametrize(
    ("name", "limits"), [("enclosing", ()), ("rendezvous", ("robot.max_speed=1e-3", "robot.max_angular_speed=0.05"))]
)
def test_speed_limits_hold_in_the_logged_poses(name: str, limits: tuple[str, ...]) -> None:
    """Logged every step, no robot centre moves faster than max_speed and no
    heading turns faster than max_angular_speed (to rounding), and the limits
    are met (not vacuous); the limited steps are counted."""
    res = run(name, "duration=10", "log_every=1", *limits)
    sc = res.scenario
    vmax, wmax = sc.robot.max_speed, sc.robot.max_angular_speed
    assert vmax is not None and wmax is not None and res.pose is not None
    dt = np.diff(res.t)[:, None]
    v = np.hypot(*np.diff(res.pose[:, :, :2], axis=0).transpose(2, 0, 1)) / dt
    w = np.abs(np.angle(np.exp(1j * np.diff(res.pose[:, :, 2], axis=0)))) / dt
    assert v.max() <= vmax * (1 + 1e-9) and w.max() <= wmax * (1 + 1e-9)
    assert v.max() > 0.99 * vmax
    assert res.saturated_steps > 0
