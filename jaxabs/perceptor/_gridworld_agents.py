"""Grid-world perceptor agents: goal-aware programs, stacked perceptors, evaluation, generation.

Letters: B batch, N episodes, T time steps, H, W image, P head outputs, Z latent size.

- `ProgramEnv(env, program)`: absorbs a task program into the environment (the
  thesis's Fig. 22 view of Thm 4.1): its `step(state, symbols)` runs
  `program(symbols ++ info["goal"])` and steps the wrapped env with the action.
  This is how the go-to-pose A* program "knows the goal" while the perceptor
  only emits `[x, y, heading]`; with it the generic `pc.train` trains the
  grid-world perceptor (the program argument being the identity).
- `StackedPerceptorNet`: the pose perceptor (pre-trained on go to pose) and a
  new wood perceptor side by side, one joint categorical latent
  `[x, y, heading, x_w, y_w]` shared by the A* program and a joint decoder
  (Fig. 32); the baseline is the wood perceptor's.
- `train_stacked`: perceptor gradients (eq. 44) for the stacked perceptors with
  `optax.multi_transform`: a much lower learning rate for the pre-trained pose
  perceptor than for the new one (sec. 4.5.3.2).
- `evaluate`: greedy rollouts, mean return, and confusion matrices of
  perceived vs true symbols (Fig. 30, 37).
- `generate`: decoder images from symbolic specifications (Fig. 31, 34).
- `refine_decoder`: after training, fits the decoder alone to observations coded
  by the perceptor's own most likely symbols (the codes `generate` feeds it),
  leaving perception, baseline and optimiser state untouched.

References: thesis sec. 4.5.2-4.5.4, Fig. 22, 28, 30-34, 37.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.envs.base import Env, State

from jaxabs import _validate as _v
from jaxabs.perceptor._checks import check_env
from jaxabs.perceptor._networks import PerceptorNet
from jaxabs.perceptor._symbols import CategoricalSymbols
from jaxabs.perceptor._train import (
    PerceptorState,
    TrainConfig,
    _check_key,
    _key_data,
    make_iteration,
    rollout,
    run_iterations,
)

__all__ = ["ProgramEnv", "StackedConfig", "StackedPerceptorNet", "confusion_matrices",
           "evaluate", "generate", "init_stacked", "make_stacked_iteration", "stacked_optimizer",
           "refine_decoder", "train_stacked"]

POSE_SIZES = (5, 5, 4)
WOOD_SIZES = (5, 5)


class ProgramEnv(Env):
    """`env` with the task program absorbed: actions are perceived symbols.

    Args:
        env: a `GridWorld` (anything with `info["goal"]` and int actions).
        program: `rho(rows [B, S + G]) -> actions [B]` on perceived symbols followed by
            the goal the program knows (`info["goal"]`, G = 3 for go to pose, 0 for
            collect wood): `pc.programs.astar(task)` (host) or `astar_jax(task)`.

    Under `vmap` over episodes a host program is still called once per step for the
    whole batch (`pure_callback` with `vmap_method="expand_dims"`).

    Example:
        >>> from jaxabs.perceptor.envs._gridworld import GridWorld
        >>> from jaxabs.perceptor.programs._astar import astar_jax
        >>> env = ProgramEnv(GridWorld(), astar_jax())
        >>> s = env.reset(jax.random.key(0))
        >>> env.step(s, s.info["symbols"]).reward.shape  # perceive perfectly, act by A*
        ()
    """

    def __init__(self, env, program: Callable[[jax.Array], jax.Array]):
        if not callable(program):
            raise TypeError(f"ProgramEnv: `program` must be callable, got "
                            f"{type(program).__name__}.")
        self.env = env
        self.program = program

    def reset(self, rng: jax.Array) -> State:
        return self.env.reset(rng)

    def step(self, state: State, action: jax.Array) -> State:
        """`action` are the perceived symbols `[S]` (int); the program picks the env action."""
        symbols = jnp.asarray(action).astype(jnp.int32).reshape((-1,))
        row = jnp.concatenate([symbols, state.info["goal"].astype(jnp.int32)])
        env_action = self.program(row[None, :])[0]
        return self.env.step(state, env_action)

    @property
    def observation_size(self):
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return len(self.env.symbol_sizes)

    @property
    def backend(self) -> str:
        return self.env.backend

    def __getattr__(self, name: str) -> Any:
        if name == "env":  # not yet set (e.g. during unpickling): avoid recursion
            raise AttributeError(name)
        return getattr(self.env, name)


class StackedPerceptorNet(nn.Module):
    """Pose perceptor + wood perceptor with one joint latent space and a joint decoder.

    `__call__(obs [B, H, W, 3]) -> (head [B, 24], baseline [B])`, the head being the
    pose logits (14, `[x, y, heading]`) followed by the wood logits (10, `[x_w, y_w]`);
    `decode(z [B, 24]) -> logits [B, H, W, 3]` reconstructs the image from the joint
    (relaxed one-hot) latent. Parameters: `{"pose": ..., "wood": ...}`, the pose part
    with the same names as a `PerceptorNet` (so pre-trained weights load into it).

    Attributes:
        obs_shape: `(H, W, 3)`.
        conv_features, hidden: both perceptors' sizes (as `PerceptorNet`).
    """

    obs_shape: tuple[int, ...]
    conv_features: tuple[int, ...] = (16, 32, 32)
    hidden: int = 256

    def setup(self):
        self.pose = PerceptorNet(obs_shape=self.obs_shape, num_outputs=sum(POSE_SIZES),
                                 conv_features=self.conv_features, hidden=self.hidden)
        self.wood = PerceptorNet(obs_shape=self.obs_shape, num_outputs=sum(WOOD_SIZES),
                                 conv_features=self.conv_features, hidden=self.hidden,
                                 decoder=True,
                                 latent_size=sum(POSE_SIZES) + sum(WOOD_SIZES))

    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        pose_head, _ = self.pose(obs)
        wood_head, value = self.wood(obs)
        return jnp.concatenate([pose_head, wood_head], -1), value

    def decode(self, z: jax.Array) -> jax.Array:
        return self.wood.decode(z)


@dataclasses.dataclass(frozen=True)
class StackedConfig:
    """Settings of stacked-perceptor training on top of a `TrainConfig`.

    Attributes:
        train: the shared settings (`learning_rate` is the new wood perceptor's).
        pretrained_learning_rate: the pre-trained pose perceptor's (much lower) step size.
    """

    train: TrainConfig = TrainConfig(autoencode=True)
    pretrained_learning_rate: float = 1e-5

    def __post_init__(self):
        if not isinstance(self.train, TrainConfig):
            raise TypeError("StackedConfig: `train` must be a TrainConfig.")
        _v.check_float("StackedConfig", "pretrained_learning_rate", self.pretrained_learning_rate)
        if not self.pretrained_learning_rate >= 0:
            raise ValueError(f"StackedConfig: `pretrained_learning_rate` must be >= 0, got "
                             f"{self.pretrained_learning_rate}.")


def _labels(params) -> Any:
    """`"pretrained"` for every pose-perceptor leaf, `"new"` for the rest."""
    inner = params["params"]
    return {"params": {k: jax.tree_util.tree_map(
        lambda _, k=k: "pretrained" if k == "pose" else "new", v) for k, v in inner.items()}}


def stacked_optimizer(config: StackedConfig) -> optax.GradientTransformation:
    """Adam with two learning rates (`optax.multi_transform`), after global-norm clipping."""
    tx = optax.multi_transform({"pretrained": optax.adam(config.pretrained_learning_rate),
                                "new": optax.adam(config.train.learning_rate)}, _labels)
    clip = config.train.max_grad_norm
    return optax.chain(optax.clip_by_global_norm(clip), tx) if clip > 0 else tx


def init_stacked(env, *, key: jax.Array, config: StackedConfig = StackedConfig(),
                 pose_params: Any | None = None) -> PerceptorState:
    """Initialises stacked perceptors, loading a pre-trained pose perceptor.

    Args:
        env: the collect-wood env (observations `[H, W, 3]`).
        key: PRNG key.
        config: settings.
        pose_params: params of a `PerceptorNet` trained on go to pose (e.g.
            `state.params` from `pc.train`); its trunk, symbol and baseline weights are
            loaded into the pose perceptor (its decoder, if any, is dropped). None keeps
            the random initialisation.

    Returns:
        A `PerceptorState` (network `StackedPerceptorNet`, symbols `(5, 5, 4, 5, 5)`).
    """
    obs_shape = tuple(int(d) for d in env.observation_size)
    cfg = config.train
    net = StackedPerceptorNet(obs_shape=obs_shape, conv_features=cfg.conv_features,
                              hidden=cfg.hidden)
    k_init, k_next = jax.random.split(key)
    params = jax.jit(net.init)(k_init, jnp.zeros((1, *obs_shape), jnp.float32))
    if pose_params is not None:
        src = pose_params["params"]
        dst = params["params"]["pose"]
        missing = set(dst) - set(src)
        if missing:
            raise ValueError(f"init_stacked: `pose_params` lacks {sorted(missing)}.")
        loaded = {k: src[k] for k in dst}
        shapes_ok = jax.tree_util.tree_map(lambda a, b: a.shape == b.shape, loaded, dict(dst))
        if not all(jax.tree_util.tree_leaves(shapes_ok)):
            raise ValueError("init_stacked: `pose_params` shapes differ from the pose perceptor "
                             "(same conv_features/hidden and observation shape needed).")
        params = {"params": {**params["params"], "pose": loaded}}
    opt_state = jax.jit(stacked_optimizer(config).init)(params)
    return PerceptorState(params=params, opt_state=opt_state, step=jnp.zeros((), jnp.int32),
                          key=_key_data(k_next), network=net,
                          symbols=CategoricalSymbols(POSE_SIZES + WOOD_SIZES))


def make_stacked_iteration(env, program: Callable, config: StackedConfig,
                           network: nn.Module) -> Callable:
    """One update of the stacked perceptors (eq. 44 with the two-rate optimiser), jittable.

    `program(symbols [N, 5]) -> symbols-or-actions` as in `pc.train` (the identity for a
    `ProgramEnv`). Returns `iteration(state) -> (state, metrics)`.
    """
    return make_iteration(env, program, CategoricalSymbols(POSE_SIZES + WOOD_SIZES),
                          config.train, network, tx=stacked_optimizer(config))


def train_stacked(env, program: Callable | None = None, *, key: jax.Array,
                  config: StackedConfig = StackedConfig(), pose_params: Any | None = None,
                  callback: Callable[[int, PerceptorState, dict], None] | None = None,
                  ) -> tuple[PerceptorState, dict[str, np.ndarray]]:
    """Trains stacked pose + wood perceptors on collect wood (sec. 4.5.3.2).

    Args:
        env: a `ProgramEnv(GridWorld("collect_wood"), astar(...))` (or any env taking
            the joint symbols as actions when `program` is None).
        program: applied to the sampled symbols before `env.step` (default identity).
        key: PRNG key.
        config: `StackedConfig`.
        pose_params: the pre-trained pose perceptor's params (see `init_stacked`).
        callback: called after every chunk as `callback(step, state, metrics)`.

    Checkpoints and resumption follow `config.train.checkpoint_dir` / `checkpoint_every`
    as in `pc.train` (a resumed run keeps the checkpoint's parameters, not `pose_params`).

    Returns:
        `(state, history)` like `pc.train`: `history["mean_return"]` etc. per iteration,
        `env_steps`, `wall_s` and `compile_s`.
    """
    program = program if program is not None else (lambda s: jax.lax.stop_gradient(s))
    if not isinstance(config, StackedConfig):
        raise TypeError(f"train_stacked: `config` must be a StackedConfig, got "
                        f"{type(config).__name__}.")
    if not callable(program):
        _v.fail("train_stacked", "program", "callable or None", program, exc=TypeError)
    _check_key(key, "train_stacked")
    check_env(env, where="train_stacked")
    state = init_stacked(env, key=key, config=config, pose_params=pose_params)
    iteration = make_stacked_iteration(env, program, config, state.network)
    return run_iterations(iteration, state, config.train, desc="stacked perceptors",
                          caller="train_stacked", callback=callback)


def confusion_matrices(true: np.ndarray, pred: np.ndarray, sizes: tuple[int, ...],
                       mask: np.ndarray | None = None) -> list[np.ndarray]:
    """Counts `C[i][t, p]` of true value t perceived as p, for each symbol i.

    Args:
        true, pred: int `[M, S]` true and perceived symbols.
        sizes: categories of each of the S symbols.
        mask: optional `[M]` weights (1 for valid steps).

    Returns:
        S int64 matrices `[sizes[i], sizes[i]]` (rows: true values, columns: perceived).
    """
    true, pred = np.asarray(true), np.asarray(pred)
    if true.shape != pred.shape or true.ndim != 2 or true.shape[1] != len(sizes):
        raise ValueError(f"confusion_matrices: `true`/`pred` must both be [M, {len(sizes)}], "
                         f"got {true.shape} and {pred.shape}.")
    w = np.ones(len(true)) if mask is None else np.asarray(mask, np.float64).reshape(-1)
    out = []
    for i, n in enumerate(sizes):
        c = np.zeros((n, n), np.float64)
        np.add.at(c, (np.clip(true[:, i], 0, n - 1), np.clip(pred[:, i], 0, n - 1)), w)
        out.append(np.rint(c).astype(np.int64))
    return out


def evaluate(env, program: Callable | None, state: PerceptorState, *, key: jax.Array,
             num_episodes: int, episode_length: int, chunk: int = 250) -> dict[str, Any]:
    """Greedy (most likely symbols) rollouts: mean return and confusion matrices.

    Args:
        env, program: as for training (`program` None: the identity).
        state: a trained `PerceptorState` (categorical symbols).
        key: PRNG key.
        num_episodes, episode_length: evaluation size (rolled out in `chunk`-episode
            batches with one compiled function).
        chunk: episodes per batch.

    Returns:
        dict with `mean_return` (float), `returns [num_episodes]`, `confusion` (list of
        matrices, rows true, columns perceived), `accuracy` (per symbol, over valid
        steps) and `steps` (valid steps counted).
    """
    program = program if program is not None else (lambda s: jax.lax.stop_gradient(s))
    run = jax.jit(lambda p, k: rollout(env, program, state.network, state.symbols, p, k,
                                       num_episodes=chunk, episode_length=episode_length,
                                       greedy=True))
    returns, trues, preds, masks = [], [], [], []
    n_chunks = -(-num_episodes // chunk)
    for i, k in enumerate(jax.random.split(key, n_chunks)):
        traj = run(state.params, k)
        take = min(chunk, num_episodes - i * chunk)
        returns.append(np.asarray(traj.reward.sum(0))[:take])
        trues.append(np.asarray(traj.true_symbols)[:, :take].reshape(-1, traj.symbols.shape[-1]))
        preds.append(np.asarray(traj.symbols)[:, :take].reshape(-1, traj.symbols.shape[-1]))
        masks.append(np.asarray(traj.mask)[:, :take].reshape(-1))
    true, pred, mask = np.concatenate(trues), np.concatenate(preds), np.concatenate(masks)
    sizes = state.symbols.sizes
    conf = confusion_matrices(true, pred, sizes, mask)
    acc = [float(np.trace(c) / max(c.sum(), 1)) for c in conf]
    rets = np.concatenate(returns)
    return {"mean_return": float(rets.mean()), "returns": rets, "confusion": conf,
            "accuracy": acc, "steps": int(mask.sum())}


def generate(state: PerceptorState, symbols: jax.Array) -> jax.Array:
    """Decoder images `omega_v(s | sigma)` of symbolic specifications (Fig. 31, 34).

    Args:
        state: an autoencoding perceptor's `PerceptorState` (categorical symbols).
        symbols: int `[B, S]` specifications (e.g. `[x, y, heading]` rows).

    Returns:
        `[B, H, W, C]` float32 images (per-pixel Bernoulli means, in `[0, 1]`).
    """
    sym = jnp.asarray(symbols).astype(jnp.int32)
    sizes = state.symbols.sizes
    if sym.ndim != 2 or sym.shape[1] != len(sizes):
        raise ValueError(f"generate: `symbols` must be [B, {len(sizes)}], got {sym.shape}.")
    z = jnp.concatenate([jax.nn.one_hot(sym[:, i], n) for i, n in enumerate(sizes)], -1)
    return jax.nn.sigmoid(state.network.apply(state.params, z, method="decode"))


def _is_decoder_leaf(path) -> bool:
    return any(str(getattr(p, "key", "")).startswith(("dec_", "deconv")) for p in path)


def _decoder_labels(params) -> Any:
    return jax.tree_util.tree_map_with_path(
        lambda p, _: "decoder" if _is_decoder_leaf(p) else "frozen", params)


@functools.partial(jax.jit, static_argnames=("network", "symbols", "steps", "batch_size",
                                             "learning_rate"))
def _fit_decoder(params, obs, key, *, network, symbols, steps, batch_size, learning_rate):
    """`steps` Adam steps on the decoder leaves only, in one `lax.scan` (one compile per
    network, data shape and settings). Minibatches are coded by the frozen perceptor:
    the relaxed symbol at zero noise."""
    tx = optax.multi_transform({"decoder": optax.adam(learning_rate),
                                "frozen": optax.set_to_zero()}, _decoder_labels(params))
    frozen = params

    def step(carry, k):
        params, opt = carry
        x = obs[jax.random.randint(k, (batch_size,), 0, obs.shape[0])]
        head, _ = network.apply(frozen, x)
        z = symbols.relaxed(head, jnp.zeros((batch_size, symbols.noise_size), head.dtype))

        def loss(p):
            logits = network.apply(p, z, method="decode")
            return optax.sigmoid_binary_cross_entropy(logits, x).mean()

        value, grads = jax.value_and_grad(loss)(params)
        updates, opt = tx.update(grads, opt, params)
        return (optax.apply_updates(params, updates), opt), value

    (params, _), losses = jax.lax.scan(step, (params, tx.init(params)),
                                       jax.random.split(key, steps))
    return params, losses


def refine_decoder(state: PerceptorState, obs: jax.Array, *, key: jax.Array, steps: int = 1000,
                   batch_size: int = 256, learning_rate: float = 3e-3,
                   ) -> tuple[PerceptorState, np.ndarray]:
    """Fits the decoder alone to `obs` coded by the perceptor's most likely symbols.

    During training (eq. 44-45) the decoder reconstructs each image from *sampled*
    symbols, which the entropy bonus keeps from always being the perceived ones, so
    its images of a given specification blur towards its neighbours'. This step
    trains only the decoder omega_v, by minibatch Adam on the same per-pixel
    Bernoulli loss, on `(code(psi(obs)), obs)` pairs, where the code is the
    relaxed symbol at zero noise: the one-hot of the most likely categories (what
    `generate` decodes) or the Gaussian mean. No true symbols are used. Encoder,
    symbol head, baseline, optimiser state and step are returned unchanged.

    Args:
        state: an autoencoding perceptor's `PerceptorState` (`pc.train` with
            `autoencode=True`, or `train_stacked`).
        obs: `[D, *O]` observations in `[0, 1]` (e.g. `rollout(...).obs` at valid steps).
        key: PRNG key (minibatch draws).
        steps, batch_size, learning_rate: the Adam fit; all steps run in one `lax.scan`.

    Returns:
        `(state, losses [steps])`: the state with refitted decoder parameters and the
        minibatch loss of each step.
    """
    obs = jnp.asarray(obs, jnp.float32)
    network = state.network
    shape = tuple(int(d) for d in getattr(network, "obs_shape", obs.shape[1:]))
    if obs.ndim != len(shape) + 1 or tuple(obs.shape[1:]) != shape or obs.shape[0] < 1:
        raise ValueError(f"refine_decoder: `obs` must be [D, {', '.join(map(str, shape))}] "
                         f"with D >= 1, got {obs.shape}.")
    lo, hi = float(jnp.min(obs)), float(jnp.max(obs))
    if lo < 0.0 or hi > 1.0:
        raise ValueError(f"refine_decoder: `obs` must lie in [0, 1] (Bernoulli targets), got "
                         f"values in [{lo:.3g}, {hi:.3g}].")
    for name, v in (("steps", steps), ("batch_size", batch_size)):
        if not isinstance(v, int | np.integer) or v < 1:
            raise ValueError(f"refine_decoder: `{name}` must be a positive int, got {v!r}.")
    if not learning_rate > 0:
        raise ValueError(f"refine_decoder: `learning_rate` must be > 0, got {learning_rate}.")
    if "decoder" not in jax.tree_util.tree_leaves(_decoder_labels(state.params)):
        raise ValueError("refine_decoder: `state` has no decoder (train it with "
                         "TrainConfig(autoencode=True)).")
    params, losses = _fit_decoder(state.params, obs, key, network=network,
                                  symbols=state.symbols, steps=int(steps),
                                  batch_size=int(batch_size), learning_rate=float(learning_rate))
    return state.replace(params=params), np.asarray(losses)
