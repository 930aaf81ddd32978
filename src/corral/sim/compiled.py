"""The compiled engine: :func:`corral.sim.engine.run_loop` in numba, for loops whose every stage has a kernel.

Every stage of a loop declares its compiled form (``stage.kernel()``, a
:class:`~corral.sim.layout.KernelSpec`: a kernel of its slot and the parameters
it computes with, packed by the stage itself).  :func:`pack` puts the specs of a
loop's stages together into the records of :mod:`corral.sim.layout` (the
scalars, then a fixed slot for plant, observer, law, filters and probe; no stage
is recognised by its type here), and :func:`supports` is "every stage has a kernel
this engine has", naming the first that does not.  Then an ``@njit`` loop
(:func:`_advance`, which takes the problem, state, logs and scratch records) runs
chunks of steps, returning to Python between chunks (about every 0.2 s of work,
the first ones short) to poll the run's :class:`~corral.sim.control.RunControl`
(a stop, progress, the log blocks of a sink).  The per-step cost is O(M + E):
one pass over the followers and the edges, and the closest pair of robots kept
by a neighbour list rebuilt on a hashed grid only when the robots have moved far
enough.  The plant state is stored by rows (a state entry a row) so that the
loops over robots vectorise; the unicycle's RK4 step runs stage by stage over
blocks of robots (see :func:`_step_unicycle`).

Every step reproduces the reference loop (:func:`~corral.sim.engine.run_loop`
with the stages of :func:`~corral.sim.loop.build_loop`) operation for
operation: observe at control and log steps, the law at ``k % hold == 0``,
logging every ``log_every``-th step and the last, RK4 with the actuator (the
inverse input map, force/torque limits) and the speed limits inside every
stage for the unicycle, the post-step speed clip, effort, input variation,
saturated steps, the closest robots, non-finite inputs and states, the
growth monitor of the scenario's ``[divergence]`` table, and the convergence
tracker (max_i |xi_i| against the tolerance at every observation, and |xi_F|
over the run's last tenth and twentieth).  Floating-point
results differ from NumPy's by rounding only.  The law is the row kernels of
:mod:`corral.law_kernels`, which a single robot's controller calls too.

To add a kernel (say a safety filter's): give the stage a ``kernel()``, add its
code to :data:`KERNELS`, its arrays to its record in :mod:`corral.sim.layout`
(``FilterRecord``), fill them in :func:`_compose`, and call it in
:func:`_advance` at its slot.

:func:`run_compiled` returns the same per-copy :class:`~corral.sim.loop.Copies`
as the reference loop.  This module imports :mod:`corral.sim.loop`, never
:mod:`corral.sim.engine` (which loads it lazily).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final, TypeVar

import numpy as np

from .._arrays import Array
from .._kernel_cache import kernel_jit as njit  # numba's njit; its cache sees every file a kernel compiles in
from ..errors import SimulationError
from ..law import ControlLaw
from ..law_kernels import control, gains, local_error
from ..model import head_state
from ..problem import Problem
from ..safety_kernels import P_RANGE, filter_row, work_rows
from .contacts import ContactSpec, compiled_state, record_of, start_compiled, track
from .control import ProgressFn, RunControl, as_control
from .gcc import ring_rows
from .grid import _cell_hash, _grid_pass, bucket
from .layout import (
    BAD_INPUT,
    BAD_STATE,
    C_LAST,
    C_PEAK,
    C_TAIL,
    COMPLETE,
    CURVE_COLUMNS,
    F_C,
    F_DT,
    F_GROWTH,
    F_KAPPA,
    F_MIN_ERROR,
    F_MU,
    F_SKIN,
    F_TOL,
    FILTER_SAFETY,
    GROWN,
    H_COS,
    H_DX,
    H_DY,
    H_G1,
    H_G2,
    H_R,
    H_RING,
    H_SIN,
    H_VS,
    H_W,
    I_BRUTE,
    I_CONTINUOUS,
    I_EVERY,
    I_FEW,
    I_HOLD,
    I_LIMITED,
    I_MONITOR,
    I_STEPS,
    I_UNICYCLE,
    I_UNIFORM,
    K_LEGS,
    K_LINE,
    K_LOOP,
    K_SINUSOID,
    K_SPLINE,
    P_T0,
    P_T1,
    P_X0,
    P_X1,
    P_X2,
    P_X3,
    P_Y0,
    P_Y1,
    P_Y2,
    P_Y3,
    R_FMAX,
    R_IJ,
    R_IL,
    R_IM,
    R_J,
    R_L,
    R_M,
    R_TMAX,
    R_VMAX,
    R_WMAX,
    RUNNING,
    S_AX,
    S_AY,
    S_PX,
    S_PY,
    S_WX,
    S_WY,
    SLOTS,
    T_HI,
    T_KIND,
    T_LO,
    T_VX,
    T_VY,
    T_X,
    T_Y,
    FilterRecord,
    KernelSpec,
    LawRecord,
    LogRecord,
    ObserverRecord,
    PlantRecord,
    ProbeRecord,
    ProblemRecord,
    ScratchRecord,
    StateRecord,
    csr,
    f64,
    i64,
)
from .loop import Copies, Loop, build_loop
from .record import BlockFeed, Recorder

__all__ = ["Packed", "pack", "pack_arrays", "ring_rows", "run_compiled", "run_packed", "supports"]

#: Robot-steps in the first chunk; later chunks are sized to take about ``CHUNK_SECONDS``.
CHUNK_WORK = 200_000
CHUNK_SECONDS = 0.2
#: Up to this many followers the closest pair is found by checking every pair.
BRUTE_MAX = 8
#: Neighbour-list radius over the closest distance so far, minus one (the list's skin).
SKIN = 0.5
#: Robots a block of the unicycle's RK4 step (its work arrays stay in the L1/L2 cache);
#: teams of fewer than FEW robots are stepped one robot at a time.
BLOCK = 256
FEW = 32
#: The headings' cosines and sines are advanced by the angle-sum formula each step
#: and recomputed from the headings every RESYNC steps (a few ulps of drift at most).
RESYNC = 16
#: The per-step helpers are inlined into the loop by numba (each is called at one
#: place): a call that passes arrays costs two atomic reference counts per array.
_INLINE: Final = "always"

_F = TypeVar("_F", bound=Callable[..., Any])

#: Status codes of a stop asked between chunks (beside :mod:`.layout`'s): a copy
#: ``STOPPING`` logs the state of the step it is at, then is ``INTERRUPTED``.
STOPPING, INTERRUPTED = 5, 6


def _counted(fn: _F) -> _F:
    """A cached numba kernel without reference counting of its arrays (``_nrt=False``).

    It allocates nothing, and a call that passes arrays then costs no atomic counts
    (two per array otherwise, which cost more than a block of work).
    """
    return njit(cache=True, nogil=True, _nrt=False)(fn)


# ----------------------------------------------------------------------------- the problem as arrays


@dataclass(frozen=True)
class Packed:
    """A loop as the records the compiled loop reads (built once by :func:`pack`).

    Attributes
    ----------
    problem : ProblemRecord
        The :class:`~corral.sim.layout.ProblemRecord` (a slot a stage: timing,
        plant, observer, law, filters, monitor, probe).
    names : tuple of str
        The follower ids, for messages.
    offsets : (B, T, 2) ndarray or None
        Per-copy target offsets from the target source (m), or None.

    Examples
    --------
    >>> from corral import assemble, load
    >>> pk = pack(assemble(load("rendezvous", ["duration=0.2"])))  # packs only: nothing compiles
    >>> pk.M, pk.T, pk.steps, pk.dt, pk.unicycle, pk.names
    (4, 1, 20, 0.01, True, ('R1', 'R2', 'R3', 'R4'))
    """

    problem: ProblemRecord
    names: tuple[str, ...]
    offsets: Array | None = None

    @property
    def robot(self) -> Array:
        """(10, M) the robot rows ``R_*``."""
        return self.problem.plant.robot

    @property
    def M(self) -> int:
        """Followers."""
        return int(self.robot.shape[1])

    @property
    def T(self) -> int:
        """Targets."""
        return int(self.problem.observer.target.shape[0])

    @property
    def steps(self) -> int:
        """Plant steps of the run."""
        return int(self.problem.ints[I_STEPS])

    @property
    def dt(self) -> float:
        """Plant step (s)."""
        return float(self.problem.floats[F_DT])

    @property
    def every(self) -> int:
        """Log every n-th step."""
        return int(self.problem.ints[I_EVERY])

    @property
    def unicycle(self) -> bool:
        """Whether the plant is the unicycle (else the double integrator)."""
        return bool(self.problem.ints[I_UNICYCLE])

    @property
    def filtered(self) -> bool:
        """Whether the loop has the safety filter."""
        return len(self.problem.filters.codes) > 0

    @property
    def K(self) -> int:
        """Obstacles the safety filter senses (0 without one)."""
        return len(self.problem.filters.ob_kind) if self.filtered else 0

    @property
    def brute_max(self) -> int:
        """Up to this many robots the closest pair is found by checking every pair."""
        return int(self.problem.ints[I_BRUTE])

    @property
    def growth(self) -> float:
        """The growth monitor's factor (inf: no monitor)."""
        return float(self.problem.floats[F_GROWTH])

    @property
    def min_error(self) -> float:
        """The growth monitor's least error (m; inf: no monitor)."""
        return float(self.problem.floats[F_MIN_ERROR])


