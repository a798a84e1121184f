"""Checkpoints of pytrees: msgpack via flax.serialization, atomic writes, never pickle.

A checkpoint is one `.msgpack` file holding `{"format", "sha256", "body"}` where
`body` is the msgpack of `{"step": int, "tree": state_dict, "meta": {...}}` and
`sha256` its digest, so truncated or corrupted files are refused, not half-read.
Restoring needs a *target* pytree of the same structure (for example the freshly
initialised state), so that NamedTuples, dataclasses and dtypes come back
exactly as they were built.

Trust. Every field read back is validated and an error names the file and the field
(`step` a non-negative int, `meta` a dict with str keys, each leaf an array whose
shape matches the target's and whose dtype casts to it without changing kind, so a
float leaf is never cast into an int target). `latest_checkpoint` ignores stray
files; `save_checkpoint` removes orphan temporary files left by interrupted saves
and fsyncs the directory after the atomic rename, so the new name survives a crash.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
import time
from pathlib import Path
from typing import Any, TypeVar

import jax
import numpy as np
from flax import serialization

from jaxabs import _validate as _v

__all__ = [
    "latest_checkpoint",
    "read_checkpoint_meta",
    "restore_checkpoint",
    "save_checkpoint",
]

T = TypeVar("T")
_SUFFIX = ".msgpack"
_FORMAT = "jaxabs-checkpoint-1"
_ORPHAN_AGE_S = 600.0  # temporary files older than this are left by interrupted saves


def _check_path(where: str, path: Any) -> Path:
    if not isinstance(path, (str, os.PathLike)) or (isinstance(path, str) and not path):
        _v.fail(where, "path", "a file path (str or os.PathLike)", path, exc=TypeError)
    return Path(path)


def _check_meta(where: str, meta: Any, field: str = "meta") -> None:
    """JSON-like: str keys; str/int/float/bool/None, lists and dicts of them."""
    if isinstance(meta, dict):
        for k, x in meta.items():
            if not isinstance(k, str):
                _v.fail(where, field, "a dict with str keys", exc=TypeError,
                        got=f"key {_v.describe(k)}")
            _check_meta(where, x, f"{field}[{k!r}]")
    elif isinstance(meta, (list, tuple)):
        for i, x in enumerate(meta):
            _check_meta(where, x, f"{field}[{i}]")
    elif not (meta is None or isinstance(meta, (str, int, float, bool))):
        _v.fail(where, field, "JSON-like (str, int, float, bool, None, list, dict)", meta,
                exc=TypeError)


def _fsync_dir(directory: Path) -> None:
    """Makes a rename in `directory` durable (POSIX; a no-op where dirs cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _clean_orphans(path: Path) -> None:
    """Removes temporary files of interrupted saves: those of `path`, and old ones."""
    now = time.time()
    for p in path.parent.glob(f"*{_SUFFIX}.*.tmp"):
        try:
            if p.name.startswith(path.name + ".") or now - p.stat().st_mtime > _ORPHAN_AGE_S:
                p.unlink()
        except OSError:
            pass


def save_checkpoint(
    path: str | os.PathLike, tree: Any, *, step: int = 0, meta: dict[str, Any] | None = None
) -> Path:
    """Writes `tree` to `path` atomically (temporary file, fsync, rename).

    Args:
      path: file to write; a directory's parent must exist or is created.
      tree: any pytree of arrays / scalars (NamedTuple, dict, flax struct).
      step: training step stored with the tree.
      meta: extra JSON-like metadata (str / int / float / bool values).

    Returns:
      The path written.

    Raises:
      TypeError: `path` is not a path, `step` not an int, `meta` not JSON-like.
      ValueError: a negative `step`, or `path` is an existing directory or its parent
        cannot be created.
    """
    w = "save_checkpoint"
    path = _check_path(w, path)
    step = _v.check_int(w, "step", step, min=0)
    meta = {} if meta is None else meta
    if not isinstance(meta, dict):
        _v.fail(w, "meta", "a dict or None", meta, exc=TypeError)
    _check_meta(w, meta)
    if path.is_dir():
        _v.fail(w, "path", "a file path", got=f"{str(path)!r}, an existing directory")
    for parent in path.parents:  # a file where a folder of `path` should be
        if parent.exists():
            if not parent.is_dir():
                _v.fail(w, "path", "a path inside a directory",
                        got=f"{str(path)!r}, whose parent {str(parent)!r} is a file")
            break
    _v.check_checkpoint_dir(w, "path", path.parent)  # its folder: usable before writing
    _clean_orphans(path)
    state = serialization.to_state_dict(jax.device_get(tree))
    body = serialization.msgpack_serialize({"step": step, "tree": state, "meta": dict(meta)})
    data = serialization.msgpack_serialize(
        {"format": _FORMAT, "sha256": hashlib.sha256(body).hexdigest(), "body": body}
    )
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def _leaf_check(target: Any, restored: Any, path: Path) -> None:
    t_leaves, t_def = jax.tree_util.tree_flatten(target)
    r_leaves, r_def = jax.tree_util.tree_flatten(restored)
    if t_def != r_def:
        raise ValueError(_v._bounded(
            f"restore_checkpoint: {path}: field `tree` has structure {r_def}, the target's is "
            f"{t_def}."))
    paths = [jax.tree_util.keystr(k) for k, _ in jax.tree_util.tree_flatten_with_path(target)[0]]
    for i, (t, r) in enumerate(zip(t_leaves, r_leaves, strict=True)):
        field = f"tree{paths[i]}" if i < len(paths) else f"tree leaf {i}"
        if isinstance(r, (str, bytes, dict, list)) or r is None:
            raise ValueError(f"restore_checkpoint: {path}: field `{field}` holds "
                             f"{type(r).__name__}, expected an array.")
        if np.shape(t) != np.shape(r):
            raise ValueError(
                f"restore_checkpoint: {path}: field `{field}` has shape {np.shape(r)}, the "
                f"target expects {np.shape(t)}."
            )
        if hasattr(t, "dtype"):
            rd, td = np.asarray(r).dtype, np.dtype(t.dtype)
            same_kind = (rd.kind == td.kind or (rd.kind in "iu" and td.kind in "iu")
                         or (rd.kind == "b" and td.kind == "b"))
            if not same_kind or rd.kind not in "biuf":
                raise ValueError(
                    f"restore_checkpoint: {path}: field `{field}` has dtype {rd}, the target "
                    f"expects {td} (a cast between kinds, e.g. float into int, is refused)."
                )
            if rd.kind in "iu" and np.asarray(r).size:
                info = np.iinfo(td)
                a = np.asarray(r)
                if a.min() < info.min or a.max() > info.max:
                    raise ValueError(
                        f"restore_checkpoint: {path}: field `{field}` has values in "
                        f"[{a.min()}, {a.max()}], outside the target's {td}."
                    )


def _read_payload(path: Path, who: str) -> dict[str, Any]:
    """Reads and verifies a checkpoint file; returns `{"step", "tree", "meta"}` validated."""
    if path.is_dir():
        raise ValueError(f"{who}: {path} is a directory, not a checkpoint file.")
    if not path.is_file():
        raise FileNotFoundError(f"{who}: no checkpoint at {path}.")
    try:
        outer = serialization.msgpack_restore(path.read_bytes())
    except Exception as e:
        raise ValueError(_v._bounded(f"{who}: {path} is not a valid checkpoint ({e}).")) from e
    if not isinstance(outer, dict) or outer.get("format") != _FORMAT:
        raise ValueError(f"{who}: {path} is not a jaxabs checkpoint (field `format`).")
    body = outer.get("body", b"")
    if not isinstance(body, bytes):
        raise ValueError(f"{who}: {path}: field `body` must be bytes, got "
                         f"{type(body).__name__}.")
    if not isinstance(outer.get("sha256"), str) or (
            hashlib.sha256(body).hexdigest() != outer.get("sha256")):
        raise ValueError(f"{who}: {path} is corrupted (checksum mismatch); refusing to load it.")
    try:
        payload = serialization.msgpack_restore(body)
    except Exception as e:
        raise ValueError(_v._bounded(f"{who}: {path}: field `body` is not msgpack ({e}).")) from e
    if not isinstance(payload, dict) or "tree" not in payload:
        raise ValueError(f"{who}: {path} is not a jaxabs checkpoint (field `tree` missing).")
    step = payload.get("step", 0)
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        raise ValueError(_v._bounded(f"{who}: {path}: field `step` must be an int >= 0, got "
                                     f"{_v.describe(step)}."))
    meta = payload.get("meta", {})
    if not isinstance(meta, dict):
        raise ValueError(f"{who}: {path}: field `meta` must be a dict, got "
                         f"{type(meta).__name__}.")
    try:
        _check_meta(who, meta)
    except TypeError as e:
        raise ValueError(f"{path}: {e}") from None
    if not isinstance(payload["tree"], (dict, list, tuple, np.ndarray, int, float)):
        raise ValueError(f"{who}: {path}: field `tree` must be a state dict, got "
                         f"{type(payload['tree']).__name__}.")
    return payload


def restore_checkpoint(path: str | os.PathLike, target: T) -> tuple[T, int, dict[str, Any]]:
    """Reads a checkpoint written by `save_checkpoint` into the structure of `target`.

    Args:
      path: the checkpoint file.
      target: a pytree with the structure, shapes and dtypes to restore into.

    Returns:
      `(tree, step, meta)`.

    Raises:
      FileNotFoundError: no such file.
      ValueError: the file is not a checkpoint, a field is invalid (named with the file),
        or a leaf does not fit `target` (structure, shape, or dtype kind).
    """
    path = _check_path("restore_checkpoint", path)
    payload = _read_payload(path, "restore_checkpoint")
    try:
        tree = serialization.from_state_dict(target, payload["tree"])
    except Exception as e:
        raise ValueError(_v._bounded(
            f"restore_checkpoint: {path}: field `tree` does not fit the target: {e}")) from e
    _leaf_check(target, tree, path)
    tree = jax.tree_util.tree_map(
        lambda t, r: np.asarray(r, dtype=np.asarray(t).dtype) if hasattr(t, "dtype") else r,
        target,
        tree,
    )
    return tree, payload.get("step", 0), dict(payload.get("meta", {}))


def read_checkpoint_meta(path: str | os.PathLike) -> tuple[int, dict[str, Any]]:
    """Returns `(step, meta)` of a checkpoint without needing a restore target.

    The file is checked (format and checksum) exactly as by `restore_checkpoint`.
    """
    payload = _read_payload(_check_path("read_checkpoint_meta", path), "read_checkpoint_meta")
    return payload.get("step", 0), dict(payload.get("meta", {}))


def latest_checkpoint(directory: str | os.PathLike, prefix: str = "ckpt_") -> Path | None:
    """Returns the checkpoint `directory/<prefix><step>.msgpack` with the largest step.

    Only regular files named exactly `<prefix><ASCII digits>.msgpack` count; anything
    else in the folder (stray files, temporary files, sub-folders) is ignored. Returns
    None when the directory does not exist or holds no checkpoint.
    """
    w = "latest_checkpoint"
    if not isinstance(directory, (str, os.PathLike)) or directory == "":
        _v.fail(w, "directory", "a directory path (str or os.PathLike)", directory,
                exc=TypeError)
    if not isinstance(prefix, str):
        _v.fail(w, "prefix", "a str", prefix, exc=TypeError)
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        _v.fail(w, "directory", "a directory", got=f"{str(directory)!r}, a file")
    if not directory.is_dir():
        return None
    pattern = re.compile(re.escape(prefix) + r"([0-9]+)" + re.escape(_SUFFIX) + r"\Z")
    best, best_step = None, -1
    for p in directory.iterdir():
        m = pattern.match(p.name)
        if m and int(m.group(1)) > best_step and p.is_file():
            best, best_step = p, int(m.group(1))
    return best
