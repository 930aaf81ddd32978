"""The architecture as data: the one list of corral's layers, lowest first.

A module may import only modules of strictly lower layers, or of its own unit
(a top-level module or subpackage).  Inside a subpackage listed in
:data:`PACKAGES` the same holds between its modules, its ``__init__`` above
them all.  :data:`MATHS` imports none of :data:`FORBIDDEN_FOR_MATHS`, and no
module takes part in an import cycle.

``tests/test_architecture.py`` reads every import of the source (lazy ones
and ``importlib.import_module("corral...")`` too; those under ``if
TYPE_CHECKING:`` count between units but not inside a subpackage nor for
cycles) and enforces this list; it also checks that the package docstring
and the README's architecture section show it as :func:`render` does.  A new
module is one entry here, and the failing test prints the text to paste.
This module imports nothing.
"""

from __future__ import annotations

#: A layer: the names in it, and what they are (one line).
Layer = tuple[tuple[str, ...], str]

#: The top-level units, lowest first.
LAYERS: tuple[Layer, ...] = (
    (("_layers", "_kernel_cache"), "this list; numba's cache for corral's kernels (import no corral module)"),
    (("_arrays", "errors"), "array conventions, typed errors"),
    (
        ("io", "scenario", "model", "obstacles"),
        "atomic files; typed scenario data (imports no maths); robot model; obstacle geometry",
    ),
    (("graph", "formation", "targets"), "the network and its assumptions; formations; target motion"),
    (("design", "sampled"), "gains and bounds; envelopes of the sampled, held loop"),
    (("law", "law_kernels"), "the control law as pure functions; the same as numba row kernels"),
    (("safety",), "one robot's safety constraints (CBF, APF) and its exact 2-D QP"),
    (("safety_kernels",), "the safety filter as numba row kernels"),
    (("references",), "what the robots must follow over the run; S's amplification; the held residual"),
    (("geometry_check",), "slots against bodies, boxes, obstacles and walls; cages too loose or too tight"),
    (("problem",), "a scenario assembled into maths"),
    (("view",), "one robot's slice of a problem"),
    (("cage", "avoidance_check"), "what a cage can push, hold-back and sigma; references through obstacles"),
    (("cautions",), "every warning about a problem, gathered once for check, run, sweep and a Result"),
    (("report", "sim"), "the check report; the closed-loop simulator"),
    (("records",), "run records: MCAP logs written from the log blocks as a run goes, and read back"),
    (("viz",), "pictures (matplotlib)"),
    (("runs",), "run folders: the registry of their files, save and load"),
    (("cluster",), "a dask.distributed cluster to run a sweep on: connect or start one, its failures"),
    (("sweep",), "sweeps: a grid of parameters times seeds, runs.csv"),
    (("runtime",), "the distributed runtime: agents, the world and launches over transports"),
    (("cli",), "the command line"),
)

#: Inside a subpackage: its modules, lowest first (its ``__init__`` is above them all).
PACKAGES: dict[str, tuple[Layer, ...]] = {
    "sim": (
        (
            ("layout", "control", "grid"),
            "what a stage's compiled form is, the kernels' records and indices; run control; the hashed grid",
        ),
        (("stages",), "the stages' protocols and the values between them"),
        (
            ("plants", "gcc", "record", "metrics", "series", "starts", "safety_filter"),
            "the built-in stages; logs; metrics",
        ),
        (("world", "result"), "the rigid-body world (pymunk); a run's Result and its summary"),
        (("caging", "avoidance"), "boxes in a world: its stages and delivery metrics; avoidance metrics"),
        (("contacts",), "gaps and contact events at every plant step: the reference tracker and its kernel"),
        (("loop",), "the wired stages of a problem (build_loop) and a run's per-copy outcome"),
        (("compiled",), "the numba loop"),
        (("engine",), "the reference loop; simulate and its batches"),
    ),
    "scenario": (
        (
            ("fields", "geometry", "spec", "topology"),
            "validation toolkit; plane geometry; the typed scenario; a subgroup's topology as edges",
        ),
        (("generate", "cages"), "[swarm] and cage formations expanded before validation"),
        (("sections",), "a reader and a writer per section"),
        (("overrides", "dump"), "--set; TOML out"),
        (("files",), "built-ins, paths and text"),
    ),
    "records": (
        (("msgdefs",), "the ROS 2 message definitions of the log's topics"),
        (("mcap",), "the MCAP log: its block sink, its writer from a Result, its reader"),
    ),
    "viz": (
        (("plotting", "sweep"), "a run's pictures; a sweep's picture"),
        (("html", "animate"), "the one-page HTML report of a run or a sweep; a run's animation (GIF, MP4)"),
        (("live",), "the live view of a running run (the animation's arena in a window)"),
    ),
    "runtime": (
        (("messages",), "what the processes send each other, and the check every receiver applies"),
        (("transport", "wire"), "the transport interface; the in-process bus; faults; the bytes on the wire (CDR)"),
        (("zenoh_transport", "dds_transport"), "the network transports: Zenoh; DDS with ROS 2's topics and types"),
        (("agent",), "one follower's controller as an agent: what it hears, computes and sends"),
        (("launch", "live"), "the world and the agents over a transport, recorded as a run: in lockstep; on the clock"),
        (("processes",), "one OS process per agent over Zenoh or DDS; corral agent and corral world"),
    ),
}

#: The mathematics is pure: matrices in, results out ...
MATHS = frozenset(
    {"model", "obstacles", "safety", "safety_kernels", "graph", "formation", "targets", "design", "law", "law_kernels"}
)
#: ... and imports none of these.
FORBIDDEN_FOR_MATHS = frozenset({"scenario", "io", "problem", "view", "sim", "viz", "runs", "sweep", "cli"})


def _block(layers: tuple[Layer, ...], indent: str = "") -> list[str]:
    width = max(len(", ".join(names)) for names, _ in layers) + 2
    return [f"{indent}{', '.join(names):<{width}}{what}".rstrip() for names, what in reversed(layers)]


def render(packages: bool = True) -> str:
    """Give the layers as text, highest first, a layer a line.

    Parameters
    ----------
    packages : bool
        Add the order inside each subpackage of :data:`PACKAGES` (the README
        shows it; the package docstring shows the layers without it).

    Returns
    -------
    str
        The lines, each ending in a newline.
    """
    lines = _block(LAYERS)
    if packages:
        for name, layers in PACKAGES.items():
            lines += ["", f"inside {name}/:", *_block(layers, "  ")]
    return "\n".join(lines) + "\n"
