"""The stages of the closed loop and the values that pass between them.

One step of every engine (this reference loop, and any compiled or batched
one) is, in order::

    sense -> observe -> control -> filters -> actuate -> step the plant -> record

* a :class:`Plant` (or a rigid-body world) holds its state as an opaque value
  and reports what can be measured as a :class:`Sensed`;
* a :class:`TargetSource` gives the target states (closed form, or from the
  world, or paused by a hold-back rule: it has state of its own);
* an :class:`Observer` turns both into the :class:`Observation` every later
  stage sees (for GCC: the formation, its feed-forward and the local errors);
* a :class:`Controller` maps the observation to head-point accelerations;
* zero or more :class:`Filter` s correct them (e.g. a safety filter), each
  able to log channels of its own;
* an :class:`Actuator` is the robot's own low-level controller, turning a
  head acceleration into what drives the plant (force and torque for the
  unicycle); the plant calls it inside its integration, as a robot's inner
  loop runs much faster than the distributed law.

Arrays carry a leading batch axis ``B`` (copies of the run; ``B = 1`` for a
single run): ``heads`` is (B, M, 4), per-robot parameters such as ``radii``
are (M,).

Any stage may also declare how the compiled engine runs it (:class:`Compiled`):
``kernel()`` returns a :class:`~corral.sim.layout.KernelSpec` (a kernel of its
slot and the parameters it packs), or None.  A stage without one runs on the
reference engine only; :func:`corral.sim.compiled.supports` names it.  A stage
that holds fewer copies than any batch may declare ``max_batch`` (an int: the
rigid-body world's is 1); :func:`corral.sweep.batch_limit` reads it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from .._arrays import Array, Mask
from .layout import KernelSpec


@dataclass(frozen=True)
class Sensed:
    """What a plant reports about its state.

    Attributes
    ----------
    heads : (B, M, 4) ndarray
        Linear head-point states ``[x, vx, y, vy]``.
    centres : (B, M, 2) ndarray
        Robot centres (m).
    pose : (B, M, 3) ndarray or None
        ``[x, y, heading]`` of the centres, or None for a plant without headings.
    extra : mapping of str to ndarray
        World-specific arrays (e.g. ``"boxes"`` (B, nb, 3)), which observers and
        target sources may read.
    """

    heads: Array
    centres: Array
    pose: Array | None = None
    extra: Mapping[str, Array] = field(default_factory=dict)


@dataclass(frozen=True)
class Observation:
    """What a stage may see at time ``t``.

    Attributes
    ----------
    t : float
        Time (s).
    heads : (B, M, 4) ndarray
        Head-point states.
    targets : (B, T, 4) ndarray
        Target states.
    centres : (B, M, 2) ndarray
        Robot centres (m).
    radii : (M,) ndarray
        Robot radii (m).
    pose : (B, M, 3) ndarray or None
        Centre poses, or None for a plant without headings.
    h : (M, 4) ndarray
        Formation vector at t.
    gamma : (M, 2) ndarray
        Its feed-forward at t.
    xi : (B, M, 4) ndarray
        Local errors (eq. 11).
    extra : mapping of str to ndarray
        World-specific arrays (boxes, obstacles).
    held : mapping of str to ndarray
        The filters' channels from the previous control step, held with the
        input since (e.g. ``"infeasible"`` (B, M): which robots' safety QPs were
        relaxed, which each robot publishes with its state); empty at the first
        step and for the controller.
    """

    t: float
    heads: Array
    targets: Array
    centres: Array
    radii: Array
    pose: Array | None
    h: Array
    gamma: Array
    xi: Array
    extra: Mapping[str, Array] = field(default_factory=dict)
    held: Mapping[str, Array] = field(default_factory=dict)


class Plant(Protocol):
    """Dynamics that never change while they run; the engine keeps the state."""

    @property
    def name(self) -> str:
        """The dynamics' name (the result's ``dynamics``)."""
        ...

    def initial_state(self, pose0: Array) -> Any:
        """The state at rest in the poses ``pose0`` (B, M, 3) of the robot centres."""
        ...

    def sense(self, state: Any) -> Sensed:
        """What can be measured of ``state``."""
        ...

    def step(self, state: Any, u: Array, dt: float, actuator: Actuator) -> tuple[Any, Mask]:
        """Advance by dt under head accelerations u held over the step, through ``actuator``.

        Parameters
        ----------
        state : object
            The plant's state (from :meth:`initial_state` or a previous step).
        u : (B, M, 2) ndarray
            Head-point accelerations (m/s^2), held over the step.
        dt : float
            The step (s).
        actuator : Actuator
            Turns ``u`` into what drives the plant, called inside the integration.

        Returns
        -------
        tuple
            The new state and (B,) whether a limit acted.
        """
        ...


class Actuator(Protocol):
    """A robot's low-level controller: head acceleration to plant input."""

    def __call__(self, state: Array, u: Array) -> tuple[Array, Mask]:
        """Plant input from the plant's state rows and u (B, M, 2); and (B,) whether a limit acted."""
        ...


