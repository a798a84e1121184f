"""One validation layer for every public entry point (jaxabs, pm, pc, glide, infer).

Each check takes `where` (the public function's name, e.g. `"infer.Importance"`) and
`name` (the argument's name), returns the validated value (never a silently converted
one) and raises `ValueError` (wrong value) or `TypeError` (wrong type) with a message
`"<where>: `<name>` must be <expected>, got <what>."` whose length is bounded by
`MAX_MESSAGE` characters, so that a huge argument cannot flood a log.

The rules, shared by all entry points:

- **Numbers.** `str`/`bytes` are never numbers; `bool` is not an int; a float is never
  truncated to an int (`2.7` and `100.0` are refused where an int is expected); values are
  finite unless `finite=False`; ranges are checked (`min`/`max`, open or closed).
- **Arrays.** Real dtypes only (complex, object, str refused; bool only where asked);
  no zero-width axes; shapes match a spec with `None` wildcards; lengths agree across
  arguments (`check_same_length`); integer values that would overflow a target dtype are
  refused (`check_int_fits`), never wrapped.
- **Keys.** Exactly one PRNG key: a typed key of shape `()` or a raw `uint32[2]`; a batch
  of keys is refused.
- **Names.** Printable, re-parseable identifiers (`[A-Za-z_][A-Za-z0-9_]*` by default, or a
  caller's pattern), not in a caller-supplied reserved set.
- **Paths.** `check_checkpoint_dir` creates (or checks) a usable, writable directory
  *before* any work starts.
- **Callables.** `fingerprint` hashes a value by content, callables included (code object
  bytes, constants, names, closure cell values, defaults and referenced globals,
  recursively); what it cannot hash by content raises `FingerprintError`.

Inside `jit` the arguments are tracers: shape and dtype checks still run (they are
static); value checks (finiteness, ranges) are skipped for tracers, and `checked` turns
a function's own `chex` value assertions into a `ValueError` raised after the compiled
call (chex's `chexify`, which is built on `jax.experimental.checkify`). `check_shapes`
wraps `chex.assert_shape` (trace-time, jit-safe) into the same `ValueError`s.

chex decision (issue 24): chex stays a dependency and is used here, for the shape
assertions (`check_shapes`) and the jit-safe runtime checks (`checked`).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import math
import numbers
import os
import re
import tempfile
import types
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "MAX_MESSAGE",
    "FingerprintError",
    "all_finite",
    "check_array",
    "check_bool",
    "check_checkpoint_dir",
    "check_choice",
    "check_float",
    "check_int",
    "check_int_fits",
    "check_key",
    "check_name",
    "check_names",
    "check_same_length",
    "check_shape",
    "check_shapes",
    "checked",
    "describe",
    "fail",
    "fingerprint",
]

MAX_MESSAGE = 500  # characters; longer messages are cut in the middle
_MAX_REPR = 80
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


class FingerprintError(TypeError):
    """A value (or a callable inside it) cannot be fingerprinted by content."""


def _bounded(msg: str, limit: int = MAX_MESSAGE) -> str:
    if len(msg) <= limit:
        return msg
    half = (limit - 5) // 2
    return msg[:half] + " ... " + msg[-half:]


def describe(value: Any) -> str:
    """A short description of `value` for error messages: type, shape/dtype, bounded repr."""
    if isinstance(value, jax.core.Tracer):
        return f"a traced {value.dtype}{list(value.shape)}"
    if isinstance(value, (np.ndarray, jax.Array)) and getattr(value, "ndim", 0) > 0:
        return f"an array {value.dtype}{list(value.shape)}"
    try:
        r = repr(value)
    except Exception:  # noqa: BLE001 - a broken __repr__ must not hide the real error
        r = f"<{type(value).__name__}>"
    if len(r) > _MAX_REPR:
        r = r[: _MAX_REPR - 3] + "..."
    return f"{type(value).__name__} {r}"


def fail(where: str, name: str, expected: str, value: Any = dataclasses.MISSING, *,
         exc: type[Exception] = ValueError, got: str | None = None) -> None:
    """Raises `exc("<where>: `<name>` must be <expected>, got <value>.")`, bounded."""
    if got is None:
        got = describe(value) if value is not dataclasses.MISSING else ""
    msg = f"{where}: `{name}` must be {expected}" + (f", got {got}." if got else ".")
    raise exc(_bounded(msg))


def _is_tracer(x: Any) -> bool:
    return isinstance(x, jax.core.Tracer)


def _scalar_of(where: str, name: str, value: Any, what: str) -> Any:
    """Unwraps a 0-d numpy / jax array; refuses str/bytes/None and arrays with axes."""
    if isinstance(value, (str, bytes, bytearray)) or value is None:
        fail(where, name, what, value, exc=TypeError)
    if isinstance(value, (np.ndarray, jax.Array, np.generic)):
        if np.ndim(value) != 0:
            fail(where, name, f"{what} (a scalar)", value, exc=TypeError)
        if _is_tracer(value):
            return value
        return np.asarray(value)[()]
    return value


def _check_range(where, name, v, what, min, max, min_open, max_open):
    lo_bad = min is not None and (v <= min if min_open else v < min)
    hi_bad = max is not None and (v >= max if max_open else v > max)
    if lo_bad or hi_bad:
        lo = "" if min is None else ("> " if min_open else ">= ") + f"{min}"
        hi = "" if max is None else ("< " if max_open else "<= ") + f"{max}"
        fail(where, name, f"{what} {lo}{' and ' if lo and hi else ''}{hi}", v)


def check_int(where: str, name: str, value: Any, *, min: int | None = None,
              max: int | None = None, allow_none: bool = False) -> int | None:
    """An `int` (Python or numpy integer, or a 0-d integer array); no bool, float or str.

    Returns:
      The value as a Python `int` (or None when `allow_none` and it is None).
    """
    if value is None and allow_none:
        return None
    v = _scalar_of(where, name, value, "an int")
    if isinstance(v, (bool, np.bool_)):
        fail(where, name, "an int, not a bool", value, exc=TypeError)
    if _is_tracer(v) or not isinstance(v, (numbers.Integral, np.integer)):
        hint = " (a float is never truncated; pass int(...) yourself)" if isinstance(
            v, (numbers.Real, np.floating)) else ""
        fail(where, name, "an int" + hint, value, exc=TypeError)
    v = int(v)
    _check_range(where, name, v, "an int", min, max, False, False)
    return v


def check_float(where: str, name: str, value: Any, *, min: float | None = None,
                max: float | None = None, min_open: bool = False, max_open: bool = False,
                finite: bool = True, allow_none: bool = False) -> float | None:
    """A real number (int or float, numpy or 0-d array); no bool, str, bytes or complex.

    Args:
      finite: refuse NaN and +-inf (default). With `finite=False` NaN is still refused;
        +-inf is then subject to `min`/`max` only.

    Returns:
      The value as a Python `float` (or None when `allow_none` and it is None).
    """
    if value is None and allow_none:
        return None
    v = _scalar_of(where, name, value, "a real number")
    if _is_tracer(v):
        fail(where, name, "a concrete real number (not a traced value)", value, exc=TypeError)
    if isinstance(v, (bool, np.bool_)):
        fail(where, name, "a real number, not a bool", value, exc=TypeError)
    if isinstance(v, (complex, np.complexfloating)):
        fail(where, name, "a real number, not complex", value, exc=TypeError)
    if not isinstance(v, (numbers.Real, np.integer, np.floating)):
        fail(where, name, "a real number", value, exc=TypeError)
    v = float(v)
    if math.isnan(v) or (finite and math.isinf(v)):
        fail(where, name, "a finite real number" if finite else "a number, not NaN", value)
    _check_range(where, name, v, "a real number", min, max, min_open, max_open)
    return v


def check_bool(where: str, name: str, value: Any) -> bool:
    """A `bool` (or `np.bool_`); 0/1, strings and arrays are refused."""
    if not isinstance(value, (bool, np.bool_)):
        fail(where, name, "a bool (True or False)", value, exc=TypeError)
    return bool(value)


def check_choice(where: str, name: str, value: Any, choices: Iterable[Any]) -> Any:
    """One of `choices` (compared with `==` after a type check against the choices' types)."""
    choices = tuple(choices)
    types_ = tuple({type(c) for c in choices})
    is_bool = isinstance(value, (bool, np.bool_))
    type_ok = isinstance(value, types_) and (
        is_bool == any(isinstance(c, bool) for c in choices))
    if not type_ok or value not in choices:
        fail(where, name, "one of " + ", ".join(repr(c) for c in choices), value,
             exc=ValueError if type_ok else TypeError)
    return value


_KINDS = {
    "float": ("f",), "int": ("i", "u"), "number": ("f", "i", "u"),
    "bool": ("b",), "any": ("f", "i", "u", "b"),
}


def _kind(dt: np.dtype) -> str:
    """numpy's dtype kind, also for ml_dtypes (bfloat16, float8, int4: numpy says "V")."""
    if dt.kind != "V":
        return dt.kind
    for k, t in (("f", jnp.floating), ("i", jnp.signedinteger), ("u", jnp.unsignedinteger),
                 ("c", jnp.complexfloating)):
        if jnp.issubdtype(dt, t):
            return k
    return "V"


def check_array(where: str, name: str, value: Any, *, ndim: int | Iterable[int] | None = None,
                shape: tuple[int | None, ...] | None = None, kind: str = "number",
                allow_empty: bool = False, finite: bool = True) -> np.ndarray | jax.Array:
    """A real array: dtype kind, rank, shape spec, no zero-width axis, finite values.

    Args:
      ndim: the allowed rank (or ranks).
      shape: the expected shape with `None` wildcards (implies `ndim`).
      kind: "float", "int", "number" (default: float or int), "bool" or "any" (real or
        bool). Complex, object and string dtypes are always refused.
      allow_empty: allow axes of size 0.
      finite: refuse NaN/inf (checked on concrete values only, never on tracers).

    Returns:
      The value unchanged if it is a numpy or jax array, else `np.asarray(value)` (lists,
      tuples, scalars; the dtype is numpy's, never cast).
    """
    if isinstance(value, (str, bytes, bytearray)) or value is None or isinstance(
            value, Mapping):
        fail(where, name, "an array", value, exc=TypeError)
    if isinstance(value, (np.ndarray, jax.Array)):
        arr = value
    else:
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError) as e:
            fail(where, name, "an array (a rectangular list of numbers)", value,
                 exc=TypeError, got=f"{describe(value)} ({type(e).__name__})")
    dt = np.dtype(arr.dtype)
    kind_of = _kind(dt)
    if kind_of == "c":
        fail(where, name, "a real array (complex is never truncated to its real part)",
             exc=TypeError, got=f"dtype {dt}")
    if kind_of not in _KINDS[kind]:
        want = {"float": "a float array", "int": "an integer array", "number": "a numeric "
                "(float or int) array", "bool": "a bool array", "any": "a real array"}[kind]
        fail(where, name, want, exc=TypeError, got=f"dtype {dt}")
    if ndim is not None and shape is None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if arr.ndim not in allowed:
            fail(where, name, f"an array of rank {' or '.join(map(str, allowed))}",
                 got=f"shape {tuple(arr.shape)}")
    if shape is not None:
        if arr.ndim != len(shape) or any(
                s is not None and s != d for s, d in zip(shape, arr.shape, strict=False)):
            spec = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
            fail(where, name, f"an array of shape {spec}", got=f"shape {tuple(arr.shape)}")
    if not allow_empty and any(d == 0 for d in arr.shape):
        fail(where, name, "an array without zero-width axes", got=f"shape {tuple(arr.shape)}")
    if finite and kind_of == "f" and not _is_tracer(arr):
        bad = ~np.isfinite(np.asarray(arr, np.float32) if dt.kind == "V" else np.asarray(arr))
        if bad.any():
            n = int(bad.sum())
            first = tuple(int(i) for i in np.argwhere(bad)[0])
            fail(where, name, "finite (no NaN or inf)",
                 got=f"{n} non-finite of {bad.size} (first at index {first})")
    return arr


