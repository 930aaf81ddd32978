"""The ``corral`` command: ``list``, ``check``, ``run`` and ``sweep``.

Exit codes (also in ``corral --help``): 0 success; 1 a run that diverged (what
was computed is written, marked partial); 2 a mistake in the input (bad
scenario or ``--set``, failed assumptions, bad arguments) or results that
cannot be written: one line on stderr and nothing written; 3 an internal error
(a bug): one line, ``CORRAL_TRACEBACK=1`` shows the traceback; 130 interrupted
by Ctrl-C (SIGINT) and 143 terminated by SIGTERM: a run writes what was
computed, marked partial.

Signals: :func:`main` installs corral's own SIGINT and SIGTERM handler first
thing; it raises nothing and walks no frame.  Before the simulation loop starts
(reading, assembling, checking, the time-estimate probe) nothing has been
computed that is worth keeping, so a signal ends the command with nothing
written: the ``corral`` executable exits at once (as before :func:`main` took
over); :func:`main` called with arguments (tests, scripts) stops at its next
safe point, the probe stopping through the run control.  Once the loop runs, a
signal asks it to stop (:meth:`corral.sim.control.RunControl.request_stop`,
polled by the engines), and the run returns what it computed; every later
signal, and any signal once the loop is over, is only recorded, so results are
always written whole.

stderr carries corral's own lines only (``corral: ...``, each one line):
library warnings are silenced.  A closed stdout (``corral list | head -1``) is
not a failure; a full one (``> /dev/full``) is said on stderr.
"""

from __future__ import annotations

# Only what is already loaded at interpreter start is imported here: the rest is
# imported where it is used, after the signal handlers below are in place.
import json
import math
import os
import re
import signal
import sys
import time
from typing import TYPE_CHECKING, Any

from . import __version__
from .errors import AssumptionError, CorralError, FeasibilityError, ScenarioError

if TYPE_CHECKING:
    import argparse
    from collections.abc import Sequence
    from pathlib import Path
    from types import FrameType

    from .problem import Problem
    from .scenario import Scenario
    from .sim.result import Result

EXIT_OK, EXIT_DIVERGED, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 3
EXIT_INTERRUPTED = 128 + signal.SIGINT  # 130
EXIT_TERMINATED = 128 + signal.SIGTERM  # 143


def _early_exit(signum: int, frame: object) -> None:
    """A signal before :func:`main` took over: nothing has been done, so say so and stop."""
    os.write(2, b"corral: error: interrupted\n" if signum == signal.SIGINT else b"corral: error: terminated\n")
    os._exit(128 + signum)


if __name__ == "__main__" or os.path.basename((getattr(sys, "argv", None) or [""])[0]) == "corral":  # not an import
    for _s in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(_s) != signal.SIG_IGN:
            signal.signal(_s, _early_exit)

#: Runs of at least this many steps (plant steps times a world's sub-steps) ...
PROBE_FROM_STEPS = 50_000
#: ... or this much work (those times the robots) are timed by a short probe first ...
PROBE_FROM_WORK = 10**7
#: ... of this many steps (fewer when a step is more work than this many robots',
#: down to one), and longer ones until one takes PROBE_SECONDS (s) ...
PROBE_STEPS = 400
PROBE_STEPS_ROBOTS = 6
PROBE_SECONDS = 0.05
#: ... and announced with their estimated time when it is over this (s).
LONG_RUN_S = 60.0
#: Seconds the check of one subgroup of 1000 followers takes (one core, measured:
#: the design's dense eigenvalues and Phi, which grow as n^3) ...
CHECK_S_AT_1000 = 2.0
#: ... and this for each follower (the sparse parts: 10^5 followers check in about 5 s) ...
CHECK_S_PER_FOLLOWER = 5e-5
#: Reading a [swarm]: seconds and bytes a generated follower (measured: 10^5 in 4.5 s, 0.43 GB) ...
READ_S_PER_FOLLOWER, READ_BYTES_PER_FOLLOWER = 4.5e-5, 4300
#: ... and a read or a check estimated over this (s) says so before it starts, with stage lines.
LONG_CHECK_S = 5.0
#: Longest line corral writes on stderr (characters).
MAX_LINE = 2000

SET_HELP = """\
--set KEY=VALUE (repeatable) changes one field of the scenario before it is checked:
  KEY    dotted (controller.mu); entries of [[targets]], [[subgroups]],
         [[followers]] and [[edges]] are addressed by id or by index
         (followers.R1.pose, edges.0.weight)
  VALUE  a TOML value: 20, 0.2, true, "text", [0, 0, 0], { shape = "none" };
         a bare word that is not one is taken as a string (dynamics=unicycle)
  examples:
    --set duration=20 --set controller.mu=0.2 --set controller.c=auto
    --set 'followers.R1.pose=[0,0,0]' --set edges.0.weight=2
  An error in a value names the argument, not the file:
    corral: error: --set duration=abc: duration: must be a number, got a string
"""

EXIT_HELP = """\
exit codes:
  0    success
  1    run: the run diverged; what was computed is written, marked partial;
       sweep: runs were lost on a dask cluster; the finished ones are written
  2    a mistake in the input (a bad scenario or --set, failed assumptions, bad
       arguments) or results that cannot be written: one line on stderr, and
       nothing is written
  3    an internal error (a bug in corral): one line on stderr
       (CORRAL_TRACEBACK=1 shows the traceback)
  130  interrupted by Ctrl-C (SIGINT)
  143  terminated by SIGTERM (timeout, a batch scheduler)
  On 130 and 143 a run writes what it computed, marked partial (a sweep: the
  runs that finished); a second signal never loses it.
"""

#: ``corral run --help``'s text; {files} is the run folder's files, from the
#: registry of writers (:func:`corral.runs.describe`), so a new file lists itself.
RUN_HELP = """\
writes into DIR (default runs/NAME):
{files}\
The files are written into a staging folder first and then moved in, so DIR
never mixes two runs; corral outputs of an earlier run that this run does not
replace are removed, other files in DIR are left alone.  DIR is checked before
simulating; the scenario file itself is never overwritten.  Runs estimated at
over a minute say so first; Ctrl-C (or SIGTERM) keeps what was computed.
"""


class _UsageError(CorralError):
    """Bad command-line arguments (argparse's complaint, as one line)."""


