"""Demonstrations: an expert's episodes, and what the other pieces read from them.

A demonstrations dict holds `observations [D, T, *O]` and `actions [D, T, *A]`, optionally
the true `symbols [D, T, d]` (where the user has them) and `mask [D, T]` (1 while the episode
runs; default all ones). `collect` records them from an expert program acting on the env's
true symbols (`state.info["symbols"]`).

Letters: D demonstrations, T steps, O observation shape, A action shape, d symbol columns.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs import _validate as _v

__all__ = ["collect", "check_demonstrations", "flatten"]

_KEYS = ("observations", "actions", "symbols", "mask")


def collect(env, expert: Callable, *, key: jax.Array, num: int, length: int) -> dict:
    """Episodes of `expert(true symbols [B, d]) -> actions [B, ...]` on a Brax-protocol env.

    Args:
      env: an env whose state carries the true symbols in `info["symbols"]`.
      expert: the demonstrator, a pure-JAX program of the true symbols (e.g.
        `pc.programs.lqr_force_jax()`).
      key: PRNG key (the episodes' initial states).
      num: D, the number of demonstrations.
      length: T, steps per demonstration (steps after `done` are masked out).

    Returns:
      `{"observations" [D, T, *O], "actions" [D, T, *A], "symbols" [D, T, d], "mask" [D, T]}`
      as numpy arrays.

    Example:
      >>> env = pc.envs.CartPoleTwin(observation="state", force="continuous")
      >>> demos = loop.collect(env, pc.programs.lqr_force_jax(), key=key, num=2, length=10)
      >>> demos["symbols"].shape, demos["actions"].shape
      ((2, 10, 4), (2, 10))
    """
    w = "loop.collect"
    if not callable(expert):
        _v.fail(w, "expert", "a callable symbols [B, d] -> actions [B, ...]", expert,
                exc=TypeError)
    _v.check_key(w, "key", key)
    num = _v.check_int(w, "num", num, min=1)
    length = _v.check_int(w, "length", length, min=1)
    state = jax.vmap(env.reset)(jax.random.split(key, num))
    if "symbols" not in state.info:
        _v.fail(w, "env", "an env with the true symbols in state.info['symbols']", env,
                exc=TypeError)

    def body(s, _):
        act = expert(s.info["symbols"])
        nxt = jax.vmap(env.step)(s, act)
        return nxt, (s.obs, act, s.info["symbols"], 1.0 - s.done.astype(jnp.float32))

    _, (obs, act, sym, mask) = jax.jit(
        lambda s: jax.lax.scan(body, s, None, length=length))(state)
    swap = lambda x: np.swapaxes(np.asarray(x), 0, 1)  # noqa: E731  [T, D] -> [D, T]
    return {"observations": swap(obs), "actions": swap(act), "symbols": swap(sym),
            "mask": swap(mask)}


def check_demonstrations(where: str, demos, *, need_symbols: bool = False) -> dict:
    """The demonstrations dict validated (shapes agree, finite, known keys); numpy arrays."""
    if not isinstance(demos, Mapping):
        _v.fail(where, "demonstrations", "a dict with 'observations' [D, T, ...] and 'actions' "
                "[D, T, ...]", demos, exc=TypeError)
    unknown = sorted(set(demos) - set(_KEYS))
    if unknown:
        _v.fail(where, "demonstrations", f"a dict with keys among {list(_KEYS)}",
                got=f"unknown keys {unknown}")
    for k in ("observations", "actions"):
        if k not in demos:
            _v.fail(where, "demonstrations", f"a dict with {k!r} [D, T, ...]",
                    got=f"keys {sorted(demos)}")
    if need_symbols and "symbols" not in demos:
        _v.fail(where, "demonstrations", "a dict with the true 'symbols' [D, T, d]",
                got=f"keys {sorted(demos)}")
    out = {}
    for k in demos:
        nd = {"symbols": 3, "mask": 2}.get(k)
        arr = _v.check_array(where, f"demonstrations[{k!r}]", demos[k],
                             ndim=nd if nd else None, kind="any" if k == "mask" else "number")
        arr = np.asarray(arr)
        if arr.ndim < 2:
            _v.fail(where, f"demonstrations[{k!r}]", "an array [D, T, ...]",
                    got=f"shape {arr.shape}")
        out[k] = arr
    d, t = out["observations"].shape[:2]
    for k, arr in out.items():
        if arr.shape[:2] != (d, t):
            _v.fail(where, f"demonstrations[{k!r}]", f"an array [D={d}, T={t}, ...] like "
                    "'observations'", got=f"shape {arr.shape}")
    out["mask"] = (np.ones((d, t), np.float32) if "mask" not in out
                   else out["mask"].astype(np.float32))
    if not np.any(out["mask"] > 0):
        _v.fail(where, "demonstrations['mask']", "at least one valid step", got="all zeros")
    return out


def flatten(demos: dict, *, max_steps: int | None = None) -> dict:
    """The valid steps of every demonstration, `[N, ...]` each (evenly subsampled to at most
    `max_steps`, keeping the first and the last)."""
    keep = demos["mask"].reshape(-1) > 0
    out = {k: v.reshape((-1, *v.shape[2:]))[keep] for k, v in demos.items() if k != "mask"}
    n = int(keep.sum())
    if max_steps is not None and n > max_steps:
        idx = np.unique(np.linspace(0, n - 1, max_steps).round().astype(int))
        out = {k: v[idx] for k, v in out.items()}
    return out
