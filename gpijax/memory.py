"""Peak memory of a solve, estimated from its sizes before anything is allocated, and the limit.

:func:`check_memory_for` runs before a scenario is discretized (from the scenario and settings
alone), :func:`check_memory` for an already built MDP; both raise a one-line
:class:`~gpijax.errors.LimitError` when the estimate exceeds :func:`memory_limit`: the
``max_memory_gib`` asked for, else the available host memory (``MemAvailable`` of
``/proc/meminfo``) or, on an accelerator, its free memory times the devices.
"""

from __future__ import annotations

import math

from .devices import configure_cpu_devices
from .errors import GpijaxError, LimitError
from .kernels import LANES, kernel_bytes
from .mdp import DiscreteMDP, build_axes, error_grid
from .scenario import Scenario
from .settings import SolverSettings

configure_cpu_devices()  # before JAX starts its backend (no-op when it already has)

import jax  # noqa: E402

GIB = 1024**3
__all__ = [
    "GIB",
    "available_memory",
    "check_memory",
    "check_memory_for",
    "device_memory",
    "estimate_memory",
    "estimate_memory_for",
    "memory_limit",
]


def _estimate(T: int, nx: int, ny: int, nth: int, nv: int, nw: int, K1: int) -> int:
    """Peak bytes of a solve, from its sizes alone (nothing allocated)."""
    n_states = T * nx * ny * nth
    values = 12 * n_states * 4  # V, T V, policies, ℓ, tiled successors, the MDP's float64 cost
    data = kernel_bytes((T, nx, ny, nth), nv, nw, K1)
    host = 3 * data // 2  # the float64 rows the kernel data is cast from (transient)
    nwp = -(-nw // LANES) * LANES
    per_slice = nx * ny * nth * (3 * nwp + 4 * K1 * K1) * 4  # one evaluation slice
    rows = n_states * (2 + 2 * K1) * 4  # a policy's evaluation rows (kernels.evaluation_rows)
    base = 450 * 1024**2  # JAX runtime and compiled code
    return int(values + data + host + per_slice + rows + base)


def _sizes(mdp: DiscreteMDP) -> tuple[int, ...]:
    g = mdp.grid
    K1 = max(ax.width for ax in mdp.axes)
    return (g.period, g.nx, g.ny, g.nth, len(mdp.v), len(mdp.w), K1)


def estimate_memory(mdp: DiscreteMDP) -> int:
    """Estimated peak bytes of solving ``mdp``: value arrays, kernel data, temporaries."""
    return _estimate(*_sizes(mdp))


def estimate_memory_for(scenario: Scenario, settings: SolverSettings) -> int:
    """:func:`estimate_memory` of the MDP that ``(scenario, settings)`` would build, allocating nothing."""
    g = error_grid(scenario, settings)
    axes = build_axes(scenario, settings, g)
    K1 = max(ax.width for ax in axes)
    return _estimate(g.period, g.nx, g.ny, g.nth, *settings.controls, K1)


def available_memory() -> int:
    """Bytes available on this machine (``MemAvailable``; a conservative 4 GiB if unknown)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 4 * GIB


def device_memory() -> int | None:
    """Free bytes on the first accelerator (``memory_stats``), or None on CPU / when unknown."""
    dev = jax.local_devices()[0]
    if dev.platform == "cpu":
        return None
    try:
        stats = dev.memory_stats() or {}
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    except (KeyError, TypeError, ValueError, RuntimeError):
        return None


def memory_limit(max_memory_gib: float | None = None) -> float:
    """The limit in bytes: ``max_memory_gib`` (a positive finite number), else the available
    memory (host memory; on an accelerator, the device's free memory times the devices used)."""
    if max_memory_gib is None:
        dev = device_memory()
        if dev is not None:
            return float(dev * len(jax.local_devices()))
        return float(available_memory())
    if isinstance(max_memory_gib, bool) or not isinstance(max_memory_gib, (int, float)):
        raise GpijaxError(f"--max-memory must be a number of GiB, got {max_memory_gib!r}")
    if not (math.isfinite(max_memory_gib) and max_memory_gib > 0):
        raise GpijaxError(f"--max-memory must be a positive number of GiB, got {max_memory_gib}")
    return float(max_memory_gib) * GIB


def _refuse(need: int, limit: float, nx, ny, nth, T, nv, nw) -> None:
    if need > limit:
        raise LimitError(
            f"estimated peak memory {need / GIB:.1f} GiB for {nx}x{ny}x{nth} x T={T} "
            f"with {nv}x{nw} controls exceeds the limit of {limit / GIB:.1f} GiB; "
            "lower --res or --controls, or raise --max-memory"
        )


def check_memory(mdp: DiscreteMDP, max_memory_gib: float | None = None) -> int:
    """Raise :class:`~gpijax.errors.LimitError` if the estimated peak exceeds the limit; return
    the estimate (bytes)."""
    limit = memory_limit(max_memory_gib)
    need = estimate_memory(mdp)
    g = mdp.grid
    _refuse(need, limit, g.nx, g.ny, g.nth, g.period, len(mdp.v), len(mdp.w))
    return need


def check_memory_for(
    scenario: Scenario, settings: SolverSettings, max_memory_gib: float | None = None
) -> int:
    """:func:`check_memory` before anything is allocated (from the scenario and settings alone)."""
    limit = memory_limit(max_memory_gib)
    need = estimate_memory_for(scenario, settings)
    _refuse(need, limit, *settings.res, scenario.period, *settings.controls)
    return need
