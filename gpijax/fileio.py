"""Atomic file writes: write a temporary file beside the target, then rename it into place.

A reader never sees a half-written file, and an interrupted write leaves the old file (or none).
A write killed hard (``kill -9``) leaves its temporary file behind; such files (named
``.NAME.XXXXXXXX[.ext].tmp[.ext]``, older than :data:`STALE_S` seconds) are removed the next time
the folder is written. Output paths are checked *before* the work starts
(:func:`check_output_path`), and every OS failure of a write is one :class:`OutputError` line.

:func:`file_lock` serializes work between processes with an advisory ``fcntl.flock`` on a lock
file (the policy cache takes one per entry, so two solves of the same problem do not both run);
where Python has no ``fcntl`` (Windows) it does not lock.

:func:`read_text` reads an input file of a scenario (the TOML file, a reference's CSV) as UTF-8
text, every failure one :class:`~gpijax.errors.ScenarioError` line.
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import re
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from .errors import OutputError, ScenarioError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no advisory locks, file_lock does not lock
    fcntl = None

#: Extensions of the outputs (checked before the work starts).
PLOT_EXTENSIONS = (".png", ".pdf", ".svg", ".eps", ".ps", ".jpg", ".jpeg", ".tif", ".tiff")
ANIMATION_EXTENSIONS = (".gif",)
HDF5_EXTENSIONS = (".h5", ".hdf5", ".hdf")
#: Temporary files older than this (seconds) are taken for leftovers of killed writes.
STALE_S = 300.0
#: The temporary-name pattern of :func:`atomic_path` (``mkstemp`` adds 8 characters of [a-z0-9_]).
_TMP_RE = re.compile(r"^\..+\.[a-z0-9_]{8}(\.[A-Za-z0-9]+)*\.tmp(\.[A-Za-z0-9]+)?$")


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def remove_stale_temps(folder: str | Path, older_than: float = STALE_S) -> list[Path]:
    """Remove temporary files of killed writes in ``folder``; return those removed."""
    removed = []
    now = time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        if not _TMP_RE.match(entry.name):
            continue
        try:
            if entry.is_file(follow_symlinks=False) and now - entry.stat().st_mtime > older_than:
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            pass  # another process removed or renamed it meanwhile
    return removed


def check_output_path(
    path: str | Path, flag: str, extensions: tuple[str, ...] | None = None
) -> Path:
    """Check, before any work, that ``path`` can be written; raise :class:`OutputError` if not.

    The extension must be one of ``extensions`` (lower case, with the dot; ``None``: any). The
    target must not be a directory; its nearest existing ancestor must be a directory in which a
    file can be created (tried for real, so read-only mounts and ``/proc`` are caught, as root too).
    Missing folders are created by the write itself.
    """
    p = Path(path)
    if str(path) == "" or p.name in ("", ".", ".."):
        raise OutputError(f"{flag} {str(path)!r}: not a file name")
    if extensions is not None and p.suffix.lower() not in extensions:
        got = repr(p.suffix) if p.suffix else "no extension"
        raise OutputError(f"{flag} {str(path)!r}: {got}, expected one of {', '.join(extensions)}")
    if p.is_dir():
        raise OutputError(f"{flag} {str(path)!r}: is a directory")
    folder = p.parent
    while not folder.exists():
        if folder.is_symlink():  # a dangling link
            raise OutputError(f"{flag} {str(path)!r}: {str(folder)!r} is a broken link")
        folder = folder.parent
    if not folder.is_dir():
        raise OutputError(f"{flag} {str(path)!r}: {str(folder)!r} is not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".gpijax-probe.", suffix=".tmp", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(
            f"{flag} {str(path)!r}: cannot write in {str(folder)!r}: {_why(exc)}"
        ) from None
    return p


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = "", ext: str = "") -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto ``path`` on success.

    The temporary name is ``.NAME.XXXXXXXX{suffix}.tmp{ext}`` (``ext`` for writers that pick the
    format from the name). Stale temporaries of killed writes in the folder are removed first.
    OS failures (read-only folder, disk full, a directory in the way) raise :class:`OutputError`
    and leave no temporary file.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(path.parent)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{path.name}.", suffix=suffix + ".tmp" + ext, dir=path.parent
        )
        os.close(fd)
    except OSError as exc:
        raise OutputError(f"cannot write {str(path)!r}: {_why(exc)}") from None
    tmp = Path(tmp)
    try:
        try:
            yield tmp
        except OSError as exc:
            if exc.errno in (
                errno.ENOSPC,
                errno.EDQUOT,
                errno.EROFS,
                errno.EACCES,
                errno.EPERM,
                errno.EIO,
            ):
                raise OutputError(f"cannot write {str(path)!r}: {_why(exc)}") from None
            raise
        try:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(
                tmp, 0o666 & ~umask
            )  # mkstemp creates 0600; give the file the usual permissions
            os.replace(tmp, path)
        except OSError as exc:
            raise OutputError(f"cannot write {str(path)!r}: {_why(exc)}") from None
    finally:
        with contextlib.suppress(OSError):
            if tmp.exists():
                tmp.unlink()


def read_text(path: Path, what: str) -> str:
    """The text of an input file as UTF-8 (a leading byte-order mark is dropped).

    Args:
        path: the file.
        what: what it is, for messages (``"scenario file"``, ``"reference.file"``).

    Raises:
        ScenarioError: the file cannot be read, or is not UTF-8 (naming the first bad byte).
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"cannot read {what} {str(path)!r}: {exc.strerror}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"{what} {str(path)!r} is not UTF-8 text (byte {exc.start}: {data[exc.start : exc.start + 1]!r})"
        ) from None


