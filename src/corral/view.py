"""Per-robot views of a problem: the slice of the team one follower's own controller needs.

A :class:`RobotView` holds, for one follower and nothing more: its id and index,
its in-neighbours (the followers it listens to) with their weights ``w_ij``, the
targets it hears with their weights ``w_ik`` (only informed followers hear any),
its subgroup, its formation slot (so that ``h_i(t)``, ``h_i'(t)`` and
``gamma_i(t)`` are evaluated for it alone), the control law of the design (gains
``K`` and ``B'P``, ``c``, ``mu``, ``kappa`` and the law's name), the control
period, its body (head offset, mass, inertia, limits) and its row of the steady
state ``S`` (which combination of targets it tracks, eq. 19).

:class:`RobotController` is a follower's controller built from its view alone: it
publishes ``z_i = x_i - h_i(t)`` and computes ``xi_i`` (eq. 11) and ``u_i = c K
xi_i + gamma_i - mu f(xi_i)`` from its own head state, its neighbours' published
``z_j`` and the states of the targets it hears, through the same law code the
simulator runs (:func:`corral.law.robot_step`, or the row kernels of
:mod:`corral.law_kernels` that the compiled engine inlines): there is one
transcription of the law, not two.

**What a neighbour publishes.**  Each follower publishes its own ``z_j = x_j -
h_j(t)`` (:meth:`RobotController.publish`), computed from its own formation slot;
a controller takes its neighbours' ``z_j`` as they arrive, in the view's
neighbour order.  So a view carries no formation of its neighbours (nothing of
the team beyond its own row), and a distributed runtime exchanges ``z`` between
agents, as the paper's robots do.

:func:`team_csr` gives the team's rows at once as CSR arrays (follower-follower,
target-follower and the steady state ``S``), read from the same sparse blocks
the views are sliced from, so that an engine packing the whole team and an agent
holding one row see the same numbers; :func:`robot_views` builds every view in
one pass over those arrays, in time ``O(M + E)`` (never densifying).

Layer: just above :mod:`corral.problem` (it reads a :class:`~corral.problem.Problem`
and the maths below it; nothing of the simulator).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ._arrays import Array
from .errors import CorralError, ScenarioError
from .formation import Formation, sampled_reference
from .law import LAWS, ControlLaw, formation_state, robot_step
from .model import Robots
from .problem import Problem

IndexArray = NDArray[np.int64]

#: How many known follower ids an unknown-robot error lists before it abbreviates.
SHOWN_IDS = 12


class CSR(NamedTuple):
    """One block of the team's weights in compressed sparse row form.

    Row ``i`` (follower i, file order) holds the columns ``indices[indptr[i]:indptr[i + 1]]``
    (sorted ascending, no stored zeros) with the values ``weights[...]`` of the same
    range.  All three arrays are read-only.

    Attributes
    ----------
    indptr : (M + 1,) int64 ndarray
        Where each row starts in ``indices`` and ``weights``.
    indices : (nnz,) int64 ndarray
        Column indices (followers or targets, file order).
    weights : (nnz,) float64 ndarray
        The values (edge weights ``w_ij`` / ``w_ik``, or entries of ``S``).
    """

    indptr: IndexArray
    indices: IndexArray
    weights: Array

    def row(self, i: int) -> tuple[IndexArray, Array]:
        """The columns and values of row ``i``.

        Parameters
        ----------
        i : int
            The row (follower index).

        Returns
        -------
        indices : (n,) int64 ndarray
        weights : (n,) float64 ndarray
            Read-only views into the block's arrays.

        Examples
        --------
        >>> import numpy as np
        >>> m = CSR(np.array([0, 1, 1]), np.array([1]), np.array([0.5]))
        >>> m.row(0)
        (array([1]), array([0.5]))
        """
        a, b = int(self.indptr[i]), int(self.indptr[i + 1])
        return self.indices[a:b], self.weights[a:b]


def _csr_block(m: Any) -> CSR:
    """``m`` (a scipy sparse array) as read-only int64 / float64 CSR arrays.

    Sorted and without stored zeros, in a copy (``m`` itself is left alone).
    """
    c = m.tocsr(copy=True)
    c.eliminate_zeros()
    c.sort_indices()
    out = CSR(
        np.array(c.indptr, dtype=np.int64),
        np.array(c.indices, dtype=np.int64),
        np.array(c.data, dtype=np.float64),
    )
    for a in out:
        a.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class TeamCSR:
    """The team's rows as CSR arrays: what every follower hears, and what it tracks.

    Attributes
    ----------
    neighbours : CSR
        (M, M) follower-to-follower weights: row i holds ``w_ij`` for every follower
        j that i listens to (the follower block of the network's ``W``).
    targets : CSR
        (M, T) target-to-follower weights: row i holds ``w_ik`` for every target k
        that i hears (empty for an uninformed follower).
    reference : CSR
        (M, T) the steady state ``S`` (eq. 19): row i holds the weights of the
        targets follower i tracks.
    """

    neighbours: CSR
    targets: CSR
    reference: CSR

    @property
    def M(self) -> int:
        """The number of followers (rows)."""
        return len(self.neighbours.indptr) - 1


def _check_problem(fn: str, problem: object) -> None:
    """Refuse a ``problem`` argument that is not a :class:`~corral.problem.Problem`, naming it."""
    if not isinstance(problem, Problem):
        raise CorralError(f"{fn}: problem: must be a Problem (corral.assemble(scenario)), got {type(problem).__name__}")


def team_csr(problem: Problem) -> TeamCSR:
    """The team's CSR arrays, from the sparse blocks of the problem's network and steady state.

    These are the arrays :func:`robot_views` slices every view from, so an engine
    that packs them (the compiled engine's neighbour and target rows) holds exactly
    the rows the per-robot controllers hold.  Never densifies: ``O(M + E)``.

    Parameters
    ----------
    problem : Problem
        An assembled problem whose steady state exists.

    Returns
    -------
    TeamCSR
        ``neighbours`` (M, M), ``targets`` (M, T) and ``reference`` (M, T), each as
        read-only int64 ``indptr`` / ``indices`` and float64 ``weights``.

    Raises
    ------
    CorralError
        When the problem has no steady state (L1 is singular).

    Examples
    --------
    >>> import corral
    >>> from corral.view import team_csr
    >>> rows = team_csr(corral.assemble(corral.load("enclosing")))
    >>> rows.M, rows.neighbours.indptr.dtype
    (6, dtype('int64'))
    """
    _check_problem("team_csr", problem)
    if problem.steady is None:
        raise CorralError("view: no steady state (L1 is singular), so no follower has a row of S")
    net = problem.network
    return TeamCSR(
        neighbours=_csr_block(net.WF_csr),
        targets=_csr_block(net.WT_csr),
        reference=_csr_block(problem.steady.S_csr),
    )


@dataclass(frozen=True)
class FormationSlot:
    """One follower's row of its subgroup's formation: slot ``slot`` of ``formation``.

    Attributes
    ----------
    formation : Formation
        The subgroup's formation (a :class:`~corral.formation.Ring`,
        :class:`~corral.formation.Offsets`, a
        :class:`~corral.formation.CallableFormation`, ...), as the problem's
        :class:`~corral.formation.TeamFormation` holds it.
    slot : int
        The follower's row in it (its position among its subgroup's followers,
        file order).
    period : float or None
        The control period of the feed-forward exact for the zero-order hold
        (``[controller] feedforward = "sampled"``), None for the continuous one:
        :meth:`h` and :meth:`gamma` are then those of
        :func:`corral.formation.sampled_reference`, as the team's observer has them.

    Examples
    --------
    >>> from corral.formation import Ring
    >>> FormationSlot(Ring(4, 1.0), 1).h(0.0).round(12).tolist()
    [0.0, -0.0, 1.0, 0.0]
    """

    formation: Formation
    slot: int
    period: float | None = None

    def h(self, t: float) -> Array:
        """The formation vector ``h_i(t)`` the law tracks.

        With the sampled feed-forward a ring's velocity entries are those the held
        input realises at the samples.

        Parameters
        ----------
        t : float
            Time (s).

        Returns
        -------
        (4,) float64 ndarray
            ``[hx, hx', hy, hy']`` of this slot.
        """
        if self.period is None:
            return np.asarray(self.formation.h(t)[self.slot], dtype=float)
        return np.asarray(sampled_reference(self.formation, t, self.period)[0][self.slot], dtype=float)

    def hdot(self, t: float) -> Array:
        """Its time derivative ``h_i'(t)``.

        Parameters
        ----------
        t : float
            Time (s).

        Returns
        -------
        (4,) float64 ndarray
        """
        return np.asarray(self.formation.hdot(t)[self.slot], dtype=float)

    def gamma(self, t: float) -> Array:
        """The feed-forward held from ``t``.

        ``gamma_i(t) = B~ (h_i' - A h_i)``, the formation's own acceleration, or with
        a ``period`` the one exact for the zero-order hold.

        Parameters
        ----------
        t : float
            Time (s).

        Returns
        -------
        (2,) float64 ndarray
            Computed by :func:`corral.formation.sampled_reference`, as for the team.
        """
        return np.asarray(sampled_reference(self.formation, t, self.period)[1][self.slot], dtype=float)


@dataclass(frozen=True)
class Body:
    """One follower's physical parameters (SI units; a limit is ``inf`` when off).

    The fields are those of :class:`corral.model.Robots`, for one robot.

    Attributes
    ----------
    radius : float
        Body radius (m).
    head_offset : float
        Distance of the head point ahead of the centre, ``l`` (m).
    mass : float
        Mass (kg).
    inertia : float
        Moment of inertia about the centre (kg m^2).
    max_speed : float
        Largest forward speed (m/s).
    max_angular_speed : float
        Largest turn rate (rad/s).
    max_force : float
        Largest forward force (N).
    max_torque : float
        Largest torque (N m).
    """

    radius: float
    head_offset: float
    mass: float
    inertia: float
    max_speed: float
    max_angular_speed: float
    max_force: float
    max_torque: float


@dataclass(frozen=True, eq=False)
class RobotView:
    """Everything one follower's own controller needs, and nothing more.

    Indices are into the team's file order (``index`` and ``neighbour_index``
    into the followers, ``target_index`` and ``reference_index`` into the
    targets); the arrays are read-only and aligned with the id tuples beside them
    (sorted by index).  Views are compared by identity (they hold arrays).

    Attributes
    ----------
    id : str
        The follower's id.
    index : int
        Its row in the team (file order).
    subgroup : str
        Its subgroup's id.
    neighbours : tuple of str
        The followers it listens to (its in-neighbours).
    neighbour_index : (n_in,) int64 ndarray
        Their indices.
    neighbour_weights : (n_in,) float64 ndarray
        The weights ``w_ij`` (negative ones only from other subgroups, Assumption 3).
    targets : tuple of str
        The targets it hears (empty unless it is informed).
    target_index : (n_targets,) int64 ndarray
        Their indices.
    target_weights : (n_targets,) float64 ndarray
        The weights ``w_ik``.
    formation : FormationSlot
        Its formation row: ``h_i(t)``, ``h_i'(t)``, ``gamma_i(t)``.
    law : ControlLaw
        The design's law: ``K``, ``BtP`` = B'P, ``c``, ``mu``, ``kappa`` and
        ``law`` ("continuous" or "discontinuous").
    period : float
        The control period (s): the law is sampled every ``period`` and held in
        between (the scenario's ``dt * hold``, i.e. ``1 / control_rate``).
    body : Body
        Its physical parameters.
    reference_targets : tuple of str
        The targets in its row of the steady state ``S`` (what it tracks, eq. 19).
    reference_index : (n_ref,) int64 ndarray
        Their indices.
    reference_weights : (n_ref,) float64 ndarray
        Its row of ``S``: the follower tracks ``h_i + sum_k S_ik x_k``.
    """

    id: str
    index: int
    subgroup: str
    neighbours: tuple[str, ...]
    neighbour_index: IndexArray = field(repr=False)
    neighbour_weights: Array = field(repr=False)
    targets: tuple[str, ...]
    target_index: IndexArray = field(repr=False)
    target_weights: Array = field(repr=False)
    formation: FormationSlot = field(repr=False)
    law: ControlLaw = field(repr=False)
    period: float
    body: Body = field(repr=False)
    reference_targets: tuple[str, ...] = field(repr=False)
    reference_index: IndexArray = field(repr=False)
    reference_weights: Array = field(repr=False)

    @property
    def informed(self) -> bool:
        """Whether the follower hears at least one target."""
        return len(self.targets) > 0

    def reference(self, t: float, x_targets: Array) -> Array:
        """Its reference ``h_i(t) + sum_k S_ik x_k`` (eq. 19), as the team's logged ``ref``.

        ``h_i`` is :meth:`FormationSlot.h`: with the sampled feed-forward a ring's
        velocity entries are the sampled ones (``alpha h_i'``), as the law tracks them.

        Parameters
        ----------
        t : float
            Time (s).
        x_targets : (..., n_ref, 4) array_like
            The states of the targets in ``reference_targets``, in that order.

        Returns
        -------
        (..., 4) float64 ndarray
        """
        x = np.asarray(x_targets, dtype=float)
        return np.asarray(self.formation.h(t) + np.einsum("k,...kc->...c", self.reference_weights, x))


def _index_of(problem: Problem, robot_id: str) -> int:
    net = problem.network
    try:
        return net.followers.index(robot_id)
    except ValueError:
        pass
    known = ", ".join(net.followers[:SHOWN_IDS])
    if net.M > SHOWN_IDS:
        known += f", ... ({net.M} in all)"
    what = "a target, not a follower" if robot_id in net.targets else "no follower of this problem"
    raise CorralError(f"robot {robot_id!r}: {what}; the followers are {known}")


class _Team:
    """What every view is sliced from, read once.

    The CSR rows, each follower's formation part and slot, the law, the period and
    the bodies' columns.
    """

    def __init__(self, problem: Problem, law: str | None) -> None:
        _check_problem("robot_view", problem)
        if law is not None and law not in LAWS:
            raise ScenarioError(
                "robot_view", "law", f"unknown law {law!r}; must be None or one of {', '.join(map(repr, LAWS))}"
            )
        self.law = ControlLaw.from_design(problem.require(), law)
        net = problem.network
        self.problem = problem
        self.rows = team_csr(problem)
        sc = problem.scenario
        self.period = float(sc.dt * sc.hold)
        self.feedforward = problem.feedforward_period
        self.part = np.full(net.M, -1, dtype=np.int64)
        self.slot = np.zeros(net.M, dtype=np.int64)
        for p, (idx, _) in enumerate(problem.formation.parts):
            ix = np.asarray(idx, dtype=np.int64)
            self.part[ix] = p
            self.slot[ix] = np.arange(len(ix))
        if np.any(self.part < 0):
            raise CorralError(
                f"view: follower {net.followers[int(np.argmax(self.part < 0))]} is in no part of the team formation"
            )
        r = problem.robots
        cols = [np.asarray(getattr(r, k), dtype=float).tolist() for k in Robots.__dataclass_fields__]
        self.bodies = list(zip(*cols, strict=True))  # one tuple of floats per follower
        self._body: dict[tuple[float, ...], Body] = {}  # alike robots share one Body

    def body(self, i: int) -> Body:
        key = self.bodies[i]
        b = self._body.get(key)
        if b is None:
            b = self._body[key] = Body(*key)
        return b

    def view(self, i: int) -> RobotView:
        rows = self.rows
        ni, nw = rows.neighbours.row(i)
        ti, tw = rows.targets.row(i)
        ri, rw = rows.reference.row(i)
        return self._make(i, ni, nw, ti, tw, ri, rw)

    def _make(
        self,
        i: int,
        ni: IndexArray,
        nw: Array,
        ti: IndexArray,
        tw: Array,
        ri: IndexArray,
        rw: Array,
    ) -> RobotView:
        net = self.problem.network
        f = self.problem.formation.parts[int(self.part[i])][1]
        n_ids, t_ids = net.followers, net.targets
        return RobotView(
            id=net.followers[i],
            index=i,
            subgroup=net.follower_group[i],
            neighbours=tuple(n_ids[j] for j in ni.tolist()),
            neighbour_index=ni,
            neighbour_weights=nw,
            targets=tuple(t_ids[k] for k in ti.tolist()),
            target_index=ti,
            target_weights=tw,
            formation=FormationSlot(f, int(self.slot[i]), self.feedforward),
            law=self.law,
            period=self.period,
            body=self.body(i),
            reference_targets=tuple(t_ids[k] for k in ri.tolist()),
            reference_index=ri,
            reference_weights=rw,
        )


def robot_view(problem: Problem, robot_id: str, law: str | None = None) -> RobotView:
    """One follower's view of the problem.

    Each call reads the team's arrays afresh (``O(M + E)``); for many followers
    use :func:`robot_views`, which reads them once.

    Parameters
    ----------
    problem : Problem
        An assembled problem whose assumptions hold (it has a design).
    robot_id : str
        The follower's id.
    law : str, optional
        "continuous" or "discontinuous", overriding the design's law (as
        :meth:`corral.law.ControlLaw.from_design` takes it).

    Returns
    -------
    RobotView

    Raises
    ------
    CorralError
        When ``robot_id`` is not a follower of the problem (the message names it
        and the known followers, on one line).
    AssumptionError
        The first failing assumption, when the problem has no design
        (:meth:`corral.problem.Problem.require`).
    ValueError
        For an unknown ``law`` or the continuous law without ``kappa > 0``.

    Examples
    --------
    >>> import corral
    >>> from corral.view import robot_view
    >>> v = robot_view(corral.assemble(corral.load("enclosing")), "R3")
    >>> v.neighbours, v.targets, v.subgroup
    (('R1', 'R2'), (), 'G1')
    """
    i = _index_of(problem, robot_id)
    return _Team(problem, law).view(i)


def robot_views(problem: Problem, law: str | None = None) -> tuple[RobotView, ...]:
    """Every follower's view, in file order, built in one pass over the team's CSR rows.

    Time and memory ``O(M + E)`` (followers and edges): the rows are sliced from
    :func:`team_csr`'s arrays, never densified, and no view scans another's edges.

    Parameters
    ----------
    problem : Problem
        An assembled problem whose assumptions hold (it has a design).
    law : str, optional
        Overrides the design's law, as for :func:`robot_view`.

    Returns
    -------
    tuple of RobotView
        ``views[i]`` is follower i's (``views[i].index == i``).

    Raises
    ------
    AssumptionError
        The first failing assumption, when the problem has no design.
    ValueError
        For an unknown ``law`` or the continuous law without ``kappa > 0``.

    Examples
    --------
    >>> import corral
    >>> from corral.view import robot_views
    >>> [v.id for v in robot_views(corral.assemble(corral.load("enclosing"))) if v.informed]
    ['R1', 'R4']
    """
    team = _Team(problem, law)
    net, rows = problem.network, team.rows
    n_ptr, n_idx, n_w = rows.neighbours
    t_ptr, t_idx, t_w = rows.targets
    r_ptr, r_idx, r_w = rows.reference
    n_cut, t_cut, r_cut = n_ptr.tolist(), t_ptr.tolist(), r_ptr.tolist()
    return tuple(
        team._make(
            i,
            n_idx[n_cut[i] : n_cut[i + 1]],
            n_w[n_cut[i] : n_cut[i + 1]],
            t_idx[t_cut[i] : t_cut[i + 1]],
            t_w[t_cut[i] : t_cut[i + 1]],
            r_idx[r_cut[i] : r_cut[i + 1]],
            r_w[r_cut[i] : r_cut[i + 1]],
        )
        for i in range(net.M)
    )


def _shaped(name: str, robot: str, a: Any, shape: tuple[int, ...]) -> Array:
    x = np.asarray(a, dtype=float)
    if x.size == 0 and x.ndim < len(shape) and 0 in shape:  # nothing heard: [] will do
        x = x.reshape(shape)
    if x.ndim < len(shape) or x.shape[x.ndim - len(shape) :] != shape:
        want = " x ".join(str(s) for s in shape)
        raise ValueError(f"robot {robot}: {name} must be (..., {want}), got shape {x.shape}")
    return x


@dataclass(frozen=True)
class RobotController:
    """One follower's controller, built from its view alone.

    It publishes ``z_i = x_i - h_i(t)`` for its out-neighbours
    (:meth:`publish`) and computes its input from what it hears (:meth:`control`):
    ``xi_i = sum_j w_ij (z_i - z_j) + sum_k w_ik (z_i - x_k)`` (eq. 11) and
    ``u_i = c K xi_i + gamma_i - mu f(xi_i)`` (eq. 8 / 21), through the law code
    the simulator runs: :func:`corral.law.robot_step` (the reference engine's
    :func:`~corral.law.local_error` and :class:`~corral.law.ControlLaw`), or with
    ``compiled=True`` the row kernels of :mod:`corral.law_kernels` that the
    compiled engine inlines.

    Parameters
    ----------
    view : RobotView
        The follower's view (:func:`robot_view`).
    compiled : bool, default False
        Use the numba row kernels (:func:`corral.law_kernels.robot_step`; plain
        ``(4,)`` states only, no batch axes) instead of the NumPy law.

    Examples
    --------
    >>> import numpy as np, corral
    >>> from corral.view import RobotController, robot_views
    >>> views = robot_views(corral.assemble(corral.load("enclosing")))
    >>> ctl = [RobotController(v) for v in views]
    >>> x = np.zeros((6, 4))
    >>> z = np.stack([c.publish(0.0, x[c.view.index]) for c in ctl])  # what each publishes
    >>> me = ctl[2]
    >>> me.control(0.0, x[2], z[me.view.neighbour_index], np.zeros((0, 4))).shape
    (2,)
    """

    view: RobotView
    compiled: bool = False
    _gains: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.compiled:
            from . import law_kernels  # numba: imported only when asked for

            object.__setattr__(self, "_gains", (law_kernels.robot_step, law_kernels.gains(self.view.law)))

    def publish(self, t: float, x_self: Array) -> Array:
        """What this follower sends its out-neighbours: ``z_i = x_i - h_i(t)``.

        Parameters
        ----------
        t : float
            Time (s).
        x_self : (..., 4) array_like
            Its own head-point state ``[hx, hx', hy, hy']``.

        Returns
        -------
        (..., 4) float64 ndarray

        Raises
        ------
        ValueError
            When ``x_self`` does not end in 4 entries.
        """
        x = _shaped("x_self", self.view.id, x_self, (4,))
        return formation_state(x, self.view.formation.h(t))

    def step(self, t: float, x_self: Array, z_neighbours: Array, x_targets: Array) -> tuple[Array, Array]:
        """The local error and the input: ``(xi_i, u_i)``.

        Parameters
        ----------
        t : float
            Time (s): where the formation row is evaluated.
        x_self : (..., 4) array_like
            Its own head-point state.
        z_neighbours : (..., n_in, 4) array_like
            The neighbours' published ``z_j = x_j - h_j`` (:meth:`publish`), in the
            order of ``view.neighbours``.
        x_targets : (..., n_targets, 4) array_like
            The states ``[x, vx, y, vy]`` of the targets it hears, in the order of
            ``view.targets``.

        Returns
        -------
        xi : (..., 4) float64 ndarray
            Its local error, eq. (11).
        u : (..., 2) float64 ndarray
            Its head-point acceleration command, eq. (8) / (21).

        Raises
        ------
        ValueError
            When an argument's trailing shape does not match the view (or, with
            ``compiled=True``, when it has batch axes).
        """
        v = self.view
        n, k = len(v.neighbours), len(v.targets)
        x = _shaped("x_self", v.id, x_self, (4,))
        zn = _shaped("z_neighbours", v.id, z_neighbours, (n, 4))
        xt = _shaped("x_targets", v.id, x_targets, (k, 4))
        h, gam = sampled_reference(v.formation.formation, t, v.formation.period)
        h, gam = h[v.formation.slot], gam[v.formation.slot]
        if not self.compiled:
            return robot_step(v.law, x, h, gam, zn, v.neighbour_weights, xt, v.target_weights)
        if x.ndim != 1 or zn.ndim != 2 or xt.ndim != 2:
            raise ValueError(f"robot {v.id}: the compiled controller takes one state (4,), not a batch")
        kernel, g = self._gains
        c = np.ascontiguousarray
        xi, u = kernel(
            c(x),
            c(h, dtype=float),
            c(gam, dtype=float),
            c(zn),
            c(v.neighbour_weights),
            c(xt),
            c(v.target_weights),
            g.K,
            g.btp,
            g.c,
            g.mu,
            g.kappa,
            g.continuous,
        )
        return np.asarray(xi), np.asarray(u)

    def control(self, t: float, x_self: Array, z_neighbours: Array, x_targets: Array) -> Array:
        """The input ``u_i = c K xi_i + gamma_i - mu f(xi_i)``.

        Parameters
        ----------
        t : float
            Time (s).
        x_self : (..., 4) array_like
            Its own head-point state.
        z_neighbours : (..., n_in, 4) array_like
            The neighbours' published ``z_j``, in the order of ``view.neighbours``.
        x_targets : (..., n_targets, 4) array_like
            The heard targets' states, in the order of ``view.targets``.

        Returns
        -------
        (..., 2) float64 ndarray

        Raises
        ------
        ValueError
            As :meth:`step`.
        """
        return self.step(t, x_self, z_neighbours, x_targets)[1]
