"""The time axis split over the devices: the jitted, sharded improvement and evaluation.

The time axis is split over the local devices (``n_dev``; every process's in a multi-process
run): each holds a block of consecutive slices and receives its successor's first slice by a
cyclic ``lax.ppermute`` (a one-slice halo). On CPU, :mod:`gpijax` asks JAX for one CPU device
per core (:func:`gpijax.devices.configure_cpu_devices`), which is how a solve uses every core.
The number of devices is at most T (:func:`gpijax.devices.device_count`); when it does not
divide T, the last block is padded with masked slices.

:class:`Operators` wraps the block operators of :mod:`gpijax.kernels`
(:func:`~gpijax.kernels.improve_block`, :func:`~gpijax.kernels.evaluate_block`) in
``shard_map`` and ``jit``, and places host arrays on the devices; :func:`operators` caches them
per kernel shape, period and device count, so solves reuse compiled code.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .devices import configure_cpu_devices
from .kernels import (
    TIE_RTOL,
    KernelShape,
    evaluate_block,
    evaluate_block_ordered,
    evaluation_rows,
    improve_block,
    improve_block_ordered,
)

configure_cpu_devices()  # before JAX starts its backend (no-op when it already has)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from jax import lax  # noqa: E402
from jax.sharding import Mesh, NamedSharding  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

__all__ = ["Operators", "operators"]

_TIME = P("time")  # sharded along the mesh's one axis, "time"


def _shard_map():
    try:
        from jax import shard_map  # JAX >= 0.6

        return functools.partial(shard_map, check_vma=False)
    except ImportError:  # pragma: no cover - older JAX
        from jax.experimental.shard_map import shard_map

        return functools.partial(shard_map, check_rep=False)


@dataclass(frozen=True)
class _TimeBlocks:
    """The T slices as ``n_dev`` blocks of ``block`` consecutive slices, the last one padded.

    Its methods run inside ``shard_map`` (on one device's block, axis name ``"time"``).
    """

    period: int
    n_dev: int

    @property
    def block(self) -> int:
        return -(-self.period // self.n_dev)

    @property
    def padded(self) -> int:
        return self.block * self.n_dev

    def valid(self):
        """Which slices of this device's block are real (not padding)."""
        me = lax.axis_index("time")
        return (me * self.block + jnp.arange(self.block)) < self.period

    def successor(self, Vb):
        """Each slice's successor V_{t+1}: the next slice, across devices by a halo; the last
        real slice reads slice 0 (sent by device 0) instead of its padded neighbour."""
        n_dev, T, Tb = self.n_dev, self.period, self.block
        if n_dev == 1:
            return jnp.roll(Vb, -1, axis=0)
        perm = [(i, (i - 1) % n_dev) for i in range(n_dev)]
        nxt = lax.ppermute(Vb[:1], "time", perm=perm)
        out = jnp.concatenate([Vb[1:], nxt], axis=0)
        if self.padded == T:
            return out
        last_dev, last_i = divmod(T - 1, Tb)  # where the last real slice lives
        first = Vb[:1] if last_dev == 0 else lax.ppermute(Vb[:1], "time", [(0, last_dev)])
        hit = (lax.axis_index("time") == last_dev) & (jnp.arange(Tb) == last_i)
        return jnp.where(hit[:, None, None, None], first, out)

    def halo(self, Vb):
        """``(halo, last)`` of a time-ordered sweep: this device's last real slice ``last`` and
        the value its successor held before the sweep (the next device's first slice, or slice 0)."""
        last_dev, last_i = divmod(self.period - 1, self.block)
        last = jnp.where(lax.axis_index("time") == last_dev, last_i, self.block - 1)
        return lax.dynamic_index_in_dim(self.successor(Vb), last, keepdims=False), last

    def vmax(self, x):
        """``max`` of ``x`` over the real slices of every device."""
        return lax.pmax(jnp.max(jnp.where(self.valid()[:, None, None, None], x, 0.0)), "time")


def _improve_local(blocks: _TimeBlocks, shape: KernelShape, data, V, policy, tie):
    """One device's improvement: ``(T V, greedy policy, [‖T V − V‖∞, ‖T V‖∞, changed])``."""
    tie_abs = tie * jnp.maximum(1.0, blocks.vmax(jnp.abs(V)))  # ties relative to the value scale
    TV, pol = improve_block(data, blocks.successor(V), policy, shape, tie_abs)
    changed = jnp.sum(jnp.where(blocks.valid()[:, None, None, None], pol != policy, False))
    stats = jnp.stack(
        [
            blocks.vmax(jnp.abs(TV - V)),
            blocks.vmax(jnp.abs(TV)),
            lax.psum(changed.astype(jnp.float32), "time"),
        ]
    )
    return TV, pol, stats


def _improve_ordered_local(blocks: _TimeBlocks, shape: KernelShape, data, V, policy, tie):
    """One device's time-ordered improvement (:func:`~gpijax.kernels.improve_block_ordered`):
    ``(W, greedy policy, [bound on ‖T W − W‖∞, ‖W‖∞, changed])``.

    Only each block's last real slice read a value that the sweep then changed (its halo), so
    ``‖T W − W‖∞ ≤ γ max_d ‖W − V‖∞`` over the slices that served as halos: every device's
    first slice (for one device, slice 0)."""
    tie_abs = tie * jnp.maximum(1.0, blocks.vmax(jnp.abs(V)))
    halo, last = blocks.halo(V)
    W, pol = improve_block_ordered(data, halo, last, policy, shape, tie_abs)
    valid = blocks.valid()
    changed = jnp.sum(jnp.where(valid[:, None, None, None], pol != policy, False))
    moved = jnp.where(valid[0], jnp.max(jnp.abs(W[0] - V[0])), 0.0)
    stats = jnp.stack(
        [
            shape.gamma * lax.pmax(moved, "time"),
            blocks.vmax(jnp.abs(W)),
            lax.psum(changed.astype(jnp.float32), "time"),
        ]
    )
    return W, pol, stats


def _evaluate_local(
    blocks: _TimeBlocks, shape: KernelShape, ordered: bool, data, V, policy, max_sweeps, tol
):
    """One device's evaluation loop: ``(V, sweeps, last change)``; ``ordered``: each sweep
    backwards through the block from its halo (:func:`~gpijax.kernels.evaluate_block_ordered`)."""
    rows = evaluation_rows(data, policy, shape)  # loop-invariant: gathered once

    def sweep(Vb):
        if not ordered:
            return evaluate_block(data, blocks.successor(Vb), rows, shape)
        return evaluate_block_ordered(data, *blocks.halo(Vb), rows, shape)

    def cond(c):
        n, _, delta = c
        return (n < max_sweeps) & (delta >= tol)

    def body(c):
        n, Vb, _ = c
        Vn = sweep(Vb)
        return n + 1, Vn, blocks.vmax(jnp.abs(Vn - Vb))

    n, Vb, delta = lax.while_loop(cond, body, (0, V, jnp.float32(jnp.inf)))
    return Vb, n, delta


class Operators:
    """The jitted improvement and evaluation of one kernel shape, period and device count.

    The period T is padded to ``n_dev * block`` slices (``block = ceil(T / n_dev)``); padded
    slices hold zero rows, are left out of every statistic, and the last real slice reads
    slice 0 (sent by device 0) instead of its padded neighbour.
    """

    def __init__(self, shape: KernelShape, period: int, n_dev: int):
        self.shape, self.period, self.n_dev = shape, period, n_dev
        blocks = _TimeBlocks(period, n_dev)
        self.block, self.padded = blocks.block, blocks.padded
        self.mesh = Mesh(np.array(jax.devices()[:n_dev]), ("time",))
        self.value_sharding = NamedSharding(self.mesh, _TIME)
        local = functools.partial(_improve_local, blocks, shape)
        self._improve = self._sharded(local, scalars=1, out_specs=(_TIME, _TIME, P()))
        local = functools.partial(_improve_ordered_local, blocks, shape)
        self._improve_ordered = self._sharded(local, scalars=1, out_specs=(_TIME, _TIME, P()))
        self._evaluate, self._evaluate_ordered = (
            self._sharded(
                functools.partial(_evaluate_local, blocks, shape, ordered),
                scalars=2,
                out_specs=(_TIME, P(), P()),
            )
            for ordered in (False, True)
        )

    def _data_spec(self, data):
        """The partition specs of :class:`~gpijax.kernels.KernelData`: along time, ``lu`` replicated."""
        return jax.tree_util.tree_map(lambda _: _TIME, data)._replace(lu=P())

    def _named(self, spec):
        return jax.tree_util.tree_map(
            lambda s: NamedSharding(self.mesh, s), spec, is_leaf=lambda s: isinstance(s, P)
        )

    def _sharded(self, local: Callable, scalars: int, out_specs: tuple) -> Callable:
        """``local(data, V, policy, *scalars)`` mapped over the devices' time blocks, jitted."""
        smap = _shard_map()

        def run(data, V, pol, *args):
            in_specs = (self._data_spec(data), _TIME, _TIME) + (P(),) * scalars
            return smap(local, mesh=self.mesh, in_specs=in_specs, out_specs=out_specs)(
                data, V, pol, *args
            )

        return jax.jit(run)

    def pad(self, x: np.ndarray) -> np.ndarray:
        """``x`` with its leading (time) axis zero-padded to ``padded`` slices."""
        extra = self.padded - x.shape[0]
        return x if extra == 0 else np.pad(x, [(0, extra)] + [(0, 0)] * (x.ndim - 1))

    def _global(self, host: np.ndarray, sharding):
        """A device array from a host array every process holds (each places its own shards)."""
        return jax.make_array_from_callback(host.shape, sharding, lambda idx: host[idx])

    def put(self, data):
        """Place :class:`KernelData` (NumPy) on the devices, padded and sharded along time."""
        padded = jax.tree_util.tree_map(self.pad, data._replace(lu=None))._replace(lu=data.lu)
        shardings = self._named(self._data_spec(padded))
        return jax.tree_util.tree_map(self._global, padded, shardings)

    def put_values(self, x: np.ndarray):
        """A value-shaped ``(T, NTH, NX, NY)`` array, padded and sharded along time."""
        return self._global(self.pad(np.asarray(x)), self.value_sharding)

    def take_values(self, x) -> np.ndarray:
        """The real slices of a padded device array, as NumPy (gathered from every process)."""
        if not x.is_fully_addressable:
            from jax.experimental import multihost_utils

            x = multihost_utils.process_allgather(x, tiled=True)
        return np.asarray(x)[: self.period]

    def improve(self, data, V, policy, tie: float = TIE_RTOL):
        """``(T V, greedy policy, [‖T V − V‖∞, ‖T V‖∞, changed count])``; the previous action is
        kept where its value is within ``tie · max(1, ‖V‖∞)`` of the minimum."""
        return self._improve(data, V, policy, jnp.float32(tie))

    def improve_ordered(self, data, V, policy, tie: float = TIE_RTOL):
        """``(W, greedy policy, [bound on ‖T W − W‖∞, ‖W‖∞, changed count])``: one
        time-ordered sweep, each block backwards from its halo."""
        return self._improve_ordered(data, V, policy, jnp.float32(tie))

    def evaluate(self, data, V, policy, max_sweeps: int, tol: float, ordered: bool = False):
        """Up to ``max_sweeps`` sweeps of ``V ← ℓ_π + γ P_π V``; stop when one moves V < tol
        (``ordered``: each sweep backwards in time through every block, from its halo)."""
        run = self._evaluate_ordered if ordered else self._evaluate
        return run(data, V, policy, jnp.int32(max_sweeps), jnp.float32(tol))


@functools.lru_cache(maxsize=16)
def operators(shape: KernelShape, period: int, n_dev: int = 1) -> Operators:
    """The :class:`Operators` of a kernel shape and period (cached: solves reuse compiled code)."""
    return Operators(shape, period, n_dev)