def check_same_length(where: str, axis: int = 0, **arrays: Any) -> int:
    """All `arrays` (name=value) have the same size along `axis`; returns it."""
    sizes = {k: np.shape(v)[axis] if np.ndim(v) > axis else None for k, v in arrays.items()}
    if len(set(sizes.values())) > 1:
        parts = ", ".join(f"`{k}` {s}" for k, s in sizes.items())
        names = ", ".join(f"`{k}`" for k in arrays)
        raise ValueError(_bounded(f"{where}: {names} must have the same length along axis "
                                  f"{axis}, got {parts}."))
    return next(iter(sizes.values()))


def check_int_fits(where: str, name: str, value: Any, dtype: Any) -> np.ndarray:
    """Integer `value` fits `dtype` without wrapping (e.g. int64 actions -> int32).

    Returns:
      `np.asarray(value).astype(dtype)` (exact: it was checked to fit).
    """
    arr = np.asarray(value)
    dt = np.dtype(dtype)
    if arr.dtype.kind not in "iu" or dt.kind not in "iu":
        fail(where, name, f"an integer array castable to {dt}", exc=TypeError,
             got=f"dtype {arr.dtype}")
    info = np.iinfo(dt)
    if arr.size and (arr.min() < info.min or arr.max() > info.max):
        fail(where, name, f"integers in [{info.min}, {info.max}] (the range of {dt}); they "
             "would wrap", got=f"values in [{arr.min()}, {arr.max()}] ({arr.dtype})")
    return arr.astype(dt)


