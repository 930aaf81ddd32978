"""Run folders: a :class:`~corral.sim.result.Result` saved as files and loaded back.

:func:`save` writes a Result as a folder and :func:`load` reads one back as a
Result that stands alone (the resolved scenario and the arrays; no live
problem).

The files of a run folder are a registry of writers (:class:`Writer`),
:data:`WRITERS`: each names its file, says whether a run wants it (the
pictures need at least two samples and ``pictures=True``), writes it
atomically and describes it in one line for ``corral run --help``.  Staging,
the swap, the removal of stale files and the checks of :func:`check_folder`
all read the registry, so a new file (``animation.gif``) is one
:func:`register` call.  The built-in files are ``scenario.toml`` (the
resolved scenario: rerunning it reproduces the run), ``run.npz`` (every logged
channel), ``summary.json`` (:meth:`Result.summary`, non-finite numbers as null;
always moved in last: a folder without it is not a run folder), ``run.mcap``
(the run as ROS 2 messages, :mod:`corral.records`; ``mcap=False`` writes
none; ``corral run`` streams it as the run goes and :func:`save` moves the
stream in, ``mcap_stream=``), and ``trajectories.png`` and ``error.png``
(:mod:`corral.viz.plotting`).

A folder never mixes two runs: :func:`save` writes every file into a fresh
staging folder inside the run folder, then moves them in, ``summary.json``
last, and removes the corral outputs of an earlier run that this run does not
replace (the pictures, when it has a single sample).  Signals are held while the
files move, and a failure before that leaves the folder as it was.  Other files
in the folder (a user's notes) are left alone.  :func:`check_folder` says before
a run whether :func:`save` could write there.

A folder has one writer at a time: :func:`claim` locks it (``fcntl.flock`` on
the hidden :data:`LOCK` file inside it, which the kernel releases when the
writer ends, even by SIGKILL), either waiting for the writer before (what
:func:`save` does) or refusing in one line (``corral run`` and ``corral
sweep``).  Under the lock the leftovers of a killed writer (its staging folder,
its temporary files) are removed (:meth:`FolderLock.clean`): nobody else can be
writing them.

Importing this module loads neither numpy nor a result (``corral --help`` lists
the registry): they are imported where they are used.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import glob
import json
import math
import os
import re
import shutil
import stat
import tempfile
import threading
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import CorralError

if TYPE_CHECKING:
    from .sim.result import Result

#: Prefix of the staging folder :func:`save` writes into (inside the run folder).
STAGING = ".corral-staging-"
#: The hidden file inside a folder that its writer locks (:func:`claim`); removed when it is released.
LOCK = ".corral.lock"
#: The file that makes a folder a run folder: removed first and moved in last.
MARKER = "summary.json"
#: The run's MCAP log (:mod:`corral.records`).
MCAP = "run.mcap"
#: The built-in pictures, written only for runs with at least two samples.
PICTURES = ("trajectories.png", "error.png")
#: The files :func:`load` reads.
LOADED = ("scenario.toml", "run.npz", MARKER)


@dataclass(frozen=True)
class Options:
    """What a caller of :func:`save` asks for beyond the result.

    Its fields are the keywords ``**options`` of :func:`save`, :func:`outputs`
    and :func:`stale`; a writer's ``wants`` reads them.

    Attributes
    ----------
    pictures : bool
        Write the pictures (they need at least two samples all the same).
    mcap : bool
        Write ``run.mcap``, the run's MCAP log (:mod:`corral.records`;
        ``corral run --no-mcap`` turns it off).
    """

    pictures: bool = True
    mcap: bool = True


def always(result: Result, options: Options) -> bool:
    """A file every run writes: the default ``wants`` of a :class:`Writer`.

    Parameters
    ----------
    result : Result
        The run being saved (not read).
    options : Options
        What the caller asked for (not read).

    Returns
    -------
    bool
        Always True.
    """
    return True


def mcap_log(result: Result, options: Options) -> bool:
    """The MCAP log: with ``mcap`` on.

    Parameters
    ----------
    result : Result
        The run being saved (not read).
    options : Options
        What the caller asked for; ``options.mcap`` must be on.

    Returns
    -------
    bool
        Whether the run writes ``run.mcap``.
    """
    return options.mcap


def picture(result: Result, options: Options) -> bool:
    """A picture: with ``pictures`` on and at least two samples to draw.

    Parameters
    ----------
    result : Result
        The run being saved; its ``t`` counts the samples.
    options : Options
        What the caller asked for; ``options.pictures`` must be on.

    Returns
    -------
    bool
        Whether the run writes the picture.
    """
    return options.pictures and len(result.t) > 1


@dataclass(frozen=True)
class Writer:
    """One file of a run folder; :func:`register` adds it to :data:`WRITERS`.

    Attributes
    ----------
    name : str
        The file's name in the folder (a plain file name, not hidden).
    description : str
        One line for ``corral run --help``.
    write : callable
        ``write(result, path)`` writes the file at ``path`` atomically (through
        :mod:`corral.io`; an OSError is reported naming the file in the run
        folder).
    wants : callable, default :func:`always`
        ``wants(result, options)`` (an :class:`Options`): whether the run writes
        it (else an earlier run's file of that name is removed).
    order : float, default 100.0
        Where it comes among the files, lowest first: they are written, listed
        and moved in in this order, but for ``summary.json``, which is always
        moved in last (the built-in files are 10 to 50).

    Examples
    --------
    >>> [(w.name, w.order) for w in writers()]  # doctest: +NORMALIZE_WHITESPACE
    [('scenario.toml', 10), ('run.npz', 20), ('summary.json', 30), ('run.mcap', 35),
     ('trajectories.png', 40), ('error.png', 50), ('animation.gif', 60), ('animation.mp4', 61),
     ('report.html', 62), ('run.gif', 63)]
    """

    name: str
    description: str
    write: Callable[[Result, Path], None]
    wants: Callable[[Result, Options], bool] = always
    order: float = 100.0


#: The run folder's files by name; :func:`writers` gives them in order.
WRITERS: dict[str, Writer] = {}


def register(writer: Writer, *, replace: bool = False) -> Writer:
    """Add ``writer`` to :data:`WRITERS`, so that every run folder may hold its file.

    Parameters
    ----------
    writer : Writer
        The file's writer.
    replace : bool
        Replace a writer of the same name (else that name being taken is an error).

    Returns
    -------
    Writer
        ``writer`` itself.

    Raises
    ------
    ValueError
        For a name that is not a plain file name (or is hidden) or is taken, or
        an order that is not a finite number.
    """
    name = writer.name
    if not name or name != Path(name).name or name.startswith("."):
        raise ValueError(f"writer {name!r}: the name must be a plain file name, not hidden")
    if name in WRITERS and not replace:
        raise ValueError(f"writer {name!r}: already registered (replace=True replaces it)")
    if not math.isfinite(writer.order):
        raise ValueError(f"writer {name!r}: the order must be a finite number, got {writer.order}")
    WRITERS[name] = writer
    return writer


def writers() -> tuple[Writer, ...]:
    """The registered writers in their order.

    Returns
    -------
    tuple of Writer
        Every writer of :data:`WRITERS`, lowest ``order`` first.
    """
    return tuple(sorted(WRITERS.values(), key=lambda w: w.order))


def names() -> tuple[str, ...]:
    """Every file name a run folder may hold, in order.

    Returns
    -------
    tuple of str
        The names of :func:`writers`.
    """
    return tuple(w.name for w in writers())


def describe() -> str:
    """The files of a run folder, a line each (name and description), for ``--help``.

    Returns
    -------
    str
        The lines, each indented by two spaces and ending in a newline.
    """
    ws = writers()
    width = max(len(w.name) for w in ws) + 2
    return "".join(f"  {w.name:<{width}}{w.description}\n" for w in ws)


def outputs(result: Result, **options: Any) -> tuple[str, ...]:
    """The files :func:`save` writes for ``result`` with ``options``, in order.

    Parameters
    ----------
    result : Result
        The run to be saved.
    **options
        The fields of :class:`Options` (``pictures=False``: no pictures).

    Returns
    -------
    tuple of str
        The names of the writers whose ``wants`` says yes (no pictures for a
        single sample).

    Raises
    ------
    TypeError
        For a keyword :class:`Options` does not have.
    """
    opts = Options(**options)
    return tuple(w.name for w in writers() if w.wants(result, opts))


def stale(result: Result, folder: str | Path, **options: Any) -> list[str]:
    """The corral outputs of an earlier run that :func:`save` would remove.

    Parameters
    ----------
    result : Result
        The run to be saved.
    folder : str or Path
        The run folder (it need not exist).
    **options
        The fields of :class:`Options`, as given to :func:`save`.

    Returns
    -------
    list of str
        The names, in order, of the files in ``folder`` that this run does not
        write (a picture, for a run with a single sample).
    """
    d = Path(folder)
    keep = outputs(result, **options)
    return [n for n in names() if n not in keep and os.path.lexists(d / n)]


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or os.path.samefile(a, b)
    except OSError:
        return False


def _replaceable(out: Path, keep: Sequence[str | Path] = ()) -> None:
    """Every output name in ``out`` is absent or a file that may be replaced."""
    for name in names():
        p = out / name
        try:
            mode = os.lstat(p).st_mode
        except FileNotFoundError:
            continue
        except OSError as e:
            raise CorralError(f"{p}: cannot use it: {e.strerror or e}") from None
        if not (stat.S_ISREG(mode) or stat.S_ISLNK(mode)):
            what = "a folder" if stat.S_ISDIR(mode) else "not a regular file"
            raise CorralError(f"{p} is {what}: corral cannot replace it with its {name}; choose another --out")
        for k in keep:
            if _same(p, Path(k)):
                raise CorralError(
                    f"{p} is the scenario being run: writing the results into {out} would overwrite it; "
                    "choose another --out"
                )


def _not_dangling(out: Path) -> None:
    """Refuse a dangling link: stat says "missing", then mkdir says "exists"."""
    if out.is_symlink() and not out.exists():
        target = os.readlink(out)
        raise CorralError(f"{out}: is a symbolic link to {target}, which does not exist; choose another --out")


def check_folder(folder: str | Path, keep: Sequence[str | Path] = ()) -> Path:
    """Check before a run that :func:`save` could write it into ``folder``; creates nothing.

    Parameters
    ----------
    folder : str or Path
        The run folder (``--out``); it need not exist.
    keep : sequence of str or Path
        Files that must not be overwritten (the inputs: the scenario being run).

    Returns
    -------
    Path
        ``folder``.

    Raises
    ------
    CorralError
        Naming ``folder`` (or the file in it) when it is empty, a dangling
        symbolic link, not a folder, an
        output name in it is taken by a folder (or anything but a regular file
        or a link), it cannot be written (read-only), or one of ``keep`` would
        be overwritten.
    """
    if str(folder) == "":
        raise CorralError("the output folder must not be empty (use --out . for the current folder)")
    out = Path(folder)
    _not_dangling(out)
    try:
        st: os.stat_result | None = out.stat()
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise CorralError(f"{out}: cannot be the output folder: {e.strerror or e}") from None
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise CorralError(f"{out}: exists and is not a folder; choose another --out")
    if st is not None:
        _replaceable(out, keep)
    anc = out
    while not anc.exists() and anc != anc.parent:  # the nearest existing folder is where the first write goes
        anc = anc.parent
    try:
        fd, probe = tempfile.mkstemp(prefix=".corral-probe-", dir=anc if anc.exists() else None)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise CorralError(f"{out}: cannot write there: {e.strerror or e}") from None
    return out


def _mkdirs(out: Path) -> list[Path]:
    """Create ``out`` and its missing parents; returns the folders created, deepest first."""
    created = []
    p = out
    while not p.exists() and p != p.parent:
        created.append(p)
        p = p.parent
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        from . import io

        raise io.renamed(e, out) from None
    return created


# ----------------------------------------------------------------------------- one writer at a time

#: The locks this process holds; a forked child closes its copies of them (only the parent holds a lock).
_HELD: weakref.WeakSet[FolderLock] = weakref.WeakSet()
#: The temporary file :func:`corral.io.atomic_open` writes for a file NAME: ``.NAME.`` and 8 of mkstemp's letters.
_TEMP = r"\.{}\.[a-z0-9_]{{8}}\.tmp"
#: What :func:`check_folder`'s write probe is called (a writer killed between its two calls leaves one).
_PROBE = ".corral-probe-"
#: What a run's MCAP stream is called while it is written into its folder (:func:`stream_file`).
STREAM = ".corral-stream-"
#: What ``flock`` fails with on a filesystem without locks (NFS without lockd, Lustre without ``-o flock``).
_NO_LOCKS = frozenset(getattr(errno, n) for n in ("ENOLCK", "ENOSYS", "EOPNOTSUPP", "ENOTSUP") if hasattr(errno, n))


class FolderLock:
    """A writer's hold on a folder: from :func:`claim` until :meth:`release`.

    It is a context manager (leaving the block releases it).  While it is held
    no other :func:`claim` of the folder succeeds, in this process (another
    thread) or any other; the kernel releases it when the process ends, however
    it ends.

    Attributes
    ----------
    folder : Path
        The folder held.
    unlocked : str or None
        None when the lock is held; else why the folder's filesystem gave none
        (a cluster filesystem mounted without locks): the writer goes on
        alone, and another one would not be noticed.
    """

    def __init__(self, folder: Path, fd: int, created: list[Path], unlocked: str | None = None) -> None:
        self.folder = folder
        self.unlocked = unlocked
        self._fd: int | None = fd
        self._created = created  # the folders the claim made, deepest first
        self._thread = threading.get_ident()  # who claimed it: waiting for it there would never end
        self._live: set[str] = set()  # this writer's streams in the folder (stream_file): clean leaves them

    @property
    def held(self) -> bool:
        """Whether the lock is still held (not yet released)."""
        return self._fd is not None

    def clean(self, files: Sequence[str] = ()) -> list[str]:
        """Remove what writers killed while writing the folder left in it.

        Their staging folders (``.corral-staging-*``), the write probes of
        :func:`check_folder`, their MCAP streams (``.corral-stream-*`` and
        its temporary file; not this writer's own, :func:`stream_file`), and
        the temporary files of :func:`corral.io.atomic_open` for the names
        ``files``: while the lock is held nobody else writes them.

        Parameters
        ----------
        files : sequence of str
            The files written straight into the folder (``runs.csv``), whose
            temporary siblings are removed.

        Returns
        -------
        list of str
            The names removed, sorted.

        Raises
        ------
        RuntimeError
            When the lock has been released.
        """
        if self._fd is None:
            raise RuntimeError(f"{self.folder}: the lock was released; claim the folder again")
        if self.unlocked is not None:  # another writer may be writing them
            return []
        temp = re.compile("|".join(_TEMP.format(re.escape(n)) for n in files)) if files else None
        removed = []
        with contextlib.suppress(OSError), os.scandir(self.folder) as entries:
            for entry in entries:
                name = entry.name
                if not (
                    name.startswith((STAGING, _PROBE, STREAM, "." + STREAM))
                    or (temp is not None and temp.fullmatch(name))
                ):
                    continue
                if any(name.startswith((live, f".{live}.")) for live in self._live):  # this writer's stream
                    continue
                if entry.is_dir(follow_symlinks=False):
                    shutil.rmtree(entry.path, ignore_errors=True)
                else:
                    with contextlib.suppress(OSError):
                        os.unlink(entry.path)
                removed.append(name)
        return sorted(removed)

    def release(self) -> None:
        """Let the next writer in: the lock file goes, then the lock.

        This writer's MCAP streams (:func:`stream_file`) that were not moved in
        go first (a run that failed), and the folders the claim made go too
        when nothing was written into them.  Releasing twice does nothing.
        """
        fd, self._fd = self._fd, None
        if fd is None:
            return
        _HELD.discard(self)
        try:
            for live in self._live:  # this writer's streams not moved in (a run that failed): dead now
                with contextlib.suppress(OSError):
                    (self.folder / live).unlink(missing_ok=True)
                for tmp in self.folder.glob(f".{glob.escape(live)}.*.tmp"):
                    with contextlib.suppress(OSError):
                        tmp.unlink()
            path = self.folder / LOCK
            with contextlib.suppress(OSError):
                if _same_file(fd, path):  # still held: a writer waiting on it sees it gone and starts over
                    os.unlink(path)
            for d in self._created:
                try:
                    d.rmdir()
                except OSError:  # something was written there
                    break
        finally:
            os.close(fd)

    def _forget(self) -> None:
        """In a forked child: close the copy of the descriptor (the lock stays the parent's)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # never released (an error in the caller): it goes with the descriptor
            self._forget()

    def __repr__(self) -> str:
        return f"FolderLock({str(self.folder)!r}, {'held' if self.held else 'released'})"


def _forget_all() -> None:
    for lock in list(_HELD):
        lock._forget()
    _HELD.clear()


os.register_at_fork(after_in_child=_forget_all)  # a worker forked by a sweep must not keep its folder locked


def _same_file(fd: int, path: Path) -> bool:
    """Whether ``path`` is still the file open as ``fd`` (not removed, nor replaced)."""
    try:
        a, b = os.fstat(fd), os.stat(path, follow_symlinks=False)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _open_lock(out: Path) -> int:
    """Open (or create) the lock file of ``out``: a regular file, never through a link."""
    from . import io

    path = out / LOCK
    flags = os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC  # NONBLOCK: a FIFO there must not hang
    not_file = f"{path}: is not a regular file, and corral locks {out} through it; remove it or choose another --out"
    try:
        try:
            fd = os.open(path, os.O_RDWR | flags, 0o666)
        except PermissionError:  # another user's lock file: a read-only descriptor locks as well
            fd = os.open(path, os.O_RDONLY | flags)
    except IsADirectoryError:
        raise CorralError(not_file) from None
    except OSError as e:
        if e.errno == errno.ELOOP:  # a symbolic link: never written through
            raise CorralError(not_file) from None
        raise io.renamed(e, out) from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise CorralError(not_file)
    return fd


def _holder(fd: int) -> str:
    """Who holds the lock, as its lock file says: ``corral process (pid N, since HH:MM:SS)``."""
    try:
        pid_text, since_text, host = os.pread(fd, 512, 0).decode("utf-8").split(None, 2)
        pid, since, host = int(pid_text), float(since_text), host.strip()
    except (OSError, ValueError, UnicodeDecodeError):
        return "process"  # not written yet (it is being claimed), or not readable
    here = os.uname().nodename
    if host == here:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:  # a killed writer's stamp: the new holder has not written its own yet
            return "process"
        except OSError:
            pass
    when = time.localtime(since)
    fmt = "%H:%M:%S" if when[:3] == time.localtime()[:3] else "%Y-%m-%d %H:%M:%S"
    on = "" if host == here else f" on {host}"
    return f"corral process (pid {pid}{on}, since {time.strftime(fmt, when)})"


def _not_mine(out: Path, fd: int) -> None:
    """Refuse to wait for a lock this thread holds (it would wait for ever)."""
    me = threading.get_ident()
    for lock in list(_HELD):
        if lock._thread == me and lock._fd is not None and _same_file(lock._fd, out / LOCK):
            raise RuntimeError(
                f"{out}: this thread holds its lock already and would wait for itself for ever; "
                "write under the lock held (runs.save(..., lock=...))"
            )


def claim(folder: str | Path, *, wait: bool) -> FolderLock:
    """Become the one writer of ``folder`` (created if needed) until the lock is released.

    The lock is ``fcntl.flock`` on the hidden file :data:`LOCK` in the folder,
    which says who holds it (pid, host, since when) and is removed on release.
    The kernel drops the lock when its process ends, even by SIGKILL, so a
    killed writer never leaves the folder locked (its lock file is taken over).
    Every claim opens the file anew, so threads of one process exclude each
    other too; a process forked while holding it does not hold it.  On a
    filesystem without locks the claim succeeds unlocked (its ``unlocked``
    says why; the leftovers are then left alone).

    Parameters
    ----------
    folder : str or Path
        The folder (a run folder, a sweep's ``--out``).
    wait : bool
        Wait for the writer holding it to be done (True), or raise at once (False).

    Returns
    -------
    FolderLock
        The held lock (a context manager).

    Raises
    ------
    CorralError
        With ``wait=False``, when another writer holds it: ``OUT is being
        written by another corral process (pid N, since HH:MM:SS); wait for it
        or choose another --out``.  Also when the lock file's name is taken by
        something other than a regular file.
    OSError
        When the folder cannot be made or written (naming it).
    RuntimeError
        With ``wait=True``, when this thread holds the folder's lock already.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     with claim(d, wait=True):
    ...         try:
    ...             claim(d, wait=False)
    ...         except CorralError as e:
    ...             print(str(e).replace(d, "OUT").split(" (")[0])
    OUT is being written by another corral process
    """
    out = Path(folder)
    _not_dangling(out)
    created: list[Path] = []
    unlocked: str | None = None
    while True:
        created = _mkdirs(out) + created
        fd = _open_lock(out)
        try:
            if wait:
                _not_mine(out, fd)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise CorralError(
                    f"{out} is being written by another {_holder(fd)}; wait for it or choose another --out"
                ) from None
            except OSError as e:
                if e.errno not in _NO_LOCKS:
                    raise
                unlocked = f"{out}: its filesystem has no locks ({e.strerror or e})"
                break
            if _same_file(fd, out / LOCK):
                break
        except BaseException:
            os.close(fd)
            raise
        os.close(fd)  # its writer released it (and removed it) while we waited: take the new one
    with contextlib.suppress(OSError):  # who holds it, for the next one's message (not on a read-only descriptor)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {time.time():.3f} {os.uname().nodename}\n".encode(), 0)
    lock = FolderLock(out, fd, created, unlocked)
    _HELD.add(lock)
    return lock


def stream_file(lock: FolderLock) -> Path:
    """A name for a run's MCAP stream inside the held folder, that :meth:`FolderLock.clean` leaves alone.

    ``corral run`` streams the run's MCAP log (:class:`corral.records.McapStream`)
    into this file while it simulates, and :func:`save` (``mcap_stream=``)
    moves it in as ``run.mcap``.  The name is hidden (``.corral-stream-<pid>-
    <random>.mcap``) and the lock remembers it: the cleaning of :func:`save`
    under this lock keeps it (and its temporary file), while the next writer's,
    after this one was killed, removes it.

    Parameters
    ----------
    lock : FolderLock
        The folder's lock, held.

    Returns
    -------
    Path
        The stream's file (not made).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d, claim(d, wait=True) as lock:
    ...     path = stream_file(lock)
    ...     _ = path.write_bytes(b"streaming")
    ...     print(path.name.startswith(STREAM), lock.clean(), path.exists())
    True [] True
    """
    if not lock.held:
        raise ValueError(f"{lock!r}: not held")
    name = f"{STREAM}{os.getpid()}-{os.urandom(4).hex()}.mcap"
    lock._live.add(name)
    return lock.folder / name


def save(
    result: Result,
    folder: str | Path,
    *,
    lock: FolderLock | None = None,
    wait: bool = True,
    mcap_stream: str | Path | None = None,
    **options: Any,
) -> Path:
    """Write ``result`` into ``folder`` (created if needed), one run, whole.

    The folder is first claimed (:func:`claim`): a save waits for another
    writer of the folder to be done, and then removes what writers killed while
    writing it left there (:meth:`FolderLock.clean`).  Every file
    :func:`outputs` names is written into a staging folder first; only when
    all are written do they replace the folder's files (``summary.json`` last,
    with Ctrl-C and SIGTERM held while they move), and corral outputs this run
    does not write are removed (:func:`stale`), so the folder holds one run,
    whole, whoever else writes it at the same time.  Other files in it are left
    alone.

    Parameters
    ----------
    result : Result
        The run.
    folder : str or Path
        The run folder.
    lock : FolderLock, optional
        The folder's lock, already held (``corral run`` claims it before
        simulating); else ``save`` claims it and releases it when done.
    wait : bool, default True
        Without ``lock``: wait for another writer of the folder (else raise
        :func:`claim`'s one-line error).
    mcap_stream : str or Path, optional
        The run's MCAP log, already written (a finished
        :class:`corral.records.McapStream`, in the folder under
        :func:`stream_file`'s name): moved in as ``run.mcap`` instead of
        writing it again (removed when ``mcap=False``).
    **options
        The fields of :class:`Options` (``pictures=False`` writes none,
        ``mcap=False`` no ``run.mcap``).

    Returns
    -------
    Path
        The folder.

    Raises
    ------
    CorralError
        When an output name in ``folder`` is taken by a folder (or anything but
        a regular file or a link) or cannot be inspected; nothing is written.
        With ``wait=False``, when another writer holds the folder.
    OSError
        When a file cannot be written (a full disk, a read-only folder): it
        names the file in ``folder`` and leaves the folder as it was (folders
        ``save`` created are removed again).
    ValueError
        When ``lock`` is released or not ``folder``'s.
    RuntimeError
        Without ``lock``, when this thread holds the folder's lock (it would
        wait for itself).

    Examples
    --------
    >>> import tempfile
    >>> from corral import assemble, load, simulate
    >>> res = simulate(assemble(load("rendezvous", ["duration=0.2"])), engine="reference")
    >>> outputs(res)
    ('scenario.toml', 'run.npz', 'summary.json', 'run.mcap', 'trajectories.png', 'error.png')
    >>> with tempfile.TemporaryDirectory() as d:
    ...     out = save(res, Path(d) / "run", pictures=False)
    ...     sorted(p.name for p in out.iterdir())
    ['run.mcap', 'run.npz', 'scenario.toml', 'summary.json']
    """
    from . import io

    out = Path(folder)
    wanted = outputs(result, **options)
    if lock is None:
        with claim(out, wait=wait) as held:
            return save(result, out, lock=held, mcap_stream=mcap_stream, **options)
    if not lock.held or not _same(lock.folder, out):
        raise ValueError(f"save into {out}: the lock given is {lock!r}, not a held lock of {out}")
    lock.clean()  # a killed writer's staging folder: nobody else can be writing it
    _replaceable(out)
    try:
        staging = Path(tempfile.mkdtemp(prefix=STAGING, dir=out))
    except OSError as e:
        raise io.renamed(e, out) from None
    try:
        for name in wanted:
            try:
                if name == MCAP and mcap_stream is not None:
                    os.replace(mcap_stream, staging / name)
                else:
                    WRITERS[name].write(result, staging / name)
            except OSError as e:
                raise io.renamed(e, out / name) from None
        if mcap_stream is not None and MCAP not in wanted:
            Path(mcap_stream).unlink(missing_ok=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    with io.deferred_interrupt():  # the files move in whole, or not at all
        try:
            _swap(staging, out, wanted)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return out


def _swap(staging: Path, out: Path, wanted: tuple[str, ...]) -> None:
    """Move the staged files in, the summary last, and remove the outputs not in ``wanted``.

    The old summary goes first and the new one comes last (a folder without
    ``summary.json`` is not a run folder).
    """
    from . import io

    for name in (MARKER, *(n for n in names() if n not in wanted)):
        try:
            (out / name).unlink(missing_ok=True)
        except OSError as e:
            raise io.renamed(e, out / name) from None
    for name in (*(n for n in wanted if n != MARKER), MARKER):
        try:
            os.replace(staging / name, out / name)
        except OSError as e:
            raise io.renamed(e, out / name) from None


# ----------------------------------------------------------------------------- the built-in files


def _savefig(fig: Any, fh: Any) -> None:
    fig.savefig(fh, format="png", dpi=120)


def _write_scenario(result: Result, path: Path) -> None:
    from . import io
    from .scenario import dump_toml

    io.write_text(path, dump_toml(result.scenario))


def _write_arrays(result: Result, path: Path) -> None:
    from . import io

    io.write_npz(path, **dict(result.arrays))


def _write_summary(result: Result, path: Path) -> None:
    from . import io

    io.write_json(path, io.clean(result.summary()))


def _write_mcap(result: Result, path: Path) -> None:
    from .records import write_mcap

    write_mcap(result, path)


def _write_trajectories(result: Result, path: Path) -> None:
    from . import io
    from .viz.plotting import plot_trajectories

    io.write_with(path, partial(_savefig, plot_trajectories(result)))


def _write_error(result: Result, path: Path) -> None:
    from . import io
    from .viz.plotting import plot_error

    io.write_with(path, partial(_savefig, plot_error(result)))


for _writer in (
    Writer("scenario.toml", "the resolved scenario (rerunning it reproduces the run)", _write_scenario, order=10),
    Writer("run.npz", "the logged arrays (numpy's npz)", _write_arrays, order=20),
    Writer(MARKER, "metrics, status and warnings (moved in last)", _write_summary, order=30),
    Writer(
        MCAP,
        "the run as ROS 2 messages (MCAP: Foxglove, ros2 bag; --no-mcap: none)",
        _write_mcap,
        wants=mcap_log,
        order=35,
    ),
    Writer("trajectories.png", "X-Y paths (at least two samples)", _write_trajectories, wants=picture, order=40),
    Writer(
        "error.png", "|xi_i| of every follower against t (at least two samples)", _write_error, wants=picture, order=50
    ),
):
    register(_writer)


def later(result: Result, options: Options) -> bool:
    """A file another command writes into the folder afterwards: ``save`` never writes it.

    Registered all the same, so that a new run into the folder removes the one
    an earlier run left (an ``animation.gif`` or a ``report.html`` of the
    previous run would show a run the folder no longer holds).

    Parameters
    ----------
    result : Result
        The run being saved (not read).
    options : Options
        What the caller asked for (not read).

    Returns
    -------
    bool
        Always False.
    """
    return False


def _written_later(result: Result, path: Path) -> None:  # pragma: no cover - never called (wants=later)
    raise AssertionError(f"{path.name} is written by another command, not by runs.save")


for _writer in (
    Writer("animation.gif", "corral animate's animation (removed by a new run)", _written_later, wants=later, order=60),
    Writer(
        "animation.mp4", "corral animate --format mp4's (removed by a new run)", _written_later, wants=later, order=61
    ),
    Writer("report.html", "corral report's page (removed by a new run)", _written_later, wants=later, order=62),
    Writer(
        "run.gif",
        "corral replay DIR/run.mcap's animation (removed by a new run)",
        _written_later,
        wants=later,
        order=63,
    ),
):
    register(_writer)


#: The statuses a run can end in.
STATUSES = ("complete", "diverged", "interrupted")
#: What summary.json must hold for :func:`load`, and the type each must have.
_SUMMARY_KEYS: dict[str, tuple[type, ...]] = {
    "law": (str,),
    "dynamics": (str,),
    "steps": (int,),
    "status": (str,),
    "saturated_steps": (int,),
    "c": (int, float),
}


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0]}" if text else type(e).__name__


def _read_arrays(path: Path, sc: Any) -> dict[str, Any]:
    """run.npz's arrays, checked against the scenario beside them (a one-line error naming the file)."""
    import zipfile

    import numpy as np

    try:
        with path.open("rb") as fh, np.load(fh, allow_pickle=False) as z:  # (our handle: closed on any error)
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError) as e:
        raise CorralError(f"{path}: not a readable run archive ({_first_line(e)})") from None
    for key in ("t", "x"):
        if key not in arrays:
            raise CorralError(f"{path}: has no array {key!r}: not a run's arrays")
    t, x = arrays["t"], arrays["x"]
    width = len(sc.followers) + len(sc.targets)
    if t.ndim != 1 or x.shape != (len(t), width, 4):
        raise CorralError(
            f"{path}: x has shape {x.shape} and t {t.shape}, but scenario.toml has {len(sc.followers)} followers "
            f"and {len(sc.targets)} targets, so x must be ({len(t)}, {width}, 4): the files are not one run's"
        )
    return arrays


def _read_summary(path: Path) -> dict[str, Any]:
    """summary.json, with the keys :func:`load` needs of the right types (a one-line error naming the file)."""
    try:
        s = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CorralError(f"{path}: not JSON ({_first_line(e)})") from None
    if not isinstance(s, dict):
        raise CorralError(f"{path}: must hold a JSON object, got {type(s).__name__}")
    for key, types in _SUMMARY_KEYS.items():
        if key not in s:
            raise CorralError(f"{path}: has no {key!r}: not a run's summary")
        v = s[key]
        if isinstance(v, bool) or not isinstance(v, types):
            raise CorralError(f"{path}: {key} must be {' or '.join(t.__name__ for t in types)}, got {v!r}")
    if s["status"] not in STATUSES:
        raise CorralError(f"{path}: status must be one of {', '.join(STATUSES)}, got {s['status']!r}")
    return s


def load(folder: str | Path) -> Result:
    """Read a run folder written by :func:`save` (or ``corral run``).

    Parameters
    ----------
    folder : str or Path
        The run folder; it must hold ``scenario.toml``, ``run.npz`` and
        ``summary.json`` (the pictures are not read).

    Returns
    -------
    Result
        The run as it was saved: the resolved scenario, every logged array and
        the accumulated measures of the summary; it stands alone (its
        :meth:`~corral.sim.result.Result.summary` is recomputed from them).

    Raises
    ------
    CorralError
        When one of the three files is missing (``folder`` is not a run folder), or
        one is corrupt or not the others' run (a truncated archive, an ``x`` whose
        shape is not the scenario's, a summary that is not JSON, lacks a key or
        names an unknown status): one line naming the file.
    ScenarioError
        When ``scenario.toml`` is malformed.

    Examples
    --------
    >>> import tempfile
    >>> import numpy as np
    >>> from corral import assemble, load as load_scenario, simulate
    >>> res = simulate(assemble(load_scenario("rendezvous", ["duration=0.2"])), engine="reference")
    >>> with tempfile.TemporaryDirectory() as d:
    ...     back = load(save(res, d, pictures=False))
    >>> back.status, back.followers, np.array_equal(back.x, res.x)
    ('complete', ('R1', 'R2', 'R3', 'R4'), True)
    >>> back.summary()["final_error"] == res.summary()["final_error"]
    True
    """
    from .scenario import load as load_scenario
    from .sim import avoidance, caging  # noqa: F401  (register the delivery and avoidance metrics)
    from .sim.result import from_saved

    d = Path(folder)
    for name in LOADED:
        if not (d / name).is_file():
            raise CorralError(f"{d}: not a run folder ({name} is missing)")
    sc = load_scenario(d / "scenario.toml")
    arrays = _read_arrays(d / "run.npz", sc)
    s = _read_summary(d / "summary.json")
    return from_saved(sc, arrays, s)
