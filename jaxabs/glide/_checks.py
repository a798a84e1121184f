"""Argument checks at GLIDE's public boundary (one place, so a shared layer can replace it).

Every check takes the calling function's name `fn` and the argument's `name`, and raises a
`TypeError` (wrong kind of value: a str or bool for a number, a float for an int, a complex or
non-numeric array, a batch of PRNG keys) or a `ValueError` (right kind, bad value: NaN/inf,
out of range, wrong shape, a zero-width axis) whose message names both and what was expected.
Nothing is converted silently: an int argument must be an int, not 2.0.

Magnitudes: GLIDE computes in float32. Lengths (fixations, `d_max`) must lie within `±LENGTH_MAX`
and rates within `[1/RATE_MAX, RATE_MAX]`, so that distances, their prefix sums and
`rate * distance` stay far inside float32's range.
"""

from __future__ import annotations

import numbers

import jax
import numpy as np

LENGTH_MAX = 1e30
RATE_MAX = 1e30


def _kind(v) -> str:
    return type(v).__name__


def _is_real_scalar(v) -> bool:
    if isinstance(v, (bool, np.bool_, str, bytes)):
        return False
    if isinstance(v, numbers.Real):
        return True
    a = getattr(v, "dtype", None)
    return (a is not None and np.ndim(v) == 0 and np.issubdtype(np.dtype(a), np.number)
            and not np.issubdtype(np.dtype(a), np.complexfloating))


def real(fn: str, name: str, v, *, positive: bool = False, lo: float | None = None,
         hi: float | None = None) -> float:
    """A finite real scalar (Python, NumPy or 0-d array; not bool/str/complex) as a float."""
    if not _is_real_scalar(v):
        raise TypeError(f"{fn}: `{name}` must be a real number, got {_kind(v)} {v!r:.60}.")
    x = float(v)
    if not np.isfinite(x):
        raise ValueError(f"{fn}: `{name}` must be finite, got {x!r}.")
    if positive and not x > 0:
        raise ValueError(f"{fn}: `{name}` must be a positive finite number, got {x!r}.")
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise ValueError(f"{fn}: `{name}` must be in [{lo:g}, {hi:g}], got {x!r}.")
    return x


def integer(fn: str, name: str, v, *, lo: int | None = None, hi: int | None = None) -> int:
    """A Python or NumPy integer (not bool, not a float such as 2.0) as an int."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (numbers.Integral, np.integer)):
        raise TypeError(f"{fn}: `{name}` must be an int, got {_kind(v)} {v!r:.60}.")
    x = int(v)
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        bound = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ValueError(f"{fn}: `{name}` must be an int {bound}, got {x}.")
    return x


def array(fn: str, name: str, v, *, shape: str, last: int | None = None,
          min_len: int = 1, finite: bool = True, dtype=np.float64,
          max_abs: float | None = None, integral: bool = False) -> np.ndarray:
    """A real array of the rank of `shape` (e.g. "[T, 2]"; last axis `last` when given, no
    zero-width axis, at least `min_len` rows), finite, as a NumPy array of `dtype`.
    `integral`: an integer dtype is required instead of a real one."""
    ndim = shape.count(",") + 1
    if isinstance(v, (str, bytes)) or v is None or isinstance(v, (bool, np.bool_)):
        raise TypeError(f"{fn}: `{name}` must be an array, got {_kind(v)}.")
    try:
        a = np.asarray(v)
    except (TypeError, ValueError) as e:  # ragged nested lists
        raise ValueError(f"{fn}: `{name}` must be a rectangular array ({e}).") from None
    want = "an integer" if integral else "a real"
    ok = (np.issubdtype(a.dtype, np.integer) if integral
          else np.issubdtype(a.dtype, np.number) and not np.issubdtype(a.dtype, np.complexfloating))
    if not ok or a.dtype == np.bool_:
        raise TypeError(f"{fn}: `{name}` must be {want} array, got dtype {a.dtype}.")
    if a.ndim != ndim or (last is not None and a.shape[-1] != last):
        raise ValueError(f"{fn}: `{name}` must be {shape}, got {a.shape}.")
    if 0 in a.shape:
        raise ValueError(f"{fn}: `{name}` must have no zero-width axis, got {a.shape}.")
    if a.shape[0] < min_len:
        raise ValueError(f"{fn}: `{name}` needs at least {min_len} rows, got {a.shape[0]}.")
    if finite and not np.all(np.isfinite(a)):
        raise ValueError(f"{fn}: `{name}` contains NaN/inf.")
    if max_abs is not None and np.max(np.abs(a)) > max_abs:
        raise ValueError(f"{fn}: `{name}` has magnitudes up to {np.max(np.abs(a)):.3g}, above "
                         f"{max_abs:g} (float32 would overflow; use other units).")
    return a.astype(dtype, copy=False)


def real_dtype(fn: str, name: str, v):
    """`jnp.asarray(v)` of a real (integer or floating, not bool/complex) dtype; traced values
    pass (only the dtype is checked)."""
    import jax.numpy as jnp

    if isinstance(v, (str, bytes)) or v is None:
        raise TypeError(f"{fn}: `{name}` must be a real array, got {_kind(v)}.")
    try:
        a = jnp.asarray(v)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{fn}: `{name}` must be a real array ({e}).") from None
    if a.dtype == bool or not (jnp.issubdtype(a.dtype, jnp.integer)
                               or jnp.issubdtype(a.dtype, jnp.floating)):
        raise TypeError(f"{fn}: `{name}` must be a real array, got dtype {a.dtype}.")
    if 0 in a.shape:
        raise ValueError(f"{fn}: `{name}` must have no zero-width axis, got {a.shape}.")
    return a


def finite_if_concrete(fn: str, name: str, a) -> None:
    """Refuses NaN/inf in `a` where it is concrete (outside `jit`); traced values pass."""
    try:
        bad = not np.all(np.isfinite(np.asarray(a)))
    except jax.errors.TracerArrayConversionError:
        return
    if bad:
        raise ValueError(f"{fn}: `{name}` contains NaN/inf.")


def prng_key(fn: str, name: str, key):
    """One PRNG key: a typed key of shape `()` or a raw `uint32 [2]` key, not a batch."""
    if isinstance(key, jax.Array) and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.shape != ():
            raise ValueError(f"{fn}: `{name}` must be a single PRNG key, got a batch of shape "
                             f"{key.shape}.")
        return key
    a = np.asarray(key) if isinstance(key, (jax.Array, np.ndarray)) else None
    if a is not None and a.dtype == np.uint32 and a.shape == (2,):
        return key
    if a is not None and a.dtype == np.uint32 and a.ndim == 2 and a.shape[-1] == 2:
        raise ValueError(f"{fn}: `{name}` must be a single PRNG key, got a batch of shape "
                         f"{a.shape}.")
    raise TypeError(f"{fn}: `{name}` must be a PRNG key (jax.random.key(seed)), got "
                    f"{_kind(key)}.")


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