def _parser() -> argparse.ArgumentParser:
    import argparse
    from typing import NoReturn

    from .runs import describe
    from .scenario.spec import LAW_NAMES

    class _Parser(argparse.ArgumentParser):
        def error(self, message: str) -> NoReturn:
            raise _UsageError(f"{message} (see '{self.prog} --help')")

    fmt = argparse.RawDescriptionHelpFormatter
    p = _Parser(
        prog="corral",
        description="Group coordinated control of networked mobile robots: check a scenario's "
        "assumptions and design, simulate it, list the built-in scenarios.",
        epilog="examples:\n  corral list\n  corral check enclosing\n"
        "  corral run enclosing --out runs/enclosing --set duration=20\n\n" + EXIT_HELP,
        formatter_class=fmt,
    )
    p.add_argument("--version", action="version", version=f"corral {__version__}")
    sub = p.add_subparsers(
        dest="command",
        required=True,
        metavar="{list,show,new,check,run,sweep,launch,world,agent,animate,replay,report}",
    )
    sub.add_parser(
        "list",
        help="list the built-in scenarios",
        description="List the built-in scenarios.",
        epilog="corral show NAME prints one's file, with its comments; corral new FILE --from NAME copies it",
    )
    s = sub.add_parser(
        "show",
        help="print a built-in scenario's file, with its comments",
        description="Print a built-in scenario's file as it is written, with the comments that explain its values.",
        epilog="examples:\n  corral show transport\n  corral show transport --path",
        formatter_class=fmt,
    )
    s.add_argument("name", help="a built-in name (corral list)")
    s.add_argument("--path", action="store_true", help="print the file's path instead")
    n = sub.add_parser(
        "new",
        help="start a scenario file of your own from a built-in",
        description="Copy a built-in scenario's file, comments and all, to FILE to start from; its name "
        "becomes FILE's stem (so corral run FILE writes runs/STEM).",
        epilog="example:\n  corral new my-enclosing.toml --from enclosing && corral check my-enclosing.toml",
        formatter_class=fmt,
    )
    n.add_argument("file", help="the new scenario file (refused if it exists, unless --force)")
    n.add_argument(
        "--from", dest="source", default="enclosing", metavar="NAME", help="the built-in (default enclosing)"
    )
    n.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    c = sub.add_parser(
        "check",
        help="check a scenario's assumptions and show the design",
        description="Check a scenario's assumptions (exit 0 when they hold and a controller "
        "could be designed, 2 otherwise) and show the design.",
        epilog=SET_HELP + "\n" + EXIT_HELP,
        formatter_class=fmt,
    )
    c.add_argument("scenario", help="a scenario file or a built-in name (corral list)")
    c.add_argument("--json", action="store_true", help='print one JSON object (on an error: {"error": ...})')
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field (repeatable)")
    r = sub.add_parser(
        "run",
        help="simulate a scenario and write its results",
        description="Simulate a scenario and write its results.",
        epilog=RUN_HELP.format(files=describe()) + "\n" + SET_HELP + "\n" + EXIT_HELP,
        formatter_class=fmt,
    )
    r.add_argument("scenario", help="a scenario file or a built-in name (corral list)")
    r.add_argument("--out", metavar="DIR", default=None, help="output folder (default runs/NAME)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field (repeatable)")
    r.add_argument("--law", choices=LAW_NAMES, help="override controller.law")
    r.add_argument("--quiet", action="store_true", help="only warnings and errors (no progress, notes or summary)")
    r.add_argument(
        "--force",
        action="store_true",
        help="run a scenario that check refuses (no c both proven and sampled-stable); summary.json records it",
    )
    r.add_argument("--no-mcap", action="store_true", help="write no run.mcap (the run's MCAP log)")
    r.add_argument("--live", action="store_true", help="draw the arena in a window while it runs (needs a display)")
    w = sub.add_parser(
        "sweep",
        help="run a scenario over a grid of parameters and seeds",
        description="Run a scenario over a grid of --param values times the seeds 0..N-1 (batched, on all "
        "cores); write DIR/runs.csv (one row per run: run, seed, each swept key, every summary.json metric) "
        "and DIR/sweep.png.",
        epilog="examples:\n  corral sweep enclosing --param controller.mu=0:0.2:5 --seeds 20\n"
        "  corral sweep transport --seeds 8 --cluster local --workers 2\n\n" + SET_HELP + "\n" + EXIT_HELP,
        formatter_class=fmt,
    )
    w.add_argument("scenario", help="a scenario file or a built-in name (corral list)")
    w.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="KEY=START:STOP:COUNT|KEY=v1,v2,...",
        help="a swept key: COUNT values from START to STOP, or a list of values (repeatable: a grid)",
    )
    w.add_argument("--seeds", type=int, default=1, metavar="N", help="run every grid point with seeds 0..N-1")
    w.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field (repeatable)")
    w.add_argument("--out", metavar="DIR", default=None, help="output folder (default runs/NAME-sweep)")
    w.add_argument(
        "--workers", type=int, default=None, metavar="N", help="workers (default one per core; --cluster local: 2)"
    )
    w.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS|local",
        help="run on a dask.distributed cluster: its scheduler's address (tcp://host:8786), or local "
        "(a local cluster of --workers processes)",
    )
    w.add_argument(
        "--force",
        action="store_true",
        help="run grid points that check refuses (as corral run --force); their rows say forced",
    )
    w.add_argument("--quiet", action="store_true", help="only warnings and errors (no progress or summary)")
    a = sub.add_parser(
        "launch",
        help="run the world and every robot's agent over a transport, and write the run",
        description="Run the world (the plants of corral run) and one agent per follower, each computing its "
        "own input from the messages it hears, over a transport with the faults asked for; write the run "
        "folder of corral run, with the network's counts in summary.json.",
        epilog="example:\n  corral launch enclosing --transport inproc --loss 0.3 --delay 0.02\n\n"
        + SET_HELP
        + "\n"
        + EXIT_HELP,
        formatter_class=fmt,
    )
    a.add_argument("scenario", help="a scenario file or a built-in name (corral list)")
    a.add_argument(
        "--transport",
        choices=("inproc", "zenoh", "dds"),
        default="inproc",
        help="inproc: one process, simulated lockstep (deterministic)",
    )
    a.add_argument("--loss", default="0", metavar="P", help="drop each message with probability P (default 0)")
    a.add_argument("--delay", default="0", metavar="SECONDS", help="delay each message by SECONDS (default 0)")
    a.add_argument("--jitter", default="0", metavar="SECONDS", help="add an exponential delay of this mean")
    a.add_argument("--seed", type=int, default=0, metavar="N", help="seeds the faults and the tracker's noise")
    a.add_argument(
        "--zenoh-config", default=None, metavar="FILE", help="zenoh: a JSON5 session configuration (TLS, access)"
    )
    a.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field (repeatable)")
    a.add_argument("--out", metavar="DIR", default=None, help="output folder (default runs/NAME)")
    a.add_argument("--quiet", action="store_true", help="only warnings and errors (no progress, notes or summary)")
    a.add_argument("--no-mcap", action="store_true", help="write no run.mcap (the run's MCAP log)")
    for name, what in (
        ("world", "the world alone on the wall clock (the plants of corral run, publishing the tracked poses)"),
        ("agent", "one follower's controller on the wall clock"),
    ):
        g = sub.add_parser(name, help=what, description=what[0].upper() + what[1:] + ".", formatter_class=fmt)
        g.add_argument("scenario", help="a scenario file or a built-in name (corral list)")
        if name == "agent":
            g.add_argument("--robot", required=True, metavar="ID", help="the follower it controls")
        g.add_argument("--transport", choices=("zenoh", "dds"), default="zenoh", help="the middleware")
        g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="zenoh: listen here")
        g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="zenoh: connect there")
        g.add_argument("--domain", type=int, default=0, metavar="N", help="dds: the domain id")
        g.add_argument(
            "--zenoh-config", default=None, metavar="FILE", help="zenoh: a JSON5 session configuration (TLS, access)"
        )
        g.add_argument("--start", type=float, default=None, metavar="EPOCH", help="the run's start (time.time())")
        g.add_argument("--loss", default="0", metavar="P", help="drop each message it sends with probability P")
        g.add_argument("--delay", default="0", metavar="SECONDS", help="delay each message it sends")
        g.add_argument("--jitter", default="0", metavar="SECONDS", help="add an exponential delay of this mean")
        g.add_argument("--seed", type=int, default=0, metavar="N", help="seeds its faults")
        g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a field")
        g.add_argument("--quiet", action="store_true", help="only warnings and errors")
        if name == "agent":
            g.add_argument("--start-file", default=None, metavar="PATH", help="wait for the start epoch in PATH")
            g.add_argument("--ready-file", default=None, metavar="PATH", help="write PATH once subscribed")
            g.add_argument("--stats", default=None, metavar="PATH", help="write its counts (JSON) to PATH")
        else:
            g.add_argument("--out", metavar="DIR", default=None, help="output folder (default runs/NAME)")
    _report_parser(sub, fmt)
    _animation_parsers(sub, fmt)
    return p


