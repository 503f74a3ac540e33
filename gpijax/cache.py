"""Policy cache: solutions keyed by their content hash under :func:`cache_dir`.

The folder is ``$GPIJAX_CACHE``, else ``$XDG_CACHE_HOME/gpijax``, else ``~/.cache/gpijax``
(``gpijax cache list``, ``gpijax cache clear``). A solve with the same scenario and settings as an
earlier one is a cache hit (the file is loaded and validated against the requested scenario and
settings, not recomputed). Writes are atomic; a cache that cannot be written (read-only, full,
not a folder) never loses a solve: a warning goes to the ``gpijax`` logger and the solution is
served from memory (and still written to ``out`` when asked).

Two concurrent solves of the same problem are locked against each other: a solve (a cache miss)
takes an exclusive lock on the entry's lock file ``<entry>.lock`` beside it
(:func:`~gpijax.fileio.file_lock`, ``fcntl.flock``), checks the cache again once it holds it, and
only then solves and writes the entry. A second process asking for the same problem meanwhile
reports ``waiting for another solve of this problem (lock ...)``, waits, and is then a cache hit.
The lock file is removed on release and is no cache entry (:func:`cache_entries`); a leftover of a
killed process is removed by :func:`clear_cache` (unless it is held). Without the lock, the solves
would both run, each renaming a complete file into place (the last one wins; both are valid),
which is what happens where Python has no ``fcntl`` (Windows), where the lock file cannot be made
(a read-only cache) and in a multi-process solve (whose processes must solve together).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from .devices import is_main_process
from .errors import OutputError, PolicyFileError
from .fileio import file_lock, remove_stale_lock
from .hashing import content_hash
from .policy_file import PolicyTable, load_policy, table_from_solution, write_policy
from .progress import log, progress_callback, report
from .scenario import Scenario
from .settings import SolverSettings

if TYPE_CHECKING:
    from .solution import Solution


def cache_dir() -> Path:
    """``$GPIJAX_CACHE``, else ``$XDG_CACHE_HOME/gpijax``, else ``~/.cache/gpijax``."""
    if os.environ.get("GPIJAX_CACHE"):
        return Path(os.environ["GPIJAX_CACHE"])
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "gpijax"


def cache_entries() -> list[Path]:
    """The policy files in the cache, oldest first."""
    folder = cache_dir()
    if not folder.is_dir():
        return []
    return sorted(folder.glob("policy-*.h5"), key=lambda p: (p.stat().st_mtime, p.name))


def clear_cache() -> list[Path]:
    """Remove every policy file (and stale temporary or lock file) from the cache; return them.

    Temporary files of writes still in flight (younger than :data:`~gpijax.fileio.STALE_S`)
    and lock files held by a solve in progress are left alone.
    """
    from .fileio import STALE_S

    folder = cache_dir()
    gone = cache_entries()
    if folder.is_dir():
        now = time.time()
        gone += [
            p for p in sorted(folder.glob(".policy-*.tmp")) if now - p.stat().st_mtime > STALE_S
        ]
    for p in gone:
        try:
            p.unlink()
        except FileNotFoundError:  # removed meanwhile by someone else
            pass
        except OSError as exc:
            raise OutputError(f"cannot remove {str(p)!r} from the cache: {exc.strerror}") from None
    if folder.is_dir():
        gone += [p for p in sorted(folder.glob("policy-*.h5.lock")) if remove_stale_lock(p)]
    return gone


def cache_path(scenario: Scenario, settings: SolverSettings) -> Path:
    return cache_dir() / f"policy-{content_hash(scenario, settings)[:20]}.h5"


def lock_path(entry: Path) -> Path:
    """The lock file of the cache entry ``entry``: ``<entry>.lock`` beside it."""
    return entry.with_name(entry.name + ".lock")


def _stamp(path: Path) -> tuple[int, int, int] | None:
    """What tells whether ``path`` was replaced: inode, modification time, size (``None``: none)."""
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_ino, st.st_mtime_ns, st.st_size


def _multi_process() -> bool:
    """True in a multi-process solve, whose processes must all enter the solve (no lock then)."""
    if "jax" not in sys.modules:
        return False
    import jax

    return jax.process_count() > 1


@contextlib.contextmanager
def _entry_lock(entry: Path, say: Callable[[str], None]) -> Iterator[bool]:
    """Hold the lock of cache entry ``entry`` (see the module docstring); yield whether held."""
    if _multi_process():
        yield False
        return

    def waiting(lock: Path) -> None:
        say(f"waiting for another solve of this problem (lock {lock})")

    with file_lock(lock_path(entry), on_wait=waiting) as held:
        yield held


class _Entry:
    """The cache entry of one problem: its path and content hash, loaded or solved and written."""

    def __init__(self, scenario: Scenario, settings: SolverSettings, progress):
        self.scenario, self.settings, self.progress = scenario, settings, progress
        self.t0 = time.perf_counter()
        self.path = cache_path(scenario, settings)
        self.key = content_hash(scenario, settings)

    def say(self, line: str) -> None:
        report(self.progress, line)

    def load(self) -> PolicyTable | None:
        """The entry, validated against the problem; ``None`` (and a line) if it is invalid."""
        try:
            found = load_policy(
                self.path, scenario=self.scenario, expected_hash=self.key, settings=self.settings
            )
        except PolicyFileError as exc:
            self.say(f"cache entry invalid, re-solving: {exc}")
            return None
        self.say(f"cache hit: {self.path} ({time.perf_counter() - self.t0:.2f} s)")
        return found

    def fill(
        self, seen, force: bool, max_memory_gib: float | None, devices: int | None
    ) -> tuple[PolicyTable, Solution | None, Path | None]:
        """Under the entry's lock: the entry another process wrote meanwhile (unless ``force``),
        else a solve, written to the entry (by process 0 of a multi-process solve).

        Args:
            seen: the entry's :func:`_stamp` before the lock (``None``: there was none).

        Returns:
            ``(table, solution or None when loaded, the entry or None when it was not written)``.
        """
        from .solver import solve  # JAX is imported only when a solve is needed

        with _entry_lock(self.path, self.say):
            # checked again under the lock: another process may have solved it meanwhile
            if not force and self.path.is_file() and _stamp(self.path) != seen:
                table = self.load()
                if table is not None:
                    return table, None, self.path
            solution = solve(
                self.scenario,
                self.settings,
                max_memory_gib=max_memory_gib,
                progress=self.progress,
                devices=devices,
            )
            table = table_from_solution(solution)
            if not is_main_process():  # a multi-process solve: process 0 writes the files
                return table, solution, None
            try:
                write_policy(self.path, solution)
            except OutputError as exc:
                log.warning(f"policy not cached ({exc}); serving it from memory")
                return table, solution, None
            return table, solution, self.path


def _write_out(out: str | Path, solution: Solution | None, entry: Path) -> None:
    """Write the policy to ``out`` (atomically): the solution, else a copy of the cache entry."""
    if solution is not None:
        write_policy(out, solution)
        return
    import shutil

    from .fileio import atomic_path

    with atomic_path(out, suffix=".h5") as tmp:
        shutil.copyfile(entry, tmp)


def solve_cached(
    scenario: Scenario,
    settings: SolverSettings | None = None,
    force: bool = False,
    out: str | Path | None = None,
    verbose: bool = False,
    max_memory_gib: float | None = None,
    progress=None,
    devices: int | None = None,
) -> tuple[PolicyTable, Path | None]:
    """Load the cached policy for ``(scenario, settings)`` or solve and cache it (quiet unless asked).

    Returns ``(table, path)``: the cache file, or ``out`` (or ``None``) when the cache could not
    be written. With ``out`` the policy is also written there (atomically). ``settings``
    defaults to ``SolverSettings()``; ``progress`` and ``verbose`` are those of
    :func:`gpijax.solver.solve` (a cache hit is one progress line).

    A cache miss solves under the entry's lock: another process solving the same problem is
    waited for (one progress line), and its entry then served as a cache hit.

    Raises:
        OutputError: ``out`` cannot be written (the cache, if written, still holds the solve).
    """
    settings = SolverSettings() if settings is None else settings
    entry = _Entry(scenario, settings, progress_callback(progress, verbose))
    seen = None if force or not entry.path.is_file() else _stamp(entry.path)
    table = None if seen is None else entry.load()
    solution, cached = None, entry.path
    if table is None:
        table, solution, cached = entry.fill(seen, force, max_memory_gib, devices)
        if solution is not None and not is_main_process():
            return table, None  # process 0 writes the files
    if out is not None:
        _write_out(out, solution, entry.path)
        if cached is None:
            cached = Path(out)
    return table, cached
