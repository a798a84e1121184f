"""Checks for perceptor drivers: the Brax env protocol, the program's actions, and the
non-finite stop of the training loops (`stop_if_nonfinite`).

Both checks only trace (`jax.eval_shape`): nothing is computed and a host program is not
called, so they cost a trace of `reset`, `step` and the program, and give a message naming
the argument, what was expected and what was given instead of an error from deep inside
`vmap`/`scan`.

Letters: N episodes, O observation shape, S symbol shape, A action shape.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs import _validate as _v

__all__ = ["check_env", "check_program", "check_resume", "stop_if_nonfinite",
           "training_fingerprint"]

_STATE_FIELDS = ("obs", "reward", "done", "info")


def _describe(tree) -> str:
    leaves = jax.tree_util.tree_leaves(tree)
    return ", ".join(f"{x.dtype}{list(x.shape)}" for x in leaves) or "no arrays"


def check_env(env, *, where: str = "train"):
    """Checks that `env` follows Brax's `Env` protocol (traced only).

    Args:
      env: the environment: `reset(key) -> State`, `step(state, action) -> State`,
        `observation_size` (int or shape), `State.obs [*O]`, `State.reward []`,
        `State.done []`, `State.info` a dict.
      where: the calling function's name, for messages.

    Returns:
      The abstract (`jax.ShapeDtypeStruct`) state `env.reset(key)` returns.

    Raises:
      TypeError: `env` is a class, lacks `reset`/`step`/`observation_size`, or `reset`
        returns something without the State fields.
      ValueError: `reset` fails, or `obs`/`reward`/`done` have the wrong shapes.
    """
    name = type(env).__name__
    if isinstance(env, type):
        raise TypeError(f"{where}: `env` must be an env instance, got the class {env.__name__} "
                        f"(call {env.__name__}()).")
    for attr in ("reset", "step"):
        if not callable(getattr(env, attr, None)):
            raise TypeError(f"{where}: `env` must follow Brax's Env protocol (reset(key), "
                            f"step(state, action), observation_size); {name} has no callable "
                            f"`{attr}`.")
    try:
        size = env.observation_size
    except Exception as e:  # noqa: BLE001 - any failure is a protocol violation
        raise TypeError(f"{where}: `env.observation_size` of {name} failed: "
                        f"{type(e).__name__}: {e}") from e
    try:
        obs_shape = (int(size),) if isinstance(size, int) else tuple(int(d) for d in size)
    except TypeError:
        raise TypeError(f"{where}: `env.observation_size` must be an int or a shape tuple, got "
                        f"{size!r}.") from None
    try:
        state = jax.eval_shape(env.reset, jax.random.key(0))
    except Exception as e:  # noqa: BLE001
        raise ValueError(f"{where}: `env.reset(key)` of {name} failed: "
                         f"{type(e).__name__}: {e}") from e
    missing = [f for f in _STATE_FIELDS if not hasattr(state, f)]
    if missing:
        raise TypeError(f"{where}: `env.reset(key)` must return a brax State with "
                        f"{', '.join(_STATE_FIELDS)}; {name}.reset returned "
                        f"{type(state).__name__} without {', '.join(missing)}.")
    if tuple(state.obs.shape) != obs_shape:
        raise ValueError(f"{where}: `env.reset(key).obs` has shape {tuple(state.obs.shape)} but "
                         f"`env.observation_size` is {obs_shape}.")
    for f in ("reward", "done"):
        shape = tuple(getattr(getattr(state, f), "shape", (None,)))
        if shape != ():
            raise ValueError(f"{where}: `env.reset(key).{f}` must be a scalar (one env; "
                             f"train vmaps it), got shape {shape}.")
    if not isinstance(state.info, Mapping):
        raise TypeError(f"{where}: `env.reset(key).info` must be a dict, got "
                        f"{type(state.info).__name__}.")
    return state


def check_program(env, program: Callable, symbols, *, num_episodes: int,
                  where: str = "train") -> None:
    """Checks that `program(symbols [N, *S])` gives actions `env.step` accepts (traced only).

    Args:
      env: an env that passed `check_env`.
      program: `rho(symbols [N, *S]) -> actions [N, *A]`.
      symbols: `GaussianSymbols` / `CategoricalSymbols` (gives S and its dtype).
      num_episodes: N.
      where: the calling function's name, for messages.

    Raises:
      ValueError: the program fails on symbols of the right shape, returns actions
        without the leading batch axis N, `env.step` rejects them, or `env.step` returns a
        State whose structure, shapes or dtypes differ from `env.reset`'s (a `lax.scan`
        carry must keep them).
    """
    n = int(num_episodes)
    keys = jax.random.split(jax.random.key(0), n)
    states = jax.eval_shape(jax.vmap(env.reset), keys)
    head = jnp.zeros((n, symbols.num_outputs), jnp.float32)
    sym = jax.eval_shape(lambda k: symbols.sample(k, head)[0], jax.random.key(0))
    pname = getattr(program, "name", None) or getattr(program, "__name__", None) \
        or type(program).__name__
    try:
        act = jax.eval_shape(program, sym)
    except Exception as e:  # noqa: BLE001
        raise ValueError(f"{where}: `program` {pname!r} failed on symbols {sym.dtype}"
                         f"{list(sym.shape)} ([N, *S] with N={n}): {type(e).__name__}: {e}"
                         ) from e
    leaves = jax.tree_util.tree_leaves(act)
    if not leaves or any(x.ndim < 1 or x.shape[0] != n for x in leaves):
        raise ValueError(f"{where}: `program` {pname!r} must return actions [N, *A] with "
                         f"N={n} (one per episode) for symbols {sym.dtype}{list(sym.shape)}, "
                         f"got {_describe(act)}.")
    try:
        nxt = jax.eval_shape(jax.vmap(env.step), states, act)
    except Exception as e:  # noqa: BLE001
        raise ValueError(f"{where}: `env.step` of {type(env).__name__} rejected the actions of "
                         f"`program` {pname!r} ({_describe(act)}): {type(e).__name__}: {e}"
                         ) from e
    s0, s1 = jax.tree_util.tree_structure(states), jax.tree_util.tree_structure(nxt)
    if s0 != s1:
        raise ValueError(f"{where}: `env.step` must return a State of the same structure as "
                         f"`env.reset` (it is a scan carry); reset gave {s0}, step gave {s1}.")
    flat0 = jax.tree_util.tree_flatten_with_path(states)[0]
    for (path, a), b in zip(flat0, jax.tree_util.tree_leaves(nxt), strict=True):
        if a.shape != b.shape or a.dtype != b.dtype:
            raise ValueError(f"{where}: `env.step` changed state{jax.tree_util.keystr(path)} "
                             f"from {a.dtype}{list(a.shape[1:])} (reset) to "
                             f"{b.dtype}{list(b.shape[1:])}; a scan carry must keep its "
                             "shapes and dtypes.")


_WATCHED = ("loss", "grad_norm")


_all_finite = jax.jit(_v.all_finite)  # one compile per parameter tree, not two per leaf


def stop_if_nonfinite(caller: str, step: int, state, metrics, *, kept=None) -> None:
    """Stops training with a `ValueError` when it has diverged.

    Called after every chunk, *before* it is checkpointed, so the last checkpoint on
    disk is the last good one. Checks the per-iteration `loss` and `grad_norm` metrics
    (`[n]`, the chunk's iterations) and every floating leaf of `state.params`.

    Args:
      caller: the public function's name, for the message.
      step: iterations done after this chunk.
      state: the state after the chunk (with `params`).
      metrics: the chunk's metrics `{name: [n]}`.
      kept: the last good checkpoint's path (or None), named in the message.

    Raises:
      ValueError: loss, gradients or parameters are NaN/inf (as for non-finite actions).
    """
    first, what = None, None
    for name in _WATCHED:
        if name in metrics:
            v = np.atleast_1d(np.asarray(metrics[name]))
            bad = ~np.isfinite(v.reshape(v.shape[0], -1)).all(axis=1) if v.size else v
            if bad.any():
                i = step - len(v) + 1 + int(np.argmax(bad))
                if first is None or i < first:
                    value = v.reshape(v.shape[0], -1)[int(np.argmax(bad))][0]
                    first, what = i, f"the {name.replace('_', ' ')} became {value}"
    params_ok = bool(_all_finite(getattr(state, "params", None)))
    if first is None and params_ok:
        return
    if first is None:
        what, where = "the parameters became non-finite", f"by iteration {step}"
    else:
        where = f"in iteration {first}"
    raise ValueError(
        f"{caller}: training diverged: {what} {where}; training stopped"
        + (f", last good checkpoint kept: {kept}" if kept else " (no checkpoint written)")
        + ". Lower `learning_rate`, keep `max_grad_norm` > 0, or check the rewards and the "
        "program's actions for extreme values.")


def training_fingerprint(caller: str, iteration: Callable, state) -> str:
    """A content fingerprint of one training: the update function with everything it
    closes over (env, program, symbols, network, optimiser and `TrainConfig` settings
    except the run length and checkpointing), plus the initial key.

    Raises:
      FingerprintError: (a `TypeError`) something in it cannot be fingerprinted; a run
        with `checkpoint_dir` then refuses to start rather than risk resuming another
        training's checkpoint.
    """
    return _v.fingerprint((iteration, state.network, state.symbols, np.asarray(state.key)),
                          where=f"{caller} (checkpoint fingerprint)")


def check_resume(caller: str, path, meta: Mapping, fingerprint: str) -> None:
    """Refuses to resume from a checkpoint written by a different training."""
    saved = meta.get("fingerprint")
    if saved is None:
        warnings.warn(f"{caller}: {path} has no training fingerprint (written by an older "
                      "jaxabs); resuming from it without checking that it is the same "
                      "training.", UserWarning, stacklevel=3)
    elif saved != fingerprint:
        raise ValueError(
            f"{caller}: {path} was written by a different training (its env, program, "
            f"symbols, network, key or settings differ: fingerprint {str(saved)[:12]} vs "
            f"{fingerprint[:12]}); refusing to resume from it. Use another "
            "`checkpoint_dir` or remove that folder's checkpoints.")