def _report_parser(sub: Any, fmt: Any) -> None:
    """``corral report``'s subparser."""
    e = sub.add_parser(
        "report",
        help="write a run's or a sweep's one-page HTML report",
        description="Write DIR/report.html: one self-contained page (no network) of a run folder (its summary, "
        "the check report of its scenario, the resolved scenario, its pictures and a playback of the run) or of a "
        "sweep folder (its runs.csv as a sortable table, its picture).  Every text from the run is escaped and "
        "the page runs no script but its own.",
        epilog="examples:\n  corral report runs/enclosing\n  corral report runs/enclosing-sweep --out sweep.html\n\n"
        + EXIT_HELP,
        formatter_class=fmt,
    )
    e.add_argument("folder", metavar="DIR", help="a run folder (corral run) or a sweep folder (corral sweep)")
    e.add_argument("--out", metavar="FILE", default=None, help="where to write the page (default DIR/report.html)")


def _animation_parsers(sub: Any, fmt: Any) -> None:
    """``corral animate`` and ``corral replay``."""
    for name, what, source, default in (
        ("animate", "render a run folder's animation", "RUN_DIR", "RUN_DIR/animation.gif (.mp4 with --format mp4)"),
        ("replay", "render the animation of a run recorded in an MCAP file", "RUN.mcap", "RUN.gif next to it"),
    ):
        g = sub.add_parser(
            name,
            help=what,
            description=what[0].upper() + what[1:] + ": the robots as discs of their radius with a heading tick, "
            "short trails and head points, the targets, the formation references (+), boxes and obstacles, "
            "and the time.  GIF always; MP4 with the video extra (pip install 'corral[video]').",
            epilog=f"example:\n  corral {name} {'runs/enclosing' if name == 'animate' else 'run.mcap'} --fps 20 "
            "--speed 2\n\n" + EXIT_HELP,
            formatter_class=fmt,
        )
        g.add_argument("source", metavar=source, help="a run folder (corral run)" if name == "animate" else
                       "an MCAP file (corral run or corral launch)")  # fmt: skip
        g.add_argument("--format", choices=("gif", "mp4"), default=None, help="default: from --out, else gif")
        g.add_argument("--fps", default="20", metavar="N", help="frames per second (default 20)")
        g.add_argument("--speed", default="1", metavar="X", help="run seconds per second of animation (default 1)")
        g.add_argument(
            "--size", default=None, metavar="WxH", help="frame pixels (default 640 wide, the scene's aspect)"
        )
        g.add_argument("--out", default=None, metavar="FILE", help=f"the file (default {default})")
        g.add_argument("--quiet", action="store_true", help="only errors")


# ----------------------------------------------------------------------------- output


def _line(msg: str) -> str:
    """``msg`` as one terminal line, at most :data:`MAX_LINE` characters.

    Characters that are not printable (a newline, an ANSI escape) are escaped.
    """
    s = "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in msg)
    return s if len(s) <= MAX_LINE else s[: MAX_LINE - 3] + "..."


def _note(msg: str) -> None:
    try:
        print(f"corral: {_line(msg)}", file=sys.stderr, flush=True)
    except (OSError, ValueError):  # stderr closed: nothing more to say
        return
    except RuntimeError:  # from a signal handler that interrupted a print to stderr (re-entrant)
        return


def _err(msg: str) -> None:
    _note(f"error: {msg}")


def _warn(msg: str) -> None:
    _note(f"warning: {msg}")


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the flush at exit cannot fail again."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
    finally:
        os.close(devnull)


class _Stdout:
    """stdout that may be closed by the reader or fail.

    Closed by the reader (``| head``) is not a failure; a failure (``> /dev/full``)
    is said once, on stderr.
    """

    def __init__(self) -> None:
        self.closed = False
        self.error: OSError | None = None

    def say(self, text: str) -> None:
        if self.closed:
            return
        try:
            print(text, file=sys.stdout, flush=True)
        except OSError as e:
            self._failed(e)

    def flush(self) -> None:
        if self.closed:
            return
        try:
            sys.stdout.flush()
        except OSError as e:
            self._failed(e)
        except ValueError:  # already closed
            self.closed = True

    def _failed(self, e: OSError) -> None:
        self.closed = True
        if not isinstance(e, BrokenPipeError):
            self.error = e
        _silence_stdout()


# ----------------------------------------------------------------------------- signals


def _say_now(msg: str) -> None:
    """:func:`_note` just before ``os._exit``: straight to file descriptor 2."""
    try:
        os.write(2, f"corral: {_line(msg)}\n".encode(errors="backslashreplace"))
    except OSError:  # stderr closed: nothing more to say
        return


class _Interrupted(Exception):
    """A signal before the simulation loop started: the command ends, nothing written.

    Raised by :meth:`_Signals.check` at safe points (never from the handler).
    """


