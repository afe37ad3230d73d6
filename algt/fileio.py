"""Writing files so that no reader ever sees half of one: the one writer of every algt artifact.

:func:`atomic_write` writes ``data`` to a hidden temporary file in the target's own directory
(``.<name>.<random>.tmp``), flushes and ``fsync``s it, renames it over the target and syncs the
directory. The target therefore holds either its old content or the complete new one, whatever
happens meanwhile (full disk, kill, power loss). The temporary file is created with mode
``0o666`` masked by the process umask, exactly like a file opened with ``open(path, "w")``
(``tempfile.mkstemp`` would make every artifact ``0600``).

Every failure of the file system is an :class:`OutputError`: an ``OSError`` whose message is one
line naming the path and the problem (``runs/x/g.json: No space left on device``); nothing is
left behind (the temporary file is removed). A temporary file that a killed process could not
remove is found by :func:`remove_stale_temporaries` (resumed runs call it).

Figures go through the same path: :func:`save_figure` renders a matplotlib figure to memory
first, :func:`png_bytes` encodes an image array.

Outputs are regular files only, and never one of the command's inputs
(:func:`check_output_path` with ``inputs``, before any work; :func:`atomic_write` refuses a
device, FIFO or socket again at the write). A symlink given as an output is followed: the file
it points to is replaced (atomically, in that file's directory) and the link stays.
:func:`file_fingerprint` identifies a file by its content (what a resumed run checks) and
:func:`directory_lock` keeps a second process out of an output directory in use
(docs/reliability.md).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import io
import os
import secrets
import stat
from pathlib import Path
from typing import Iterable, Iterator

__all__ = ["OutputError", "atomic_write", "check_output_path", "make_directory", "save_figure", "png_bytes",
           "remove_stale_temporaries", "file_fingerprint", "directory_lock", "TEMP_GLOB", "LOCK_FILE"]

#: Glob of the temporary files :func:`atomic_write` creates (hidden, ``.tmp`` suffix).
TEMP_GLOB = ".*.tmp"
#: The lock file :func:`directory_lock` holds in an output directory.
LOCK_FILE = ".algt.lock"


class OutputError(OSError):
    """A file that cannot be written; ``str(exc)`` is one line naming the path and the problem."""

    def __init__(self, path: str | os.PathLike, problem: str, errno_: int | None = None):
        super().__init__(errno_ or 0, problem)
        self.path = str(path)
        self.problem = problem

    def __str__(self) -> str:
        return f"{self.path}: {self.problem}"

    def __reduce__(self):  # crosses process boundaries intact (worker pools)
        return type(self), (self.path, self.problem, self.errno)


def _problem(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def make_directory(directory: str | os.PathLike) -> Path:
    """``mkdir -p``; failures (a file in the way, permission) are one-line :class:`OutputError` errors."""
    directory = Path(directory)
    for parent in (directory, *directory.parents):
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise OutputError(parent, "is not a directory", errno.ENOTDIR)
            break
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        where = Path(exc.filename) if exc.filename else directory
        raise OutputError(where, f"cannot create directory ({_problem(exc)})", exc.errno) from exc
    if not directory.is_dir():
        raise OutputError(directory, "is not a directory", errno.ENOTDIR)
    return directory


def check_output_path(path: str | os.PathLike, inputs: Iterable[str | os.PathLike | None] = ()) -> Path:
    """Fail early (before any work) when ``path`` cannot be an output file.

    Creates the parent directory if needed; raises :class:`OutputError` when the path is a
    directory, a device, FIFO or socket, one of ``inputs`` (the same file, through any link;
    None entries are skipped), its parent is not a directory, or the directory is not writable.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(path, "is a directory (give a file name)", errno.EISDIR)
    _check_regular(path)
    for source in inputs:
        if source is not None and _same_file(path, Path(source)):
            raise OutputError(path, f"is also an input ({source}): give another output path", errno.EEXIST)
    make_directory(path.parent)
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise OutputError(path, f"cannot write in {path.parent} (permission denied)", errno.EACCES)
    return path


