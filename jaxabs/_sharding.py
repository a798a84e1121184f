"""Shard a leading batch axis over all devices with `jax.sharding` (no-op on one device)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["batch_mesh", "shard_batch", "pad_batch"]


def batch_mesh(devices: Sequence[jax.Device] | None = None, axis_name: str = "batch") -> Mesh:
    """A 1D mesh over `devices` (default: `jax.devices()`) with one axis `axis_name`."""
    devices = list(jax.devices() if devices is None else devices)
    return Mesh(np.asarray(devices), (axis_name,))


def pad_batch(tree: Any, multiple: int) -> tuple[Any, int]:
    """Pads every leaf's leading axis to a multiple of `multiple` by repeating the last row.

    Returns `(padded_tree, original_size)`; slice results with `[:original_size]`.
    """
    leaves = jax.tree_util.tree_leaves(tree)
    if not leaves:
        return tree, 0
    n = int(np.shape(leaves[0])[0])
    pad = (-n) % multiple

    def _pad(x):
        if pad == 0:
            return x
        x = jax.numpy.asarray(x)
        return jax.numpy.concatenate([x, jax.numpy.repeat(x[-1:], pad, axis=0)], axis=0)

    return jax.tree_util.tree_map(_pad, tree), n


def shard_batch(tree: Any, mesh: Mesh | None = None, *, axis_name: str = "batch") -> Any:
    """Places every leaf of `tree` with its leading axis split over the mesh's devices.

    Args:
      tree: pytree of arrays `[B, ...]`, all with the same B.
      mesh: a mesh with axis `axis_name` (default: `batch_mesh()` over all devices).

    Returns:
      The same tree, sharded (`NamedSharding(mesh, P(axis_name))`). With one
      device this is a plain `device_put`, so code is the same on a laptop and a pod.

    Raises:
      ValueError: leaves disagree on B, or B is not divisible by the device count
        (use `pad_batch` first).
    """
    mesh = batch_mesh(axis_name=axis_name) if mesh is None else mesh
    leaves = jax.tree_util.tree_leaves(tree)
    sizes = {int(np.shape(x)[0]) if np.ndim(x) else None for x in leaves}
    if None in sizes:
        raise ValueError(
            "shard_batch: every leaf of `tree` needs a leading batch axis; got a scalar."
        )
    if len(sizes) > 1:
        raise ValueError(
            f"shard_batch: leaves of `tree` have different batch sizes {sorted(sizes)}."
        )
    n_dev = mesh.shape[axis_name]
    if sizes and next(iter(sizes)) % n_dev:
        raise ValueError(
            f"shard_batch: batch size {next(iter(sizes))} is not divisible by the "
            f"{n_dev} devices of axis {axis_name!r}; pad it with pad_batch()."
        )
    sharding = NamedSharding(mesh, PartitionSpec(axis_name))
    return jax.device_put(tree, sharding)