def _records(
    *,
    robot: Any,
    formation: Any,
    target: Any,
    legs: Any,
    curves: Any = None,
    graph: tuple[tuple[Any, Any, Any], tuple[Any, Any, Any]],
    S: tuple[Any, Any, Any],
    law: tuple[Any, Any, float, float, float, bool],
    steps: int,
    dt: float,
    hold: int,
    log_every: int,
    unicycle: bool,
    growth: float | None,
    min_error: float | None,
    brute_max: int | None,
    tolerance: float,
    safety: KernelSpec | None = None,
) -> ProblemRecord:
    """The problem record of the packed parameters.

    robot (M, 7) as :func:`pack_arrays`; law (K, B'P, c, mu, kappa, continuous);
    safety: the safety filter's spec, if any.
    """
    rob = f64(robot)[:, :7]
    K, btp, c, mu, kappa, continuous = law
    monitor = growth is not None and min_error is not None
    ints = i64([0] * 10)
    ints[I_STEPS], ints[I_HOLD], ints[I_EVERY] = steps, hold, log_every
    ints[I_UNICYCLE], ints[I_CONTINUOUS], ints[I_MONITOR] = int(unicycle), int(continuous), int(monitor)
    ints[I_BRUTE] = BRUTE_MAX if brute_max is None else brute_max
    ints[I_LIMITED] = int(bool(np.isfinite(rob[:, 3:7]).any()))
    ints[I_FEW], ints[I_UNIFORM] = FEW, int(bool((rob == rob[:1]).all()))
    floats = f64([0.0] * 8)
    floats[F_DT], floats[F_C], floats[F_MU], floats[F_KAPPA] = dt, c, mu, kappa
    floats[F_GROWTH] = math.inf if growth is None else growth
    floats[F_MIN_ERROR] = math.inf if min_error is None else min_error
    floats[F_SKIN] = SKIN
    floats[F_TOL] = tolerance
    (nb_ptr, nb_idx, nb_w), (tg_ptr, tg_idx, tg_w) = graph
    return ProblemRecord(
        ints=ints,
        floats=floats,
        plant=PlantRecord(np.ascontiguousarray(np.hstack([rob, 1.0 / rob[:, :3]]).T)),
        observer=ObserverRecord(
            f64(formation),
            f64(target).reshape(-1, 7),
            f64(legs).reshape(-1, 9),
            f64(np.zeros((0, CURVE_COLUMNS)) if curves is None else curves).reshape(-1, CURVE_COLUMNS),
            nb_ptr,
            nb_idx,
            nb_w,
            tg_ptr,
            tg_idx,
            tg_w,
        ),
        law=LawRecord(f64(K), f64(btp)),
        filters=_filter_record(safety, len(rob), unicycle),
        probe=ProbeRecord(*S),
    )


def _filter_record(spec: KernelSpec | None, M: int, unicycle: bool) -> FilterRecord:
    """The filter slot's record: the safety filter's arrays, or placeholders without one."""
    if spec is None:
        z = np.zeros(1)
        return FilterRecord(i64([]), np.zeros(1), z, z, z, z, i64([0]), i64([0]), np.zeros((1, 2)), z)
    a = spec.arrays
    offset = f64(a["offset"]) if unicycle else np.zeros(M)  # the double integrator's centre is its head point
    return FilterRecord(
        i64([FILTER_SAFETY]),
        f64(a["params"]),
        f64(a["radius"]),
        offset,
        f64(a["a_max"]),
        f64(a["v_max"]),
        i64(a["ob_kind"]),
        i64(a["ob_ptr"]),
        f64(a["ob_xy"]).reshape(-1, 2),
        f64(a["ob_r"]),
    )


def pack_arrays(
    *,
    robot: Any,
    formation: Any,
    target: Any,
    legs: Any,
    curves: Any = None,
    W_F: Any,
    W_T: Any,
    S: Any,
    law: ControlLaw,
    steps: int,
    dt: float,
    hold: int,
    log_every: int,
    unicycle: bool,
    names: tuple[str, ...],
    growth: float | None = None,
    min_error: float | None = None,
    brute_max: int | None = None,
    tolerance: float = 0.01,
) -> Packed:
    """A :class:`Packed` from arrays, without stages (the benchmarks call it directly).

    Parameters
    ----------
    robot : (M, 7) array_like
        ``[l, m, J, max_speed, max_angular_speed, max_force, max_torque]`` per robot
        (inf: no limit).
    formation : (M, 11) array_like
        Formation rows as :func:`~corral.sim.gcc.ring_rows` makes them (offsets in
        columns ``H_DX``, ``H_DY``).
    target, legs : (T, 7) and (n, 9) array_like
        Target rows and waypoint legs as :func:`corral.sim.gcc.target_rows` makes them.
    curves : (n, 10) array_like or None
        The target rows' sinusoids and cubic pieces (None: none).
    W_F, W_T : (M, M) and (M, T) ndarray or sparse array
        The follower and target columns of the weight matrix W.
    S : (M, T) ndarray or sparse array
        The steady-state map of the reference probe.
    law : ControlLaw
        The law and its gains.
    steps, dt, hold, log_every : int, float, int, int
        Timing as :class:`~corral.sim.loop.Loop` has it (dt in s).
    unicycle : bool
        The unicycle plant, else the double integrator.
    names : tuple of str
        Follower ids, for messages.
    growth, min_error : float or None
        The growth monitor's thresholds; None turns it off.
    brute_max : int or None
        Check every pair for the closest robots up to this many robots (None: the
        default ``BRUTE_MAX``).
    tolerance : float
        The convergence tracker's tolerance (m) on max_i |xi_i|.

    Returns
    -------
    Packed
        The records the compiled loop reads.
    """
    g = gains(law)
    problem = _records(
        robot=robot,
        formation=formation,
        target=target,
        legs=legs,
        curves=curves,
        graph=(csr(W_F), csr(W_T)),
        S=csr(S),
        law=(g.K, g.btp, g.c, g.mu, g.kappa, g.continuous),
        steps=steps,
        dt=dt,
        hold=hold,
        log_every=log_every,
        unicycle=unicycle,
        growth=growth,
        min_error=min_error,
        brute_max=brute_max,
        tolerance=tolerance,
    )
    return Packed(problem, names)


# ----------------------------------------------------------------------------- a loop's stages, put together

#: The kernels the compiled loop has, by slot (a stage's ``KernelSpec.code``).
KERNELS: Final[dict[str, frozenset[str]]] = {
    "plant": frozenset({"unicycle", "double-integrator"}),
    "actuator": frozenset({"head-point", "acceleration"}),
    "targets": frozenset({"closed-form"}),
    "observer": frozenset({"gcc"}),
    "controller": frozenset({"continuous", "discontinuous"}),
    "filter": frozenset({"safety"}),
    "monitor": frozenset({"growth"}),
    "probe": frozenset({"reference"}),
}
#: The actuator kernel each plant kernel is driven through.
ACTUATOR_OF: Final = {"unicycle": "head-point", "double-integrator": "acceleration"}


def _stages(loop: Loop) -> list[tuple[str, Any]]:
    """(slot, stage) of every stage of ``loop``, in the order of a step."""
    return [
        ("plant", loop.plant),
        ("actuator", loop.actuator),
        ("targets", loop.targets),
        ("observer", loop.observer),
        ("controller", loop.controller),
        *(("filter", f) for f in loop.filters),
        *(("monitor", m) for m in loop.monitors),
        *(("probe", p) for p in loop.probes),
    ]


def kernel_of(slot: str, stage: Any) -> KernelSpec | str:
    """The compiled form of ``stage`` in ``slot``, or why it has none (naming it).

    A subclass of a stage with a kernel has none unless it declares its own: it may
    compute otherwise than the class it derives from.

    Parameters
    ----------
    slot : str
        The slot the stage fills (one of :data:`~corral.sim.layout.SLOTS`).
    stage : object
        The stage.

    Returns
    -------
    KernelSpec or str
        Its spec, or a one-line reason naming the slot and the stage's type.
    """
    what = f"the {slot} {type(stage).__name__}"
    owner = next((k for k in type(stage).__mro__ if "kernel" in vars(k)), None)
    if owner is not None and owner is not type(stage):  # it may compute otherwise than its base
        return f"{what} has no compiled form of its own (it inherits {owner.__name__}.kernel)"
    make = getattr(stage, "kernel", None)
    spec = make() if callable(make) else None
    if not isinstance(spec, KernelSpec):
        return f"{what} has no compiled form"
    if spec.why_not is not None:
        return f"{what} has no compiled form: {spec.why_not}"
    if spec.slot != slot or spec.code not in KERNELS[slot]:
        return f"{what} declares a kernel the compiled engine does not have ({spec.slot} {spec.code!r})"
    return spec


def _compose(pb: Problem, loop: Loop | None, law: str | None) -> Packed | str:
    """The loop's stages put together into a :class:`Packed`, or why they cannot be."""
    if pb.steady is None or pb.design is None:
        return "no design (the problem cannot run)"
    if loop is None:
        loop = build_loop(pb, law=law)
    specs: dict[str, list[KernelSpec]] = {slot: [] for slot in SLOTS}
    names: dict[str, str] = {}
    for slot, stage in _stages(loop):
        spec = kernel_of(slot, stage)
        if isinstance(spec, str):
            return spec
        specs[slot].append(spec)
        names.setdefault(slot, type(stage).__name__)
    if len(specs["monitor"]) > 1:
        return f"{len(specs['monitor'])} monitors (the compiled loop has one monitor slot)"
    if len(specs["probe"]) != 1:
        return f"{len(specs['probe'])} probes (the compiled loop logs one reference probe)"
    if len(specs["filter"]) > 1:
        return f"{len(specs['filter'])} filters (the compiled loop has one filter slot)"
    (plant,), (act,), (targets,), (observer,), (ctrl,), (probe,) = (
        specs[k] for k in ("plant", "actuator", "targets", "observer", "controller", "probe")
    )
    if ACTUATOR_OF[plant.code] != act.code:
        return f"the actuator {names['actuator']} has no compiled form with the plant {names['plant']}"
    p, a = plant.arrays, act.arrays
    M = len(p["head_offset"])
    inf = np.full(M, math.inf)
    if plant.code == "unicycle":
        if not all(np.array_equal(p[k], a[k]) for k in ("head_offset", "mass", "inertia")):
            return f"the actuator {names['actuator']} drives other robots than the plant {names['plant']}"
        body = [p[k] for k in ("head_offset", "mass", "inertia", "max_speed", "max_angular_speed")]
        robot = np.stack([*body, a["max_force"], a["max_torque"]], axis=-1)
    else:  # the double integrator reads the head offsets only (the initial head points)
        one = np.ones(M)
        robot = np.stack([p["head_offset"], one, one, inf, inf, inf, inf], axis=-1)
    o, t, s = observer.arrays, targets.arrays, probe.arrays
    T = len(t["target"])
    if not (
        len(loop.names) == M
        and len(o["formation"]) == M
        and len(o["nb_ptr"]) == len(o["tg_ptr"]) == len(s["s_ptr"]) == M + 1
        and all(len(x) == 0 or int(x.max()) < T for x in (o["tg_idx"], s["s_idx"]))
    ):
        return "stages of different teams (the plant, observer, targets and probe disagree on M or T)"
    (monitor,) = specs["monitor"] or (None,)
    mp = {} if monitor is None else monitor.params
    problem = _records(
        robot=robot,
        formation=o["formation"],
        target=t["target"],
        legs=t["legs"],
        curves=t["curves"],
        graph=((o["nb_ptr"], o["nb_idx"], o["nb_w"]), (o["tg_ptr"], o["tg_idx"], o["tg_w"])),
        S=(s["s_ptr"], s["s_idx"], s["s_w"]),
        law=(
            ctrl.arrays["K"],
            ctrl.arrays["btp"],
            ctrl.params["c"],
            ctrl.params["mu"],
            ctrl.params["kappa"],
            ctrl.code == "continuous",
        ),
        steps=loop.steps,
        dt=loop.dt,
        hold=loop.hold,
        log_every=loop.log_every,
        unicycle=plant.code == "unicycle",
        growth=mp.get("growth"),
        min_error=mp.get("min_error"),
        brute_max=None,
        tolerance=loop.tolerance,
        safety=specs["filter"][0] if specs["filter"] else None,
    )
    if specs["filter"] and len(specs["filter"][0].arrays["radius"]) != M:
        return "stages of different teams (the safety filter and the plant disagree on M)"
    return Packed(problem, tuple(loop.names), t.get("offsets"))


