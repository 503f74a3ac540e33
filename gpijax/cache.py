"""Policy cache: solutions keyed by their content hash under :func:`cache_dir`.

The folder is ``$GPIJAX_CACHE``, else ``$XDG_CACHE_HOME/gpijax``, else ``~/.cache/gpijax``
(``gpijax cache list``, ``gpijax cache clear``). A solve with the same scenario and settings as an
earlier one is a cache hit (the file is loaded and validated against the requested scenario and
settings, not recomputed). Writes are atomic; a cache that cannot be written (read-only, full,
not a folder) never loses a solve: a warning goes to the ``gpijax`` logger and the solution is
served from memory (and still written to ``out`` when asked).

Two concurrent solves of the same problem are not locked against each other: both solve, and
each renames a complete file into place (the last one wins; both are valid).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from .devices import is_main_process
from .errors import OutputError, PolicyFileError
from .policy_file import (
    PolicyTable,
    content_hash,
    load_policy,
    table_from_solution,
    write_policy,
)
from .progress import log, progress_callback, report
from .scenario import Scenario
from .settings import SolverSettings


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
    """Remove every policy file (and stale temporary file) from the cache; return them.

    Temporary files of writes still in flight (younger than :data:`~gpijax.fileio.STALE_S`)
    are left alone.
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
    return gone


def cache_path(scenario: Scenario, settings: SolverSettings) -> Path:
    return cache_dir() / f"policy-{content_hash(scenario, settings)[:20]}.h5"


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

    Raises:
        OutputError: ``out`` cannot be written (the cache, if written, still holds the solve).
    """
    settings = SolverSettings() if settings is None else settings
    progress = progress_callback(progress, verbose)

    def say(line: str) -> None:
        report(progress, line)

    t0 = time.perf_counter()
    path = cache_path(scenario, settings)
    key = content_hash(scenario, settings)
    table = None
    solution = None
    if path.is_file() and not force:
        try:
            table = load_policy(path, scenario=scenario, expected_hash=key, settings=settings)
            say(f"cache hit: {path} ({time.perf_counter() - t0:.2f} s)")
        except PolicyFileError as exc:
            say(f"cache entry invalid, re-solving: {exc}")
    cached: Path | None = path
    if table is None:
        from .solver import solve  # JAX is imported only when a solve is needed

        solution = solve(
            scenario, settings, max_memory_gib=max_memory_gib, progress=progress, devices=devices
        )
        table = table_from_solution(solution)
        if not is_main_process():  # a multi-process solve: process 0 writes the files
            return table, None
        try:
            write_policy(path, solution)
        except OutputError as exc:
            cached = None
            log.warning(f"policy not cached ({exc}); serving it from memory")
    if out is not None:
        if solution is not None:
            write_policy(out, solution)
        else:
            import shutil

            from .fileio import atomic_path

            with atomic_path(out, suffix=".h5") as tmp:
                shutil.copyfile(path, tmp)
        if cached is None:
            cached = Path(out)
    return table, cached
