"""Outputs that lose nothing: checked before the work starts, locked, written whole, never over an input.

Every subcommand that writes files uses these:

- :func:`check_output_file` / :func:`check_output_dir` run *before* the work, so a bad
  ``--out`` (an existing file where a folder is wanted, a path under a file, a read-only
  folder, the input itself, a folder inside the input) is a one-line error at once, not a
  traceback after an hour of computing;
- :class:`OutputLock` keeps two runs from writing into one folder at the same time (their
  CSVs would interleave); the second is refused with the first one's process id;
- :func:`atomic_write_text` / :func:`atomic_path` write to a temporary file beside the
  target and rename it into place, so a failure half-way leaves the old file or none,
  never a file cut mid-row;
- :func:`sigterm_as_interrupt` turns SIGTERM into :class:`KeyboardInterrupt` while the work
  runs, so ``kill`` and Ctrl-C take the same path: partial results are written, marked
  interrupted.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import tempfile
from pathlib import Path
from typing import Iterable, Iterator


class OutputError(ValueError):
    """An output path cannot be used; the message names the option and the fix."""


def _same_or_inside(path: Path, other: Path) -> str | None:
    """``'same'`` when ``path`` is ``other``, ``'inside'`` when it lies under the folder ``other``."""
    p, o = path.resolve(), other.resolve()
    if p == o or (p.exists() and o.exists() and os.path.samefile(p, o)):
        return "same"
    if o.is_dir() and (o in p.parents):
        return "inside"
    return None


def _writable_parent(path: Path, option: str) -> None:
    """The nearest existing ancestor of ``path`` must be a writable folder."""
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{option}: {path} lies under {parent}, which is a file, not a folder; choose another path")
    _probe(parent, option)


def _probe(folder: Path, option: str) -> None:
    """Create and remove a file in ``folder``: permission bits alone do not tell (root, /proc, a read-only mount)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".scopepilot-probe.", dir=folder)
    except OSError as err:
        raise OutputError(f"{option}: cannot write into {folder} ({err.strerror or err}); choose a writable folder") from None
    os.close(fd)
    os.unlink(name)


def check_output_file(path: Path, option: str, inputs: Iterable[Path] = ()) -> Path:
    """Check that ``path`` can be written as a file, is none of ``inputs`` and lies in none of them."""
    path = Path(path)
    for inp in inputs:
        rel = _same_or_inside(path, Path(inp))
        if rel == "same":
            raise OutputError(f"{option}: {path} is the input {inp}; writing it would destroy the input. "
                              "Choose another output path")
    if path.exists() and path.is_dir():
        raise OutputError(f"{option}: {path} is a folder; give a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{option}: {path} is read-only; choose another output path")
    _writable_parent(path, option)
    return path


def check_output_dir(path: Path, option: str, inputs: Iterable[Path] = ()) -> Path:
    """Check that ``path`` can be used as an output folder, is no input and lies inside none."""
    path = Path(path)
    for inp in inputs:
        rel = _same_or_inside(path, Path(inp))
        if rel == "same":
            raise OutputError(f"{option}: {path} is the input {inp}; choose an output folder outside it")
        if rel == "inside":
            raise OutputError(f"{option}: {path} lies inside the input {inp}; the next run would read its own "
                              "output. Choose an output folder outside it")
    if path.exists() and not path.is_dir():
        raise OutputError(f"{option}: {path} is a file, not a folder; choose a folder path")
    if path.exists() and not os.access(path, os.W_OK | os.X_OK):
        raise OutputError(f"{option}: cannot write into {path} (permission denied); choose a writable folder")
    if path.is_dir():
        _probe(path, option)
    else:
        _writable_parent(path, option)
    return path


class OutputLock:
    """An exclusive lock on an output folder for the life of a run (``fcntl.flock``; released on exit or crash).

    Raises :class:`OutputError` when another live process holds it.
    """

    NAME = ".scopepilot.lock"

    def __init__(self, folder: Path, option: str = "--out") -> None:
        self.folder = Path(folder)
        self.option = option
        self._fh = None

    def __enter__(self) -> "OutputLock":
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / self.NAME
        fh = open(path, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            fh.close()
            raise OutputError(f"{self.option}: {self.folder} is in use by a running scopepilot (pid {holder}); "
                              "wait for it or choose another folder") from None
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        self._fh = fh
        return self

    def __exit__(self, *exc) -> None:
        if self._fh is not None:
            with contextlib.suppress(OSError):
                (self.folder / self.NAME).unlink()
            fcntl.flock(self._fh, fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None


def partial_path(path: Path) -> Path:
    """Where a video is written before it is complete: ``.STEM.partial.SUFFIX`` beside it (the suffix kept,
    since OpenCV's writers choose the container by it); renamed onto ``path`` once closed."""
    path = Path(path)
    return path.with_name(f".{path.stem}.partial{path.suffix}")


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path``; renamed onto ``path`` only when the block ends without error."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes it 0600; a finished output gets the usual mode
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While the block runs, SIGTERM raises :class:`KeyboardInterrupt` (as Ctrl-C does) in the main thread."""
    def _raise(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    try:
        previous = signal.signal(signal.SIGTERM, _raise)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