def _check_regular(path: Path) -> None:
    """OutputError when ``path`` (followed through links) exists and is not a regular file."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return  # absent (or a dangling link): a new file is created
    if not stat.S_ISREG(mode) and not stat.S_ISDIR(mode):
        raise OutputError(path, "is a device, FIFO or socket, not a regular file: give a file name", errno.EINVAL)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)  # hard links and symlinks too
    except OSError:  # one of them does not exist yet
        return os.path.realpath(a) == os.path.realpath(b)


def atomic_write(path: str | os.PathLike, data: bytes | str) -> Path:
    """Write ``data`` (``str`` is UTF-8 encoded) to ``path``: all of it or nothing (see module doc).

    The parent directory is created. Raises :class:`OutputError` naming ``path``.
    """
    path = Path(path)
    if isinstance(data, str):
        data = data.encode("utf-8")
    if path.is_symlink():  # written through: the link's target is replaced, the link stays
        path = Path(os.path.realpath(path))
    if path.is_dir():
        raise OutputError(path, "is a directory (give a file name)", errno.EISDIR)
    _check_regular(path)
    make_directory(path.parent)
    tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # 0o666 & ~umask, as open()
    except OSError as exc:
        raise OutputError(path, f"cannot create file ({_problem(exc)})", exc.errno) from exc
    try:
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except OSError as exc:
            raise OutputError(path, _problem(exc), exc.errno) from exc
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    _sync_directory(path.parent)
    return path


def _sync_directory(directory: Path) -> None:
    """Make the rename durable (best effort: not every platform can open a directory)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def save_figure(fig, path: str | os.PathLike, **savefig_kwargs) -> Path:
    """``fig.savefig`` through :func:`atomic_write` (the format follows the suffix, PNG default)."""
    path = Path(path)
    buf = io.BytesIO()
    fmt = path.suffix.lstrip(".").lower() or "png"
    fig.savefig(buf, format=fmt, **savefig_kwargs)
    return atomic_write(path, buf.getvalue())


def png_bytes(image, path_hint: str | os.PathLike = "image") -> bytes:
    """PNG bytes of a uint8 image, ``(H, W)`` grey or ``(H, W, 3)`` **RGB** (written as RGB)."""
    import cv2
    import numpy as np

    array = np.ascontiguousarray(image)
    if array.ndim == 3:
        array = cv2.cvtColor(array, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", array, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise OutputError(path_hint, "could not encode the image as PNG")
    return buf.tobytes()


def remove_stale_temporaries(*directories: str | os.PathLike) -> list[Path]:
    """Remove the hidden ``.*.tmp`` files a killed writer left in ``directories``; return them.

    Only the temporaries of :func:`atomic_write` (and of the city-image cache, which uses the
    same pattern) match: complete outputs are renamed to their final names.
    """
    removed = []
    for d in directories:
        d = Path(d)
        if d.is_dir():
            for tmp in d.glob(TEMP_GLOB):
                if tmp.is_file():
                    tmp.unlink(missing_ok=True)
                    removed.append(tmp)
    return removed


def file_fingerprint(path: str | os.PathLike) -> str:
    """``"<size>:<sha256>"`` of a file's whole content (one read; far less than mapping the
    image): what a resumed run checks its inputs against, so that a file replaced at the same
    path is noticed."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            digest = hashlib.file_digest(fh, "sha256").hexdigest()
            size = os.fstat(fh.fileno()).st_size
    except OSError as exc:
        raise OutputError(path, f"cannot read file ({_problem(exc)})", exc.errno) from exc
    return f"{size}:{digest}"


@contextlib.contextmanager
def directory_lock(directory: str | os.PathLike) -> Iterator[Path]:
    """Hold an exclusive lock on an output directory (``flock`` of ``DIR/.algt.lock``) while the
    block runs; a second holder, in this process or another, gets an :class:`OutputError` at
    once. The kernel drops the lock when the holder exits, however it ends (kill -9 included);
    the empty lock file stays."""
    directory = make_directory(directory)
    path = directory / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as exc:
        raise OutputError(path, f"cannot create the lock file ({_problem(exc)})", exc.errno) from exc
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputError(directory, "is in use by another algt run (it holds "
                              f"{LOCK_FILE}); wait for it to finish or give another output directory",
                              errno.EBUSY) from None
        try:
            yield directory
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
