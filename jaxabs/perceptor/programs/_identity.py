"""The identity program: perceived symbols *are* the actions (policy-gradient baseline).

With `CategoricalSymbols((2,))` the perceptor's head is a learnt linear layer with a
softmax over two actions, i.e. a sigmoid unit: the thesis's policy-gradient
baseline (sec. 4.5.1.4), trained by the same `train` as the perceptor.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

__all__ = ["identity"]


def identity(*, squeeze: bool = True) -> Callable[[jax.Array], jax.Array]:
    """Returns `program(symbols [B, S]) -> actions`: `symbols[:, 0]` if `squeeze` and S == 1.

    Example:
        >>> identity()(jnp.array([[1], [0]])).tolist()
        [1, 0]
    """

    def program(symbols: jax.Array) -> jax.Array:
        symbols = jax.lax.stop_gradient(jnp.asarray(symbols))
        if squeeze and symbols.ndim == 2 and symbols.shape[1] == 1:
            return symbols[:, 0]
        return symbols

    return program
