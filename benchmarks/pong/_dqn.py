"""A deep Q-network that learns Pong from pixels; the whole training loop is jitted.

Letters: E parallel environments, N replay capacity, B batch, H/W/F frame height, width and
stack, A = 3 actions.

DQN (Mnih et al. 2015) as in the thesis's Pong experiment, written here in JAX/flax/optax:

- a small convolutional Q-network (`QNetwork`) on the stacked frames;
- a replay buffer of fixed capacity (`Buffer`): arrays `[N, ...]` written round-robin; each
  row keeps the observation stack (uint8) and only the next *frame*, from which the next
  stack is rebuilt;
- a target network copied every `target_every` steps, double-DQN targets, Huber loss, Adam;
- epsilon-greedy exploration annealed linearly;
- one step of `update` = one vectorised step of E environments (auto-reset at game end)
  and one gradient step on a sampled batch; `train` runs `update` as `lax.scan` chunks
  through `jaxabs.run_chunked` (one compile per chunk length) and checkpoints with
  `jaxabs.save_checkpoint`.

A won or lost point ends the bootstrap (`point_terminal`, like the "episodic life" trick
of Atari DQN): the next serve is random, so a point's value does not depend on what follows.

References: thesis sec. 5.5.2; V. Mnih et al., Nature 518 (2015) (DQN); H. van Hasselt
et al., AAAI 2016 (double DQN).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

import jaxabs
from jaxabs.perceptor.envs.pong import NUM_ACTIONS, Pong

__all__ = [
    "QNetwork",
    "DQNConfig",
    "Buffer",
    "DQNState",
    "make_dqn",
    "train",
    "train_runs",
    "learning_curve",
    "greedy_actions",
    "save_dqn",
    "load_dqn",
]


def space_to_depth(x: jax.Array) -> jax.Array:
    """`[B, H, W, C]` -> `[B, H/2, W/2, 4C]`: each 2x2 patch becomes one pixel's channels."""
    b, h, w, c = x.shape
    x = x.reshape(b, h // 2, 2, w // 2, 2, c).transpose(0, 1, 3, 2, 4, 5)
    return x.reshape(b, h // 2, w // 2, 4 * c)


class QNetwork(nn.Module):
    """Convolutional Q-network: `[..., H, W, F]` frames in `[0, 1]` -> `[..., A]` Q-values.

    Each conv layer has 2x2 kernels with stride 2 (`features[i]` channels, ReLU), written as
    `space_to_depth` followed by a dense map over channels (the same function as
    `nn.Conv(f, (2, 2), strides=2, padding="VALID")`; XLA's CPU convolutions are ~10x
    slower inside `lax.scan` loops, matrix products are not). Then a dense hidden layer and
    one Q-value per action. H and W must be divisible by `2 ** len(features)`.
    """

    features: tuple[int, ...] = (16, 32)
    hidden: int = 128
    num_actions: int = NUM_ACTIONS

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = obs.astype(jnp.float32)
        lead = x.shape[:-3]
        x = x.reshape((-1,) + x.shape[-3:])
        for i, f in enumerate(self.features):
            x = nn.relu(nn.Dense(f, name=f"conv{i}")(space_to_depth(x)))
        x = x.reshape((x.shape[0], -1))
        x = nn.relu(nn.Dense(self.hidden, name="hidden")(x))
        q = nn.Dense(self.num_actions, name="q")(x)
        return q.reshape(lead + (self.num_actions,))


@dataclasses.dataclass(frozen=True)
class DQNConfig:
    """Static DQN settings (hashable; every field is fixed at compile time).

    Attributes:
      num_envs: parallel games E stepped per update.
      buffer_size: replay capacity N (transitions).
      batch_size: transitions per gradient step.
      learning_rate: Adam step size.
      gamma: discount.
      eps_start / eps_end / eps_steps: epsilon-greedy schedule over updates.
      learning_starts: updates before the first gradient step (buffer warm-up).
      target_every: updates between target-network copies.
      double: double-DQN targets.
      point_terminal: a point ends the bootstrap.
      features / hidden: Q-network sizes.
    """

    num_envs: int = 16
    buffer_size: int = 50_000
    batch_size: int = 128
    learning_rate: float = 5e-4
    gamma: float = 0.99
    eps_start: float = 1.0
    eps_end: float = 0.02
    eps_steps: int = 10_000
    learning_starts: int = 500
    target_every: int = 500
    double: bool = True
    point_terminal: bool = True
    features: tuple[int, ...] = (16, 32)
    hidden: int = 128


class Buffer(NamedTuple):
    """Fixed-capacity replay buffer (rows written round-robin)."""

    obs: jax.Array  # [N, H, W, F] uint8 (frame * 255)
    action: jax.Array  # [N] int32
    reward: jax.Array  # [N] float32
    next_frame: jax.Array  # [N, H, W] uint8, newest frame of the next stack
    terminal: jax.Array  # [N] float32, 1 where the bootstrap stops
    pos: jax.Array  # [] int32, next row to write
    size: jax.Array  # [] int32, rows filled


class DQNState(NamedTuple):
    """Everything the training loop carries."""

    params: Any  # Q-network parameters
    target_params: Any  # target network parameters
    opt_state: Any  # Adam state
    buffer: Buffer
    env_state: Any  # brax State with a leading [E] axis
    key: jax.Array  # raw PRNG key [2] uint32
    step: jax.Array  # [] int32, updates done


def _to_u8(x: jax.Array) -> jax.Array:
    return jnp.round(jnp.clip(x, 0.0, 1.0) * 255.0).astype(jnp.uint8)


def _from_u8(x: jax.Array) -> jax.Array:
    return x.astype(jnp.float32) / 255.0


def greedy_actions(network: QNetwork, params: Any, obs: jax.Array) -> jax.Array:
    """Greedy actions `[...]` int32 of the Q-network for observations `[..., H, W, F]`.

    Observations are quantised to 8 bits first, as in the replay buffer.
    """
    q = network.apply(params, _from_u8(_to_u8(obs)))
    return jnp.argmax(q, axis=-1).astype(jnp.int32)


def make_dqn(env: Pong, config: DQNConfig = DQNConfig()):
    """Builds the DQN's pure functions for `env`.

    Returns:
      `(network, init, update)` where `init(key) -> DQNState` and
      `update(state) -> (state, metrics)` is one training step (jittable; scan it).
      `metrics` holds scalars: `points_won`, `points_lost` (summed over the E games),
      `games`, `game_score` (sum of final scores of games finished this step), `loss`,
      `epsilon`.
    """
    if not isinstance(config, DQNConfig):
        raise TypeError(f"make_dqn: `config` must be a DQNConfig, got {type(config).__name__}.")
    cfg = config
    network = QNetwork(features=tuple(cfg.features), hidden=cfg.hidden)
    # The learning rate lives in the optimiser state, so runs with different rates vmap.
    optimiser = optax.inject_hyperparams(optax.adam)(learning_rate=cfg.learning_rate)
    h, w, f = env.observation_size
    e, n = cfg.num_envs, cfg.buffer_size
    if n < e:
        raise ValueError(f"make_dqn: `buffer_size` ({n}) must be >= `num_envs` ({e}).")

    def init(key: jax.Array) -> DQNState:
        if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
            key = jax.random.key_data(key)
        k_net, k_env, k_next = jax.random.split(key, 3)
        params = network.init(k_net, jnp.zeros((1, h, w, f), jnp.float32))
        env_state = jax.vmap(env.reset)(jax.random.split(k_env, e))
        buffer = Buffer(
            obs=jnp.zeros((n, h, w, f), jnp.uint8),
            action=jnp.zeros((n,), jnp.int32),
            reward=jnp.zeros((n,), jnp.float32),
            next_frame=jnp.zeros((n, h, w), jnp.uint8),
            terminal=jnp.zeros((n,), jnp.float32),
            pos=jnp.zeros((), jnp.int32),
            size=jnp.zeros((), jnp.int32),
        )
        return DQNState(params, params, optimiser.init(params), buffer, env_state, k_next,
                        jnp.zeros((), jnp.int32))

    def epsilon(step):
        frac = jnp.clip(step.astype(jnp.float32) / cfg.eps_steps, 0.0, 1.0)
        return cfg.eps_start + frac * (cfg.eps_end - cfg.eps_start)

    def loss_fn(params, target_params, batch):
        obs, action, reward, next_obs, terminal = batch
        q = network.apply(params, obs)  # [B, A]
        q_a = jnp.take_along_axis(q, action[:, None], axis=1)[:, 0]
        q_next_t = network.apply(target_params, next_obs)  # [B, A]
        if cfg.double:
            a_next = jnp.argmax(network.apply(params, next_obs), axis=1)
        else:
            a_next = jnp.argmax(q_next_t, axis=1)
        v_next = jnp.take_along_axis(q_next_t, a_next[:, None], axis=1)[:, 0]
        target = reward + cfg.gamma * (1.0 - terminal) * jax.lax.stop_gradient(v_next)
        return jnp.mean(optax.huber_loss(q_a, target))

    def update(state: DQNState) -> tuple[DQNState, dict[str, jax.Array]]:
        key, k_eps, k_rand, k_reset, k_batch = jax.random.split(state.key, 5)
        env_state, buf = state.env_state, state.buffer
        eps = epsilon(state.step)
        obs_u8 = _to_u8(env_state.obs)  # [E, H, W, F]
        greedy = jnp.argmax(network.apply(state.params, _from_u8(obs_u8)), axis=-1)
        explore = jax.random.uniform(k_eps, (e,)) < eps
        action = jnp.where(explore, jax.random.randint(k_rand, (e,), 0, NUM_ACTIONS),
                           greedy).astype(jnp.int32)
        nxt = jax.vmap(env.step)(env_state, action)
        terminal = nxt.done
        if cfg.point_terminal:
            terminal = jnp.maximum(terminal, (nxt.reward != 0).astype(jnp.float32))
        rows = (buf.pos + jnp.arange(e, dtype=jnp.int32)) % n
        buf = Buffer(
            obs=buf.obs.at[rows].set(obs_u8),
            action=buf.action.at[rows].set(action),
            reward=buf.reward.at[rows].set(nxt.reward),
            next_frame=buf.next_frame.at[rows].set(_to_u8(nxt.obs[:, :, :, -1])),
            terminal=buf.terminal.at[rows].set(terminal),
            pos=(buf.pos + e) % n,
            size=jnp.minimum(buf.size + e, n),
        )
        # Finished games restart (their final score is reported first).
        finished = nxt.done > 0.5
        score = (nxt.info["score"][:, 0] - nxt.info["score"][:, 1]).astype(jnp.float32)
        fresh = jax.vmap(env.reset)(jax.random.split(k_reset, e))
        env_next = jax.tree_util.tree_map(
            lambda a, b: jnp.where(finished.reshape((e,) + (1,) * (a.ndim - 1)), a, b),
            fresh, nxt)

        # One gradient step on a uniform batch (after the warm-up).
        idx = jax.random.randint(k_batch, (cfg.batch_size,), 0, jnp.maximum(buf.size, 1))
        b_obs = _from_u8(buf.obs[idx])
        b_next = jnp.concatenate(
            [b_obs[..., 1:], _from_u8(buf.next_frame[idx])[..., None]], axis=-1)
        batch = (b_obs, buf.action[idx], buf.reward[idx], b_next, buf.terminal[idx])
        loss, grads = jax.value_and_grad(loss_fn)(state.params, state.target_params, batch)
        learn = state.step >= cfg.learning_starts
        updates, opt_state = optimiser.update(grads, state.opt_state, state.params)
        new_params = optax.apply_updates(state.params, updates)
        pick = lambda new, old: jax.tree_util.tree_map(  # noqa: E731
            lambda a, b: jnp.where(learn, a, b), new, old)
        params = pick(new_params, state.params)
        opt_state = pick(opt_state, state.opt_state)
        step = state.step + 1
        copy = (step % cfg.target_every) == 0
        target_params = jax.tree_util.tree_map(
            lambda a, b: jnp.where(copy, a, b), params, state.target_params)
        metrics = {
            "points_won": jnp.sum(nxt.reward > 0).astype(jnp.float32),
            "points_lost": jnp.sum(nxt.reward < 0).astype(jnp.float32),
            "games": jnp.sum(finished).astype(jnp.float32),
            "game_score": jnp.sum(jnp.where(finished, score, 0.0)),
            "loss": jnp.where(learn, loss, jnp.nan),
            "epsilon": eps,
        }
        return DQNState(params, target_params, opt_state, buf, env_next, key, step), metrics

    return network, init, update


def _stop_if_diverged(caller: str, step: int, params, kept: Path | None) -> None:
    """Stops training with a `ValueError` when a Q-network parameter is NaN/inf.

    Called after every chunk and before it is checkpointed, so the newest checkpoint on disk
    is the last good one. (The loss is NaN by design before `learning_starts`, so the
    parameters, which every update writes, are what is watched.)
    """
    leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(params)]
    if all(np.isfinite(x).all() for x in leaves if np.issubdtype(x.dtype, np.floating)):
        return
    raise ValueError(
        f"{caller}: training diverged: the Q-network's parameters became non-finite by update "
        f"{step}; training stopped" + (f", last good checkpoint kept: {kept}" if kept else
                                       " (no checkpoint written)")
        + ". Lower the learning rate or check the rewards.")


def train(
    env: Pong,
    config: DQNConfig = DQNConfig(),
    *,
    key: jax.Array,
    num_updates: int,
    chunk_size: int = 1000,
    verbose: bool | None = None,
    checkpoint_dir: str | Path | None = None,
    state: DQNState | None = None,
    callback: Callable[[int, DQNState, dict], None] | None = None,
) -> tuple[DQNState, dict[str, np.ndarray]]:
    """Trains the DQN for `num_updates` updates (each E env steps + one gradient step).

    Args:
      env: the Pong environment.
      config: DQN settings.
      key: PRNG key (used only when `state` is None).
      num_updates: updates to run.
      chunk_size: updates per jitted `lax.scan` chunk.
      verbose: progress line (default: when stderr is a terminal).
      checkpoint_dir: if set, `ckpt_<step>.msgpack` (the parameters) after every chunk.
      state: resume from this state.
      callback: `callback(step, state, metrics)` after every chunk.

    Returns:
      `(state, history)` with per-update metrics `[num_updates]` (see `make_dqn`).

    Example:
      >>> env = Pong()
      >>> cfg = DQNConfig(num_envs=2, buffer_size=64, batch_size=8, learning_starts=4)
      >>> state, hist = train(env, cfg, key=jax.random.key(0), num_updates=8, chunk_size=4)
      >>> hist["points_won"].shape
      (8,)
    """
    network, init, update = make_dqn(env, config)
    if state is None:
        state = init(key)
    start = int(state.step)

    @jax.jit
    def _chunk(s, _xs):
        return jax.lax.scan(lambda c, _: update(c), s, _xs)

    def chunk_fn(s, n):
        return _chunk(s, jnp.zeros((n, 0), jnp.float32))

    kept: list[Path] = []

    def cb(step, s, metrics):
        _stop_if_diverged("dqn.train", step, s.params, kept[-1] if kept else None)
        if checkpoint_dir is not None:
            kept.append(save_dqn(Path(checkpoint_dir) / f"ckpt_{step}.msgpack", s.params, config,
                                 step=step))
        if callback is not None:
            callback(step, s, metrics)

    return jaxabs.run_chunked(chunk_fn, state, num_updates, chunk_size=chunk_size,
                              desc="dqn-pong", verbose=verbose, start_step=start, callback=cb)


def train_runs(
    env: Pong,
    config: DQNConfig = DQNConfig(),
    *,
    key: jax.Array,
    learning_rates: jax.Array,
    num_updates: int,
    chunk_size: int = 1000,
    verbose: bool | None = None,
    state: DQNState | None = None,
    start_step: int = 0,
) -> tuple[DQNState, dict[str, np.ndarray]]:
    """Trains R independent DQNs at once (`vmap` over seeds and learning rates).

    Args:
      env, config: as in `train` (`config.learning_rate` is replaced per run).
      key: PRNG key, split into R seeds.
      learning_rates: `[R]` Adam step size of each run.
      num_updates: updates per run.
      chunk_size: updates per jitted chunk.
      verbose: progress line.
      state: resume from this stacked state (then `key` and `learning_rates` are unused).
      start_step: updates already done (for the progress line).

    Returns:
      `(state, history)` with a leading `[R]` axis on every state leaf and
      `history[name]` of shape `[num_updates, R]`.
    """
    _, init, _ = make_dqn(env, config)
    if state is None:
        lrs = jnp.asarray(learning_rates, jnp.float32).reshape(-1)
        state = jax.vmap(init)(jax.random.split(key, lrs.shape[0]))
        hyper = dict(state.opt_state.hyperparams)
        hyper["learning_rate"] = lrs
        state = state._replace(opt_state=state.opt_state._replace(hyperparams=hyper))
    chunk = _runs_chunk(env, config)
    num_runs = int(state.step.shape[0])

    def chunk_fn(s, n):
        # run_chunked keeps one scalar per step and metric: one metric per run and name.
        s, m = chunk(s, jnp.zeros((n, 0), jnp.float32))
        return s, {f"{k}#{r}": v[:, r] for k, v in m.items() for r in range(num_runs)}

    state, flat = jaxabs.run_chunked(
        chunk_fn, state, num_updates, chunk_size=chunk_size, desc="dqn-pong runs",
        verbose=verbose, start_step=start_step,
        callback=lambda step, s, _m: _stop_if_diverged("dqn.train_runs", step, s.params, None))
    names = sorted({k.split("#")[0] for k in flat})
    hist = {k: np.stack([flat[f"{k}#{r}"] for r in range(num_runs)], axis=1) for k in names}
    return state, hist


@functools.lru_cache(maxsize=8)
def _runs_chunk(env: Pong, config: DQNConfig):
    """The jitted chunk of vmapped updates, cached so that resumed calls do not recompile."""
    _, _, update = make_dqn(env, config)

    @jax.jit
    def chunk(s, xs):
        return jax.lax.scan(lambda c, _: jax.vmap(update)(c), s, xs)

    return chunk


def save_dqn(path: str | Path, params: Any, config: DQNConfig, *, step: int = 0) -> Path:
    """Writes the Q-network parameters (float16 on disk, to keep checkpoints small)."""
    small = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float16), params)
    meta = {"features": ",".join(str(v) for v in config.features), "hidden": config.hidden}
    return jaxabs.save_checkpoint(path, small, step=step, meta=meta)


