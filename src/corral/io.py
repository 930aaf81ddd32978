"""Atomic file output: a crash never leaves a half-written file behind.

Everything is written to a temporary file in the target folder, flushed, then
renamed over the destination.  Files get the usual permissions (``0666`` less the
umask, as ``open`` would give), and an error names the destination, never the
temporary file.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

#: The signals :func:`deferred_interrupt` holds.
HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_umask_lock = threading.Lock()


def umask() -> int:
    """The process umask (read by setting it and putting it back)."""
    with _umask_lock:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def renamed(e: OSError, path: str | Path) -> OSError:
    """``e`` naming ``path`` (the user's destination) instead of a temporary file."""
    if e.errno is None:
        return e
    out = OSError(e.errno, e.strerror or os.strerror(e.errno), str(path))
    out.__cause__ = e
    return out


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "wb", encoding: str | None = None) -> Iterator[IO[Any]]:
    """Open a temporary sibling of ``path``; on success it replaces ``path``.

    Parameters
    ----------
    path : str or Path
        The destination; its folder is made if missing.
    mode : str
        The file mode, ``"wb"`` or ``"w"``.
    encoding : str, optional
        The text encoding (text mode).

    Yields
    ------
    file object
        The temporary file, flushed and synced before the rename.

    Raises
    ------
    OSError
        A full disk, a read-only folder: the error names ``path``, not the
        temporary file (which is removed).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> with tempfile.TemporaryDirectory() as d:
    ...     with atomic_open(Path(d) / "a.txt", "w", encoding="utf-8") as fh:
    ...         _ = fh.write("whole")
    ...     sorted(p.name for p in Path(d).iterdir()), (Path(d) / "a.txt").read_text()
    (['a.txt'], 'whole')
    """
    with _replacing(path, ".tmp") as (fd, _), os.fdopen(fd, mode, encoding=encoding) as fh:
        yield fh
        fh.flush()
        os.fsync(fh.fileno())


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[str]:
    """The name of a temporary sibling of ``path`` for a writer that takes a file name; on success it replaces ``path``.

    What :func:`atomic_open` is for a library that opens the file itself (an
    encoder given a path, such as ffmpeg's).

    Parameters
    ----------
    path : str or Path
        The destination; its folder is made if missing.
    suffix : str
        The temporary file's suffix (a writer that reads its format from it: ``".mp4"``).

    Yields
    ------
    str
        The temporary file's path (it exists, empty).

    Raises
    ------
    OSError
        As :func:`atomic_open`: the error names ``path``; the temporary file is removed.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> with tempfile.TemporaryDirectory() as d:
    ...     with atomic_path(Path(d) / "a.txt") as tmp:
    ...         _ = Path(tmp).write_text("whole")
    ...     sorted(p.name for p in Path(d).iterdir()), (Path(d) / "a.txt").read_text()
    (['a.txt'], 'whole')
    """
    with _replacing(path, suffix) as (fd, tmp):
        os.close(fd)
        yield tmp


@contextlib.contextmanager
def _replacing(path: str | Path, suffix: str) -> Iterator[tuple[int, str]]:
    """A temporary sibling of ``path`` (its descriptor and name), renamed over ``path`` when the block ends.

    The one place of the project's atomic writes: the folder made, the file
    shared like any file (mkstemp makes 0600), removed on any failure, and an
    ``OSError`` that names ``path`` rather than the temporary file.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    except OSError as e:
        raise renamed(e, path) from None
    try:
        with contextlib.suppress(OSError):
            os.fchmod(fd, 0o666 & ~umask())
        yield fd, tmp
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(e, OSError):
            raise renamed(e, path) from None
        raise


@contextlib.contextmanager
def deferred_interrupt() -> Iterator[list[bool]]:
    """Hold Ctrl-C (SIGINT) and SIGTERM while the block runs, so a set of files is written whole.

    When the block ends the previous handlers return and each held signal is
    delivered to them (the default SIGINT handler then raises KeyboardInterrupt,
    after the files are whole).  Outside the main thread it only yields (signals
    cannot be handled there).

    Yields
    ------
    list of bool
        A one-element list that is ``[True]`` if a held signal arrived.
    """
    got = [False]
    if threading.current_thread() is not threading.main_thread():
        yield got
        return
    held: list[signal.Signals] = []

    def hold(signum: int, frame: object) -> None:
        got[0] = True
        if signum not in held:
            held.append(signal.Signals(signum))

    previous = {s: signal.signal(s, hold) for s in HELD_SIGNALS}
    try:
        yield got
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        for s in held:
            if previous[s] not in (signal.SIG_IGN, None):
                signal.raise_signal(s)


def clean(o: Any) -> Any:
    """JSON-safe copy: non-finite floats become null."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: clean(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [clean(v) for v in o]
    return o


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, as UTF-8 (:func:`atomic_open`)."""
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def write_json(path: str | Path, data: Any) -> None:
    """Write ``data`` to ``path`` atomically as indented JSON.

    NumPy scalars and arrays become numbers and lists; pass the data through
    :func:`clean` first if it may hold non-finite floats.

    Raises
    ------
    ValueError
        For a non-finite float (JSON has none).
    TypeError
        For a value JSON cannot hold.
    """
    write_text(path, json.dumps(data, indent=2, allow_nan=False, default=_jsonable) + "\n")


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"cannot serialise {type(o).__name__}")


def write_npz(path: str | Path, **arrays: Any) -> None:
    """Atomic ``np.savez``, uncompressed.

    A run's logs are float noise to zlib (measured on a 166 MB log: deflate saved 27 % and took 6.2 s, 3.3 s at level 1;
    storing takes 0.2 s).
    """
    with atomic_open(path, "wb") as fh:
        np.savez(fh, **arrays)


def write_with(path: str | Path, writer: Callable[[IO[Any]], None]) -> None:
    """Atomic write through a callback that writes to a binary file object."""
    with atomic_open(path, "wb") as fh:
        writer(fh)
