"""Checkpoints of pytrees: msgpack via flax.serialization, atomic writes, never pickle.

A checkpoint is one `.msgpack` file holding `{"format", "sha256", "body"}` where
`body` is the msgpack of `{"step": int, "tree": state_dict, "meta": {...}}` and
`sha256` its digest, so truncated or corrupted files are refused, not half-read.
Restoring needs a *target* pytree of the same structure (for example the freshly
initialised state), so that NamedTuples, dataclasses and dtypes come back
exactly as they were built.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from typing import Any, TypeVar

import jax
import numpy as np
from flax import serialization

__all__ = [
    "latest_checkpoint",
    "read_checkpoint_meta",
    "restore_checkpoint",
    "save_checkpoint",
]

T = TypeVar("T")
_SUFFIX = ".msgpack"
_FORMAT = "jaxabs-checkpoint-1"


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
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = serialization.to_state_dict(jax.device_get(tree))
    body = serialization.msgpack_serialize(
        {"step": int(step), "tree": state, "meta": dict(meta or {})}
    )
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
    return path


def _leaf_check(target: Any, restored: Any, path: Path) -> None:
    t_leaves, t_def = jax.tree_util.tree_flatten(target)
    r_leaves, r_def = jax.tree_util.tree_flatten(restored)
    if t_def != r_def:
        raise ValueError(
            f"checkpoint {path}: tree structure {r_def} does not match the target's {t_def}."
        )
    for i, (t, r) in enumerate(zip(t_leaves, r_leaves, strict=True)):
        if np.shape(t) != np.shape(r):
            raise ValueError(
                f"checkpoint {path}: leaf {i} has shape {np.shape(r)}, the target "
                f"expects {np.shape(t)}."
            )


def _read_payload(path: Path, who: str) -> dict[str, Any]:
    """Reads and verifies a checkpoint file; returns `{"step", "tree", "meta"}`."""
    if not path.is_file():
        raise FileNotFoundError(f"{who}: no checkpoint at {path}.")
    try:
        outer = serialization.msgpack_restore(path.read_bytes())
    except Exception as e:
        raise ValueError(f"{who}: {path} is not a valid checkpoint ({e}).") from e
    if not isinstance(outer, dict) or outer.get("format") != _FORMAT:
        raise ValueError(f"{who}: {path} is not a jaxabs checkpoint.")
    body = outer.get("body", b"")
    if not isinstance(body, bytes) or hashlib.sha256(body).hexdigest() != outer.get("sha256"):
        raise ValueError(f"{who}: {path} is corrupted (checksum mismatch); refusing to load it.")
    payload = serialization.msgpack_restore(body)
    if not isinstance(payload, dict) or "tree" not in payload:
        raise ValueError(f"{who}: {path} is not a jaxabs checkpoint.")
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
      ValueError: the file is not a checkpoint or does not fit `target`.
    """
    path = Path(path)
    payload = _read_payload(path, "restore_checkpoint")
    try:
        tree = serialization.from_state_dict(target, payload["tree"])
    except Exception as e:
        raise ValueError(f"restore_checkpoint: {path} does not fit the target: {e}") from e
    _leaf_check(target, tree, path)
    tree = jax.tree_util.tree_map(
        lambda t, r: np.asarray(r, dtype=np.asarray(t).dtype) if hasattr(t, "dtype") else r,
        target,
        tree,
    )
    return tree, int(payload.get("step", 0)), dict(payload.get("meta", {}))


def read_checkpoint_meta(path: str | os.PathLike) -> tuple[int, dict[str, Any]]:
    """Returns `(step, meta)` of a checkpoint without needing a restore target.

    The file is checked (format and checksum) exactly as by `restore_checkpoint`.
    """
    payload = _read_payload(Path(path), "read_checkpoint_meta")
    return int(payload.get("step", 0)), dict(payload.get("meta", {}))


def latest_checkpoint(directory: str | os.PathLike, prefix: str = "ckpt_") -> Path | None:
    """Returns the checkpoint `directory/<prefix><step>.msgpack` with the largest step."""
    directory = Path(directory)
    if not directory.is_dir():
        return None
    best, best_step = None, -1
    for p in directory.glob(f"{prefix}*{_SUFFIX}"):
        digits = p.name[len(prefix) : -len(_SUFFIX)]
        if digits.isdigit() and int(digits) > best_step:
            best, best_step = p, int(digits)
    return best
