"""Host-program bridge: run any Python callable inside jitted, vmapped rollouts.

Letters: B batch (environments), S symbol shape, A action shape.

A *task program* in the thesis (ch. 4) is a black box that maps perceived
symbols to actions: an LQR controller, an A* planner. `host_program` wraps a
plain Python callable with `jax.pure_callback` so that a rollout written as a
`lax.scan` over time and vmapped over environments still calls the program
**once per time step for the whole batch**, never once per environment.

References: thesis sec. 4.3 (the program as a non-differentiable black box).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["HostProgram", "HostProgramError", "host_program"]


class HostProgramError(RuntimeError):
    """A wrapped host program raised or returned something it must not."""


class HostProgram:
    """A Python callable made callable from jitted JAX code.

    Call it with `symbols[B, *S]`; it returns `actions[B, *A]`. Inside `vmap`
    the extra vmapped axes are folded into B on the host, so the wrapped `fn`
    always receives one 2D-or-more batch `symbols[N, *S]` with
    `N = prod(vmapped axes) * B` and must return `actions[N, *A]`.

    Gradients do not flow through a host program (its inputs are put under
    `stop_gradient`): perceptor gradients (Thm 4.1) never need them.
    """

    def __init__(
        self,
        fn: Callable[[np.ndarray], Any],
        action_shape: tuple[int, ...],
        action_dtype: Any,
        *,
        name: str | None = None,
        strict_dtype: bool = True,
    ):
        if not callable(fn):
            raise TypeError(f"host_program: `fn` must be callable, got {type(fn).__name__}.")
        try:
            action_shape = tuple(int(d) for d in action_shape)
        except TypeError as e:
            raise TypeError(
                f"host_program: `action_shape` must be a tuple of ints, got {action_shape!r}."
            ) from e
        if any(d < 0 for d in action_shape):
            raise ValueError(f"host_program: `action_shape` has a negative size: {action_shape}.")
        self.fn = fn
        self.action_shape = action_shape
        self.action_dtype = jnp.dtype(action_dtype)
        self.name = name or getattr(fn, "__name__", type(fn).__name__)
        self.strict_dtype = strict_dtype
        functools.update_wrapper(self, fn, updated=())

    def __repr__(self) -> str:
        return (
            f"HostProgram({self.name!r}, action_shape={self.action_shape}, "
            f"action_dtype={self.action_dtype.name})"
        )

    # Host side -----------------------------------------------------------------

    def _host_call(self, symbols: np.ndarray, *, symbol_shape: tuple[int, ...]) -> np.ndarray:
        """Runs on the host. `symbols` is `[*V, B, *S]` (V: vmapped axes)."""
        symbols = np.asarray(symbols)
        lead = symbols.shape[: symbols.ndim - len(symbol_shape)]
        n = math.prod(lead)
        flat = symbols.reshape((n, *symbol_shape))
        try:
            out = self.fn(flat)
        except Exception as e:  # Re-raised with the program's name; the cause is kept.
            raise HostProgramError(
                f"host program {self.name!r} raised {type(e).__name__}: {e} "
                f"(called with symbols of shape {flat.shape}, dtype {flat.dtype})"
            ) from e
        out = np.asarray(out)
        expected = (n, *self.action_shape)
        if out.shape != expected:
            raise HostProgramError(
                f"host program {self.name!r} returned actions of shape {out.shape}, expected "
                f"{expected} (batch {n} x action_shape {self.action_shape}) for symbols of shape "
                f"{flat.shape}."
            )
        if out.dtype != self.action_dtype:
            if self.strict_dtype or not np.can_cast(out.dtype, self.action_dtype, "same_kind"):
                raise HostProgramError(
                    f"host program {self.name!r} returned dtype {out.dtype}, expected "
                    f"{self.action_dtype} (return "
                    f"np.asarray(actions, dtype={self.action_dtype.name!r}) "
                    f"or pass strict_dtype=False to allow a same-kind cast)."
                )
            out = out.astype(self.action_dtype)
        return out.reshape((*lead, *self.action_shape))

    # Device side ---------------------------------------------------------------

    def __call__(self, symbols: jax.Array) -> jax.Array:
        """Runs the program on a batch.

        Args:
            symbols: `[B, *S]` perceived symbols (any float or int dtype).

        Returns:
            `[B, *A]` actions of dtype `action_dtype`.
        """
        symbols = jnp.asarray(symbols)
        if symbols.ndim < 1:
            raise ValueError(
                f"host program {self.name!r}: `symbols` needs a leading batch axis [B, ...], got a "
                f"scalar."
            )
        symbols = jax.lax.stop_gradient(symbols)
        symbol_shape = tuple(symbols.shape[1:])
        result = jax.ShapeDtypeStruct((symbols.shape[0], *self.action_shape), self.action_dtype)
        return jax.pure_callback(
            functools.partial(self._host_call, symbol_shape=symbol_shape),
            result,
            symbols,
            vmap_method="expand_dims",
        )


def host_program(
    fn: Callable[[np.ndarray], Any],
    action_shape: tuple[int, ...],
    action_dtype: Any = jnp.float32,
    *,
    name: str | None = None,
    strict_dtype: bool = True,
) -> HostProgram:
    """Wraps a Python callable as a task program usable under jit/vmap/scan.

    Args:
        fn: `fn(symbols[B, *S]) -> actions[B, *A]`, a plain Python/numpy function.
            It is called once per time step with the whole batch.
        action_shape: `A`, the shape of one action (e.g. `()` or `(1,)`).
        action_dtype: dtype of the actions `fn` returns.
        name: name used in error messages (default: `fn.__name__`).
        strict_dtype: if True (default), `fn` must return exactly `action_dtype`;
            if False a same-kind cast (e.g. float64 -> float32) is allowed.

    Returns:
        A `HostProgram`, callable as `program(symbols[B, *S]) -> actions[B, *A]`.

    Example:
        >>> import numpy as np, jax, jax.numpy as jnp
        >>> K = np.array([[-1.0, -2.25, -30.74, -7.07]], np.float32)
        >>> lqr = host_program(lambda s: (s @ -K.T > 0).astype(np.int32)[:, 0], (), jnp.int32)
        >>> jax.jit(lqr)(jnp.zeros((8, 4))).shape
        (8,)

    References:
        Thesis sec. 4.3; eq. 50 (the LQR program).
    """
    return HostProgram(fn, action_shape, action_dtype, name=name, strict_dtype=strict_dtype)