def pack(pb: Problem, loop: Loop | None = None, law: str | None = None) -> Packed:
    """The records of ``loop``'s stages, each packed by its own ``kernel()``.

    Parameters
    ----------
    pb : Problem
        The assembled problem.
    loop : Loop, optional
        The stages; default :func:`~corral.sim.loop.build_loop` of ``pb``.
    law : str, optional
        Overrides the scenario's law (without ``loop`` only).

    Returns
    -------
    Packed
        The records the compiled loop reads.

    Raises
    ------
    ValueError
        For what :func:`supports` refuses (the message says why).
    """
    packed = _compose(pb, loop, law)
    if isinstance(packed, str):
        raise ValueError(f"the compiled engine cannot run this problem: {packed}")
    return packed


def supports(pb: Problem, loop: Loop | None = None) -> str | None:
    """None if the compiled engine runs ``pb`` with ``loop``, else the reason.

    It runs it when every stage declares a compiled form the engine has; the reason
    names the first stage that does not.  It only packs: nothing is compiled.

    Parameters
    ----------
    pb : Problem
        The assembled problem.
    loop : Loop, optional
        The stages; default :func:`~corral.sim.loop.build_loop` of ``pb``.

    Returns
    -------
    str or None
        None, or the reason in one line.

    Examples
    --------
    >>> from corral import assemble, load
    >>> from corral.sim.loop import build_loop
    >>> pb = assemble(load("rendezvous", ["duration=0.2"]))
    >>> supports(pb) is None
    True
    >>> supports(pb, build_loop(pb, filters=[lambda obs, u: (u, {})]))
    'the filter function has no compiled form'
    """
    packed = _compose(pb, loop, None)
    return packed if isinstance(packed, str) else None


# ----------------------------------------------------------------------------- kernels
#
# Layout: a copy's plant state is (S, M), one row a state entry (x, y, heading, v, w
# for the unicycle; hx, hx', hy, hy' for the double integrator), so that the loops
# over robots read contiguous rows and vectorise; what the law reads (heads, z, xi,
# h, gamma) is (M, 4) as in the reference, a robot's row contiguous.


@njit(cache=True, inline=_INLINE)
def _nanmax(a: float, b: float) -> float:
    """Max that propagates NaN (``np.maximum``)."""
    if math.isnan(a) or math.isnan(b):
        return math.nan
    return a if a >= b else b


@njit(cache=True)
def _clip(x: float, lim: float) -> float:
    """``np.clip(x, -lim, lim)`` (NaN stays NaN)."""
    if x > lim:
        return lim
    if x < -lim:
        return -lim
    return x


@njit(cache=True)
def _norm(a: float, b: float) -> float:
    """``hypot(a, b)``: the square root when nothing under- or overflows (an ulp from it)."""
    n2 = a * a + b * b
    return math.sqrt(n2) if 1e-290 < n2 < 1e290 else math.hypot(a, b)


@njit(cache=True, inline=_INLINE)
def _targets_at(t: float, target: Any, legs: Any, curves: Any, shift: Any, xE: Any) -> None:
    """Target states at t into xE (T, 4), as each motion's :class:`~corral.targets.CompiledMotion` says.

    A line (:class:`ConstantVelocity`), waypoint legs (:class:`Waypoints`), a
    sinusoid (:class:`CircularMotion`, :class:`Lissajous`) or cubic pieces
    (:class:`Spline`: open, then at rest; or a loop), with the same formulas as
    the Python classes.  Each position is shifted by ``shift`` (T, 2) (a copy's
    ``[randomize]`` offsets).
    """
    for k in range(target.shape[0]):
        kind = target[k, T_KIND]
        if kind == K_LINE:
            x, y, vx, vy = target[k, T_X], target[k, T_Y], target[k, T_VX], target[k, T_VY]
            xE[k, 0] = x + vx * t
            xE[k, 1] = vx
            xE[k, 2] = y + vy * t
            xE[k, 3] = vy
        elif kind == K_LEGS:
            xE[k, 0] = target[k, T_X]
            xE[k, 1] = 0.0
            xE[k, 2] = target[k, T_Y]
            xE[k, 3] = 0.0
            for g in range(int(target[k, T_LO]), int(target[k, T_HI])):
                t0 = legs[g, 0]
                a, ta, tc, vp = legs[g, 8], legs[g, 5], legs[g, 6], legs[g, 7]
                if t < t0 + (2.0 * ta + tc):
                    tau = t - t0
                    if not tau > 0.0:
                        tau = 0.0
                    if tau <= ta:
                        sv = 0.5 * a * tau * tau
                        v = a * tau
                    else:
                        s1 = 0.5 * a * ta * ta
                        if tau <= ta + tc:
                            sv = s1 + vp * (tau - ta)
                            v = vp
                        else:
                            r = min(tau - ta - tc, ta)
                            sv = s1 + vp * tc + vp * r - 0.5 * a * r * r
                            v = vp - a * r
                    xE[k, 0] = legs[g, 1] + sv * legs[g, 3]
                    xE[k, 1] = v * legs[g, 3]
                    xE[k, 2] = legs[g, 2] + sv * legs[g, 4]
                    xE[k, 3] = v * legs[g, 4]
                    break
        elif kind == K_SINUSOID:
            g = int(target[k, T_LO])
            ax, wx, px = curves[g, S_AX], curves[g, S_WX], curves[g, S_PX]
            ay, wy, py = curves[g, S_AY], curves[g, S_WY], curves[g, S_PY]
            a, b = wx * t + px, wy * t + py
            xE[k, 0] = target[k, T_X] + ax * math.sin(a)
            xE[k, 1] = ax * wx * math.cos(a)
            xE[k, 2] = target[k, T_Y] + ay * math.sin(b)
            xE[k, 3] = ay * wy * math.cos(b)
        else:  # K_SPLINE, K_LOOP: cubic pieces
            lo, hi = int(target[k, T_LO]), int(target[k, T_HI])
            period = curves[hi - 1, P_T1]
            tau = t
            if kind == K_LOOP:
                tau = t - period * math.floor(t / period)
            if kind == K_SPLINE and not t < period:
                xE[k, 0] = target[k, T_X]
                xE[k, 1] = 0.0
                xE[k, 2] = target[k, T_Y]
                xE[k, 3] = 0.0
            else:
                g = hi - 1
                for j in range(lo, hi):
                    if tau < curves[j, P_T1]:
                        g = j
                        break
                s = tau - curves[g, P_T0]
                a3, a2, a1, a0 = curves[g, P_X3], curves[g, P_X2], curves[g, P_X1], curves[g, P_X0]
                b3, b2, b1, b0 = curves[g, P_Y3], curves[g, P_Y2], curves[g, P_Y1], curves[g, P_Y0]
                xE[k, 0] = ((a3 * s + a2) * s + a1) * s + a0
                xE[k, 1] = (3.0 * a3 * s + 2.0 * a2) * s + a1
                xE[k, 2] = ((b3 * s + b2) * s + b1) * s + b0
                xE[k, 3] = (3.0 * b3 * s + 2.0 * b2) * s + b1
        xE[k, 0] += shift[k, 0]
        xE[k, 2] += shift[k, 1]


@njit(cache=True, inline=_INLINE)
def _formation_heads(
    t: float, formation: Any, st: Any, cs: Any, robot: Any, unicycle: bool, h: Any, gam: Any, heads: Any, z: Any
) -> None:
    """Every follower's formation, head-point state and published state at t, in one pass.

    The formation h (M, 4) and feed-forward gamma (M, 2) at t (as
    :func:`corral.formation.sampled_reference`: a ring's velocity ``vs (-sin a, cos a)``
    and feed-forward ``(g1 sin a - g2 cos a, -g1 cos a - g2 sin a)``, continuous or
    exact for the zero-order hold by its row's coefficients), its head-point state
    (M, 4) from the plant state st (S, M) (as ``model.head_state``, with cs (2, M) the
    cosine and sine of the headings; the double integrator's state is its head) and
    what it publishes, ``z = x - h``: one pass over the team.

    A ring's phase is ``a = phase0 + w t``; its cosine and sine come from those of
    phase0 (stored) and of ``w t`` (once for every run of followers turning at the
    same rate): a few ulps from ``cos(a)``, without a drift, and one sine and
    cosine a subgroup instead of one a follower.
    """
    w_last, cw, sw = math.nan, 1.0, 0.0
    for i in range(h.shape[0]):
        if formation[i, H_RING] != 0.0:
            r, w = formation[i, H_R], formation[i, H_W]
            if w != w_last:
                cw, sw, w_last = math.cos(w * t), math.sin(w * t), w
            c0, s0 = formation[i, H_COS], formation[i, H_SIN]
            ca = c0 * cw - s0 * sw
            sa = s0 * cw + c0 * sw
            vs, g1, g2 = formation[i, H_VS], formation[i, H_G1], formation[i, H_G2]
            h0, h1, h2, h3 = r * ca, -vs * sa, r * sa, vs * ca
            gam[i, 0] = g1 * sa - g2 * ca
            gam[i, 1] = -g1 * ca - g2 * sa
        else:
            h0, h1, h2, h3 = formation[i, H_DX], 0.0, formation[i, H_DY], 0.0
            gam[i, 0] = 0.0
            gam[i, 1] = 0.0
        h[i, 0], h[i, 1], h[i, 2], h[i, 3] = h0, h1, h2, h3
        if unicycle:
            px, py, v, w = st[0, i], st[1, i], st[3, i], st[4, i]
            l = robot[R_L, i]
            c, s = cs[0, i], cs[1, i]
            x0, x1, x2, x3 = px + l * c, v * c - l * w * s, py + l * s, v * s + l * w * c
        else:
            x0, x1, x2, x3 = st[0, i], st[1, i], st[2, i], st[3, i]
        heads[i, 0], heads[i, 1], heads[i, 2], heads[i, 3] = x0, x1, x2, x3
        z[i, 0], z[i, 1], z[i, 2], z[i, 3] = x0 - h0, x1 - h1, x2 - h2, x3 - h3


