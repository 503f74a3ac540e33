"""How many devices JAX sees on a CPU-only machine: one per core, so a solve uses every core.

XLA:CPU runs one device's program on one thread pool; splitting the host into one device per
core and the time axis over them (see :mod:`gpijax.sharding`) measured about 3x faster than one
device on a 2-core machine (the single device's fused loops use the second core poorly). This
must be set before JAX starts its backend; :func:`configure_cpu_devices` does so when called
first and leaves an already started backend (or a user's own setting) alone.

``GPIJAX_CPU_DEVICES=N`` overrides the count (``1`` keeps JAX's default of one CPU device).

:func:`device_count` is how many devices a solve splits its time axis over
(:mod:`gpijax.sharding`); :func:`start_processes` joins a multi-process run.
"""

from __future__ import annotations

import os
import re


def cpu_device_count() -> int:
    """The CPU devices to ask for: ``$GPIJAX_CPU_DEVICES``, else the usable cores."""
    env = os.environ.get("GPIJAX_CPU_DEVICES", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            return 1
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def configure_cpu_devices(n: int | None = None) -> bool:
    """Ask JAX for ``n`` CPU devices (default :func:`cpu_device_count`); True if it took effect.

    A no-op when the backend has already started, when ``XLA_FLAGS`` already sets a device
    count, or when ``n`` is 1.
    """
    n = cpu_device_count() if n is None else n
    if n <= 1 or re.search(
        r"xla_force_host_platform_device_count", os.environ.get("XLA_FLAGS", "")
    ):
        return False
    import jax

    try:
        from jax._src import xla_bridge

        if xla_bridge.backends_are_initialized():
            return False
    except (ImportError, AttributeError):  # pragma: no cover - private API moved
        pass
    try:
        jax.config.update("jax_num_cpu_devices", n)
        return True
    except (AttributeError, KeyError, ValueError):  # older JAX: the XLA flag, read at start-up
        flags = os.environ.get("XLA_FLAGS", "")
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
        return True


def cpu_devices_missed() -> bool:
    """True when JAX runs fewer CPU devices than cores and nobody asked for that (JAX was
    started before :func:`configure_cpu_devices` could take effect)."""
    import jax

    asked = "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "")
    asked = asked or bool(os.environ.get("GPIJAX_CPU_DEVICES", "").strip())
    return not asked and len(jax.local_devices()) < cpu_device_count()


def device_count(period: int, devices: int | None = None) -> int:
    """Devices a solve of period T uses: ``devices`` (default all: every process's, after
    :func:`start_processes`), at most T.

    Raises:
        GpijaxError: ``devices`` below 1, or fewer than all in a multi-process run.
    """
    import jax

    from .errors import GpijaxError

    every = len(jax.devices())
    n = every if devices is None else int(devices)
    if n < 1:
        raise GpijaxError(f"devices must be at least 1, got {devices}")
    if jax.process_count() > 1 and n < every:
        raise GpijaxError(
            f"--devices {n}: a multi-process solve uses every device ({every}); leave it out"
        )
    return min(n, every, period)


def start_processes(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
) -> bool:
    """Join a multi-process (multi-host) run through ``jax.distributed.initialize``.

    The arguments, else ``$JAX_COORDINATOR_ADDRESS``, ``$JAX_NUM_PROCESSES`` and
    ``$JAX_PROCESS_ID``; with none of them this is a single-process run (returns False). Must run
    before JAX starts its backend; the CPU devices per process are configured first. Every
    process then sees every process's devices and a solve splits its time axis over all of them;
    only process 0 writes policy files (:func:`is_main_process`).
    """
    from .errors import GpijaxError

    coordinator = coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS") or None
    if coordinator is None:
        if num_processes is not None or process_id is not None:
            raise GpijaxError("--num-processes/--process-id need --coordinator HOST:PORT")
        return False
    try:
        n = int(num_processes if num_processes is not None else os.environ["JAX_NUM_PROCESSES"])
        i = int(process_id if process_id is not None else os.environ["JAX_PROCESS_ID"])
    except (KeyError, ValueError):
        raise GpijaxError(
            "--coordinator needs --num-processes N and --process-id I (or $JAX_NUM_PROCESSES and "
            "$JAX_PROCESS_ID)"
        ) from None
    if n < 1 or not 0 <= i < n:
        raise GpijaxError(f"--process-id {i} must lie in 0..{n - 1} (--num-processes {n})")
    if not re.fullmatch(r"[^\s:]+:[0-9]{1,5}", coordinator):
        raise GpijaxError(f"--coordinator {coordinator!r}: expected HOST:PORT, e.g. 10.0.0.1:1234")
    configure_cpu_devices()
    import jax

    try:  # CPU collectives across processes (the default in newer JAX; off in older ones)
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    except (AttributeError, KeyError, ValueError):
        pass
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=n, process_id=i)
    return True


def is_main_process() -> bool:
    """True in a single-process run and in process 0 of a multi-process one."""
    import sys

    if "jax" not in sys.modules:
        return True
    import jax

    return jax.process_index() == 0
