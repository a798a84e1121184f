"""Induced per-step programs as pure-JAX policies on detected symbols.

Letters: G games (batch).

`program_theta_fn(program)` turns a per-step `pm.Program` over the Pong symbols
(`pong.SYMBOL_NAMES`: `agent`, `opponent`, `ball-x`, `ball-y`, `ball-vx`, `ball-vy`) into
`theta_fn(symbols [G, 6]) -> theta [G]`, a plain JAX function (no host round trip), whose
greedy policy `pong.detector_policy` plays the game. It computes what `pm.execute` computes,
one game per row instead of one time step per row.

References: thesis sec. 5.5.2 ("an agent following a greedy policy defined by the induced
program").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.pong._detect import SYMBOL_NAMES
from jaxabs import pimachine as pm

__all__ = ["program_theta_fn", "SAT", "PONG_FUNCTIONS"]


def _sat(x):
    return jnp.clip(x, -1.0, 1.0)


SAT = pm.define_function("sat", _sat, 1, numpy_fn=lambda x: np.clip(x, -1.0, 1.0))
"""`(sat x)`, the paddle's actuator range: `x` clipped to `[-1, 1]`.

It is what `Pong.step_move` does to `theta`, so a program `(move (sat ...))` can say "full
speed towards ..." with a dead band, which the thesis's `+, -, *` can only approximate by a
small gain (the L of eq. 55 on the DQN's discrete actions then prefers `move(k d)` with
k << 1, whose greedy action is mostly NOOP). A user function of the DSL (`pm.define_function`).
"""

PONG_FUNCTIONS = pm.THESIS_FUNCTIONS.extend(SAT)
"""The thesis's functions and `sat`, for `pm.Spec(functions=...)` and `pm.parse`."""


def program_theta_fn(program, names: Sequence[str] = SYMBOL_NAMES,
                     functions: pm.FunctionSet = PONG_FUNCTIONS
                     ) -> Callable[[jax.Array], jax.Array]:
    """A JAX function computing the `theta` of a per-step `move` program.

    Args:
      program: a per-step `pm.Program` with one action of dimension 1 whose expression uses
        the variables `names` and the functions of `functions`.
      names: variable names, in the column order of the symbols.
      functions: the function set the program's calls name (default `PONG_FUNCTIONS`).

    Returns:
      `theta_fn(symbols [G, len(names)]) -> theta [G]` (float32, jittable).
    """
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
            args = [ev(a, sym) for a in node.args]
            dims = tuple(jnp.asarray(a.shape[-1], jnp.int32) for a in args)
            if node.fn not in functions:
                raise ValueError(f"program_theta_fn: function {node.fn!r} is not in "
                                 f"`functions` ({' '.join(functions)}).")
            return functions[node.fn].impl(*args, dims)
        raise TypeError(f"program_theta_fn: unsupported node {node!r}.")

    def theta_fn(symbols: jax.Array) -> jax.Array:
        out = jnp.broadcast_to(ev(expr, jnp.asarray(symbols, jnp.float32)),
                               (symbols.shape[0], 1))
        return out[:, 0].astype(jnp.float32)

    return theta_fn