@njit(cache=True, inline=_INLINE)
def _headings(th: Any, cs: Any) -> None:
    """Cosine and sine of the headings th (M,) into cs (2, M)."""
    for i in range(th.shape[0]):
        cs[0, i] = math.cos(th[i])
        cs[1, i] = math.sin(th[i])


@njit(cache=True, inline=_INLINE)
def _observe(
    t: float,
    st: Any,
    cs: Any,
    unicycle: bool,
    robot: Any,
    formation: Any,
    target: Any,
    legs: Any,
    curves: Any,
    shift: Any,
    nb_ptr: Any,
    nb_idx: Any,
    nb_w: Any,
    tg_ptr: Any,
    tg_idx: Any,
    tg_w: Any,
    heads: Any,
    h: Any,
    gam: Any,
    xE: Any,
    z: Any,
    xi: Any,
) -> None:
    """The observer: targets, formation, heads, ``z = x - h`` and xi (eq. 11) of every follower."""
    _targets_at(t, target, legs, curves, shift, xE)
    _formation_heads(t, formation, st, cs, robot, unicycle, h, gam, heads, z)
    for i in range(heads.shape[0]):
        local_error(i, z, nb_ptr, nb_idx, nb_w, xE, tg_ptr, tg_idx, tg_w, xi)


@njit(cache=True, inline=_INLINE)
def _record(
    b: int,
    slot: int,
    t: float,
    st: Any,
    unicycle: bool,
    heads: Any,
    xE: Any,
    ub: Any,
    xi: Any,
    h: Any,
    s_ptr: Any,
    s_idx: Any,
    s_w: Any,
    log_t: Any,
    log_x: Any,
    log_u: Any,
    log_xi: Any,
    log_ref: Any,
    log_pose: Any,
    count: Any,
) -> None:
    """The standard channels of copy b at ``slot``: t, x, u, xi, ref = h + S x_E, pose."""
    M = heads.shape[0]
    log_t[b, slot] = t
    x, u, e, ref = log_x[b, slot], log_u[b, slot], log_xi[b, slot], log_ref[b, slot]
    for i in range(M):
        for a in range(4):
            x[i, a] = heads[i, a]
            e[i, a] = xi[i, a]
        u[i, 0] = ub[0, i]
        u[i, 1] = ub[1, i]
        r0 = r1 = r2 = r3 = 0.0
        for q in range(s_ptr[i], s_ptr[i + 1]):
            w, k = s_w[q], s_idx[q]
            r0 += w * xE[k, 0]
            r1 += w * xE[k, 1]
            r2 += w * xE[k, 2]
            r3 += w * xE[k, 3]
        ref[i, 0], ref[i, 1], ref[i, 2], ref[i, 3] = h[i, 0] + r0, h[i, 1] + r1, h[i, 2] + r2, h[i, 3] + r3
    if unicycle:
        pose = log_pose[b, slot]
        for i in range(M):
            pose[i, 0] = st[0, i]
            pose[i, 1] = st[1, i]
            pose[i, 2] = (st[2, i] + math.pi) % (2.0 * math.pi) - math.pi
    for k in range(xE.shape[0]):
        for a in range(4):
            x[M + k, a] = xE[k, a]
    count[b] = slot + 1


# The unicycle's RK4 step, stage by stage over blocks of robots: every loop below is
# over contiguous rows without calls, so it vectorises.  Stage headings: the angle-sum
# formula from the step's heading with the turn's cosine and sine from their Taylor
# series (exact to rounding for |turn| <= 0.1, a few ulps from cos(fl(th + turn)));
# larger turns are counted and recomputed directly afterwards.


@_counted
def _rhs_free(
    c: Any, s: Any, v: Any, w: Any, ux: Any, uy: Any, L: Any, IL: Any, Mm: Any, IM: Any, Jj: Any, IJ: Any,
    D0: Any, D1: Any, D2: Any, D3: Any, D4: Any,
) -> None:  # fmt: skip
    """One stage's derivative of eq. (4) through the inverse input map, no limits."""
    for i in range(c.shape[0]):
        ci, si, vi, wi, uxi, uyi = c[i], s[i], v[i], w[i], ux[i], uy[i]
        f = Mm[i] * (uxi * ci + uyi * si + L[i] * wi * wi)
        tau = Jj[i] * ((uyi * ci - uxi * si - vi * wi) * IL[i])
        D0[i] = vi * ci
        D1[i] = vi * si
        D2[i] = wi
        D3[i] = f * IM[i]
        D4[i] = tau * IJ[i]


@_counted
def _rhs_limited(
    c: Any, s: Any, v: Any, w: Any, ux: Any, uy: Any, L: Any, IL: Any, Mm: Any, IM: Any, Jj: Any, IJ: Any,
    VM: Any, WM: Any, FM: Any, TM: Any, D0: Any, D1: Any, D2: Any, D3: Any, D4: Any,
) -> int:  # fmt: skip
    """One stage's derivative with the speed, force and torque limits.

    v and w are clipped (the robot moves and turns at the clipped speeds); returns
    how many robots a limit acted on.
    """
    hits = 0
    for i in range(c.shape[0]):
        ci, si, vi, wi, uxi, uyi = c[i], s[i], v[i], w[i], ux[i], uy[i]
        vm, wm, fm, tm = VM[i], WM[i], FM[i], TM[i]
        hit = abs(vi) > vm or abs(wi) > wm
        vi = _clip(vi, vm)
        wi = _clip(wi, wm)
        f = Mm[i] * (uxi * ci + uyi * si + L[i] * wi * wi)
        tau = Jj[i] * ((uyi * ci - uxi * si - vi * wi) * IL[i])
        hit = hit or abs(f) > fm or abs(tau) > tm
        hits += 1 if hit else 0
        D0[i] = vi * ci
        D1[i] = vi * si
        D2[i] = wi
        D3[i] = _clip(f, fm) * IM[i]
        D4[i] = _clip(tau, tm) * IJ[i]
    return hits


@_counted
def _accumulate(A0: Any, A1: Any, A2: Any, A3: Any, A4: Any, D0: Any, D1: Any, D2: Any, D3: Any, D4: Any) -> None:
    """``A += 2 D`` (the middle stages of ``k1 + 2 k2 + 2 k3 + k4``)."""
    for i in range(A0.shape[0]):
        A0[i] += 2.0 * D0[i]
        A1[i] += 2.0 * D1[i]
        A2[i] += 2.0 * D2[i]
        A3[i] += 2.0 * D3[i]
        A4[i] += 2.0 * D4[i]


@_counted
def _last(A0: Any, A1: Any, A2: Any, A3: Any, A4: Any, D0: Any, D1: Any, D2: Any, D3: Any, D4: Any) -> None:
    """``A += D`` (the last stage)."""
    for i in range(A0.shape[0]):
        A0[i] += D0[i]
        A1[i] += D1[i]
        A2[i] += D2[i]
        A3[i] += D3[i]
        A4[i] += D4[i]


@njit(cache=True)
def _turn(c: float, s: float, d: float) -> tuple[float, float]:
    """Cosine and sine of ``th + d`` from those of th (c, s), by the Taylor series of d's."""
    q = d * d
    cd = 1.0 - q * (0.5 - q * (1.0 / 24.0 - q * (1.0 / 720.0 - q * (1.0 / 40320.0))))
    sd = d * (1.0 - q * (1.0 / 6.0 - q * (1.0 / 120.0 - q * (1.0 / 5040.0 - q * (1.0 / 362880.0)))))
    return c * cd - s * sd, s * cd + c * sd


@_counted
def _stage_input(
    ahead: float, v0: Any, w0: Any, c0: Any, s0: Any, D2: Any, D3: Any, D4: Any,
    v: Any, w: Any, c: Any, s: Any, turn: Any,
) -> int:  # fmt: skip
    """The next stage's speeds ``v0 + ahead D`` and heading (cos, sin) turned by ``ahead D2``.

    Returns how many turns exceed 0.1 rad.
    """
    big = 0
    for i in range(v0.shape[0]):
        v[i] = v0[i] + ahead * D3[i]
        w[i] = w0[i] + ahead * D4[i]
        d = ahead * D2[i]
        c[i], s[i] = _turn(c0[i], s0[i], d)
        turn[i] = d
        big += 1 if abs(d) > 0.1 else 0
    return big


@_counted
def _exact_turns(th: Any, turn: Any, c: Any, s: Any) -> None:
    """Cosine and sine of ``th + turn``, directly, where the turn is over 0.1 rad."""
    for i in range(th.shape[0]):
        if abs(turn[i]) > 0.1:
            a = th[i] + turn[i]
            c[i], s[i] = math.cos(a), math.sin(a)


@_counted
def _finish(
    sixth: float, limited: bool, px: Any, py: Any, th: Any, v0: Any, w0: Any, c0: Any, s0: Any,
    A0: Any, A1: Any, A2: Any, A3: Any, A4: Any, VM: Any, WM: Any, turn: Any, L: Any,
) -> tuple[int, int, int]:  # fmt: skip
    """``s + dt/6 (k1 + 2 k2 + 2 k3 + k4)`` in place, v and w clipped after the step.

    The headings' cosine and sine are turned; returns (robots clipped, turns over 0.1 rad,
    robots whose new state or head state is not finite: :func:`_bad_heads`, counted
    here while the block is in cache).
    """
    hits = 0
    big = 0
    bad = 0
    for i in range(px.shape[0]):
        px[i] = px[i] + sixth * A0[i]
        py[i] = py[i] + sixth * A1[i]
        d = sixth * A2[i]
        th[i] = th[i] + d
        v = v0[i] + sixth * A3[i]
        w = w0[i] + sixth * A4[i]
        if limited:
            vm, wm = VM[i], WM[i]
            hits += 1 if abs(v) > vm or abs(w) > wm else 0
            v = _clip(v, vm)
            w = _clip(w, wm)
        v0[i] = v
        w0[i] = w
        c, s = _turn(c0[i], s0[i], d)
        c0[i], s0[i] = c, s
        turn[i] = d
        big += 1 if abs(d) > 0.1 else 0
        x, y, l = px[i], py[i], L[i]
        ok = (
            math.isfinite(th[i])
            and math.isfinite(x + l * c)
            and math.isfinite(v * c - l * w * s)
            and math.isfinite(y + l * s)
            and math.isfinite(v * s + l * w * c)
            and math.isfinite(x)
            and math.isfinite(y)
        )
        bad += 0 if ok else 1
    return hits, big, bad


