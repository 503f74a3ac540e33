"""Policy cache: solutions keyed by their content hash under ``$GPIJAX_CACHE``.

The default folder is ``~/.cache/gpijax``. A solve with the same scenario and settings as an
earlier one is a cache hit (the file is loaded and validated against the requested scenario and
settings, not recomputed). Writes are atomic; a cache that cannot be written (read-only, full,
not a folder) never loses a solve: a warning goes to stderr and the solution is served from
memory (and still written to ``out`` when asked).

Two concurrent solves of the same problem are not locked against each other: both solve, and
each renames a complete file into place (the last one wins; both are valid).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from .errors import OutputError, PolicyFileError
from .policy_file import (
    PolicyTable,
    content_hash,
    load_policy,
    table_from_solution,
    write_policy,
)
from .scenario import Scenario
from .settings import SolverSettings


def cache_dir() -> Path:
    return Path(os.environ.get("GPIJAX_CACHE") or Path.home() / ".cache" / "gpijax")


def cache_path(scenario: Scenario, settings: SolverSettings) -> Path:
    return cache_dir() / f"policy-{content_hash(scenario, settings)[:20]}.h5"


def solve_cached(
    scenario: Scenario,
    settings: SolverSettings,
    force: bool = False,
    out: str | Path | None = None,
    verbose: bool = False,
    max_memory_gib: float | None = None,
) -> tuple[PolicyTable, Path | None]:
    """Load the cached policy for ``(scenario, settings)`` or solve and cache it.

    Returns ``(table, path)``: the cache file, or ``out`` (or ``None``) when the cache could not
    be written. With ``out`` the policy is also written there (atomically).

    Raises:
        OutputError: ``out`` cannot be written (the cache, if written, still holds the solve).
    """
    t0 = time.perf_counter()
    path = cache_path(scenario, settings)
    key = content_hash(scenario, settings)
    table = None
    solution = None
    if path.is_file() and not force:
        try:
            table = load_policy(path, scenario=scenario, expected_hash=key, settings=settings)
            if verbose:
                print(f"cache hit: {path} ({time.perf_counter() - t0:.2f} s)", file=sys.stderr)
        except PolicyFileError as exc:
            if verbose:
                print(f"cache entry invalid, re-solving: {exc}", file=sys.stderr)
    cached: Path | None = path
    if table is None:
        from .solver import solve  # JAX is imported only when a solve is needed

        solution = solve(scenario, settings, verbose=verbose, max_memory_gib=max_memory_gib)
        table = table_from_solution(solution, scenario, settings)
        try:
            write_policy(path, solution, scenario, settings)
        except OutputError as exc:
            cached = None
            print(
                f"gpijax: warning: policy not cached ({exc}); serving it from memory",
                file=sys.stderr,
            )
    if out is not None:
        if solution is not None:
            write_policy(out, solution, scenario, settings)
        else:
            import shutil

            from .fileio import atomic_path

            with atomic_path(out, suffix=".h5") as tmp:
                shutil.copyfile(path, tmp)
        if cached is None:
            cached = Path(out)
    return table, cached