class TargetSource(Protocol):
    """Target states over a run; may keep state (e.g. a paused virtual clock)."""

    def initial(self, batch: int) -> Any:
        """The source's state for ``batch`` copies."""
        ...

    def states(self, ts: Any, t: float, sensed: Sensed) -> Array:
        """(B, T, 4) target states ``[x, vx, y, vy]`` at time t.

        Parameters
        ----------
        ts : object
            The source's state (:meth:`initial`, then :meth:`advance`).
        t : float
            Time (s).
        sensed : Sensed
            What the plant reports now (a hold-back rule may read it).
        """
        ...

    def advance(self, ts: Any, obs: Observation, dt: float) -> Any:
        """The source's state after a step of dt.

        Parameters
        ----------
        ts : object
            The source's state before the step.
        obs : Observation
            The latest observation.
        dt : float
            The step (s).
        """
        ...


class Observer(Protocol):
    """Turns what is sensed and the target states into the :class:`Observation`."""

    def __call__(self, t: float, sensed: Sensed, targets: Array) -> Observation:
        """The observation at time t."""
        ...


class Controller(Protocol):
    """Maps an observation to head-point accelerations (B, M, 2)."""

    def __call__(self, obs: Observation) -> Array:
        """(B, M, 2) head-point accelerations."""
        ...


class Monitor(Protocol):
    """Watches the logged values of a run for divergence that is not a non-finite number.

    E.g. a formation error that keeps growing.  Its state (e.g. the initial errors)
    is kept by the engine.
    """

    def initial(self, values: Mapping[str, Array]) -> Any:
        """The monitor's state from the first logged values."""
        ...

    def check(self, state: Any, t: float, values: Mapping[str, Array]) -> tuple[Mask, list[str]]:
        """(B, M) which robots diverged, and per copy a one-line reason naming the first of them.

        Parameters
        ----------
        state : object
            The monitor's state (:meth:`initial`).
        t : float
            Time of the logged values (s).
        values : mapping of str to ndarray
            The channels logged at t, each (B, ...).

        Returns
        -------
        tuple
            (B, M) bool array and a list of B reasons (empty where none diverged).
        """
        ...


class Filter(Protocol):
    """Corrects the inputs before the plant; returns them and channels to log.

    The channels are e.g. ``{"u_nominal": u}``, each (B, ...).
    """

    def __call__(self, obs: Observation, u: Array) -> tuple[Array, Mapping[str, Array]]:
        """The corrected inputs (B, M, 2) and the channels to log."""
        ...


class Compiled(Protocol):
    """A stage with a compiled form: what :mod:`corral.sim.compiled` runs it by."""

    def kernel(self) -> KernelSpec | None:
        """The kernel of the stage's slot and its packed parameters, or None.

        None means no compiled form; :meth:`KernelSpec.refused` carries a reason.
        """
        ...