@njit(cache=True)
def _unicycle_rhs(
    c: float, s: float, v: float, w: float, ux: float, uy: float, l: float, il: float, m: float, im: float,
    J: float, iJ: float, vmax: float, wmax: float, fmax: float, tmax: float,
) -> tuple[float, float, float, float, float, bool]:  # fmt: skip
    """One robot's stage of :func:`_rhs_limited`: (x', y', th', v', w', whether a limit acted)."""
    hit = abs(v) > vmax or abs(w) > wmax
    v = _clip(v, vmax)
    w = _clip(w, wmax)
    f = m * (ux * c + uy * s + l * w * w)
    tau = J * ((uy * c - ux * s - v * w) * il)
    hit = hit or abs(f) > fmax or abs(tau) > tmax
    return v * c, v * s, w, _clip(f, fmax) * im, _clip(tau, tmax) * iJ, hit


@njit(cache=True)
def _stage_trig(th: float, c: float, s: float, d: float) -> tuple[float, float]:
    """Cosine and sine of ``th + d``: :func:`_turn` for |d| <= 0.1, else directly."""
    if abs(d) <= 0.1:
        return _turn(c, s, d)
    return math.cos(th + d), math.sin(th + d)


@njit(cache=True, inline=_INLINE)
def _step_unicycle_few(st: Any, cs: Any, ub: Any, robot: Any, dt: float) -> bool:
    """:func:`_step_unicycle` one robot at a time, all four stages in registers.

    For small teams, where the blocks' calls would cost more than their work (same
    arithmetic).
    """
    hdt = 0.5 * dt
    sixth = dt / 6.0
    hit = False
    for i in range(st.shape[1]):
        l, m, J = robot[R_L, i], robot[R_M, i], robot[R_J, i]
        il, im, iJ = robot[R_IL, i], robot[R_IM, i], robot[R_IJ, i]
        vm, wm, fm, tm = robot[R_VMAX, i], robot[R_WMAX, i], robot[R_FMAX, i], robot[R_TMAX, i]
        ux, uy = ub[0, i], ub[1, i]
        th, v0, w0, c0, s0 = st[2, i], st[3, i], st[4, i], cs[0, i], cs[1, i]
        a0, a1, a2, a3, a4, h1 = _unicycle_rhs(c0, s0, v0, w0, ux, uy, l, il, m, im, J, iJ, vm, wm, fm, tm)
        c, s = _stage_trig(th, c0, s0, hdt * a2)
        b0, b1, b2, b3, b4, h2 = _unicycle_rhs(
            c, s, v0 + hdt * a3, w0 + hdt * a4, ux, uy, l, il, m, im, J, iJ, vm, wm, fm, tm
        )
        c, s = _stage_trig(th, c0, s0, hdt * b2)
        e0, e1, e2, e3, e4, h3 = _unicycle_rhs(
            c, s, v0 + hdt * b3, w0 + hdt * b4, ux, uy, l, il, m, im, J, iJ, vm, wm, fm, tm
        )
        c, s = _stage_trig(th, c0, s0, dt * e2)
        d0, d1, d2, d3, d4, h4 = _unicycle_rhs(
            c, s, v0 + dt * e3, w0 + dt * e4, ux, uy, l, il, m, im, J, iJ, vm, wm, fm, tm
        )
        st[0, i] = st[0, i] + sixth * (a0 + 2.0 * b0 + 2.0 * e0 + d0)
        st[1, i] = st[1, i] + sixth * (a1 + 2.0 * b1 + 2.0 * e1 + d1)
        d = sixth * (a2 + 2.0 * b2 + 2.0 * e2 + d2)
        st[2, i] = th + d
        v = v0 + sixth * (a3 + 2.0 * b3 + 2.0 * e3 + d3)
        w = w0 + sixth * (a4 + 2.0 * b4 + 2.0 * e4 + d4)
        hit = hit or h1 or h2 or h3 or h4 or abs(v) > vm or abs(w) > wm
        st[3, i] = _clip(v, vm)
        st[4, i] = _clip(w, wm)
        cs[0, i], cs[1, i] = _stage_trig(th, c0, s0, d)
    return hit


@_counted
def _step_unicycle(
    st: Any,
    cs: Any,
    ub: Any,
    robot: Any,
    dt: float,
    rk: Any,
    limited: bool,
    resync: bool,
    few: int,
    pv: Any,
    uniform: bool,
) -> tuple[bool, int]:
    """One RK4 step of every unicycle (st (5, M)) in place, as ``Unicycle.step``.

    The cosine and sine of the new headings go into cs (2, M) (recomputed from the headings
    when ``resync``); returns whether a limit acted and how many robots' state or head
    state is not finite.  rk (15, BLOCK): a stage's v, w, cos, sin
    (rows 0-3), its derivative (4-8), the sum ``k1 + 2 k2 + 2 k3 + k4`` (9-13) and the
    turns (14).
    """
    M = st.shape[1]
    if few > M:
        for a in range(5):
            for i in range(M):
                pv[a, i] = st[a, i]
        hit = _step_unicycle_few(st, cs, ub, robot, dt)
        if resync:
            _headings(st[2], cs)
        return hit, _bad_heads(st[0], st[1], st[2], st[3], st[4], cs[0], cs[1], robot[R_L])
    hdt = 0.5 * dt
    sixth = dt / 6.0
    hits = 0
    bad = 0
    for lo in range(0, M, BLOCK):
        hi = min(M, lo + BLOCK)
        px, py, th, v0, w0 = st[0, lo:hi], st[1, lo:hi], st[2, lo:hi], st[3, lo:hi], st[4, lo:hi]
        c0, s0, ux, uy = cs[0, lo:hi], cs[1, lo:hi], ub[0, lo:hi], ub[1, lo:hi]
        # identical robots: every block reads the first block's parameters (they stay in cache)
        p0, p1 = (0, hi - lo) if uniform else (lo, hi)
        L, Mm, Jj = robot[R_L, p0:p1], robot[R_M, p0:p1], robot[R_J, p0:p1]
        IL, IM, IJ = robot[R_IL, p0:p1], robot[R_IM, p0:p1], robot[R_IJ, p0:p1]
        VM, WM, FM, TM = robot[R_VMAX, p0:p1], robot[R_WMAX, p0:p1], robot[R_FMAX, p0:p1], robot[R_TMAX, p0:p1]
        n = hi - lo  # the work rows are the block's
        v, w, c, s = rk[0, :n], rk[1, :n], rk[2, :n], rk[3, :n]
        D0, D1, D2, D3, D4 = rk[4, :n], rk[5, :n], rk[6, :n], rk[7, :n], rk[8, :n]
        A0, A1, A2, A3, A4 = rk[9, :n], rk[10, :n], rk[11, :n], rk[12, :n], rk[13, :n]
        turn = rk[14, :n]
        for a in range(5):  # the state before the step, a block at a time (read while it is in cache)
            for i in range(lo, hi):
                pv[a, i] = st[a, i]
        # k1 from the state itself, straight into the sum
        if limited:
            hits += _rhs_limited(c0, s0, v0, w0, ux, uy, L, IL, Mm, IM, Jj, IJ, VM, WM, FM, TM, A0, A1, A2, A3, A4)
        else:
            _rhs_free(c0, s0, v0, w0, ux, uy, L, IL, Mm, IM, Jj, IJ, A0, A1, A2, A3, A4)
        if _stage_input(hdt, v0, w0, c0, s0, A2, A3, A4, v, w, c, s, turn) > 0:
            _exact_turns(th, turn, c, s)
        for stage in range(1, 4):  # k2, k3, k4 from the inputs s + ahead k
            if limited:
                hits += _rhs_limited(c, s, v, w, ux, uy, L, IL, Mm, IM, Jj, IJ, VM, WM, FM, TM, D0, D1, D2, D3, D4)
            else:
                _rhs_free(c, s, v, w, ux, uy, L, IL, Mm, IM, Jj, IJ, D0, D1, D2, D3, D4)
            if stage < 3:
                _accumulate(A0, A1, A2, A3, A4, D0, D1, D2, D3, D4)
                if _stage_input(dt if stage == 2 else hdt, v0, w0, c0, s0, D2, D3, D4, v, w, c, s, turn) > 0:
                    _exact_turns(th, turn, c, s)
            else:
                _last(A0, A1, A2, A3, A4, D0, D1, D2, D3, D4)
        clipped, big, nbad = _finish(sixth, limited, px, py, th, v0, w0, c0, s0, A0, A1, A2, A3, A4, VM, WM, turn, L)
        hits += clipped
        bad += nbad
        if big > 0:
            for i in range(hi - lo):
                if abs(turn[i]) > 0.1:
                    c0[i], s0[i] = math.cos(th[i]), math.sin(th[i])
    if resync:
        _headings(st[2], cs)
    return hits > 0, bad


@njit(cache=True, inline=_INLINE)
def _step_double_integrator(
    x0: Any, x1: Any, x2: Any, x3: Any, ux: Any, uy: Any, dt: float, p0: Any, p1: Any, p2: Any, p3: Any
) -> None:
    """One RK4 step of ``x' = A x + B u`` in place (the state's rows), as ``DoubleIntegrator.step``.

    The state before it goes into p0..p3.
    """
    hdt = 0.5 * dt
    sixth = dt / 6.0
    for i in range(x0.shape[0]):
        u0, u1 = ux[i], uy[i]
        s1, s3 = x1[i], x3[i]
        p0[i], p1[i], p2[i], p3[i] = x0[i], s1, x2[i], s3
        # k1 = (s1, ux, s3, uy); k2 = f(s + hdt k1) = k3; k4 = f(s + dt k3)
        b0, b2 = s1 + hdt * u0, s3 + hdt * u1
        d0, d2 = s1 + dt * u0, s3 + dt * u1
        x0[i] = x0[i] + sixth * (s1 + 2.0 * b0 + 2.0 * b0 + d0)
        x1[i] = s1 + sixth * (u0 + 2.0 * u0 + 2.0 * u0 + u0)
        x2[i] = x2[i] + sixth * (s3 + 2.0 * b2 + 2.0 * b2 + d2)
        x3[i] = s3 + sixth * (u1 + 2.0 * u1 + 2.0 * u1 + u1)


@_counted
def _bad_heads(px: Any, py: Any, th: Any, v: Any, w: Any, c: Any, s: Any, L: Any) -> int:
    """How many unicycles have a non-finite heading, centre or head state."""
    n = 0
    for i in range(px.shape[0]):
        l = L[i]
        ok = (
            math.isfinite(th[i])
            and math.isfinite(px[i] + l * c[i])
            and math.isfinite(v[i] * c[i] - l * w[i] * s[i])
            and math.isfinite(py[i] + l * s[i])
            and math.isfinite(v[i] * s[i] + l * w[i] * c[i])
            and math.isfinite(px[i])
            and math.isfinite(py[i])
        )
        n += 0 if ok else 1
    return n