def check_key(where: str, name: str, key: Any) -> jax.Array:
    """Exactly one PRNG key: typed (`jax.random.key`, shape ()) or raw `uint32[2]`.

    Returns:
      The key unchanged (works on traced keys; their shape and dtype are static).
    """
    if isinstance(key, (int, np.integer, float, str, bytes)) or key is None:
        fail(where, name, "a PRNG key (jax.random.key(seed))", key, exc=TypeError)
    if not hasattr(key, "dtype") or not hasattr(key, "shape"):
        fail(where, name, "a PRNG key (jax.random.key(seed))", key, exc=TypeError)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.shape != ():
            fail(where, name, "one PRNG key, not a batch of keys (index or split it)",
                 got=f"keys of shape {tuple(key.shape)}")
        return key
    if np.dtype(key.dtype) == np.uint32 and tuple(key.shape) == (2,):
        return key
    if np.dtype(key.dtype) == np.uint32 and key.ndim >= 2 and key.shape[-1] == 2:
        fail(where, name, "one PRNG key, not a batch of keys (index or split it)",
             got=f"raw keys uint32{list(key.shape)}")
    fail(where, name, "a PRNG key (jax.random.key(seed), or a raw uint32[2])", exc=TypeError,
         got=f"{key.dtype}{list(key.shape)}")
    return key  # unreachable