def load_dqn(path: str | Path, env: Pong, *, features: tuple[int, ...] = (16, 32),
             hidden: int = 128) -> tuple[QNetwork, Any, int]:
    """Reads `save_dqn`'s checkpoint: `(network, params float32, step)`.

    `features` and `hidden` give the network's architecture (as in the `DQNConfig` it was
    trained with); a checkpoint of another architecture raises `ValueError`.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"load_dqn: no checkpoint at {path}.")
    network = QNetwork(features=tuple(features), hidden=int(hidden))
    h, w, f = env.observation_size
    target = network.init(jax.random.key(0), jnp.zeros((1, h, w, f), jnp.float32))
    target16 = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float16), target)
    params, step, meta = jaxabs.restore_checkpoint(path, target16)
    saved = (meta.get("features"), meta.get("hidden"))
    if saved != (",".join(str(v) for v in features), int(hidden)):
        raise ValueError(f"load_dqn: {path} holds a network with features/hidden {saved}, "
                         f"not {features}/{hidden}.")
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), params)
    return network, params, step


def learning_curve(history: dict[str, np.ndarray], *, num_envs: int, window: int = 1000
                   ) -> dict[str, list[float]]:
    """Training score per window of updates: `21 (won - lost) / (won + lost)` points.

    Args:
      history: `train`'s history (`[U]` arrays) or one run of `train_runs`'s (`[U, R]`
        arrays sliced to `[U]`).
      num_envs: environments per update (to count environment steps).
      window: updates per point of the curve.

    Returns:
      `{"updates": [...], "env_steps": [...], "score21": [...]}` (the score a game to 21
      would have at the window's rate of won points).
    """
    won = np.asarray(history["points_won"], np.float64)
    lost = np.asarray(history["points_lost"], np.float64)
    if won.ndim != 1:
        raise ValueError(f"learning_curve: expected [U] histories, got shape {won.shape}.")
    n = won.shape[0] // window
    w = won[: n * window].reshape(n, window).sum(1)
    lo = lost[: n * window].reshape(n, window).sum(1)
    upd = (np.arange(n) + 1) * window
    return {"updates": upd.tolist(), "env_steps": (upd * num_envs).tolist(),
            "score21": (21.0 * (w - lo) / np.maximum(w + lo, 1.0)).tolist()}