@njit(cache=True, inline=_INLINE)
def _bad_rows(x0: Any, x1: Any, x2: Any, x3: Any) -> int:
    n = 0
    for i in range(x0.shape[0]):
        ok = math.isfinite(x0[i]) and math.isfinite(x1[i]) and math.isfinite(x2[i]) and math.isfinite(x3[i])
        n += 0 if ok else 1
    return n


@_counted
def _first_non_finite(st: Any, cs: Any, robot: Any, unicycle: bool) -> int:
    """The first robot whose sensed head state or centre is not finite, or -1.

    Counted first, found only then.  A unicycle's head state is non-finite with its
    heading.
    """
    if unicycle:
        if _bad_heads(st[0], st[1], st[2], st[3], st[4], cs[0], cs[1], robot[R_L]) == 0:
            return -1
        for i in range(st.shape[1]):
            one = slice(i, i + 1)
            if _bad_heads(st[0, one], st[1, one], st[2, one], st[3, one], st[4, one], cs[0, one], cs[1, one],
                          robot[R_L, one]) > 0:  # fmt: skip
                return i
        return -1
    if _bad_rows(st[0], st[1], st[2], st[3]) == 0:
        return -1
    for i in range(st.shape[1]):
        for a in range(4):
            if not math.isfinite(st[a, i]):
                return i
    return -1


@_counted
def _initial_min(x: Any, y: Any, cx: Any, cy: Any, bk: Any, order: Any, start: Any, no_ptr: Any, no_idx: Any) -> float:
    """The smallest distance between any two of the points (x, y), exactly; inf for fewer than 2, NaN for inf or NaN.

    no_ptr, no_idx: one-element int64 and int32 arrays, the pair list it does not
    keep.
    """
    M = x.shape[0]
    if M < 2:
        return math.inf
    for i in range(M):
        if not (math.isfinite(x[i]) and math.isfinite(y[i])):
            return math.nan  # (a doubling search on a NaN distance would never end)
    x0, x1, y0, y1 = x[0], x[0], y[0], y[0]
    for i in range(1, M):
        x0, x1 = min(x0, x[i]), max(x1, x[i])
        y0, y1 = min(y0, y[i]), max(y1, y[i])
    wx, wy = x1 - x0, y1 - y0
    span = max(wx, wy)
    if span == 0.0:
        return 0.0
    h = math.sqrt(wx * wy / M) if wx * wy > 0.0 else span / M
    while True:
        dmin, _, _ = _grid_pass(x, y, h, h, False, no_ptr, no_idx, cx, cy, bk, order, start)
        if dmin <= h or not h < span:  # cells of side >= span: every pair was looked at
            return dmin
        h = 2.0 * h


@_counted
def _moved(x: Any, y: Any, x0: Any, y0: Any, lim2: float) -> int:
    """How many of the points moved by at least sqrt(lim2) from (x0, y0)."""
    n = 0
    for i in range(x.shape[0]):
        dx = x[i] - x0[i]
        dy = y[i] - y0[i]
        n += 1 if dx * dx + dy * dy >= lim2 else 0
    return n


@_counted
def _closest(
    b: int,
    x: Any,
    y: Any,
    mind: Any,
    brute_max: int,
    skin: float,
    rpref: Any,
    nl_ref: Any,
    nl_ptr: Any,
    nl_idx: Any,
    nl_skin: Any,
    nl_valid: Any,
    nl_age: Any,
    cx: Any,
    cy: Any,
    bk: Any,
    order: Any,
    start: Any,
) -> None:
    """``mind[b] = min(mind[b], closest pair of the points (x, y))``, exactly, in O(M) on average.

    The pairs closer than r at the last rebuild are kept (r >= (1 + skin) times the
    smallest distance so far); while no robot has moved by half of r minus that
    distance, no other pair can come closer than it, so only the listed pairs are
    checked.  A rebuild (hashed grid) keeps the list within 8 M pairs: points at
    least d apart have at most 15 others within 1.5 d.  The smallest squared
    distance is kept, its root taken once (the root is monotonic).
    """
    D = mind[b]
    M = x.shape[0]
    if M < 2 or not D > 0.0:
        return  # nothing can be closer than 0
    if brute_max >= M:
        m2 = math.inf
        for i in range(M):
            for j in range(i + 1, M):
                dx = x[i] - x[j]
                dy = y[i] - y[j]
                m2 = min(m2, dx * dx + dy * dy)
        mind[b] = min(D, math.sqrt(m2))
        return
    ref = nl_ref[b]
    if nl_valid[b]:
        half = 0.5 * nl_skin[b] * (1.0 - 1e-9)
        if _moved(x, y, ref[0], ref[1], half * half) == 0:
            ptr = nl_ptr[b]
            idx = nl_idx[b]
            m2 = math.inf
            for i in range(M):
                xi, yi = x[i], y[i]
                for e in range(ptr[i], ptr[i + 1]):
                    j = idx[e]
                    dx = xi - x[j]
                    dy = yi - y[j]
                    m2 = min(m2, dx * dx + dy * dy)
            mind[b] = min(D, math.sqrt(m2))
            nl_age[b] += 1
            return
    # rebuild the list
    r = max((1.0 + skin) * D, rpref[b])
    while True:
        dmin, n, over = _grid_pass(x, y, r, r, True, nl_ptr[b], nl_idx[b], cx, cy, bk, order, start)
        Dn = min(D, dmin)
        if not over or r <= (1.0 + skin) * Dn:
            break
        r = max((1.0 + skin) * Dn, 0.5 * r)
    mind[b] = Dn
    nl_valid[b] = (not over) and Dn > 0.0
    nl_skin[b] = r - Dn
    for i in range(M):
        ref[0, i] = x[i]
        ref[1, i] = y[i]
    # the next radius: larger if the list lived briefly and is short, smaller if long
    if nl_age[b] < 8 and n < 3 * M:
        rpref[b] = 1.5 * r
    elif n > 6 * M:
        rpref[b] = r / 1.5
    else:
        rpref[b] = r
    nl_age[b] = 0


@_counted
def _filter_pass(
    f: Any,
    heads: Any,
    px: Any,
    py: Any,
    un: Any,
    fh: Any,
    cx: Any,
    cy: Any,
    bk: Any,
    order: Any,
    start: Any,
    rows: Any,
    ob_sensed: Any,
) -> None:
    """Every follower's safety filter (:func:`corral.safety_kernels.filter_row`) on the inputs un (M, 2).

    ``f`` is the filter record; heads (M, 4) the head states, (px, py) the
    centres.  The nominal inputs go into ``fh[0:2]`` and the flags (active,
    infeasible) into ``fh[2:4]``; the previous control step's infeasible flags
    are copied to ``fh[4]`` first (what the robots published with their
    states); ``un`` becomes the filtered inputs.  A robot's
    candidates are the robots in the 3 x 3 cells (of side ``range + 2`` max
    radius, a hashed grid rebuilt here) around its own, in ascending order (the
    reference's order); :func:`~corral.safety_kernels.filter_row` keeps those
    within range.  O(M + candidate pairs).
    """
    M = un.shape[0]
    rmax = 0.0
    for i in range(M):
        rmax = max(rmax, f.radius[i])
    h = f.params[P_RANGE] + 2.0 * rmax
    mask = bucket(px, py, h, cx, cy, bk, order, start)
    cand = rows.cand
    relaxed = fh[4]  # who was relaxed at the previous control step
    for i in range(M):
        relaxed[i] = fh[3, i]
    for i in range(M):
        n = 0
        for ddx in range(-1, 2):
            qx = cx[i] + ddx
            for ddy in range(-1, 2):
                qy = cy[i] + ddy
                q = _cell_hash(qx, qy, mask)
                for p in range(start[q], start[q + 1]):
                    j = order[p]
                    if j == i or cx[j] != qx or cy[j] != qy:
                        continue
                    k = n  # insertion: the candidates stay sorted
                    while k > 0 and cand[k - 1] > j:
                        cand[k] = cand[k - 1]
                        k -= 1
                    cand[k] = j
                    n += 1
        u0x, u0y = un[i, 0], un[i, 1]
        ux, uy, active, infeasible = filter_row(
            heads[i], px[i], py[i], f.radius[i], f.offset[i], f.a_max[i], f.v_max[i], u0x, u0y, f.params, heads, px, py,
            f.radius, f.offset, cand, n, f.ob_kind, f.ob_ptr, f.ob_xy, f.ob_r, ob_sensed, rows, relaxed,
        )  # fmt: skip
        fh[0, i], fh[1, i] = u0x, u0y
        fh[2, i] = 1.0 if active else 0.0
        fh[3, i] = 1.0 if infeasible else 0.0
        un[i, 0], un[i, 1] = ux, uy