def check_shape(where: str, name: str, value: Any, *, min_size: int = 0) -> tuple[int, ...]:
    """A shape: a tuple or list of ints >= `min_size` (no str, float, bool, negative)."""
    if not isinstance(value, (tuple, list)):
        fail(where, name, "a shape tuple of ints, e.g. () or (3,)", value, exc=TypeError)
    out = []
    for i, d in enumerate(value):
        out.append(check_int(where, f"{name}[{i}]", d, min=min_size))
    return tuple(out)


def check_name(where: str, name: str, value: Any, *, reserved: Iterable[str] = (),
               pattern: str | re.Pattern | None = None, max_length: int = 64) -> str:
    """A printable, re-parseable name, not reserved.

    Args:
      reserved: names the caller's grammar reserves (keywords, built-in names).
      pattern: a regular expression the whole name must match (default: an identifier,
        `[A-Za-z_][A-Za-z0-9_]*`).
      max_length: the longest name accepted.
    """
    if not isinstance(value, str):
        fail(where, name, "a str name", value, exc=TypeError)
    rx = _IDENT if pattern is None else re.compile(pattern)
    if not value:
        fail(where, name, "a non-empty name", value)
    if len(value) > max_length:
        fail(where, name, f"a name of at most {max_length} characters",
             got=f"{len(value)} characters")
    if not value.isprintable() or not rx.fullmatch(value):
        fail(where, name, f"a name matching {rx.pattern!r} (printable and re-parseable)", value)
    if value in set(reserved):
        fail(where, name, "a name that is not reserved", value)
    return value


def check_names(where: str, name: str, values: Any, *, reserved: Iterable[str] = (),
                pattern: str | re.Pattern | None = None, unique: bool = True,
                allow_empty: bool = False) -> tuple[str, ...]:
    """A sequence of names (each as `check_name`), distinct when `unique`."""
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        fail(where, name, "a sequence of names", values, exc=TypeError)
    reserved = frozenset(reserved)
    out = tuple(check_name(where, f"{name}[{i}]", v, reserved=reserved, pattern=pattern)
                for i, v in enumerate(values))
    if not out and not allow_empty:
        fail(where, name, "a non-empty sequence of names", values)
    if unique and len(set(out)) != len(out):
        dup = sorted({v for v in out if out.count(v) > 1})
        fail(where, name, "distinct names", got=f"repeated {dup}")
    return out