def atomic_write_text(path: str | Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def json_safe(obj):
    """``obj`` with NaN and infinities as ``None``, so that the JSON written is strict JSON.

    >>> json_safe({"ci95": float("nan"), "runs": [1.5, float("inf")]})
    {'ci95': None, 'runs': [1.5, None]}
    """
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def _take_lock(path: Path, on_wait: Callable[[Path], None] | None, blocking: bool) -> int | None:
    """An open descriptor of ``path`` holding its exclusive lock, or ``None`` (see :func:`file_lock`)."""
    waited = False
    while True:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:
            return None
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:  # another process holds it
                if not blocking:
                    os.close(fd)
                    return None
                if on_wait is not None and not waited:
                    on_wait(path)
                waited = True
                fcntl.flock(fd, fcntl.LOCK_EX)
            # the lock holds the file opened: is it still the one at ``path``? (its holder removes
            # it on release, so a waiter may have locked a removed file: then take the new one)
            held = os.fstat(fd)
            try:
                now = os.stat(path)
            except FileNotFoundError:
                now = None
            if now is not None and (now.st_dev, now.st_ino) == (held.st_dev, held.st_ino):
                return fd
            os.close(fd)
        except OSError:  # a file system without locks (ENOLCK, EOPNOTSUPP, ...)
            os.close(fd)
            return None
        except BaseException:  # interrupted while waiting
            os.close(fd)
            raise


@contextlib.contextmanager
def file_lock(
    path: str | Path, on_wait: Callable[[Path], None] | None = None, blocking: bool = True
) -> Iterator[bool]:
    """Hold an exclusive advisory lock (``fcntl.flock``) on the lock file ``path`` for the block.

    Yields ``True`` while the lock is held. The lock is first tried without waiting; when another
    process holds it, ``on_wait(path)`` is called (once) and the lock is waited for, or, with
    ``blocking=False``, the block runs at once without it. On release the lock file is removed
    (while still held: a process waiting on the removed file then takes the lock on a new one),
    so none is left behind; a process killed while holding it leaves the file, unlocked (the
    system drops the lock), which the next taker reuses.

    Yields ``False`` (and the block runs unlocked) when the lock is not held: with
    ``blocking=False`` and another holder, where Python has no ``fcntl`` (Windows: no locking at
    all, no lock file), or when the lock file cannot be created or locked (a read-only folder, a
    file system without locks), so a lock never stops the work it guards.
    """
    path = Path(path)
    fd = None if fcntl is None else _take_lock(path, on_wait, blocking)
    try:
        yield fd is not None
    finally:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(path)
            os.close(fd)  # releases the lock


def remove_stale_lock(path: str | Path) -> bool:
    """Remove the lock file ``path`` unless a process holds it (see :func:`file_lock`).

    Returns whether it was removed; a lock file that cannot be locked or removed is left alone.
    """
    if not Path(path).exists():
        return False
    with file_lock(path, blocking=False) as held:
        return held  # removed on release
