"""Progress for long jitted loops: run a jitted chunk of N steps, report between chunks.

The work inside a chunk is one jitted call (typically a `lax.scan` over N
iterations); between chunks the host prints iteration, metrics and ETA with
tqdm. Output is silent when stderr is not a terminal or when `verbose=False`.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import jax
import numpy as np
from tqdm.auto import tqdm

from jaxabs import _validate as _v
from jaxabs._host_program import host_program_errors

__all__ = ["Progress", "run_chunked"]

State = TypeVar("State")


def _fmt(v: Any) -> str:
    v = float(v)
    if v != 0 and (abs(v) >= 1e4 or abs(v) < 1e-3):
        return f"{v:.3e}"
    return f"{v:.4g}"


class Progress:
    """A progress line (iteration, metrics, ETA) that is quiet off a terminal.

    Example:
      >>> with Progress(total=100, desc="train", verbose=False) as p:
      ...     p.update(50, {"loss": 0.1})
    """

    def __init__(
        self,
        total: int,
        *,
        desc: str = "",
        verbose: bool | None = None,
        unit: str = "it",
        initial: int = 0,
    ):
        if verbose is None:
            verbose = sys.stderr.isatty()
        self.total = _v.check_int("Progress", "total", total, min=0)
        self.verbose = _v.check_bool("Progress", "verbose", verbose)
        initial = _v.check_int("Progress", "initial", initial, min=0)
        if not isinstance(desc, str) or not isinstance(unit, str):
            _v.fail("Progress", "desc` and `unit", "str", (desc, unit), exc=TypeError)
        self._bar = tqdm(
            total=self.total,
            desc=desc,
            unit=unit,
            initial=initial,
            disable=not self.verbose,
            dynamic_ncols=True,
            leave=True,
        )
        self.n = int(initial)
        self.start = time.perf_counter()

    def update(self, n: int, metrics: Mapping[str, Any] | None = None) -> None:
        """Advances by `n` iterations and shows the latest `metrics` (scalars)."""
        self.n += int(n)
        if metrics:
            self._bar.set_postfix({k: _fmt(v) for k, v in metrics.items()}, refresh=False)
        self._bar.update(int(n))

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def run_chunked(
    chunk_fn: Callable[[State, int], tuple[State, Mapping[str, jax.Array]]],
    state: State,
    num_steps: int,
    *,
    chunk_size: int,
    desc: str = "",
    verbose: bool | None = None,
    start_step: int = 0,
    callback: Callable[[int, State, Mapping[str, np.ndarray]], None] | None = None,
) -> tuple[State, dict[str, np.ndarray]]:
    """Runs `num_steps` steps as jitted chunks, reporting progress between chunks.

    Args:
      chunk_fn: `chunk_fn(state, n) -> (state, metrics)` running `n` steps, where
        each metric has a leading axis `[n]` (one value per step). It is called
        with `n = chunk_size` except possibly for the last chunk, so at most two
        shapes are compiled.
      state: initial state (any pytree).
      num_steps: total number of steps to run from `start_step`.
      chunk_size: steps per jitted call (> 0).
      desc: label of the progress line.
      verbose: show progress (default: only when stderr is a terminal).
      start_step: step count already done (for resumed runs).
      callback: called after every chunk as `callback(step, state, metrics)`
        (e.g. to checkpoint).

    Returns:
      `(state, history)` where `history[name]` is `[num_steps, ...]`: the per-step
      metrics of all chunks concatenated (extra axes, e.g. one value per run, are kept).

    Raises:
      TypeError / ValueError: a bad argument (named in the message).
      HostProgramError: a host program called inside `chunk_fn` failed (re-raised by
        type after the compiled chunk, see `host_program_errors`).
    """
    w = "run_chunked"
    if not callable(chunk_fn):
        _v.fail(w, "chunk_fn", "callable", chunk_fn, exc=TypeError)
    chunk_size = _v.check_int(w, "chunk_size", chunk_size, min=1)
    num_steps = _v.check_int(w, "num_steps", num_steps, min=0)
    start_step = _v.check_int(w, "start_step", start_step, min=0)
    if callback is not None and not callable(callback):
        _v.fail(w, "callback", "callable or None", callback, exc=TypeError)
    history: dict[str, list[np.ndarray]] = {}
    done = 0
    with Progress(start_step + num_steps, desc=desc, verbose=verbose, initial=start_step) as bar:
        for _ in range(math.ceil(num_steps / chunk_size)):
            n = min(chunk_size, num_steps - done)
            with host_program_errors():
                state, metrics = chunk_fn(state, n)
                metrics = jax.device_get(metrics)
            if not isinstance(metrics, Mapping):
                _v.fail(w, "chunk_fn", "a function returning (state, metrics dict)",
                        exc=TypeError, got=f"metrics of type {type(metrics).__name__}")
            for k, v in metrics.items():
                v = np.asarray(v)
                if v.ndim == 0:  # one value for the whole chunk: repeat it per step
                    v = np.full(n, v)
                elif v.shape[0] != n:
                    raise ValueError(
                        f"run_chunked: metric {k!r} has leading axis {v.shape[0]}, expected one "
                        f"value per step ({n}) from chunk_fn(state, {n})."
                    )
                history.setdefault(k, []).append(v)
            done += n
            bar.update(n, {k: v[-1][-1].mean() for k, v in history.items()})
            if callback is not None:
                callback(start_step + done, state, metrics)
    return state, {k: np.concatenate(v) for k, v in history.items()}