@_counted
def _advance(k_stop: int, problem: Any, run: Any, logs: Any, scratch: Any) -> None:
    """Run every running copy from its step ``kk[b]`` up to (not including) ``k_stop``.

    The body of :func:`corral.sim.engine.run_loop`, copy by copy.  problem
    (:class:`~corral.sim.layout.ProblemRecord`), run (its
    :class:`~corral.sim.layout.StateRecord`), logs (:class:`~corral.sim.layout.LogRecord`)
    and scratch (:class:`~corral.sim.layout.ScratchRecord`): their fields are taken
    out once, here (a record is a struct: no cost in the loop).
    """
    ints, floats, robot, observer = problem.ints, problem.floats, problem.plant.robot, problem.observer
    steps, hold, every = ints[I_STEPS], ints[I_HOLD], ints[I_EVERY]
    unicycle = ints[I_UNICYCLE] != 0
    continuous = ints[I_CONTINUOUS] != 0
    monitor = ints[I_MONITOR] != 0
    brute_max = ints[I_BRUTE]
    limited = ints[I_LIMITED] != 0
    few = ints[I_FEW]
    uniform = ints[I_UNIFORM] != 0
    dt, c, mu, kappa = floats[F_DT], floats[F_C], floats[F_MU], floats[F_KAPPA]
    growth, min_error, skin, tol = floats[F_GROWTH], floats[F_MIN_ERROR], floats[F_SKIN], floats[F_TOL]
    tail, last = steps - steps // 10, steps - steps // 20  # the run's last tenth and twentieth (a limit cycle's)
    formation, target, legs, curves = observer.formation, observer.target, observer.legs, observer.curves
    nb_ptr, nb_idx, nb_w = observer.nb_ptr, observer.nb_idx, observer.nb_w
    tg_ptr, tg_idx, tg_w = observer.tg_ptr, observer.tg_idx, observer.tg_w
    K, btp = problem.law.K, problem.law.btp
    s_ptr, s_idx, s_w = problem.probe.s_ptr, problem.probe.s_idx, problem.probe.s_w
    state, prev, trig, u, shift, kk = run.state, run.prev, run.trig, run.u, run.shift, run.kk
    status, who, worst, sums, sat, thr, mind = run.status, run.who, run.worst, run.sums, run.sat, run.thr, run.mind
    rpref, nl_ref, nl_ptr, nl_idx = run.rpref, run.nl_ref, run.nl_ptr, run.nl_idx
    nl_skin, nl_valid, nl_age = run.nl_skin, run.nl_valid, run.nl_age
    settle, conv = run.settle, run.conv
    log_t, log_x, log_u, log_xi, log_ref = logs.t, logs.x, logs.u, logs.xi, logs.ref
    log_pose, count, log_un, log_fa, log_inf = logs.pose, logs.count, logs.un, logs.fa, logs.inf
    heads, h, gam, xE, z, xi = scratch.heads, scratch.h, scratch.gam, scratch.xE, scratch.z, scratch.xi
    un, rk = scratch.un, scratch.rk
    cx, cy, bk, order, start = scratch.cx, scratch.cy, scratch.bk, scratch.order, scratch.start
    filters, rows, ob_sensed = problem.filters, scratch.rows, scratch.ob_sensed
    filtered = filters.codes.shape[0] > 0
    fhold = run.fhold
    S, M = state.shape[1], state.shape[2]
    for b in range(state.shape[0]):
        if status[b] != RUNNING and status[b] != STOPPING:
            continue
        st, pv, cs, ub, sh, fh = state[b], prev[b], trig[b], u[b], shift[b], fhold[b]
        cx_row, cy_row = st[0], st[1] if unicycle else st[2]  # the robots' centres
        k = kk[b]
        kh, ke = k % hold, k % every  # k modulo hold and every, kept as k advances
        pending = RUNNING if status[b] == RUNNING else INTERRUPTED  # a stop whose last sample is still to be logged
        while k < k_stop:
            t = k * dt
            if pending == RUNNING:
                update = kh == 0 and k < steps
                log = ke == 0 or k == steps
            else:  # log the stopped copy's last sample: the state it stopped from, at step k
                update, log = False, True
            slot = -(-k // every) if log else 0
            if update or log:
                _observe(
                    t, st, cs, unicycle, robot, formation, target, legs, curves, sh, nb_ptr, nb_idx, nb_w,
                    tg_ptr, tg_idx, tg_w, heads, h, gam, xE, z, xi,
                )  # fmt: skip
                if pending == RUNNING:  # the convergence tracker: max_i |xi_i| and |xi_F|
                    m2, n2, nan = -1.0, 0.0, False  # the largest |xi_i|^2: one root (it is monotonic)
                    for i in range(M):
                        a2 = xi[i, 0] * xi[i, 0] + xi[i, 1] * xi[i, 1] + xi[i, 2] * xi[i, 2] + xi[i, 3] * xi[i, 3]
                        n2 += a2
                        if a2 > m2:
                            m2 = a2
                        elif a2 != a2:
                            nan = True
                    m = math.nan if nan else (math.sqrt(m2) if m2 >= 0.0 else -math.inf)
                    if m < tol:
                        if settle[b] < 0:
                            settle[b] = k
                        conv[b, C_PEAK] = max(conv[b, C_PEAK], m)
                    else:  # at or above the tolerance, or NaN
                        settle[b], conv[b, C_PEAK] = -1, -math.inf
                    if k >= tail:
                        conv[b, C_TAIL] = _nanmax(conv[b, C_TAIL], math.sqrt(n2))
                        if k >= last:
                            conv[b, C_LAST] = _nanmax(conv[b, C_LAST], math.sqrt(n2))
            bad_u = -1
            if update:  # the law, its filter, the input's variation, the held input, its first non-finite row
                for i in range(M):
                    control(i, xi, gam, K, btp, c, mu, kappa, continuous, un)
                if filtered:  # the filters' slot: between the law and the held input
                    _filter_pass(filters, heads, cx_row, cy_row, un, fh, cx, cy, bk, order, start, rows, ob_sensed)
                var = 0.0
                for i in range(M):
                    u0, u1 = un[i, 0], un[i, 1]
                    d0, d1 = u0 - ub[0, i], u1 - ub[1, i]
                    var += math.sqrt(d0 * d0 + d1 * d1)
                    ub[0, i], ub[1, i] = u0, u1
                    if bad_u < 0 and not (math.isfinite(u0) and math.isfinite(u1)):
                        bad_u = i
                if k > 0:
                    sums[b, 1] += var
            if log:
                _record(
                    b, slot, t, st, unicycle, heads, xE, ub, xi, h, s_ptr, s_idx, s_w,
                    log_t, log_x, log_u, log_xi, log_ref, log_pose, count,
                )  # fmt: skip
                if filtered:  # the filter's channels, held with the input
                    for i in range(M):
                        log_un[b, slot, i, 0], log_un[b, slot, i, 1] = fh[0, i], fh[1, i]
                        log_fa[b, slot, i], log_inf[b, slot, i] = fh[2, i], fh[3, i]
                if pending != RUNNING:
                    status[b] = pending
                    break
                if monitor:  # GrowthMonitor: |head - ref| against max(growth e_0, min_error)
                    bad, e_bad = -1, -math.inf
                    for i in range(M):
                        dx = log_x[b, slot, i, 0] - log_ref[b, slot, i, 0]
                        dy = log_x[b, slot, i, 2] - log_ref[b, slot, i, 2]
                        e = _norm(dx, dy)
                        if k == 0:
                            g = growth * e
                            thr[b, i] = g if g > min_error or math.isnan(g) else min_error
                        if e > thr[b, i] and e > e_bad:
                            bad, e_bad = i, e
                    if bad >= 0:
                        status[b], who[b], worst[b] = GROWN, bad, e_bad
                        break
            if bad_u >= 0:  # (found only at control steps)
                who[b] = bad_u
                if log:
                    status[b] = BAD_INPUT
                    break
                pending = BAD_INPUT  # logged with the state this input came from
                continue
            if k == steps:
                status[b] = COMPLETE
                break
            if unicycle:  # the steps keep the state before them in pv
                hit, nbad = _step_unicycle(st, cs, ub, robot, dt, rk, limited, (k + 1) % RESYNC == 0, few, pv, uniform)
                if hit:
                    sat[b] += 1
            else:
                _step_double_integrator(st[0], st[1], st[2], st[3], ub[0], ub[1], dt, pv[0], pv[1], pv[2], pv[3])
                nbad = _bad_rows(st[0], st[1], st[2], st[3])
            eff = 0.0
            for i in range(M):
                eff += ub[0, i] * ub[0, i] + ub[1, i] * ub[1, i]
            sums[b, 0] += eff * dt
            bad = _first_non_finite(st, cs, robot, unicycle) if nbad > 0 else -1
            if bad >= 0:
                who[b] = bad
                if log:
                    status[b] = BAD_STATE
                    break
                for a in range(S):  # logged: the last finite state, at step k
                    for i in range(M):
                        st[a, i] = pv[a, i]
                if unicycle:
                    _headings(st[2], cs)
                pending = BAD_STATE
                continue
            if brute_max >= M:  # every pair (as in _closest, inline: a call would cost more)
                m2 = math.inf
                for i in range(M if mind[b] > 0.0 else 0):
                    for j in range(i + 1, M):
                        dx = cx_row[i] - cx_row[j]
                        dy = cy_row[i] - cy_row[j]
                        m2 = min(m2, dx * dx + dy * dy)
                mind[b] = min(mind[b], math.sqrt(m2))
            else:
                _closest(
                    b, cx_row, cy_row, mind, brute_max, skin, rpref, nl_ref, nl_ptr, nl_idx, nl_skin, nl_valid,
                    nl_age, cx, cy, bk, order, start,
                )  # fmt: skip
            if problem.contacts.on:  # gaps and contact events (pv: the state before the step)
                track(
                    b, cx_row, cy_row, pv[0], pv[1] if unicycle else pv[2], False, brute_max, problem.contacts,
                    run.ct_gap, run.ct_events, run.ct_rpref, run.ct_ref, run.ct_ptr, run.ct_idx, run.ct_margin,
                    run.ct_valid, run.ct_age, run.ct_obd, run.ct_obref, cx, cy, bk, order, start,
                )  # fmt: skip
            k += 1
            kh = kh + 1 if kh + 1 < hold else 0
            ke = ke + 1 if ke + 1 < every else 0
        kk[b] = k


# ----------------------------------------------------------------------------- the driver


@dataclass(frozen=True)
class _Run:
    """Everything the kernel reads and writes for a batch: its four records."""

    problem: ProblemRecord
    state: StateRecord
    logs: LogRecord
    scratch: ScratchRecord


def _run_chunk(run: _Run, k_stop: int) -> None:
    """Advance every running copy to step ``k_stop`` (the tests replace this to interrupt a run)."""
    _advance(k_stop, run.problem, run.state, run.logs, run.scratch)


def initial_state(pk: Packed, pose0: Array) -> Array:
    """The packed plant's states at rest in the centre poses, a state entry a row.

    As the reference plants' ``initial_state``.

    Parameters
    ----------
    pk : Packed
        The packed problem (its plant).
    pose0 : (B, M, 3) array_like
        Centre poses (m, m, rad).

    Returns
    -------
    (B, 5, M) or (B, 4, M) ndarray
        Unicycle states ``[px, py, th, v, w]`` or head states ``[x, vx, y, vy]``.
    """
    pose0 = np.asarray(pose0, dtype=float)
    s = np.zeros((*pose0.shape[:-1], 5))
    s[..., :3] = pose0
    if not pk.unicycle:
        s = head_state(s, pk.robot[R_L])
    return np.ascontiguousarray(np.swapaxes(s, -1, -2))


#: The pair list :func:`_initial_min` does not keep.
_NO_LIST = (np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int32))


def grid_scratch(M: int) -> tuple[Any, Any, Any, Any, Any]:
    """The hashed grid's work arrays for M points (cell coordinates, buckets, order, starts)."""
    size = 1 << max(1, int(2 * M - 1).bit_length())  # buckets: a power of two >= 2 M
    cell = np.zeros(M, dtype=np.int64)
    return cell, cell.copy(), cell.copy(), cell.copy(), np.zeros(size + 1, dtype=np.int64)


