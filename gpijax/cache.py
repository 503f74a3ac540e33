"""Policy cache: solutions keyed by their content hash under ``$GPIJAX_CACHE``.

The default folder is ``~/.cache/gpijax``. A solve with the same scenario and settings as an
earlier one is a cache hit (the file is loaded and validated, not recomputed). Writes are atomic.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

from .errors import PolicyFileError
from .policy_file import PolicyTable, content_hash, load_policy, write_policy
from .scenario import Scenario
from .settings import SolverSettings


def cache_dir() -> Path:
    return Path(os.environ.get("GPIJAX_CACHE", Path.home() / ".cache" / "gpijax"))


def cache_path(scenario: Scenario, settings: SolverSettings) -> Path:
    return cache_dir() / f"policy-{content_hash(scenario, settings)[:20]}.h5"


def solve_cached(
    scenario: Scenario,
    settings: SolverSettings,
    force: bool = False,
    out: str | Path | None = None,
    verbose: bool = False,
    max_memory_gib: float | None = None,
) -> tuple[PolicyTable, Path]:
    """Load the cached policy for ``(scenario, settings)`` or solve and cache it.

    Returns ``(table, path_in_cache)``; with ``out`` the file is also copied there (atomically).
    """
    t0 = time.perf_counter()
    path = cache_path(scenario, settings)
    key = content_hash(scenario, settings)
    table = None
    if path.exists() and not force:
        try:
            table = load_policy(path, scenario=scenario, expected_hash=key)
            if verbose:
                print(f"cache hit: {path} ({time.perf_counter() - t0:.2f} s)", file=sys.stderr)
        except PolicyFileError as exc:
            if verbose:
                print(f"cache entry invalid, re-solving: {exc}", file=sys.stderr)
    if table is None:
        from .solver import solve  # JAX is imported only when a solve is needed

        solution = solve(scenario, settings, verbose=verbose, max_memory_gib=max_memory_gib)
        write_policy(path, solution, scenario, settings)
        table = load_policy(path, scenario=scenario, expected_hash=key)
    if out is not None:
        from .fileio import atomic_path

        with atomic_path(out, suffix=".h5") as tmp:
            shutil.copyfile(path, tmp)
    return table, path
