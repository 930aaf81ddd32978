"""The compiled engine's data layout: what a stage declares and the records its loop reads.

A stage of the loop (:mod:`corral.sim.stages`) that the compiled engine can run
says so through ``stage.kernel()``, a :class:`KernelSpec`: which kernel of its
slot runs it (its ``code``) and the parameters that kernel reads, packed as
arrays and numbers.  A stage without a ``kernel`` method, or whose ``kernel()``
returns None, has no compiled form (the loop then runs on the reference engine,
:func:`corral.sim.compiled.supports` says why).  :mod:`corral.sim.compiled`
puts the specs of a loop's stages together into the records below, a fixed
slot for each kind of stage, and its ``@njit`` loop takes four of them::

    problem  (ProblemRecord: ints, floats, PlantRecord, ObserverRecord,
              LawRecord, FilterRecord, ProbeRecord)       read only, the same for every copy
    state    (StateRecord)                                 per copy, advanced in place
    logs     (LogRecord)                                   the recorder's buffers
    scratch  (ScratchRecord)                               work arrays of one step

They are NamedTuples of arrays, which numba passes into compiled code as plain
structs (no cost in the loop).  The problem's scalars (timing, which plant and
law, the monitor's thresholds) are two small arrays, ``ints`` and ``floats``,
read once by the loop: as record fields of their own they measured about 1%
slower on small teams.  This module imports no numba: the stages import it
whether or not the compiled engine is installed.

The index constants of the packed arrays (the scalars ``I_*`` / ``F_*``, robot
rows, formation and target columns) and the status codes of a copy are here
too, once.  numba compiles the constants into the kernels; the kernel cache
(:mod:`corral._kernel_cache`) keys every kernel on the values of the constants
it reads, so an edit here recompiles what uses it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse

from .._arrays import Array

# ----------------------------------------------------------------------------- what a stage declares

#: The slots of a loop, in the order of a step (the kinds of stage a kernel can be for).
SLOTS = ("plant", "actuator", "targets", "observer", "controller", "filter", "monitor", "probe")


@dataclass(frozen=True)
class KernelSpec:
    """How the compiled engine runs a stage: a kernel of a slot and its packed parameters.

    Parameters
    ----------
    slot : str
        The kind of stage (one of :data:`SLOTS`).
    code : str
        Which kernel of that slot runs it (e.g. ``"unicycle"`` for a plant).
    arrays : mapping of str to ndarray
        The parameters the kernel reads, by name (float64 or int64, contiguous).
    params : mapping of str to float
        Its scalar parameters, by name.
    why_not : str, optional
        Set (by :meth:`refused`) for a stage of a kind the engine knows whose
        particular content it cannot run (e.g. a formation given as a Python
        callable): the reason, and nothing else is filled in.
    """

    slot: str
    code: str
    arrays: Mapping[str, Any] = field(default_factory=dict)
    params: Mapping[str, float] = field(default_factory=dict)
    why_not: str | None = None

    @classmethod
    def refused(cls, slot: str, why: str) -> KernelSpec:
        """The spec of a stage that cannot be compiled, with the reason."""
        return cls(slot, "", why_not=why)


def f64(a: Any) -> Array:
    """A contiguous float64 copy of ``a``."""
    return np.array(a, dtype=np.float64, order="C")


def i64(a: Any) -> Any:
    """A contiguous int64 copy of ``a``."""
    return np.array(a, dtype=np.int64, order="C")


def csr(a: Any) -> tuple[Any, Array, Array]:
    """(indptr, indices, data) of a dense or sparse matrix, without explicit zeros.

    Indices are sorted: a row's entries in column order.

    Parameters
    ----------
    a : (n, m) ndarray or sparse array
        The matrix.

    Returns
    -------
    tuple of ndarray
        ``indptr`` (n + 1,) and ``indices`` int64, ``data`` float64.

    Examples
    --------
    >>> ptr, idx, w = csr([[0.0, 2.0], [3.0, 0.0]])
    >>> ptr.tolist(), idx.tolist(), w.tolist()
    ([0, 1, 2], [1, 0], [2.0, 3.0])
    """
    m = scipy.sparse.csr_array(a)
    m.eliminate_zeros()
    m.sort_indices()
    return i64(m.indptr), i64(m.indices), f64(m.data)


# ----------------------------------------------------------------------------- index constants

# status codes of a copy (kernel side)
RUNNING, COMPLETE, BAD_INPUT, BAD_STATE, GROWN = 0, 1, 2, 3, 4
# rows of the plant's ``robot`` (10, M): a parameter a row, then the inverses of the first three
R_L, R_M, R_J, R_VMAX, R_WMAX, R_FMAX, R_TMAX, R_IL, R_IM, R_IJ = range(10)
# columns of the observer's ``formation`` (M, 11): a ring's radius, rate, phase and its
# cosine and sine, or constant offsets; then a ring's velocity amplitude and feed-forward
# coefficients (corral.formation.ring_coefficients: continuous, or exact for the hold)
H_RING, H_R, H_W, H_PHASE, H_DX, H_DY, H_COS, H_SIN, H_VS, H_G1, H_G2 = range(11)
#: The number of columns of the observer's ``formation``.
H_COLUMNS = 11
# columns of the observer's ``target`` (T, 7): the kind of motion (a code of
# TARGET_KINDS, as corral.targets.CompiledMotion names it), (x, y, vx, vy), and its
# pieces: rows T_LO .. T_HI of ``legs`` (waypoints) or of ``curves`` (the others)
T_KIND, T_X, T_Y, T_VX, T_VY, T_LO, T_HI = range(7)
#: The codes of the target kinds (:data:`corral.targets.COMPILED_KINDS`) in column ``T_KIND``.
TARGET_KINDS = {"line": 0, "legs": 1, "sinusoid": 2, "spline": 3, "loop": 4}
K_LINE, K_LEGS, K_SINUSOID, K_SPLINE, K_LOOP = range(5)
# columns of ``legs`` (n, 9), as :class:`corral.targets.Waypoints` computes them
L_T0, L_X, L_Y, L_DX, L_DY, L_TACC, L_TCRUISE, L_VPEAK, L_ACCEL = range(9)
# columns of ``curves`` (n, 10): a sinusoid's one row (S_*), or a cubic piece's times
# and coefficients, highest power first, in s = t - t0 (P_*)
S_AX, S_WX, S_PX, S_AY, S_WY, S_PY = range(6)
P_T0, P_T1, P_X3, P_X2, P_X1, P_X0, P_Y3, P_Y2, P_Y1, P_Y0 = range(10)
#: The number of columns of ``curves``.
CURVE_COLUMNS = 10
# the problem's scalars: ``ints`` (steps, hold, log_every, unicycle?, continuous law?,
# growth monitor on?, brute-force pairs up to, a limit is finite?, teams stepped a
# robot at a time below, identical robots?) and ``floats`` (dt, c, mu, kappa, growth,
# min_error, the neighbour list's skin, the convergence tolerance)
I_STEPS, I_HOLD, I_EVERY, I_UNICYCLE, I_CONTINUOUS, I_MONITOR, I_BRUTE, I_LIMITED, I_FEW, I_UNIFORM = range(10)
F_DT, F_C, F_MU, F_KAPPA, F_GROWTH, F_MIN_ERROR, F_SKIN, F_TOL = range(8)
# columns of the convergence tracker's ``conv`` (B, 3): the largest max_i |xi_i| since
# it settled, the largest |xi_F| over the run's last tenth and over its last twentieth
# (-inf: none yet)
C_PEAK, C_TAIL, C_LAST = range(3)


# ----------------------------------------------------------------------------- the problem records


class PlantRecord(NamedTuple):
    """The plant slot (and its actuator).

    Which plant kernel runs is ``ints[I_UNICYCLE]``.

    Attributes
    ----------
    robot : (10, M) ndarray
        Robot parameters, a row ``R_*`` each.
    """

    robot: Array


class ObserverRecord(NamedTuple):
    """The observer slot: formation, target motions and graph.

    Attributes
    ----------
    formation : (M, 11) ndarray
        Formation rows, columns ``H_*``.
    target : (T, 7) ndarray
        Target motions, columns ``T_*``.
    legs : (n, 9) ndarray
        Waypoint legs, columns ``L_*``.
    curves : (n, 10) ndarray
        Sinusoids (``S_*``) and cubic pieces (``P_*``) of the other motions.
    nb_ptr, nb_idx, nb_w : ndarray
        Follower-follower weights in CSR form.
    tg_ptr, tg_idx, tg_w : ndarray
        Target-follower weights in CSR form.
    """

    formation: Array
    target: Array
    legs: Array
    curves: Array
    nb_ptr: Any
    nb_idx: Any
    nb_w: Array
    tg_ptr: Any
    tg_idx: Any
    tg_w: Array


class LawRecord(NamedTuple):
    """The controller slot: the gains of :func:`corral.law_kernels.control`.

    c, mu, kappa are ``floats[F_C]`` ..., the law ``ints[I_CONTINUOUS]``.

    Attributes
    ----------
    K, btp : (2, 4) ndarray
        The gains K and B'P.
    """

    K: Array
    btp: Array


class FilterRecord(NamedTuple):
    """The filters' slot, between the law and the plant: the safety filter's arrays.

    Without a filter, ``codes`` is empty and the other arrays are placeholders.

    Attributes
    ----------
    codes : (n,) ndarray of int64
        One kernel code a filter (``FILTER_SAFETY``); at most one.
    params : (N_PARAMS,) ndarray
        :func:`corral.safety_kernels.pack_settings` of its settings.
    radius, offset, a_max, v_max : (M,) ndarray
        Each follower's body radius, head offset (0 for the double integrator,
        whose centre is its head point), acceleration box and speed limit (inf
        for none).
    ob_kind, ob_ptr, ob_xy, ob_r : ndarray
        The obstacles (:class:`corral.safety_kernels.ObstacleArrays`).
    """

    codes: Any
    params: Array
    radius: Array
    offset: Array
    a_max: Array
    v_max: Array
    ob_kind: Any
    ob_ptr: Any
    ob_xy: Array
    ob_r: Array


#: The safety filter's code in ``FilterRecord.codes``.
FILTER_SAFETY = 1


class ProbeRecord(NamedTuple):
    """The probe slot: the steady state S (M, T) in CSR form, for the logged reference.

    Attributes
    ----------
    s_ptr, s_idx, s_w : ndarray
        S in CSR form, without its zeros.
    """

    s_ptr: Any
    s_idx: Any
    s_w: Array


class ContactRecord(NamedTuple):
    """The contact tracker's slot (:mod:`corral.sim.contacts`): robot bodies and obstacles.

    Attributes
    ----------
    on : int
        1 if the run tracks gaps and contacts at every plant step, else 0 (the
        other fields are then placeholders).
    radius : (M,) ndarray
        The followers' body radii (m).
    kind, ptr, xy, orad : ndarray
        The obstacles as :func:`corral.safety_kernels.pack_obstacles` packs them
        (kind (K,), ptr (K + 1,), xy (V, 2), radius (K,)).
    """

    on: int
    radius: Array
    kind: Any
    ptr: Any
    xy: Array
    orad: Array


#: The contact slot of a run that does not track contacts (the types of a tracked one).
NO_CONTACTS = ContactRecord(0, np.zeros(1), np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros((0, 2)), np.zeros(0))


class ProblemRecord(NamedTuple):
    """Everything the compiled loop reads and never writes, a slot a field.

    Attributes
    ----------
    ints : (10,) ndarray of int64
        Scalars by the ``I_*`` indices: timing, which plant and law, whether the
        monitor is on, the closest-pair search's parameters.
    floats : (7,) ndarray
        Scalars by the ``F_*`` indices: dt, the law's, the monitor's thresholds,
        the neighbour list's skin.
    plant, observer, law, filters, probe : record
        A record for each slot.
    contacts : ContactRecord
        The contact tracker's (default :data:`NO_CONTACTS`: off).
    """

    ints: Any
    floats: Array
    plant: PlantRecord
    observer: ObserverRecord
    law: LawRecord
    filters: FilterRecord
    probe: ProbeRecord
    contacts: ContactRecord = NO_CONTACTS


# ----------------------------------------------------------------------------- per-run records


class StateRecord(NamedTuple):
    """What the loop advances, per copy b (the first axis of every field).

    state / prev (B, S, M): the plant state by rows and the one before the last
    step; trig (B, 2, M): cosine and sine of the headings; u (B, 2, M): the held
    input; fhold (B, 5, M): the filter's nominal input and flags (active,
    infeasible) held with it, and the infeasible flags of the control step
    before (B, 5, 1 without a filter); shift (B, T, 2): target
    offsets; kk: the next step; status: ``RUNNING`` etc.; who / worst: the robot
    a stop names and its error; sums (B, 2): effort and input variation; sat:
    saturated steps; thr (B, M): the growth monitor's thresholds; mind: the
    closest distance so far; then the neighbour list of the closest-pair search
    (radius, positions at the rebuild, CSR pairs, skin, valid, age); then the
    convergence tracker: settle (B,), the first observed step from which max_i
    |xi_i| has stayed below the tolerance (-1 while it is at or above it at the
    last observation), and conv (B, 3) by the ``C_*`` columns; then the contact
    tracker (:mod:`corral.sim.contacts`, placeholders when it is off): ct_gap
    (B, 2) the smallest robot-robot and robot-obstacle gaps so far, ct_events
    (B,) the contact events, its neighbour list (radius preference, positions at
    the rebuild (B, 2, M), CSR pairs, margin, valid, age) and each robot's
    obstacle gap at its last evaluation (B, M) and position then (B, 2, M).
    """

    state: Array
    prev: Array
    trig: Array
    u: Array
    fhold: Array
    shift: Array
    kk: Any
    status: Any
    who: Any
    worst: Array
    sums: Array
    sat: Any
    thr: Array
    mind: Array
    rpref: Array
    nl_ref: Array
    nl_ptr: Any
    nl_idx: Any
    nl_skin: Array
    nl_valid: Any
    nl_age: Any
    settle: Any
    conv: Array
    ct_gap: Array
    ct_events: Any
    ct_rpref: Array
    ct_ref: Array
    ct_ptr: Any
    ct_idx: Any
    ct_margin: Array
    ct_valid: Any
    ct_age: Any
    ct_obd: Array
    ct_obref: Array


class LogRecord(NamedTuple):
    """The recorder's buffers the loop writes (copy-major, (B, n, ...)) and each copy's count.

    ``un``, ``fa`` and ``inf`` are the filter's channels ``u_nominal``,
    ``filter_active`` and ``infeasible`` (placeholders without a filter).
    """

    t: Array
    x: Array
    u: Array
    xi: Array
    ref: Array
    pose: Array
    count: Any
    un: Array
    fa: Array
    inf: Array


class ScratchRecord(NamedTuple):
    """Work arrays of one step.

    heads, h, gamma, x_E, z, xi, the new inputs, the unicycle's RK4 rows, the
    hashed grid of the closest-pair search (the safety filter's neighbour search
    uses it too, at control steps), and the safety filter's rows of one robot
    (:class:`corral.safety_kernels.WorkRows`, M + K rows) and sensed obstacles.
    """

    heads: Array
    h: Array
    gam: Array
    xE: Array
    z: Array
    xi: Array
    un: Array
    rk: Array
    cx: Any
    cy: Any
    bk: Any
    order: Any
    start: Any
    rows: Any
    ob_sensed: Any
