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

import concurrent.futures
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
        allow_nonfinite: bool = False,
        timeout: float | None = None,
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
        if timeout is not None and not (float(timeout) > 0):
            raise ValueError(f"host_program: `timeout` must be > 0 seconds or None, got {timeout}.")
        self.strict_dtype = strict_dtype
        self.allow_nonfinite = allow_nonfinite
        self.timeout = None if timeout is None else float(timeout)
        self.calls = 0  # host calls made so far (for diagnostics and tests)
        self._executor = None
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
        self.calls += 1
        call = self.calls
        try:
            out = self._run(flat)
        except concurrent.futures.TimeoutError as e:
            raise HostProgramError(
                f"host program {self.name!r} did not return within {self.timeout} s (call {call}, "
                f"symbols of shape {flat.shape}); it is left running in a worker thread."
            ) from e
        except Exception as e:  # Re-raised with the program's name; the cause is kept.
            raise HostProgramError(
                f"host program {self.name!r} raised {type(e).__name__}: {e} "
                f"(call {call}, symbols of shape {flat.shape}, dtype {flat.dtype})"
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
        if not self.allow_nonfinite and np.issubdtype(out.dtype, np.inexact):
            bad = ~np.isfinite(out)
            if bad.any():
                rows = np.flatnonzero(bad.reshape(n, -1).any(axis=1))
                raise HostProgramError(
                    f"host program {self.name!r} returned non-finite actions (NaN/inf) for "
                    f"{rows.size} of {n} batch rows (first: row {rows[0]}, symbols "
                    f"{flat[rows[0]].tolist()}) in call {call}; pass allow_nonfinite=True to "
                    f"accept them."
                )
        return out.reshape((*lead, *self.action_shape))

    def _run(self, flat: np.ndarray) -> Any:
        if self.timeout is None:
            return self.fn(flat)
        if self._executor is None:
            self._executor = concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix=f"host_program-{self.name}"
            )
        future = self._executor.submit(self.fn, flat)
        try:
            return future.result(timeout=self.timeout)
        except concurrent.futures.TimeoutError:
            # The hung worker cannot be killed; give later calls a fresh one.
            self._executor.shutdown(wait=False)
            self._executor = None
            raise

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
    allow_nonfinite: bool = False,
    timeout: float | None = None,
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
        allow_nonfinite: if False (default), NaN/inf in float actions is an error.
        timeout: seconds one call may take before it fails with `HostProgramError`
            (None: no limit). A timed-out call keeps running in its worker thread.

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
    return HostProgram(
        fn,
        action_shape,
        action_dtype,
        name=name,
        strict_dtype=strict_dtype,
        allow_nonfinite=allow_nonfinite,
        timeout=timeout,
    )