def neighbour_lists(B: int, M: int, listed: bool) -> tuple[Any, ...]:
    """Per-copy neighbour-list state for B copies of M robots.

    Parameters
    ----------
    B, M : int
        Copies and robots.
    listed : bool
        Whether the closest pair is kept by a neighbour list; if not, the arrays
        are one-element placeholders (the pairs are all checked).

    Returns
    -------
    tuple of ndarray
        Radius, positions at the rebuild (B, 2, M), CSR pairs, skin, valid, age.
    """
    ml = M if listed else 1
    return (
        np.zeros(B),
        np.zeros((B, 2, ml)),
        np.zeros((B, ml + 1), dtype=np.int64),
        np.zeros((B, 8 * ml + 64 if listed else 1), dtype=np.int32),
        np.zeros(B),
        np.zeros(B, dtype=np.bool_),
        np.zeros(B, dtype=np.int64),
    )


def run_packed(
    pk: Packed,
    pose0: Array,
    progress: ProgressFn | None = None,
    target_offsets: Array | None = None,
    control: RunControl | None = None,
    contacts: ContactSpec | None = None,
) -> Copies:
    """Run the packed problem from the centre poses ``pose0``, at rest.

    Parameters
    ----------
    pk : Packed
        The packed problem (:func:`pack`).
    pose0 : (B, M, 3) array_like
        Centre poses of the B copies (m, m, rad).
    progress : callable, optional
        ``progress(k, steps)``; the same as ``RunControl(progress=...)``.
    target_offsets : (B, T, 2) ndarray, optional
        Shifts of each copy's target positions (m); None: the packed target
        source's offsets, if any, else no shift.
    control : RunControl, optional
        Polled before every chunk of steps (the first chunks are short, so a stop is
        seen within about ``CHUNK_SECONDS``): a stop ends every running copy as
        ``"interrupted"``; after every chunk, and once at the end, it is handed the
        samples logged since the last block.
    contacts : ContactSpec, optional
        The bodies and obstacles whose gaps and contact events are tracked at
        every plant step (:mod:`corral.sim.contacts`); None tracks none.

    Returns
    -------
    Copies
        The per-copy outcome, as :func:`~corral.sim.engine.run_loop` gives it.
    """
    ctl = as_control(control, progress)
    pose0 = np.asarray(pose0, dtype=float)
    B, M, T = pose0.shape[0], pk.M, pk.T
    if pose0.shape[1:] != (M, 3):
        raise ValueError(f"pose0 must be (B, {M}, 3), got {pose0.shape}")
    steps, every = pk.steps, pk.every
    state = initial_state(pk, pose0)
    trig = np.zeros((B, 2, M if pk.unicycle else 1))
    if pk.unicycle:
        trig[:, 0], trig[:, 1] = np.cos(state[:, 2]), np.sin(state[:, 2])
    offsets = pk.offsets if target_offsets is None else target_offsets
    shift = np.zeros((B, T, 2)) if offsets is None else np.array(offsets, dtype=np.float64, order="C")
    if shift.shape != (B, T, 2):
        raise ValueError(f"target_offsets must be (B, {T}, 2), got {shift.shape}")
    rec = Recorder(steps, every, B, ctl.log_dir)
    channels: dict[str, Array] = {
        "x": np.zeros((B, M + T, 4)),
        "u": np.zeros((B, M, 2)),
        "xi": np.zeros((B, M, 4)),
        "ref": np.zeros((B, M, 4)),
    }
    if pk.unicycle:
        channels["pose"] = np.zeros((B, M, 3))
    if pk.filtered:
        channels["u_nominal"] = np.zeros((B, M, 2))
        channels["filter_active"], channels["infeasible"] = np.zeros((B, M)), np.zeros((B, M))
    rec.declare(channels)
    ch = rec.channels  # (their pages are touched by the recorder, outside the clock)
    rec.count = np.zeros(B, dtype=np.int64)
    none2, none1 = np.zeros((1, 1, 1, 2)), np.zeros((1, 1, 1))
    logs = LogRecord(
        ch["t"],
        ch["x"],
        ch["u"],
        ch["xi"],
        ch["ref"],
        ch["pose"] if pk.unicycle else np.zeros((1, 1, 1, 3)),
        rec.count,
        ch["u_nominal"] if pk.filtered else none2,
        ch["filter_active"] if pk.filtered else none1,
        ch["infeasible"] if pk.filtered else none1,
    )
    grid = grid_scratch(M)
    scratch = ScratchRecord(
        heads=np.zeros((M, 4)),
        h=np.zeros((M, 4)),
        gam=np.zeros((M, 2)),
        xE=np.zeros((T, 4)),
        z=np.zeros((M, 4)),
        xi=np.zeros((M, 4)),
        un=np.zeros((M, 2)),  # the new inputs
        rk=np.zeros((15, min(M, BLOCK) if pk.unicycle else 1)),  # the RK4 work rows
        cx=grid[0],
        cy=grid[1],
        bk=grid[2],
        order=grid[3],
        start=grid[4],
        rows=work_rows(M + pk.K if pk.filtered else 1),
        ob_sensed=np.zeros(max(pk.K, 1), dtype=np.int64),
    )
    lists = neighbour_lists(B, M, pk.brute_max < M)
    mind = np.empty(B)
    for b in range(B):
        mind[b] = _initial_min(state[b, 0], state[b, 1 if pk.unicycle else 2], *grid, *_NO_LIST)
    problem = pk.problem._replace(contacts=record_of(contacts))
    ct = compiled_state(B, M, problem.contacts, pk.brute_max < M)
    tracked = start_compiled(problem.contacts, state[:, 0], state[:, 1 if pk.unicycle else 2], pk.brute_max, ct, grid)
    sv = StateRecord._make(  # (a list: the neighbour lists' length is not known to mypy)
        [
            state,
            state.copy(),
            trig,
            np.zeros((B, 2, M)),
            np.zeros((B, 5, M if pk.filtered else 1)),  # fhold
            shift,
            np.zeros(B, dtype=np.int64),
            np.zeros(B, dtype=np.int64),
            np.full(B, -1, dtype=np.int64),
            np.zeros(B),
            np.zeros((B, 2)),
            np.zeros(B, dtype=np.int64),
            np.zeros((B, M)),
            mind,
            *lists,
            np.full(B, -1, dtype=np.int64),  # settle
            np.full((B, 3), -math.inf),  # conv
            *ct,
        ]
    )
    run = _Run(problem, sv, logs, scratch)
    _advance(0, run.problem, run.state, run.logs, run.scratch)  # compiles, or loads the cache, outside the clock
    out = Copies(
        recorder=rec,
        status=["complete"] * B,
        error=[None] * B,
        steps=sv.kk,
        effort=sv.sums[:, 0],
        variation=sv.sums[:, 1],
        saturated=sv.sat,
        min_distance=mind,
        settle=sv.settle,
        conv=sv.conv,
        alive=np.ones(B, dtype=bool),
        contacts=tracked,
    )
    out.engine = "compiled"
    chunk = max(1, min(CHUNK_WORK // max(1, B * M), rec.block_steps()))
    k_next = 0
    flush = BlockFeed(ctl, rec)  # after every chunk, and once at the end

    stopped = False
    start = time.perf_counter()
    try:
        ctl.report(0, steps)
        while (sv.status == RUNNING).any():
            if ctl.should_stop():
                stopped = True
                break
            k_stop = min(steps + 1, k_next + chunk)
            t0 = time.perf_counter()
            _run_chunk(run, k_stop)
            took = time.perf_counter() - t0
            k_next = k_stop
            chunk = max(1, min(4 * chunk, int(chunk * CHUNK_SECONDS / max(took, 1e-6)), rec.block_steps()))
            if (sv.status == RUNNING).any():
                ctl.report(min(k_next, steps), steps)
            flush()
        if not stopped and (sv.status == COMPLETE).all():
            ctl.report(steps, steps)  # inside the try: an interrupt here still keeps every result
    except KeyboardInterrupt:  # Python's own Ctrl-C (no handler of corral's installed)
        stopped = True
    if stopped:  # the running copies log the state of the step they are at (as a run of that duration)
        running = np.flatnonzero(sv.status == RUNNING)
        sv.status[running] = STOPPING
        _advance(steps + 1, run.problem, run.state, run.logs, run.scratch)
        for b in map(int, running):
            out.status[b], out.error[b] = "interrupted", f"interrupted at t = {int(sv.kk[b]) * pk.dt:.6g} s"
    out.wall_time_s = time.perf_counter() - start
    flush()
    dt = pk.dt
    for b in range(B):
        code, k, i = int(sv.status[b]), int(sv.kk[b]), int(sv.who[b])
        if code in (BAD_INPUT, BAD_STATE, GROWN):
            out.alive[b] = False
            out.status[b] = "diverged"
        if code == BAD_INPUT:
            out.error[b] = str(SimulationError(k * dt, pk.names[i], "control input"))
        elif code == BAD_STATE:
            out.error[b] = str(SimulationError(k * dt + dt, pk.names[i], "state"))
        elif code == GROWN:
            out.error[b] = (
                f"the formation error of robot {pk.names[i]} grew to {float(sv.worst[b]):.3g} m at "
                f"t = {k * dt:.6g} s (over {pk.growth:g} x its initial error and {pk.min_error:g} m; "
                "see [divergence]); the run was stopped"
            )
    return out


def run_compiled(
    pb: Problem,
    pose0: Array,
    progress: ProgressFn | None = None,
    *,
    loop: Loop | None = None,
    law: str | None = None,
    control: RunControl | None = None,
) -> Copies:
    """The compiled :func:`~corral.sim.engine.run_loop` of ``pb``: the same per-copy outcome.

    Parameters
    ----------
    pb : Problem
        The assembled problem.
    pose0 : (B, M, 3) array_like
        Centre poses of the B copies (m, m, rad).
    progress : callable, optional
        ``progress(k, steps)``: the progress callback of ``control``.
    loop : Loop, optional
        The stages of :func:`~corral.sim.engine.build_loop`: they give the law,
        timing and per-copy target offsets; without it they are the scenario's.
    law : str, optional
        Overrides the scenario's law (without ``loop`` only).
    control : RunControl, optional
        Stops and watches the run (:func:`run_packed`).

    Returns
    -------
    Copies
        The per-copy outcome.

    Raises
    ------
    ValueError
        For a problem :func:`supports` refuses.
    """
    spec = loop.contacts if loop is not None else ContactSpec.for_problem(pb)
    return run_packed(pack(pb, loop, law), pose0, progress, None, control, spec)
