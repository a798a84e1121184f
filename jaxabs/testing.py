"""Test helpers shared by jaxabs's tests and by users testing their own programs.

`check_jit_vmap(fn, args_list)` asserts the house-style invariants of a
jittable function: eager == `jax.jit(fn)`, `jax.vmap(fn)` over stacked inputs
== the stacked eager results, and no recompilation after the first jitted call.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs import _validate as _v

__all__ = ["check_jit_vmap", "TraceCounter", "assert_trees_close"]


def assert_trees_close(
    a: Any, b: Any, *, rtol: float = 1e-5, atol: float = 1e-6, what: str = ""
) -> None:
    """Asserts two pytrees have the same structure and allclose leaves."""
    rtol = _v.check_float("assert_trees_close", "rtol", rtol, min=0)
    atol = _v.check_float("assert_trees_close", "atol", atol, min=0)
    la, da = jax.tree_util.tree_flatten(a)
    lb, db = jax.tree_util.tree_flatten(b)
    assert da == db, f"{what}: tree structures differ: {da} vs {db}"
    for i, (x, y) in enumerate(zip(la, lb, strict=True)):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape, f"{what}: leaf {i} shape {x.shape} vs {y.shape}"
        if np.issubdtype(x.dtype, np.floating) or np.issubdtype(y.dtype, np.floating):
            np.testing.assert_allclose(x, y, rtol=rtol, atol=atol, err_msg=f"{what}: leaf {i}")
        else:
            np.testing.assert_array_equal(x, y, err_msg=f"{what}: leaf {i}")


class TraceCounter:
    """Wraps `fn` and counts how many times JAX traces it.

    Example:
      >>> c = TraceCounter(lambda x: x * 2)
      >>> f = jax.jit(c)
      >>> _ = f(jnp.ones(3)); _ = f(jnp.zeros(3))
      >>> c.count
      1
    """

    def __init__(self, fn: Callable):
        if not callable(fn):
            _v.fail("TraceCounter", "fn", "callable", fn, exc=TypeError)
        self.fn = fn
        self.count = 0

    def __call__(self, *args, **kwargs):
        self.count += 1
        return self.fn(*args, **kwargs)


def check_jit_vmap(
    fn: Callable,
    args_list: Sequence[tuple],
    *,
    rtol: float = 1e-5,
    atol: float = 1e-6,
    check_vmap: bool = True,
    in_axes: Any = 0,
) -> None:
    """Checks eager == jit, vmap == stacked eager calls, and one trace for all calls.

    Args:
      fn: a pure function of array arguments (close over static settings).
      args_list: two or more argument tuples with identical shapes and dtypes
        (different values), e.g. built with different keys.
      rtol, atol: float tolerances (float32 defaults).
      check_vmap: also check `jax.vmap(fn)` over the stacked `args_list`.
      in_axes: `in_axes` for the vmap check (`None` entries are not stacked and
        must be equal across `args_list`).
    """
    w = "check_jit_vmap"
    if not callable(fn):
        _v.fail(w, "fn", "callable", fn, exc=TypeError)
    if isinstance(args_list, (str, bytes)) or not isinstance(args_list, Sequence) or not all(
            isinstance(a, tuple) for a in args_list):
        _v.fail(w, "args_list", "a sequence of argument tuples", args_list, exc=TypeError)
    if len(args_list) < 2:
        raise ValueError("check_jit_vmap: `args_list` needs at least two argument tuples.")
    if len({len(a) for a in args_list}) != 1:
        _v.fail(w, "args_list", "tuples of the same length",
                got=f"lengths {[len(a) for a in args_list]}")
    rtol = _v.check_float(w, "rtol", rtol, min=0)
    atol = _v.check_float(w, "atol", atol, min=0)
    check_vmap = _v.check_bool(w, "check_vmap", check_vmap)
    counter = TraceCounter(fn)
    jitted = jax.jit(counter)
    eager = [fn(*args) for args in args_list]
    for i, args in enumerate(args_list):
        assert_trees_close(
            jitted(*args), eager[i], rtol=rtol, atol=atol, what=f"jit vs eager, call {i}"
        )
    assert counter.count == 1, (
        f"jitted function was traced {counter.count} times for {len(args_list)} calls of the "
        f"same shapes: something recompiles (weak types, Python scalars, closures)."
    )
    if not check_vmap:
        return
    n_args = len(args_list[0])
    axes = in_axes if isinstance(in_axes, (tuple, list)) else (in_axes,) * n_args
    stacked = tuple(
        args_list[0][j]
        if axes[j] is None
        else jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *[a[j] for a in args_list])
        for j in range(n_args)
    )
    batched = jax.vmap(fn, in_axes=tuple(axes))(*stacked)
    expected = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *eager)
    assert_trees_close(batched, expected, rtol=rtol, atol=atol, what="vmap vs stacked eager")
