"""JAX's persistent compilation cache under the policy cache: a new process skips recompiling.

A cold ``gpijax solve`` of the default grid spends about a fifth of its time compiling the
improvement and evaluation programs (measured on 2 cores: the first improvement took 4.3 s with
compilation and 1.2 s from the compilation cache, under load). The compiled programs depend only
on the static sizes of the problem (:class:`gpijax.kernels.KernelShape`: the grid, the controls,
how far a step can shift the grid, γ) and the devices, so a second solve of the same grid, the
same scenario with another cost, or a scenario whose reference moves alike, loads them from disk.

The folder is ``$GPIJAX_XLA_CACHE`` if set (``0``/``off``: disabled), else ``xla/`` inside
:func:`gpijax.cache.cache_dir`. A folder the user already gave JAX
(``jax_compilation_cache_dir``, e.g. by ``$JAX_COMPILATION_CACHE_DIR``) is left alone. JAX fixes
the folder at its first compilation with the cache on, so the first solve of a process decides
it. Entries are JAX's own (written atomically by JAX); an entry that does not load is compiled
again, so the cache can only save time, never change a result.

Example::

    >>> from gpijax.compile_cache import enable_compile_cache
    >>> enable_compile_cache()  # doctest: +SKIP
    PosixPath('/home/me/.cache/gpijax/xla')
"""

from __future__ import annotations

import os
from pathlib import Path

#: Programs that compile faster than this are not written (JAX's default is 1 s; the solver's
#: evaluation compiles in about 0.5 s).
MIN_COMPILE_S = 0.2
_OFF = {"0", "off", "false", "no"}


def compile_cache_dir() -> Path | None:
    """Where compiled programs go: ``$GPIJAX_XLA_CACHE``, else ``<cache_dir>/xla``; None if off."""
    env = os.environ.get("GPIJAX_XLA_CACHE", "").strip()
    if env.lower() in _OFF:
        return None
    if env:
        return Path(env)
    from .cache import cache_dir

    return cache_dir() / "xla"


def enable_compile_cache() -> Path | None:
    """Point JAX's persistent compilation cache at :func:`compile_cache_dir` (once per process).

    Returns:
        The folder in use, or None when disabled (by ``$GPIJAX_XLA_CACHE``, in a process other
        than the first of a multi-process run, or because the folder cannot be created). A folder already configured in JAX is kept and returned.
    """
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    path = compile_cache_dir()
    if path is None or jax.process_index() != 0:
        return None  # in a multi-process run only process 0 writes to the cache folder
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # an unwritable cache folder costs compile time, nothing else
    try:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    except (AttributeError, KeyError, ValueError):  # pragma: no cover - a JAX without them
        pass  # its defaults then decide which programs are written
    jax.config.update("jax_compilation_cache_dir", str(path))
    return path
