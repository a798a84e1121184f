"""Argument checks at GLIDE's public boundary, on top of the shared layer `jaxabs._validate`.

Every check takes the calling function's name `fn` and the argument's `name`, and raises a
`TypeError` (wrong kind of value: a str or bool for a number, a float for an int, a complex or
non-numeric array, a batch of PRNG keys) or a `ValueError` (right kind, bad value: NaN/inf,
out of range, wrong shape, a zero-width axis) whose message names both and what was expected.
Nothing is converted silently: an int argument must be an int, not 2.0. What is GLIDE's own:
shapes named by their letters ("[T, 2]"), plans, method names.
(Magnitudes that float32 cannot carry are refused where they are used: `prepare`.)
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxabs import _validate as V


def _kind(v) -> str:
    return type(v).__name__


def real(fn: str, name: str, v, *, positive: bool = False, lo: float | None = None,
         hi: float | None = None) -> float:
    """A finite real scalar (Python, NumPy or 0-d array; not bool/str/complex) as a float."""
    x = V.check_float(fn, name, v, min=lo, max=hi)
    if positive and not x > 0:
        raise ValueError(f"{fn}: `{name}` must be a positive finite number, got {x!r}.")
    return x


def integer(fn: str, name: str, v, *, lo: int | None = None, hi: int | None = None) -> int:
    """A Python or NumPy integer (not bool, not a float such as 2.0) as an int."""
    return V.check_int(fn, name, v, min=lo, max=hi)


def array(fn: str, name: str, v, *, shape: str, last: int | None = None,
          min_len: int = 1, finite: bool = True, dtype=np.float64,
          integral: bool = False) -> np.ndarray:
    """A real array of the rank of `shape` (e.g. "[T, 2]"; last axis `last` when given, no
    zero-width axis, at least `min_len` rows), finite, as a NumPy array of `dtype`.
    `integral`: an integer dtype is required instead of a real one."""
    ndim = shape.count(",") + 1
    a = np.asarray(V.check_array(fn, name, v, kind="int" if integral else "number",
                                 finite=False, allow_empty=True))
    if a.ndim != ndim or (last is not None and a.shape[-1] != last):
        raise ValueError(f"{fn}: `{name}` must be {shape}, got {a.shape}.")
    V.check_array(fn, name, a, finite=finite, kind="int" if integral else "number")
    if a.shape[0] < min_len:
        raise ValueError(f"{fn}: `{name}` needs at least {min_len} rows, got {a.shape[0]}.")
    return a.astype(dtype, copy=False)


def real_dtype(fn: str, name: str, v):
    """`jnp.asarray(v)` of a real (integer or floating, not bool/complex) dtype, no zero-width
    axis; traced values pass (only their dtype and shape are checked)."""
    return jnp.asarray(V.check_array(fn, name, v, finite=False))


def finite_if_concrete(fn: str, name: str, a) -> None:
    """Refuses NaN/inf in `a` where it is concrete (outside `jit`); traced values pass."""
    V.check_array(fn, name, a, finite=True, allow_empty=True)


def prng_key(fn: str, name: str, key):
    """One PRNG key: a typed key of shape `()` or a raw `uint32 [2]` key, not a batch."""
    return V.check_key(fn, name, key)


def plans(fn: str, value) -> list[tuple[tuple[str, str, str], ...]]:
    """Non-empty list of non-empty plans of `(action, object, location)` str triples."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)) or not value:
        raise ValueError(f"{fn}: `plans` must be a non-empty list of plans, got "
                         f"{_kind(value)}.")
    out = []
    for p in value:
        if isinstance(p, (str, bytes)) or not isinstance(p, (list, tuple)) or not p or any(
                isinstance(s, (str, bytes)) or not isinstance(s, (list, tuple)) or len(s) != 3
                or not all(isinstance(x, str) for x in s) for s in p):
            raise ValueError(f"{fn}: each plan must be a non-empty sequence of "
                             "(action, object, location) triples of str.")
        out.append(tuple(tuple(s) for s in p))
    return out


def choice(fn: str, name: str, v, options: tuple[str, ...]) -> str:
    if not isinstance(v, str) or v not in options:
        opts = ", ".join(repr(o) for o in options[:-1]) + f" or {options[-1]!r}"
        raise ValueError(f"{fn}: `{name}` must be {opts}, got {v!r:.60}.")
    return v
