"""Host-program bridge: run any Python callable inside jitted, vmapped rollouts.

Letters: B batch (environments), S symbol shape, A action shape.

A *task program* in the thesis (ch. 4) is a black box that maps perceived
symbols to actions: an LQR controller, an A* planner. `host_program` wraps a
plain Python callable with `jax.pure_callback` so that a rollout written as a
`lax.scan` over time and vmapped over environments still calls the program
**once per time step for the whole batch**, never once per environment.

Errors. Every failure of the wrapped program (an exception, a wrong shape or dtype,
non-finite actions, integers that would wrap) is a `HostProgramError`. JAX runs the
callback inside its runtime and reports its failures as `jax.errors.JaxRuntimeError`,
so a direct call `program(symbols)` re-raises the `HostProgramError` itself, and
`host_program_errors()` (a context manager and decorator) does the same around any
compiled call, e.g. `with host_program_errors(): jax.jit(rollout)(...)`. The jaxabs
drivers (`run_chunked`, the perceptor training loops) already do this.

Threads. Calls of one `HostProgram` are serialised by a lock (the wrapped `fn` never
runs twice at the same time, whichever threads call it), and its `calls` counter is
exact.

References: thesis sec. 4.3 (the program as a non-differentiable black box).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import math
import threading
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs import _validate as _v

__all__ = ["HostProgram", "HostProgramError", "host_program", "host_program_errors"]

_MARK = "HostProgramError: "


class HostProgramError(RuntimeError):
    """A wrapped host program raised or returned something it must not."""


def _from_runtime_error(e: BaseException) -> HostProgramError | None:
    """The `HostProgramError` a `JaxRuntimeError` carries in its text, if any."""
    text = str(e)
    at = text.rfind(_MARK)
    if at < 0:
        return None
    return HostProgramError(text[at + len(_MARK):].split("\n", 1)[0])


@contextlib.contextmanager
def host_program_errors():
    """Re-raises a host program's failure as `HostProgramError` after a compiled call.

    Use it as a context manager or a decorator around code that runs compiled
    functions calling host programs; other errors pass through unchanged.

    Example:
      >>> import jax, jax.numpy as jnp, numpy as np
      >>> def bad(s):
      ...     raise KeyError("no such symbol")
      >>> prog = host_program(bad, (1,))
      >>> try:
      ...     with host_program_errors():
      ...         jax.jit(prog)(jnp.zeros((2, 2))).block_until_ready()
      ... except HostProgramError as e:
      ...     print(str(e)[:39])
      host program 'bad' raised KeyError: 'no
    """
    try:
        yield
    except jax.errors.JaxRuntimeError as e:
        err = _from_runtime_error(e)
        if err is None:
            raise
        raise err from e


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
        w = "host_program"
        if not callable(fn):
            raise TypeError(f"host_program: `fn` must be callable, got {type(fn).__name__}.")
        action_shape = _v.check_shape(w, "action_shape", action_shape)
        try:
            requested = np.dtype(action_dtype)
        except TypeError:
            _v.fail(w, "action_dtype", "a numpy/jax dtype (e.g. jnp.float32, jnp.int32)",
                    action_dtype, exc=TypeError)
        if requested.kind not in "biuf":
            _v.fail(w, "action_dtype", "a real or bool dtype (float, int, uint, bool)",
                    exc=TypeError, got=f"{requested}")
        if name is not None and not (isinstance(name, str) and name.isprintable() and name):
            _v.fail(w, "name", "a non-empty printable str or None", name, exc=TypeError)
        self.strict_dtype = _v.check_bool(w, "strict_dtype", strict_dtype)
        self.allow_nonfinite = _v.check_bool(w, "allow_nonfinite", allow_nonfinite)
        self.timeout = _v.check_float(w, "timeout", timeout, min=0, min_open=True,
                                      allow_none=True)
        self.fn = fn
        self.action_shape = action_shape
        # The dtype JAX computes with (int64 -> int32 unless jax_enable_x64); a program
        # returning the requested dtype is cast to it, refused if integers would wrap.
        self.action_dtype = jnp.dtype(jax.dtypes.canonicalize_dtype(requested))
        self.requested_dtype = requested
        self.name = name or getattr(fn, "__name__", type(fn).__name__)
        self.calls = 0  # host calls made so far (for diagnostics and tests)
        self._executor = None
        self._lock = threading.RLock()
        functools.update_wrapper(self, fn, updated=())

    def __fingerprint__(self):
        """What determines this program's actions (for `jaxabs._validate.fingerprint`)."""
        return (self.fn, self.action_shape, self.requested_dtype.str, self.strict_dtype,
                self.allow_nonfinite)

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
        with self._lock:
            self.calls += 1
            call = self.calls
            return self._checked_call(flat, lead, n, call)

    def _checked_call(self, flat: np.ndarray, lead: tuple[int, ...], n: int,
                      call: int) -> np.ndarray:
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
        try:
            out = np.asarray(out)
        except Exception as e:  # noqa: BLE001 - ragged lists, objects
            raise HostProgramError(
                f"host program {self.name!r} returned {type(out).__name__}, which is not an "
                f"array of actions ({type(e).__name__}: {str(e)[:200]}) in call {call}."
            ) from None
        if out.dtype.kind not in "biuf":
            raise HostProgramError(
                f"host program {self.name!r} returned dtype {out.dtype}, expected "
                f"{self.action_dtype} (complex, object and str actions are refused) in call "
                f"{call}."
            )
        expected = (n, *self.action_shape)
        if out.shape != expected:
            raise HostProgramError(
                f"host program {self.name!r} returned actions of shape {out.shape}, expected "
                f"{expected} (batch {n} x action_shape {self.action_shape}) for symbols of shape "
                f"{flat.shape}."
            )
        if out.dtype != self.action_dtype:
            exact = out.dtype == self.requested_dtype  # e.g. int64 asked, int32 computed
            if not exact and (self.strict_dtype or
                              not np.can_cast(out.dtype, self.action_dtype, "same_kind")):
                raise HostProgramError(
                    f"host program {self.name!r} returned dtype {out.dtype}, expected "
                    f"{self.action_dtype} (return "
                    f"np.asarray(actions, dtype={self.action_dtype.name!r}) "
                    f"or pass strict_dtype=False to allow a same-kind cast)."
                )
            if out.dtype.kind in "iu" and self.action_dtype.kind in "iu":
                info = np.iinfo(self.action_dtype)
                if out.size and (out.min() < info.min or out.max() > info.max):
                    raise HostProgramError(
                        f"host program {self.name!r} returned {out.dtype} actions in "
                        f"[{out.min()}, {out.max()}], outside {self.action_dtype}'s range "
                        f"[{info.min}, {info.max}] (they would wrap) in call {call}."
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
        where = f"host program {self.name!r}"
        symbols = _v.check_array(where, "symbols", symbols, kind="any", finite=False)
        if symbols.ndim < 1:
            raise ValueError(
                f"host program {self.name!r}: `symbols` needs a leading batch axis [B, ...], got a "
                f"scalar."
            )
        traced = isinstance(symbols, jax.core.Tracer)
        symbols = jax.lax.stop_gradient(jnp.asarray(symbols))
        symbol_shape = tuple(symbols.shape[1:])
        result = jax.ShapeDtypeStruct((symbols.shape[0], *self.action_shape), self.action_dtype)
        call = functools.partial(
            jax.pure_callback,
            functools.partial(self._host_call, symbol_shape=symbol_shape),
            result,
            symbols,
            vmap_method="expand_dims",
        )
        if traced:
            return call()
        with host_program_errors():  # an eager call: raise the program's own error type
            return jax.block_until_ready(call())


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

    Raises:
        TypeError: `fn` is not callable, `action_shape` is not a tuple of ints (`"3"`,
            `(1.7,)`, `5`), `action_dtype` is not a real or bool dtype, or a flag is not
            a bool.
        ValueError: a negative `action_shape` entry or a `timeout` <= 0.
        HostProgramError: (when called) the program raised, timed out, or returned
            actions of the wrong shape/dtype, non-finite floats or integers that would
            wrap to `action_dtype`; see `host_program_errors` under `jit`.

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
