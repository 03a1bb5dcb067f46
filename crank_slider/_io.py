"""Files written so that nothing half-written is ever left under a final name.

Every file the toolkit writes goes through :func:`atomic_path` (or its
wrappers :func:`atomic_write_text`, :func:`atomic_write_bytes`,
:func:`atomic_open`, :func:`atomic_savefig`): the content is written to a
temporary file with a unique name in the target's own folder, flushed to disk
(``fsync``), then renamed over the target (``os.replace``, atomic on POSIX).
A reader sees either the old file or the new one, never a part. The
temporary file is removed on any exception, on Ctrl-C (SIGINT) and on
SIGTERM (while a write is in progress SIGTERM is turned into
:class:`Interrupted` if nothing else handles it). After SIGKILL a temporary
file can remain; its name starts with a dot and contains ``.tmp``, and it is
never mistaken for a result.

:class:`OutputFolder` does the same for a whole folder of results (the
command line's ``--out``): it is checked before any computation, the results
are written into a staging folder beside it, and the staging folder is
swapped in whole at the end, so two runs into one folder never mix.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from .errors import ParameterError

__all__ = [
    "Interrupted",
    "OutputError",
    "OutputFolder",
    "atomic_open",
    "atomic_path",
    "atomic_savefig",
    "atomic_write_bytes",
    "atomic_write_text",
    "pending_signal",
    "termination_as_interrupt",
]

#: Text every temporary name carries (``.<stem>.<random>.tmp<suffix>``).
TEMP_MARK = ".tmp"
#: The file that marks a folder as a crank-slider output folder.
MARKER_FILE = "settings.toml"


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; ``signum`` says which (a KeyboardInterrupt)."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


class OutputError(ParameterError):
    """An output path cannot be used (the message names the option and why)."""


_RECEIVED: list[int] = []


def _raise_interrupted(signum, frame):  # pragma: no cover - called by the OS
    _RECEIVED.append(int(signum))
    raise Interrupted(signum)


def pending_signal() -> int | None:
    """The first SIGINT/SIGTERM that :func:`termination_as_interrupt` turned into an exception.

    Counted from the start of the outermost :func:`termination_as_interrupt`
    block that is still open. Code that catches KeyboardInterrupt to return
    partial results (as ``simulate`` does) can hide it; a caller asks here
    afterwards.
    """
    return _RECEIVED[0] if _RECEIVED else None


@contextlib.contextmanager
def termination_as_interrupt(signals=(signal.SIGTERM,)) -> Iterator[None]:
    """Within the block, the given signals raise :class:`Interrupted` (main thread only).

    A signal whose handler is not the default one (someone else handles it)
    is left alone; outside the main thread nothing is changed.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    for s in signals:
        if signal.getsignal(s) in (signal.SIG_DFL, signal.default_int_handler):
            old[s] = signal.signal(s, _raise_interrupted)
    if old and all(h in (signal.SIG_DFL, signal.default_int_handler) for h in old.values()):
        # the outermost scope: signals of earlier scopes (already handled) are forgotten
        _RECEIVED.clear()
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _temp_name(path: Path) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f"{TEMP_MARK}{path.suffix}",
                               dir=path.parent)
    os.close(fd)
    return Path(tmp)


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, mode: int | None = None) -> Iterator[Path]:
    """A temporary path to write ``path``'s new content to; renamed over ``path`` on success.

    The temporary file is in ``path``'s folder (created if missing), has a
    unique name ending in ``.tmp<suffix of path>`` (so that writers that
    choose the format by the suffix, matplotlib's ``savefig`` or numpy's
    ``savez``, still do), and is removed if the block raises anything,
    KeyboardInterrupt and SIGTERM (:class:`Interrupted`) included.

    Parameters
    ----------
    path : str or path-like
        Final file name.
    mode : int, optional
        Permission bits of the new file; default those of the file it
        replaces, else 0o644.

    Yields
    ------
    pathlib.Path
        The temporary file (exists, empty) to write to.
    """
    path = Path(path)
    if path.name == "":
        raise OutputError(f"not a file name: {str(path)!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    with termination_as_interrupt():
        tmp = _temp_name(path)
        try:
            yield tmp
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            if mode is None:
                try:
                    mode = os.stat(path).st_mode & 0o777
                except FileNotFoundError:
                    mode = 0o644
            os.chmod(tmp, mode)
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    _fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w", *, encoding: str | None = "utf-8",
                newline: str | None = None) -> Iterator[IO[Any]]:
    """``open`` for writing through :func:`atomic_path` (``mode`` "w" or "wb")."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp:
        if mode == "wb":
            with open(tmp, "wb") as fh:
                yield fh
        else:
            with open(tmp, "w", encoding=encoding, newline=newline) as fh:
                yield fh


def atomic_write_text(path: str | os.PathLike[str], text: str, *,
                      encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "w", encoding=encoding) as fh:
        fh.write(text)
    return Path(path)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def atomic_savefig(fig, path: str | os.PathLike[str], **kwargs) -> Path:
    """``fig.savefig`` into a temporary file, then renamed to ``path``; returns the path."""
    path = Path(path)
    kwargs.setdefault("format", path.suffix.lstrip(".") or "png")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kwargs)
    return path


# ---------------------------------------------------------------------------
# Output folders
# ---------------------------------------------------------------------------

_STAGING = re.compile(r"^\.(?P<name>.+)\.(?P<kind>staging|old)-(?P<pid>\d+)-[^/]+$")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class OutputFolder:
    """A results folder checked before the computation and replaced whole at the end.

    Checks, in this order, each failing with a one-line :class:`OutputError`
    that names ``option``: the name is not empty; it is not an existing
    file; an existing folder is empty, or ``force`` is set and the folder is
    a crank-slider output (it holds :data:`MARKER_FILE`: ``force`` never
    replaces a folder of other files); the parent folder is writable (a
    staging folder is made there now, so this is proven, not guessed).

    Results are written into :attr:`staging` (``.<name>.staging-<pid>-*``
    beside the target) with the atomic helpers; :meth:`commit` then renames
    it to the target in one step (with ``force`` the old folder is first
    renamed aside, then removed), under a lock on the parent folder, so a
    concurrent run sees the old folder or the new one, never a mix. Leaving
    the ``with`` block without :meth:`commit` (an exception, SIGINT,
    SIGTERM) removes the staging folder. Staging folders left by processes
    that no longer run (SIGKILL) are removed when the next OutputFolder is
    made beside them.

    Parameters
    ----------
    path : str or path-like
        The results folder.
    force : bool
        Replace an existing output folder of this toolkit.
    option : str
        Name of the option in messages (``"--out"``).
    """

    def __init__(self, path: str | os.PathLike[str], *, force: bool = False,
                 option: str = "--out") -> None:
        text = os.fspath(path)
        if not text.strip():
            raise OutputError(f"{option} must name a folder, got {text!r}")
        self.option = option
        self.force = bool(force)
        self.path = Path(text).absolute()
        if self.path.name in ("", ".", ".."):
            self.path = self.path.resolve()
        self._check_target()
        parent = self.path.parent
        if not parent.is_dir():
            try:
                parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise OutputError(f"{option} {text}: cannot create the parent folder "
                                  f"({exc.strerror})") from None
        self._remove_stale(parent)
        try:
            self.staging = Path(tempfile.mkdtemp(
                prefix=f".{self.path.name}.staging-{os.getpid()}-", dir=parent))
        except OSError as exc:
            raise OutputError(f"{option} {text}: folder {parent} is not writable "
                              f"({exc.strerror})") from None
        umask = os.umask(0o022)
        os.umask(umask)
        os.chmod(self.staging, 0o777 & ~umask)  # mkdtemp made it 0700
        self._done = False

    def _check_target(self) -> None:
        p, option = self.path, self.option
        if p.exists() and not p.is_dir():
            raise OutputError(f"{option} {p}: is an existing file, not a folder")
        if p.is_dir() and any(p.iterdir()):
            if not self.force:
                raise OutputError(
                    f"{option} {p}: the folder already holds files (another run's results?); "
                    f"use --force to replace it whole, or another folder")
            if not (p / MARKER_FILE).is_file():
                raise OutputError(
                    f"{option} {p}: not a crank-slider output folder (no {MARKER_FILE}); "
                    f"--force replaces only those: choose another folder")
        if p.is_dir() and not os.access(p.parent, os.W_OK):
            raise OutputError(f"{option} {p}: its parent folder is not writable")

    def _remove_stale(self, parent: Path) -> None:
        with contextlib.suppress(OSError):
            for entry in parent.iterdir():
                m = _STAGING.match(entry.name)
                if m and m["name"] == self.path.name and not _pid_alive(int(m["pid"])):
                    shutil.rmtree(entry, ignore_errors=True)

    def file(self, name: str) -> Path:
        """Where the file ``name`` of the results is written now (inside :attr:`staging`)."""
        if self._done:
            raise RuntimeError("the output folder was already committed or discarded")
        return self.staging / name

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        fd = os.open(self.path.parent, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)  # releases the lock

    def commit(self) -> Path:
        """Swap the staging folder in as the results folder; returns its path.

        Raises
        ------
        OutputError
            If, without ``force``, another run has filled the folder since
            the check (this run's results are then discarded, the other
            run's kept whole).
        """
        if self._done:
            raise RuntimeError("the output folder was already committed or discarded")
        with termination_as_interrupt(), self._locked():
            _fsync_dir(self.staging)
            try:
                os.rename(self.staging, self.path)  # target absent or an empty folder
            except OSError as exc:
                if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR):
                    raise
                if not self.force or not (self.path / MARKER_FILE).is_file():
                    self.discard()
                    raise OutputError(
                        f"{self.option} {self.path}: another run wrote its results there "
                        f"meanwhile (kept); this run's results were discarded") from None
                old = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.old-{os.getpid()}-",
                                            dir=self.path.parent))
                os.rename(self.path, old / "results")
                os.rename(self.staging, self.path)
                shutil.rmtree(old, ignore_errors=True)
            _fsync_dir(self.path.parent)
        self._done = True
        return self.path

    def discard(self) -> None:
        """Remove the staging folder and everything written into it (idempotent)."""
        if not self._done:
            shutil.rmtree(self.staging, ignore_errors=True)
            self._done = True

    def __enter__(self) -> OutputFolder:
        return self

    def __exit__(self, *exc) -> None:
        self.discard()