def check_checkpoint_dir(where: str, name: str, value: Any, *, create: bool = True,
                         allow_none: bool = True) -> Path | None:
    """A usable checkpoint directory, checked (and created) before any work starts.

    The directory is created if missing (`create=True`), and a temporary file is written
    and removed to prove it writable.

    Returns:
      The directory as a `Path` (None when `allow_none` and it is None).
    """
    if value is None and allow_none:
        return None
    if not isinstance(value, (str, os.PathLike)) or (isinstance(value, str) and not value):
        fail(where, name, "a directory path (str or os.PathLike)", value, exc=TypeError)
    path = Path(value)
    if path.exists() and not path.is_dir():
        fail(where, name, "a directory", got=f"{str(path)!r}, which is an existing file")
    if not path.exists():
        if not create:
            fail(where, name, "an existing directory", got=f"{str(path)!r} (missing)")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            fail(where, name, "a directory that can be created",
                 got=f"{str(path)!r} ({type(e).__name__}: {e.strerror or e})")
    try:
        fd, tmp = tempfile.mkstemp(dir=path, prefix=".jaxabs-write-test.", suffix=".tmp")
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        fail(where, name, "a writable directory",
             got=f"{str(path)!r} ({type(e).__name__}: {e.strerror or e})")
    return path


# Jit-safe checks -------------------------------------------------------------------------


def check_shapes(where: str, **specs: tuple[Any, tuple]) -> None:
    """`name=(array, expected_shape)` pairs checked with `chex.assert_shape` (jit-safe).

    `expected_shape` uses chex's spec: ints, `None` for any size, `...` for any axes.
    """
    for arg, (x, expected) in specs.items():
        try:
            chex.assert_shape(x, expected)
        except AssertionError:
            spec = "[" + ", ".join("..." if s is Ellipsis else "*" if s is None else str(s)
                                   for s in expected) + "]"
            fail(where, arg, f"an array of shape {spec}", got=f"shape {tuple(np.shape(x))}")


def all_finite(tree: Any) -> jax.Array:
    """A traced bool scalar: every inexact leaf of `tree` is finite (jit-safe)."""
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)
              if jnp.issubdtype(jnp.result_type(x), jnp.inexact)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.array(True)


def checked(fn: Callable, where: str) -> Callable:
    """Wraps `fn` (which may be jitted) so that its chex value assertions raise `ValueError`.

    Inside `fn`, `chex.assert_tree_all_finite(x)` and the other chex value assertions
    run under jit through `chex.chexify` (checkify); a failure is raised *after* the
    compiled call, synchronously, as `ValueError("<where>: ...")`.
    """
    run = chex.chexify(fn, async_check=False)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return run(*args, **kwargs)
        except AssertionError as e:
            raise ValueError(_bounded(f"{where}: {e}")) from None

    return wrapper


# Fingerprints ------------------------------------------------------------------------------

_MAX_DEPTH = 64
# Types from these modules hold state outside their attributes (files, locks, sockets).
_OPAQUE_MODULES = frozenset({"builtins", "_io", "io", "_thread", "threading", "socket",
                             "_socket", "sqlite3", "_sqlite3", "_queue", "queue"})


