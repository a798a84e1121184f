"""Induced per-step programs as pure-JAX policies on detected symbols.

Letters: G games (batch).

`program_theta_fn(program)` turns a per-step `pm.Program` over the Pong symbols
(`agent`, `opponent`, `ball-x`, `ball-y`) into `theta_fn(symbols [G, 4]) -> theta [G]`, a
plain JAX function (no host round trip), whose greedy policy `pong.detector_policy` plays
the game. It computes what `pm.execute` computes, one game per row instead of one time step
per row.

References: thesis sec. 5.5.2 ("an agent following a greedy policy defined by the induced
program").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

from jaxabs.pimachine.pong._detect import SYMBOL_NAMES

__all__ = ["program_theta_fn"]


def program_theta_fn(program, names: Sequence[str] = SYMBOL_NAMES
                     ) -> Callable[[jax.Array], jax.Array]:
    """A JAX function computing the `theta` of a per-step `move` program.

    Args:
      program: a per-step `pm.Program` with one action of dimension 1 whose expression uses
        the variables `names` and the functions registered in `pm.FUNCTIONS`.
      names: variable names, in the column order of the symbols.

    Returns:
      `theta_fn(symbols [G, len(names)]) -> theta [G]` (float32, jittable).
    """
    from jaxabs import pimachine as pm

    if not isinstance(program, pm.Program):
        raise TypeError(f"program_theta_fn: `program` must be a pm.Program, got "
                        f"{type(program).__name__}.")
    if program.mode != "per_step":
        raise ValueError(f"program_theta_fn: needs a per-step program, got mode {program.mode!r}.")
    index = {n: i for i, n in enumerate(names)}
    expr = program.root.arg

    def ev(node, sym):
        if isinstance(node, pm.Var):
            if node.name not in index:
                raise ValueError(f"program_theta_fn: unknown variable {node.name!r} "
                                 f"(known: {list(names)}).")
            return sym[:, index[node.name]][:, None]  # [G, 1]
        if isinstance(node, pm.Param):
            return jnp.asarray(node.value, jnp.float32)[None, :]  # [1, d]
        if isinstance(node, pm.Call):
            return pm.FUNCTIONS[node.fn].numpy_impl(*(ev(a, sym) for a in node.args))
        raise TypeError(f"program_theta_fn: unsupported node {node!r}.")

    def theta_fn(symbols: jax.Array) -> jax.Array:
        out = jnp.broadcast_to(ev(expr, jnp.asarray(symbols, jnp.float32)),
                               (symbols.shape[0], 1))
        return out[:, 0].astype(jnp.float32)

    return theta_fn