class _Signals:
    """corral's own SIGINT and SIGTERM handler (see the module docstring).

    It records every signal and raises nothing.  Its ``phase`` says what a signal
    does: ``"before"`` the loop, end the command with nothing written (at once in
    the executable, else at the next :meth:`check`); while the loop ``"runs"``,
    stop it through ``control``; ``"after"`` it, nothing (the results are being
    written whole; a signal while they are says so, once).
    """

    def __init__(self, exit_at_once: bool = False) -> None:
        self.received: list[int] = []
        self.phase = "before"
        #: Whether a signal before the loop ends the process at once (the executable).
        self.exit_at_once = exit_at_once
        #: Whether a signal came before the loop started (then nothing is kept).
        self.early = False
        #: The run control of the command's runs (the probe's and the loop's).
        self.control: Any = None
        #: Where the results are being written (said once if a signal arrives then).
        self.writing: str | None = None
        self.said_writing = False
        self.previous: dict[int, Any] = {}
        #: The command being run, once the arguments are parsed.
        self.command: str | None = None
        #: The output folder's lock (:func:`corral.runs.claim`), released when the command ends.
        self.claim: Any = None

    def install(self) -> None:
        import threading

        if threading.current_thread() is not threading.main_thread():
            return
        for s in (signal.SIGINT, signal.SIGTERM):
            old = signal.getsignal(s)
            if old == signal.SIG_IGN:  # nohup, a background job: keep ignoring it
                continue
            self.previous[s] = old
            signal.signal(s, self._handle)

    def restore(self) -> None:
        for s, old in self.previous.items():
            signal.signal(s, old if old is not None else signal.SIG_DFL)
        self.previous = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.received.append(signum)
        if self.phase != "after" and self.control is not None:
            self.control.request_stop()  # the loop, or the probe, stops at its next poll
        if self.phase == "before" and self.exit_at_once:
            _say_now(f"error: {self.stopped_line}")
            self.release()  # the folder it made goes too
            os._exit(self.code)
        if self.writing is not None and not self.said_writing:
            self.said_writing = True
            _note(f"writing the results into {self.writing}; they will be whole (then corral stops)")

    def release(self) -> None:
        """Release the output folder's lock, if the command holds one."""
        claim, self.claim = self.claim, None
        if claim is not None:
            claim.release()

    def check(self) -> None:
        """A safe point: raise :class:`_Interrupted` if a signal came before the loop started."""
        if self.received and (self.phase == "before" or self.early):
            raise _Interrupted

    def start(self) -> None:
        """The simulation loop starts: from now on a signal stops it, keeping what it computed."""
        self.early = bool(self.received)
        self.phase = "runs"

    def finish(self) -> None:
        """The loop is over: from now on a signal is only recorded."""
        self.phase = "after"

    @property
    def code(self) -> int:
        return 128 + (self.received[0] if self.received else signal.SIGINT)

    @property
    def what(self) -> str:
        first = self.received[0] if self.received else signal.SIGINT
        return "terminated (SIGTERM)" if first == signal.SIGTERM else "interrupted"

    @property
    def stopped_line(self) -> str:
        """What corral says when a signal ended the command before the loop."""
        return f"{self.what}; nothing was written" if self.command == "run" else self.what


# ----------------------------------------------------------------------------- commands


def _assemble(sc: Scenario) -> Problem:
    """Assemble, naming the file when the graph itself is malformed."""
    from .problem import assemble

    try:
        return assemble(sc)
    except AssumptionError as e:
        raise ScenarioError(sc.source, "edges", e.problem) from None
    except FeasibilityError as e:
        raise ScenarioError(sc.source, f"subgroups[{e.subgroup}].formation", str(e)) from None


def cmd_list(stdout: _Stdout, signals: _Signals) -> int:
    """``corral list``: every built-in scenario and its description, a line each; returns the exit code."""
    from .scenario import builtin_names, load

    for name in builtin_names():
        sc = load(name)
        signals.check()
        stdout.say(_line(f"{name:16s} {sc.description}"))
    return EXIT_OK


def cmd_show(args: argparse.Namespace, stdout: _Stdout) -> int:
    """``corral show NAME``: a built-in's file as written (or its path with ``--path``)."""
    from .scenario import builtin_path

    path = builtin_path(args.name)
    stdout.say(str(path) if args.path else path.read_text(encoding="utf-8").rstrip("\n"))
    return EXIT_OK


#: The ``name = "..."`` line of a built-in file (its first top-level key).
_NAME_LINE = re.compile(r'^name = "[^"]*"$', re.MULTILINE)


def cmd_new(args: argparse.Namespace, stdout: _Stdout) -> int:
    """``corral new FILE --from NAME``: the built-in's file copied to FILE, named after FILE's stem."""
    from pathlib import Path

    from . import io
    from .scenario import builtin_path, loads
    from .scenario.fields import NAME

    text = builtin_path(args.source).read_text(encoding="utf-8")
    out = Path(args.file)
    if out.suffix != ".toml":
        raise _UsageError(f"{out}: a scenario file's name ends in .toml")
    if out.is_dir():
        raise ScenarioError(str(out), "", "is a folder: give the new file's name")
    if out.exists() and not args.force:
        raise ScenarioError(str(out), "", "exists already (corral new --force overwrites it)")
    if not out.parent.is_dir():
        raise ScenarioError(str(out), "", f"its folder {out.parent} does not exist")
    stem, named = out.stem, ""
    if NAME.fullmatch(stem) and len(stem) <= 64:
        text, done = _NAME_LINE.subn(f'name = "{stem}"', text, count=1)
        named = f', name = "{stem}"' if done else ""
    loads(text, str(out))  # what is written loads (a test runs it for every built-in)
    try:
        io.write_text(out, text)
    except OSError as e:
        raise ScenarioError(str(out), "", f"cannot write: {e.strerror or e}") from None
    stdout.say(f"wrote {out} (the built-in {args.source}{named}); next: corral check {out}")
    return EXIT_OK


def cmd_check(args: argparse.Namespace, signals: _Signals, stdout: _Stdout) -> int:
    """``corral check``: the scenario's report (text, or JSON with ``--json``).

    Returns
    -------
    int
        0 if every check holds, else 2.
    """
    import json

    from .io import clean
    from .report import check_report, format_report
    from .scenario import load

    if (reading := _swarm_estimate(args.scenario, args.set)) is not None:
        _note(reading)
    sc = load(args.scenario, args.set)
    signals.check()
    slow = _check_estimate(sc)
    if slow is not None:
        _note(slow)
    start = time.perf_counter()
    pb = _assemble(sc)
    signals.check()
    from .sim.starts import validate

    validate(pb, [sc.seed])  # the start a run would draw
    if slow is not None:
        _note(f"check: the network and the design took {_duration(time.perf_counter() - start)}; now the report")
    rep = check_report(pb)
    signals.check()
    if args.json:
        stdout.say(json.dumps(clean(rep), indent=2))
    else:
        stdout.say("\n".join(_line(ln) for ln in format_report(rep).splitlines()))
    return EXIT_OK if rep["ok"] else EXIT_USAGE


def _swarm_estimate(name: str, overrides: Sequence[str]) -> str | None:
    """The line announcing a long read of a ``[swarm]`` (on stderr), None for a small one.

    A swarm's lists are generated and validated when the file is read, about
    :data:`READ_S_PER_FOLLOWER` s and :data:`READ_BYTES_PER_FOLLOWER` bytes a
    follower, before anything can announce the check.  Only a small file (a
    swarm's is a few lines) is looked at, its overrides applied to a copy; any
    error is left to the real read.
    """
    from .scenario import SUBGROUP_MAX, SwarmSpec, apply_overrides, read_raw, resolve
    from .scenario.generate import MAX_FOLLOWERS

    d = SwarmSpec()
    try:
        path = resolve(name)
        if path.stat().st_size > 1 << 16:
            return None
        raw = read_raw(path)
        apply_overrides(raw, overrides, str(name))
        swarm = raw.get("swarm")
        if not isinstance(swarm, dict):
            return None
        size = int(swarm.get("size", d.size))
        n = int(swarm.get("subgroups", d.subgroups)) * size
    except Exception:  # the real read says what is wrong
        return None
    if n * READ_S_PER_FOLLOWER <= LONG_CHECK_S or n > MAX_FOLLOWERS or size > SUBGROUP_MAX:  # else refused at once
        return None
    return (
        f"generating a swarm of {n} followers: about {_duration(n * READ_S_PER_FOLLOWER)} and "
        f"{n * READ_BYTES_PER_FOLLOWER / 1e9:.2g} GB to read before it is checked"
    )