class _Hasher:
    def __init__(self, where: str):
        self.h = hashlib.sha256()
        self.where = where
        self.seen: dict[int, int] = {}  # id -> order of first visit (shared and cyclic refs)
        self.keep: list[Any] = []  # keeps visited objects alive so ids stay unique

    def tag(self, t: str) -> None:
        self.h.update(b"\x00" + t.encode() + b"\x01")

    def refuse(self, path: str, value: Any, why: str) -> None:
        raise FingerprintError(_bounded(
            f"{self.where}: cannot fingerprint {path} ({describe(value)}) by content: {why}. "
            "Resuming from a checkpoint is refused because a different value could not be "
            "told apart; pass plain functions, arrays, numbers, strings and containers of "
            "them."))

    def add(self, v: Any, path: str, depth: int = 0) -> None:  # noqa: C901 - a type switch
        if depth > _MAX_DEPTH:
            self.refuse(path, v, f"nested deeper than {_MAX_DEPTH} levels")
        if v is None or v is Ellipsis or isinstance(
                v, (bool, int, float, complex, str, bytes, slice, range)):
            self.tag(type(v).__name__)
            self.h.update(repr(v).encode())
            return
        if isinstance(v, enum.Enum):
            self.tag("enum:" + type(v).__qualname__)
            self.h.update(repr(v.value).encode())
            return
        if isinstance(v, (np.generic, np.ndarray)) or isinstance(v, jax.Array):
            if _is_tracer(v):
                self.refuse(path, v, "a traced value has no content yet")
            if isinstance(v, jax.Array) and jnp.issubdtype(v.dtype, jax.dtypes.prng_key):
                self.tag("key:" + str(jax.random.key_impl(v)))
                v = jax.random.key_data(v)
            a = np.asarray(v)
            if a.dtype.kind == "O":
                self.refuse(path, v, "object arrays have no byte content")
            self.tag(f"array:{a.dtype.str}:{a.shape}")
            self.h.update(np.ascontiguousarray(a).tobytes())
            return
        if isinstance(v, (np.dtype, type)):
            self.tag("type")
            self.h.update(str(getattr(v, "__module__", "")).encode() + b"." +
                          str(getattr(v, "__qualname__", v)).encode())
            return
        if isinstance(v, types.ModuleType):
            self.tag("module:" + v.__name__)
            return
        if id(v) in self.seen:  # a shared or cyclic reference (a recursive function)
            self.tag(f"ref:{self.seen[id(v)]}")
            return
        self.seen[id(v)] = len(self.seen)
        self.keep.append(v)
        self._add_compound(v, path, depth)

    def _add_compound(self, v: Any, path: str, depth: int) -> None:
        d = depth + 1
        hook = getattr(type(v), "__fingerprint__", None)
        if callable(hook):  # an object says which of its values determine its behaviour
            self.tag("hook:" + type(v).__qualname__)
            self.add(hook(v), f"{path}.__fingerprint__()", d)
            return
        if isinstance(v, (tuple, list, frozenset, set)) and not hasattr(v, "_fields"):
            self.tag(type(v).__name__ + f":{len(v)}")
            items = sorted(v, key=repr) if isinstance(v, (set, frozenset)) else v
            for i, x in enumerate(items):
                self.add(x, f"{path}[{i}]", d)
            return
        if isinstance(v, Mapping):
            self.tag(f"{type(v).__name__}:{len(v)}")
            for k in sorted(v, key=repr):
                self.add(k, f"{path} key", d)
                self.add(v[k], f"{path}[{k!r}]", d)
            return
        if isinstance(v, tuple):  # NamedTuple
            self.tag("namedtuple:" + type(v).__qualname__)
            for f, x in zip(v._fields, v, strict=True):
                self.add(x, f"{path}.{f}", d)
            return
        if dataclasses.is_dataclass(v):
            self.tag("dataclass:" + type(v).__qualname__)
            for f in dataclasses.fields(v):
                self.add(getattr(v, f.name), f"{path}.{f.name}", d)
            return
        if isinstance(v, functools.partial):
            self.tag("partial")
            self.add(v.func, f"{path}.func", d)
            self.add(v.args, f"{path}.args", d)
            self.add(v.keywords, f"{path}.keywords", d)
            return
        if isinstance(v, types.MethodType):
            self.tag("method")
            self.add(v.__func__, f"{path}.__func__", d)
            self.add(v.__self__, f"{path}.__self__", d)
            return
        if isinstance(v, types.FunctionType):
            self._add_function(v, path, d)
            return
        if isinstance(v, types.CodeType):
            self._add_code(v, path, d)
            return
        wrapped = getattr(v, "__wrapped__", None)
        if wrapped is not None and callable(v):  # jax.jit, functools.wraps, HostProgram
            self.tag("wrapped:" + type(v).__qualname__)
            self.add(wrapped, f"{path}.__wrapped__", d)
            state = {k: x for k, x in getattr(v, "__dict__", {}).items()
                     if k != "__wrapped__" and not k.startswith("_")}
            if state and not isinstance(v, types.BuiltinFunctionType):
                self.add(state, f"{path}.__dict__", d)
            return
        if isinstance(v, (types.BuiltinFunctionType, np.ufunc)):
            # C functions: their content is fixed by their module and name.
            mod = getattr(v, "__module__", None) or type(getattr(v, "__self__", None)).__name__
            self.tag(f"builtin:{mod}.{getattr(v, '__qualname__', v.__name__)}")
            return
        slots = [s for c in type(v).__mro__ for s in getattr(c, "__slots__", ())]
        if (hasattr(v, "__dict__") or slots) and type(v).__module__ not in _OPAQUE_MODULES:
            fields = dict(getattr(v, "__dict__", {}))
            fields.update({s: getattr(v, s) for s in slots if hasattr(v, s)})
            self.tag("object:" + type(v).__module__ + "." + type(v).__qualname__)
            call = vars(type(v)).get("__call__")
            if isinstance(call, types.FunctionType):  # a callable object's behaviour
                self.add(call, f"{path}.__call__", d)
            self.add(fields, f"{path}.__dict__", d)
            return
        self.refuse(path, v, f"objects of type {type(v).__qualname__} have no inspectable "
                    "content")

    def _add_function(self, fn: types.FunctionType, path: str, d: int) -> None:
        library = _is_library(fn)  # installed code: its code is fixed by its name
        if library:
            self.tag(f"library:{fn.__module__}.{fn.__qualname__}")
        else:
            self.tag("function:" + fn.__qualname__)
            self._add_code(fn.__code__, f"{path}.__code__", d)
        # Defaults and closure cells carry values (a library factory's settings, the
        # user's callables it closed over), so they are hashed for library code too.
        self.add(fn.__defaults__, f"{path}.__defaults__", d)
        self.add(fn.__kwdefaults__, f"{path}.__kwdefaults__", d)
        for i, cell in enumerate(fn.__closure__ or ()):
            try:
                content = cell.cell_contents
            except ValueError:  # an empty cell (a name bound later)
                self.tag("empty-cell")
                continue
            name = fn.__code__.co_freevars[i]
            self.add(content, f"{path} closure `{name}`", d)
        if library:
            return
        glb = fn.__globals__
        for name in _global_names(fn.__code__):
            if name in glb:
                self.add(name, path, d)
                self.add(glb[name], f"{path} global `{name}`", d)

    def _add_code(self, code: types.CodeType, path: str, d: int) -> None:
        self.tag("code")
        self.h.update(code.co_code)
        self.add(code.co_names, f"{path}.co_names", d)
        self.add(code.co_varnames, f"{path}.co_varnames", d)
        self.add(code.co_freevars, f"{path}.co_freevars", d)
        self.add(code.co_argcount, path, d)
        self.add(code.co_kwonlyargcount, path, d)
        for i, c in enumerate(code.co_consts):
            self.add(c, f"{path}.co_consts[{i}]", d)


_LIBRARIES = frozenset({"jaxabs", "jax", "jaxlib", "numpy", "scipy", "optax", "flax", "chex",
                        "numpyro", "brax", "mujoco", "equinox", "functools", "itertools",
                        "math", "operator", "collections", "typing", "dataclasses"})


def _is_library(fn: types.FunctionType) -> bool:
    """A function of jaxabs, its dependencies or an installed package (not user code)."""
    top = (fn.__module__ or "").partition(".")[0]
    if top in _LIBRARIES:
        return True
    file = fn.__code__.co_filename
    return "site-packages" in file or "dist-packages" in file or file.startswith("<frozen")


def _global_names(code: types.CodeType) -> list[str]:
    """Names a code object (and the code objects nested in it) may read as globals."""
    names, stack = [], [code]
    while stack:
        c = stack.pop()
        names.extend(c.co_names)
        stack.extend(x for x in c.co_consts if isinstance(x, types.CodeType))
    return sorted(set(names))


def fingerprint(value: Any, *, where: str = "fingerprint") -> str:
    """A sha256 hex digest of `value` by content, callables included.

    Numbers, strings, arrays (dtype, shape and bytes), PRNG keys, containers,
    NamedTuples, dataclasses and plain objects are hashed by their values. A Python
    function is hashed by its code object (bytecode, constants, names, nested code),
    its default values, its closure cells' values and the values of the globals it
    reads, recursively (the code and globals of functions of jaxabs, its dependencies and
    installed packages by their qualified names; their defaults and closure cells by
    value); `functools.partial`, bound methods and wrappers (`jax.jit`,
    `functools.wraps`) by what they wrap; an object with a `__fingerprint__()` method
    (`HostProgram`) by the value that method returns. Modules, classes and C
    functions (`np.sin`) are hashed by their qualified names.

    Two lambdas that differ only in a constant or a closed-over value get different
    fingerprints; the same function rebuilt in a fresh process gets the same one.

    Raises:
      FingerprintError: (a `TypeError`) something inside `value` has no content that
        can be hashed (an open file, a generator, a traced array, an object array).
    """
    hasher = _Hasher(where)
    hasher.add(value, "the value")
    return hasher.h.hexdigest()