def _check_estimate(sc: Scenario) -> str | None:
    """The line announcing a long check (on stderr), None for a quick one.

    The design's cost grows as the cube of the largest subgroup (its dense block's
    eigenvalues and Phi: about :data:`CHECK_S_AT_1000` s at 1000 followers on one
    core) plus :data:`CHECK_S_PER_FOLLOWER` a follower (the sparse network, the
    references, the report).  A check estimated over :data:`LONG_CHECK_S` is
    announced before it starts.
    """
    from collections import Counter

    sizes = Counter(f.subgroup for f in sc.followers)
    n, total = max(sizes.values(), default=0), len(sc.followers)
    est = CHECK_S_AT_1000 * (n / 1000) ** 3 + CHECK_S_PER_FOLLOWER * total
    if est <= LONG_CHECK_S:
        return None
    return (
        f"checking {total} followers, {n} in the largest subgroup: about {_duration(est)} with a core to itself, "
        "several times longer when other work shares the cores (the design's dense blocks grow as the cube of a "
        "subgroup's size; at most 4000 a subgroup)"
    )


class _Progress:
    """The run's progress callback: marks the loop's start, prints the start line, drives a bar.

    On the engine's first call it tells the signal handler that the loop starts (a
    signal from then on keeps what was computed) and prints the start line; it
    drives a tqdm bar when stderr is a terminal and the run lasts over a second.
    """

    def __init__(self, quiet: bool, banner: str, signals: _Signals) -> None:
        self.quiet, self.banner, self.signals = quiet, banner, signals
        self.bar: Any = None
        self.started = False

    def __call__(self, k: int, steps: int) -> None:
        if not self.started:
            self.started = True
            self.signals.start()
            if not self.quiet and not self.signals.early:
                _note(self.banner)
                if sys.stderr.isatty():
                    from tqdm import tqdm

                    delay = float(os.environ.get("CORRAL_PROGRESS_DELAY", "1.0"))  # tests set 0
                    self.bar = tqdm(total=steps, unit="step", delay=delay, file=sys.stderr, leave=False)
        if self.bar is not None:
            self.bar.update(k - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 2 * 3600:
        return f"{s / 60:.0f} min"
    if s < 2 * 86400:
        return f"{s / 3600:.0f} h"
    return f"{s / 86400:.0f} days"


def _count(n: int) -> str:
    """1e8, 2.5e7; small counts as they are."""
    if n < 10**6:
        return str(n)
    mantissa, exponent = f"{n:.1e}".split("e")
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"


def _substeps(sc: Scenario) -> int:
    """Rigid-body sub-steps of one plant step (1 without a ``[world]``)."""
    return 1 if sc.world is None else max(1, math.ceil(sc.dt / sc.world.substep - 1e-9))


def _estimate(pb: Problem, simulate: Any, control: Any = None) -> float | None:
    """Seconds the run of ``pb`` should take, timed by probes.

    A run is probed when its work (plant steps times a ``[world]``'s sub-steps, and
    that times the robots) reaches :data:`PROBE_FROM_STEPS` or :data:`PROBE_FROM_WORK`,
    whatever its step count.  The first probe is of :data:`PROBE_STEPS` steps, fewer
    when a step is more work than :data:`PROBE_STEPS_ROBOTS` robots' (down to one
    step, so that the first probe is bounded by its work, not its steps); each next
    one is four times longer, until one takes :data:`PROBE_SECONDS` (an engine's
    fixed costs then no longer dominate).  None for runs too small to need one, or
    when the probes say nothing.  The probes run under ``control``: a stop request
    ends them.
    """
    from dataclasses import replace

    sc = pb.scenario
    per_step = _substeps(sc)
    robots = max(1, len(sc.followers))
    if sc.steps * per_step < PROBE_FROM_STEPS and sc.steps * per_step * robots < PROBE_FROM_WORK:
        return None
    n, rate = max(1, sc.hold, min(PROBE_STEPS, math.ceil(PROBE_STEPS * PROBE_STEPS_ROBOTS / (per_step * robots)))), None
    while n < sc.steps // 4:
        try:
            res = simulate(replace(pb, scenario=replace(sc, duration=n * sc.dt)), control=control)
        except Exception:  # the estimate is a courtesy; the run itself will say what is wrong
            return None
        if res.steps < min(50, n) or res.wall_time_s <= 0:
            break
        rate = res.wall_time_s / res.steps
        if res.wall_time_s >= PROBE_SECONDS or res.status != "complete":
            break
        n *= 4
    return None if rate is None else float(rate * sc.steps)


def cmd_run(args: argparse.Namespace, signals: _Signals, stdout: _Stdout, simulate: Any = None) -> int:
    """``corral run``: simulate a scenario and write its run folder; returns the exit code.

    The exit codes are the module docstring's: 0 complete, 1 diverged (what was
    computed is written, marked partial), 130 or 143 stopped by a signal.
    ``simulate`` replaces :func:`corral.sim.engine.simulate` (``corral launch``).
    """
    import logging
    from pathlib import Path

    from . import runs
    from .cautions import run_warnings
    from .io import clean
    from .scenario import load, resolve
    from .sim import engine
    from .sim.control import RunControl

    simulate = engine.simulate if simulate is None else simulate

    signals.control = control = RunControl()  # the signal handler stops the probe and the loop through it
    if args.out == "":
        raise _UsageError("--out must not be empty (use --out . for the current folder)")
    overrides = list(args.set) + ([f"controller.law={args.law}"] if getattr(args, "law", None) else [])
    if not args.quiet and (reading := _swarm_estimate(args.scenario, overrides)) is not None:
        _note(reading)
    sc = load(args.scenario, overrides)
    signals.check()
    if not args.quiet and (slow := _check_estimate(sc)) is not None:
        _note(slow)
    pb = _assemble(sc)
    signals.check()
    try:
        pb.require()
    except CorralError as e:
        raise ScenarioError(sc.source, "", str(e)) from None
    forced = pb.refusal
    if forced is not None and not getattr(args, "force", False):
        where = "controller.c" if pb.design is not None and pb.design.refusal else ""  # else: the references
        raise ScenarioError(sc.source, where, f"{forced} (corral run --force runs it all the same)")
    out = Path(args.out) if args.out is not None else Path("runs") / sc.name
    runs.check_folder(out, keep=[resolve(args.scenario)])  # fail before simulating, not after
    signals.claim = runs.claim(out, wait=False)  # one writer: another corral writing it is refused now, not after
    if signals.claim.unlocked is not None:
        _warn(f"{signals.claim.unlocked}: another corral writing it at the same time would not be noticed")
    signals.check()
    warned = run_warnings(pb)  # check's warnings, and --force's line: what the Result and summary.json hold
    signals.check()
    for w in warned:
        _warn(w)

    if not args.quiet:
        est = _estimate(pb, simulate, control)
        signals.check()  # a signal during the probe stopped it
        if est is not None and est > LONG_RUN_S:
            sub = _substeps(sc)
            each = f" of {_count(sub)} rigid-body sub-steps each" if sub > 1 else ""
            _note(f"about {_duration(est)} for {_count(sc.steps)} steps{each}; Ctrl-C keeps what was computed")
    progress = _Progress(
        args.quiet, f"simulating {sc.name}: {sc.steps} steps of {sc.dt:g} s, {pb.network.M} robots", signals
    )
    stream = _mcap_stream(args, signals.claim, pb, control)  # run.mcap written as the run goes (None: --no-mcap)
    _live_view(args, sc, control)  # after the stream: the log gets each block first
    try:
        res = simulate(pb, progress=progress, control=control)
    finally:
        progress.close()
    signals.finish()  # from here on a signal is only recorded: the results will be written
    signals.check()  # a signal before the loop started: it stopped at once, nothing is kept
    res = _finish(res, warned, signals)
    streamed = _mcap_finish(stream, res)

    stale = runs.stale(res, out)
    if len(res.t) < 2 and not args.quiet:
        _note(
            f"no pictures: the run logged {len(res.t)} sample{'' if len(res.t) == 1 else 's'} "
            "(trajectories.png and error.png need two)"
            + (f"; removed the earlier run's {' and '.join(stale)} from {out}" if stale else "")
        )
    signals.writing = str(out)
    mpl_log = logging.getLogger("matplotlib")  # its font-cache notice would reach stderr through logging
    level = mpl_log.level
    mpl_log.setLevel(logging.ERROR)
    try:
        runs.save(res, out, lock=signals.claim, mcap=stream is not None, mcap_stream=streamed)
    except OSError as e:
        raise CorralError(
            f"cannot write {e.filename or out}: {e.strerror or e}; {out} keeps what it had "
            "(nothing of this run was written)"
        ) from None
    finally:
        mpl_log.setLevel(level)
    signals.writing = None
    if signals.received and res.status == "complete":
        _err(f"{signals.what} after the run completed; the complete results are in {out}")
        return signals.code
    if not args.quiet:
        stdout.say(_line(_paragraph(clean(res.summary()), out)))
    if res.status == "diverged":
        _err(f"{res.error} (partial results in {out})")
        return EXIT_DIVERGED
    if res.status == "interrupted":
        _err(f"{res.error}; partial results in {out}")
        return signals.code
    return EXIT_OK


def _mcap_stream(args: argparse.Namespace, lock: Any, pb: Any, control: Any) -> Any:
    """The run's MCAP log, streamed into the claimed folder as blocks come; None with ``--no-mcap``.

    Without the MCAP packages it says in one line that the log is off and why,
    and the run goes on without it.
    """
    if getattr(args, "no_mcap", False):
        return None
    from . import runs
    from .records import McapStream

    try:
        stream = McapStream(runs.stream_file(lock), pb, stop=control.should_stop)
    except CorralError as e:  # mcap or mcap-ros2-support missing
        _warn(str(e))
        return None
    control.watch(stream.on_block)
    return stream


def _mcap_finish(stream: Any, res: Result) -> Any:
    """The finished stream's file for :func:`corral.runs.save`; None when it has not every sample.

    A world that feeds no blocks (or fewer than it logged) leaves the log to
    :func:`corral.records.write_mcap`, from the Result, at save.
    """
    if stream is None:
        return None
    if stream.samples != len(res.t):
        stream.abort()
        return None
    try:
        return stream.finish(res)
    except OSError:  # a full disk: save writes it again, and says which file could not be written
        stream.abort()
        return None


def _live_view(args: argparse.Namespace, sc: Scenario, control: Any) -> None:
    """``--live``: watch the run in a window, or say in one line why not and run without it."""
    if not getattr(args, "live", False):
        return
    from .viz.live import LiveView, unavailable

    why = unavailable()
    if why is not None:
        _note(f"note: --live needs a display ({why}); running without the live view")
        return
    control.watch(LiveView(sc, should_stop=control.should_stop).on_block)  # Ctrl-C ends the holding back


def _positive(option: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise _UsageError(f"{option} {text}: must be a positive number")
    return v


def _pixels(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    w, sep, h = text.lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit() and 16 <= int(w) <= 8192 and 16 <= int(h) <= 8192):
        raise _UsageError(f"--size {text}: must be WIDTHxHEIGHT in pixels, each 16 to 8192 (640x480)")
    return int(w), int(h)


def cmd_animate(args: argparse.Namespace, signals: _Signals, stdout: _Stdout) -> int:
    """``corral animate RUN_DIR``, ``corral replay RUN.mcap``: write the run's animation (:mod:`corral.viz.animate`)."""
    from pathlib import Path

    from .viz.animate import animate, output_format

    fps, speed = _positive("--fps", args.fps), _positive("--speed", args.speed)
    size = _pixels(args.size)
    if args.out == "":
        raise _UsageError("--out must not be empty")
    source = Path(args.source)
    fmt = output_format(args.out, args.format)
    if args.command == "animate":
        from . import runs

        out = Path(args.out) if args.out is not None else source / f"animation.{fmt}"
        if not source.is_dir():
            raise CorralError(f"{source}: not a run folder (no such folder)")
        res = runs.load(source)
    else:
        out = Path(args.out) if args.out is not None else source.with_suffix(f".{fmt}")
        if not source.is_file():
            raise CorralError(f"{source}: no such MCAP file")
        try:
            from .records import read_mcap  # type: ignore[import-not-found,unused-ignore]
        except ImportError:
            raise CorralError("corral replay needs corral.records (MCAP run records), missing here") from None
        res = read_mcap(source)
    signals.check()
    from .sim.control import RunControl

    signals.control = control = RunControl()
    signals.start()  # from here a signal stops the rendering at the next frame: the temporary file is removed

    def stop(i: int, n: int) -> None:
        if control.should_stop():
            raise _Interrupted

    info = animate(res, out, fmt=fmt, fps=fps, speed=speed, size=size, progress=stop)
    if not args.quiet:
        span = float(res.t[-1] - res.t[0]) if len(res.t) else 0.0
        stdout.say(
            f"wrote {info.path}: {info.frames} frames of {info.size[0]}x{info.size[1]} at {fps:g} fps "
            f"({span:.2f} s of run at {speed:g}x) in {info.seconds:.1f} s"
        )
    return EXIT_OK


def _finish(res: Result, warned: tuple[str, ...], signals: _Signals) -> Result:
    """The result as written: check's warnings, and a SIGTERM named as such."""
    from dataclasses import replace

    error = res.error
    if res.status == "interrupted" and signals.received and signals.received[0] == signal.SIGTERM:
        error = (error or "interrupted").replace("interrupted", "terminated by SIGTERM", 1)
    return replace(res, warnings=warned, error=error)


def _paragraph(s: dict[str, Any], out: Path) -> str:
    tc = s["convergence_time"]
    conv = (
        f"converged (every |xi_i| below {s['tolerance']:g} at every control step) at t = {tc:.2f} s"
        if tc is not None
        else f"did not converge to within {s['tolerance']:g}"
    )
    if s.get("limit_cycle_amplitude") is not None:  # positions settle at the samples, the local errors do not
        conv += f" (a limit cycle: |xi_F| keeps reaching {s['limit_cycle_amplitude']:.3g})"
    state = "" if s["status"] == "complete" else f" [{s['status'].upper()}: partial]"
    md = s["min_distance"] if s["min_distance"] is not None and math.isfinite(s["min_distance"]) else None

    def g3(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3g}"

    return (
        f"{s['scenario']}{state}: {s['dynamics']} robots, {s['law']} law, c = {s['c']:.4g}; "
        f"{s['steps']} steps ({s['simulated_time']:.2f} s simulated) in {s['wall_time_s']:.3g} s. "
        f"The formation {conv}; final error {g3(s['final_error'])} m, {g3(s.get('final_velocity_error'))} m/s, "
        f"final |xi_F| {g3(s['xi_norm_final'])}; "
        f"closest robots {'n/a' if md is None else f'{md:.3f} m'} apart; {s['saturated_steps']} saturated steps. "
        + _deliveries(s)
        + f"Results in {out}/."
    )


def _deliveries(s: dict[str, Any]) -> str:
    """The boxes' sentence of a transport run ('' without boxes)."""
    boxes = s.get("boxes")
    if not boxes:
        return ""
    each = ", ".join(
        f"{b['id']} {'delivered' if b['delivered'] else 'NOT delivered'}"
        + ("" if b["final_distance"] is None else f" ({b['final_distance']:.3f} m from its goal)")
        for b in boxes
    )
    when = s.get("delivery_time")
    escaped = s.get("box_escaped")
    return (
        f"Boxes: {each}; "
        + (f"all delivered at t = {when:.2f} s" if when is not None else "not all delivered")
        + (f"; box {escaped['id']} left the cage at t = {escaped['time']:.2f} s" if isinstance(escaped, dict) else "")
        + ". "
    )


# ----------------------------------------------------------------------------- main


def _error_json(e: BaseException) -> dict[str, Any]:
    """``{"error": {"file", "field", "message"}}`` for ``check --json``."""
    from .scenario.overrides import OverrideError

    file = field = None
    extra: dict[str, Any] = {}
    if isinstance(e, OverrideError):
        file, field, extra = e.scenario, e.field or None, {"set": e.override}
    elif isinstance(e, ScenarioError):
        file, field = e.source, e.field or None
    elif isinstance(e, OSError):
        file = e.filename
    return {"error": {"file": file, "field": field, "message": _line(str(e))} | extra}


def cmd_sweep(args: argparse.Namespace, signals: _Signals, stdout: _Stdout) -> int:
    """``corral sweep`` (:func:`corral.sweep.command`) under the signal handler's run control.

    Returns the exit code: the signal's (130 or 143) when one stopped the runs.
    """
    from .sim.control import RunControl
    from .sweep import command

    signals.control = control = RunControl()  # the signal handler stops the runs through it
    if args.out == "":
        raise _UsageError("--out must not be empty (use --out . for the current folder)")
    if args.workers is not None and args.workers < 1:
        raise _UsageError(f"--workers must be a positive number of processes, got {args.workers}")
    if args.cluster is not None and not args.cluster.strip():
        raise _UsageError("--cluster must be a dask scheduler's address (tcp://host:8786) or local")
    if args.cluster not in (None, "local") and args.workers is not None:
        raise _UsageError(f"--workers is for --cluster local; the cluster at {args.cluster} has its own workers")

    def started() -> None:  # planned: from here on a signal stops the runs, keeping the finished ones
        signals.check()
        signals.start()

    code = command(
        args.scenario,
        args.param,
        args.seeds,
        args.set,
        args.out,
        workers=args.workers,
        quiet=args.quiet,
        note=_note,
        say=stdout.say,
        control=control,
        started=started,
        finished=signals.finish,  # from here on a signal is only recorded: the files are written whole
        force=args.force,
        cluster=args.cluster.strip() if args.cluster is not None else None,
        stopped=lambda: signals.what,
    )
    return signals.code if code == EXIT_INTERRUPTED and signals.received else code


def _probability(text: str) -> float:
    x = float(text)
    if not (0.0 <= x < 1.0):
        raise ValueError
    return x


def _seconds(text: str) -> float:
    x = float(text)
    if not (math.isfinite(x) and 0.0 <= x <= 3600.0):
        raise ValueError
    return x


def _faults(args: argparse.Namespace) -> Any:
    """The faults of ``--loss``, ``--delay``, ``--jitter`` and ``--seed``, each checked (one-line errors)."""
    from .runtime.transport import Faults

    checks = (("--loss", args.loss, _probability, "a probability in [0, 1)"),
              ("--delay", args.delay, _seconds, "seconds in [0, 3600]"),
              ("--jitter", args.jitter, _seconds, "seconds in [0, 3600]"))  # fmt: skip
    values = {}
    for flag, text, conv, what in checks:
        try:
            values[flag] = conv(text)
        except ValueError:
            raise _UsageError(f"{flag} must be {what}, got {text!r}") from None
    return Faults(values["--loss"], values["--delay"], values["--jitter"], args.seed)


def _need(kind: str) -> None:
    from .runtime.processes import transport_available

    why = transport_available(kind)
    if why is not None:
        raise _UsageError(f"--transport {kind}: {why}")


def cmd_launch(args: argparse.Namespace, signals: _Signals, stdout: _Stdout) -> int:
    """``corral launch``: the world and every agent over a transport, written as a run folder.

    As ``corral run`` (the same folder, outputs, metrics and exit codes), plus the
    network's counts in summary.json (:mod:`corral.runtime.launch`,
    :mod:`corral.runtime.processes`).
    """
    faults = _faults(args)
    if args.transport != "inproc":
        _need(args.transport)

    def simulate(pb: Any, **kw: Any) -> Any:
        if args.transport == "inproc":
            from .runtime.launch import launch_inproc

            return launch_inproc(pb, faults, **kw)
        from .runtime.processes import launch_processes

        return launch_processes(pb, args.transport, faults, zenoh_config=args.zenoh_config, **kw)

    return cmd_run(args, signals, stdout, simulate)


def cmd_world(args: argparse.Namespace, signals: _Signals, stdout: _Stdout) -> int:
    """``corral world``: the world alone on the wall clock, written as a run folder."""
    faults = _faults(args)
    _need(args.transport)

    def simulate(pb: Any, **kw: Any) -> Any:
        from .runtime.processes import run_world

        return run_world(
            pb, args.transport, listen=args.listen, connect=args.connect, domain=args.domain,
            faults=faults, start=args.start, zenoh_config=args.zenoh_config, **kw,
        )  # fmt: skip

    return cmd_run(args, signals, stdout, simulate)


def cmd_agent(args: argparse.Namespace, signals: _Signals, stdout: _Stdout) -> int:
    """``corral agent``: one follower's controller on the wall clock; prints its counts (JSON) at the end."""
    from pathlib import Path

    from .runtime.processes import run_agent_process
    from .scenario import load

    faults = _faults(args)
    _need(args.transport)
    sc = load(args.scenario, list(args.set))
    pb = _assemble(sc)
    try:
        pb.require()
    except CorralError as e:
        raise ScenarioError(sc.source, "", str(e)) from None
    if args.robot not in pb.network.followers:
        shown = ", ".join(pb.network.followers[:12]) + (", ..." if pb.network.M > 12 else "")
        raise _UsageError(f"--robot {args.robot!r}: not a follower of {sc.name} (followers: {shown})")
    out = run_agent_process(
        pb, args.robot, args.transport, listen=args.listen, connect=args.connect, domain=args.domain,
        faults=faults, start=args.start, start_file=Path(args.start_file) if args.start_file else None,
        ready_file=Path(args.ready_file) if args.ready_file else None,
        stats=Path(args.stats) if args.stats else None, zenoh_config=args.zenoh_config,
    )  # fmt: skip
    if not args.quiet:
        stdout.say(json.dumps({k: v for k, v in out.items() if k != "ages_ms"}))
    return 0


def _folder_check(folder: Path) -> tuple[dict[str, Any] | None, str | None, str | None]:
    """The check report of a run folder's scenario.toml (as ``corral check --json`` builds it), its text, or why not."""
    from .io import clean
    from .report import check_report, format_report
    from .scenario import load

    try:
        sc = load(folder / "scenario.toml")
        if (slow := _check_estimate(sc)) is not None:
            _note(slow)
        rep = check_report(_assemble(sc))
    except CorralError as e:
        return None, None, str(e)
    return clean(rep), format_report(rep), None


def cmd_report(args: argparse.Namespace, signals: _Signals, stdout: _Stdout) -> int:
    """``corral report DIR``: write the one-page HTML report of a run or a sweep folder; returns the exit code."""
    import csv
    import io as _io
    from pathlib import Path

    from .io import write_text
    from .runs import PICTURES, claim
    from .runs import load as load_run

    d = Path(args.folder)
    is_run = (d / "summary.json").is_file() and (d / "run.npz").is_file()
    is_sweep = (d / "runs.csv").is_file()
    if not d.is_dir() or not (is_run or is_sweep):
        what = "does not exist" if not os.path.lexists(d) else "is not a corral run or sweep folder"
        raise CorralError(f"{d}: {what} (a run folder has summary.json and run.npz, a sweep folder runs.csv)")
    out = Path(args.out) if args.out is not None else d / "report.html"
    inside = out.resolve().parent == d.resolve()
    lock = claim(d, wait=False) if inside else None  # a writer of the folder: not while a run writes it
    try:
        signals.check()
        pngs = sorted(p.name for p in d.glob("*.png") if p.is_file())
        order = [n for n in (*PICTURES, "sweep.png") if n in pngs] + [n for n in pngs if n not in PICTURES]
        pictures = {n: (d / n).read_bytes() for n in dict.fromkeys(order)}
        if is_run:
            from .viz.html import run_report

            res = load_run(d)
            signals.check()
            rep, text, why = _folder_check(d)
            signals.check()
            summary = json.loads((d / "summary.json").read_text(encoding="utf-8"))
            page = run_report(
                res,
                check=rep,
                check_text=text,
                check_error=why,
                scenario_text=(d / "scenario.toml").read_text(encoding="utf-8"),
                pictures=pictures,
                summary=summary,
                saved=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime((d / "summary.json").stat().st_mtime)),
            )
        else:
            from .viz.html import sweep_report

            try:
                reader = csv.DictReader(_io.StringIO((d / "runs.csv").read_text(encoding="utf-8")))
                rows = list(reader)
                columns = list(reader.fieldnames or [])
            except (csv.Error, UnicodeDecodeError) as e:
                raise CorralError(f"{d / 'runs.csv'}: not a readable CSV file ({e})") from None
            page = sweep_report(rows, columns=columns, pictures=pictures)
        signals.check()
        write_text(out, page)
    finally:
        if lock is not None:
            lock.release()
    stdout.say(_line(str(out)))
    return EXIT_OK


def _dispatch(argv: Sequence[str], signals: _Signals, stdout: _Stdout) -> int:
    args = _parser().parse_args(argv)
    signals.command = args.command
    signals.check()
    if args.command == "list":
        return cmd_list(stdout, signals)
    if args.command == "show":
        return cmd_show(args, stdout)
    if args.command == "new":
        return cmd_new(args, stdout)
    if args.command == "check":
        return cmd_check(args, signals, stdout)
    if args.command == "sweep":
        return cmd_sweep(args, signals, stdout)
    if args.command == "launch":
        return cmd_launch(args, signals, stdout)
    if args.command == "world":
        return cmd_world(args, signals, stdout)
    if args.command == "agent":
        return cmd_agent(args, signals, stdout)
    if args.command == "report":
        return cmd_report(args, signals, stdout)
    if args.command in ("animate", "replay"):
        return cmd_animate(args, signals, stdout)
    return cmd_run(args, signals, stdout)


def _reopen_closed_streams() -> None:
    """A standard stream the process was started without (``>&-``, ``2>&-``) becomes /dev/null.

    Python leaves it as None: a print to a closed stderr would land on stdout
    (``print(file=None)``), and a flush of a closed stdout would raise.  Writing
    nowhere keeps stdout what it claims (JSON stays JSON) and the exit code the
    command's.
    """
    for name in ("stdout", "stderr"):
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, "w", encoding="utf-8"))  # noqa: SIM115  (for the process's life)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv``; returns the exit code.

    Called without ``argv`` (the ``corral`` executable) the process is corral's:
    a signal before the simulation loop exits at once, and the signal handler
    stays installed until the process ends, so a signal during exit is only
    recorded; called with ``argv`` (tests, scripts) a signal before the loop ends
    the command at its next safe point, and the previous handlers return.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after ``corral``; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit code (the module docstring's list).  It raises nothing: an error
        is one line on stderr (``corral: error: ...``) and its code.

    Examples
    --------
    >>> main(["list"])  # doctest: +ELLIPSIS
    cluster          Remark 1: ...
    rendezvous       Remark 1: 4 unicycles on a directed chain meet at one static target (h = 0)
    ...
    0
    >>> main(["check", "rendezvous", "--set", "robots.count=-1"])  # the error goes to stderr
    2
    """
    import json
    import warnings

    _reopen_closed_streams()
    signals = _Signals(exit_at_once=argv is None)
    signals.install()
    args = list(sys.argv[1:] if argv is None else argv)
    stdout = _Stdout()
    failure: BaseException | None = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # stderr carries corral's own lines only
            code = _dispatch(args, signals, stdout)
    except (_Interrupted, KeyboardInterrupt):  # KeyboardInterrupt: the handler was not ours (main from a thread)
        code = signals.code
        _err(signals.stopped_line)
    except SystemExit as e:  # --help, --version
        code = e.code if isinstance(e.code, int) else EXIT_OK
    except CorralError as e:
        code, failure = EXIT_USAGE, e
        _err(str(e))
    except MemoryError as e:
        code, failure = EXIT_USAGE, e
        _err("out of memory: the scenario is too large for this machine")
    except OSError as e:
        code, failure = EXIT_USAGE, e
        _err(f"{e.filename}: {e.strerror or e}" if e.filename else f"{e.strerror or e}")
    except Exception as e:  # a bug: one line, and the traceback on request
        code, failure = EXIT_INTERNAL, e
        if os.environ.get("CORRAL_TRACEBACK"):
            import traceback

            traceback.print_exc()
        _err(f"internal error (a bug in corral): {type(e).__name__}: {e} (CORRAL_TRACEBACK=1 shows where)")
    finally:
        signals.finish()  # from here on a signal is only recorded
        signals.release()  # the output folder's next writer may start
        if argv is not None:
            signals.restore()
    json_errors = (signals.command or ("check" if "check" in args else None)) == "check" and "--json" in args
    if failure is not None and json_errors:
        stdout.say(json.dumps(_error_json(failure)))
    stdout.flush()
    if stdout.error is not None:
        _err(f"cannot write to standard output: {stdout.error.strerror or stdout.error}")
        if signals.command != "run" and code == EXIT_OK:
            code = EXIT_USAGE
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
