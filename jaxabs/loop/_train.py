"""Pieces (b) and (c.3): a perceptor trained through a (differentiable) program.

`train_perceptor` continues from a given `pc.PerceptorState` and minimises, per iteration,

    reward_coef * L_pg(rollout through the program)  +  agreement_coef * L_agree

where `L_pg` is `pc.make_loss` of one rollout of the decomposed policy (perceptor gradients,
thesis eq. 39-41, with `pc.TrainConfig`'s rule) and `L_agree` is the expert-action error of
the program run on the perceived symbols of a batch of demonstration observations,
`mean ||rho(mode psi(o)) - a||^2 / var(a)`. The program is a pure JAX function (`pm.to_jax`),
so `L_agree`'s gradient flows through it into the perceptor; `L_pg` never differentiates the
program (Thm 4.1). `pretrain` is the autoencoder start: a beta-VAE (`pc.train_beta_vae`) on
the demonstration observations whose encoder becomes the perceptor.

Letters: B batch, N demonstration steps, O observation shape, d symbols.

References: thesis sec. 4.4 (Alg. 3), eq. 44-45 and 52 (autoencoding), sec. 6.2.2.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxabs import _validate as _v
from jaxabs import perceptor as pc
from jaxabs.loop._demos import check_demonstrations, flatten

__all__ = ["PerceptorConfig", "pretrain", "train_perceptor", "perceive_all", "evaluate"]


@dataclasses.dataclass(frozen=True)
class PerceptorConfig:
    """How the loop trains its perceptor.

    Attributes:
      train: the `pc.TrainConfig` of the perceptor-gradient part (its `iterations` are per
        call of `train_perceptor`, i.e. per round; its rule, sizes and network widths are
        used as given).
      reward_coef: weight of the perceptor-gradient loss (0: no rollouts, agreement only).
      agreement_coef: weight of the expert-action agreement through the program (0: reward
        only, as `pc.train`).
      agreement_batch: demonstration steps per iteration in the agreement loss.
      agreement_steps: agreement-only updates (no rollouts: cheap) before the
        `train.iterations` updates of the weighted sum, per call (round).
      pretrain_steps: beta-VAE steps of the autoencoder start (0: a fresh perceptor).
      pretrain_beta: the VAE's KL weight (eq. 52).
    """

    train: pc.TrainConfig = pc.TrainConfig(iterations=100)
    reward_coef: float = 1.0
    agreement_coef: float = 1.0
    agreement_batch: int = 256
    agreement_steps: int = 0
    pretrain_steps: int = 1000
    pretrain_beta: float = 0.1

    def __post_init__(self):
        w = "loop.PerceptorConfig"
        if not isinstance(self.train, pc.TrainConfig):
            _v.fail(w, "train", "a pc.TrainConfig", self.train, exc=TypeError)
        for name in ("reward_coef", "agreement_coef", "pretrain_beta"):
            object.__setattr__(self, name, _v.check_float(w, name, getattr(self, name), min=0.0))
        if self.reward_coef == 0 and self.agreement_coef == 0:
            _v.fail(w, "reward_coef", "> 0 where agreement_coef is 0 (nothing to train on)",
                    self.reward_coef)
        object.__setattr__(self, "agreement_batch",
                           _v.check_int(w, "agreement_batch", self.agreement_batch, min=1))
        object.__setattr__(self, "agreement_steps",
                           _v.check_int(w, "agreement_steps", self.agreement_steps, min=0))
        object.__setattr__(self, "pretrain_steps",
                           _v.check_int(w, "pretrain_steps", self.pretrain_steps, min=0))


def _obs_shape(env) -> tuple[int, ...]:
    shape = env.observation_size
    return (int(shape),) if isinstance(shape, int) else tuple(int(s) for s in shape)


def _network(env, symbols, cfg: pc.TrainConfig) -> pc.PerceptorNet:
    """The perceptor's network, always with a decoder (so VAE parameters fit it)."""
    return pc.PerceptorNet(obs_shape=_obs_shape(env), num_outputs=symbols.num_outputs,
                           conv_features=cfg.conv_features, hidden=cfg.hidden, decoder=True,
                           latent_size=symbols.latent_size)


def pretrain(env, demonstrations, *, symbols, key: jax.Array,
             config: PerceptorConfig = PerceptorConfig()) -> pc.PerceptorState:
    """The autoencoder start: a perceptor whose encoder is a beta-VAE fitted to the
    demonstrations' observations (`config.pretrain_steps` steps; 0: a fresh perceptor).

    Returns:
      A `pc.PerceptorState` at step 0 (Gaussian symbols; the VAE's posterior mean is the
      perceived symbols).
    """
    w = "loop.pretrain"
    if not isinstance(symbols, pc.GaussianSymbols):
        _v.fail(w, "symbols", "a pc.GaussianSymbols (the autoencoder's latent)", symbols,
                exc=TypeError)
    _v.check_key(w, "key", key)
    if not isinstance(config, PerceptorConfig):
        _v.fail(w, "config", "a loop.PerceptorConfig", config, exc=TypeError)
    demos = check_demonstrations(w, demonstrations)
    k_init, k_vae = jax.random.split(key)
    net = _network(env, symbols, config.train)
    state = pc.init(env, symbols, key=k_init, config=config.train, network=net)
    if config.pretrain_steps == 0:
        return state
    obs = flatten({"observations": demos["observations"], "mask": demos["mask"]})
    vae = pc.train_beta_vae(obs["observations"], key=k_vae, config=pc.VAEConfig(
        latent_dim=symbols.dim, beta=config.pretrain_beta, steps=config.pretrain_steps,
        conv_features=config.train.conv_features, hidden=config.train.hidden))
    if jax.tree_util.tree_structure(vae.params) != jax.tree_util.tree_structure(state.params):
        raise ValueError("loop.pretrain: the VAE's network does not match the perceptor's "
                         "(symbols.num_outputs must be 2 * symbols.dim).")
    return state.replace(params=vae.params)


def _optimizer(cfg: pc.TrainConfig) -> optax.GradientTransformation:
    lr = cfg.learning_rate
    if cfg.lr_end_fraction < 1.0:
        lr = optax.linear_schedule(lr, lr * cfg.lr_end_fraction, max(cfg.iterations, 1))
    clip = [optax.clip_by_global_norm(cfg.max_grad_norm)] if cfg.max_grad_norm > 0 else []
    return optax.chain(*clip, optax.adam(lr))


def _encode(state: pc.PerceptorState) -> Callable:
    return lambda params, obs: state.symbols.mode(state.network.apply(params, obs)[0])


def perceive_all(state: pc.PerceptorState, observations, *, batch_size: int = 512) -> np.ndarray:
    """`pc.perceive` over `observations [..., *O]` in batches (numpy `[..., d]`)."""
    obs = np.asarray(observations)
    lead = obs.shape[:obs.ndim - len(state.network.obs_shape)]
    flat = obs.reshape((-1, *state.network.obs_shape))
    enc = jax.jit(_encode(state))
    out = [np.asarray(enc(state.params, jnp.asarray(flat[i:i + batch_size], jnp.float32)))
           for i in range(0, len(flat), batch_size)]
    return np.concatenate(out).reshape((*lead, -1))


def train_perceptor(env, program: Callable, demonstrations, *, state: pc.PerceptorState,
                    key: jax.Array, config: PerceptorConfig = PerceptorConfig(),
                    ) -> tuple[pc.PerceptorState, dict[str, np.ndarray]]:
    """Trains `state`'s perceptor through `program` on reward and/or agreement with the expert.

    Args:
      env: Brax-protocol env (the program's actions are its actions).
      program: a pure JAX `rho(symbols [B, d]) -> actions [B, ...]` (e.g. `pm.to_jax(...)`);
        the agreement loss differentiates it.
      demonstrations: the dict (`observations`, `actions`, optional `mask`).
      state: the perceptor to continue from (`loop.pretrain` or an earlier round).
      key: PRNG key.
      config: `loop.PerceptorConfig`.

    Returns:
      `(state, history)`: `agreement_curve` per agreement-only update; per iteration of the
      weighted sum `mean_return` (of the sampled rollout; 0 without reward), `agreement`
      (the relative action error), `env_steps` (cumulative) and `wall_s`; the scalar
      `compile_s`.
    """
    w = "loop.train_perceptor"
    if not callable(program):
        _v.fail(w, "program", "a callable symbols [B, d] -> actions", program, exc=TypeError)
    if not isinstance(state, pc.PerceptorState):
        _v.fail(w, "state", "a pc.PerceptorState (loop.pretrain(...))", state, exc=TypeError)
    if not isinstance(config, PerceptorConfig):
        _v.fail(w, "config", "a loop.PerceptorConfig", config, exc=TypeError)
    _v.check_key(w, "key", key)
    demos = check_demonstrations(w, demonstrations)
    flat = flatten({k: demos[k] for k in ("observations", "actions", "mask")})
    obs = jnp.asarray(flat["observations"], jnp.float32)
    act = jnp.asarray(flat["actions"], jnp.float32)
    act_var = jnp.maximum(jnp.var(act.reshape(len(act), -1), 0).sum(), 1e-8)
    cfg, net, sym = config.train, state.network, state.symbols
    pg_loss = pc.make_loss(net, sym, cfg)
    encode = _encode(state)

    def loss(params, k, obs, act, reward: bool):
        k_roll, k_batch = jax.random.split(k)
        total, metrics = jnp.zeros(()), {}
        if reward:
            traj = pc.rollout(env, program, net, sym, params, k_roll,
                              num_episodes=cfg.num_episodes, episode_length=cfg.episode_length)
            lr_, _ = pg_loss(params, traj)
            total = total + config.reward_coef * lr_
            metrics["mean_return"] = traj.reward.sum(0).mean()
            metrics["steps"] = traj.mask.sum()
        idx = jax.random.randint(k_batch, (config.agreement_batch,), 0, obs.shape[0])
        pred = program(encode(params, obs[idx])).reshape(act[idx].shape)
        err = jnp.sum(((pred - act[idx]) ** 2).reshape(len(idx), -1), -1).mean() / act_var
        metrics["agreement"] = err
        if config.agreement_coef > 0:
            total = total + config.agreement_coef * err
        return total, metrics

    def make_step(reward: bool, tx):
        def step(params, opt_state, k, obs, act):
            (_, metrics), g = jax.value_and_grad(loss, has_aux=True)(params, k, obs, act, reward)
            updates, opt_state = tx.update(g, opt_state, params)
            return optax.apply_updates(params, updates), opt_state, metrics
        return jax.jit(step)

    params = state.params
    k_sup, k_mix = jax.random.split(key)
    t0 = time.perf_counter()
    phases = []  # (name, compiled step, optimiser state, keys)
    for name, n, reward in (("agreement", config.agreement_steps, False),
                            ("mixed", cfg.iterations, config.reward_coef > 0)):
        if n == 0 or (not reward and config.agreement_coef == 0):
            continue
        tx_n = _optimizer(dataclasses.replace(cfg, iterations=n))
        opt = tx_n.init(params)
        keys = jax.random.split(k_sup if name == "agreement" else k_mix, n)
        step = make_step(reward, tx_n).lower(params, opt, keys[0], obs, act).compile()
        phases.append((name, step, opt, keys))
    compile_s = time.perf_counter() - t0
    hist: dict = {"agreement_curve": [], "mean_return": [], "agreement": [], "steps": []}
    walls, t1 = [], time.perf_counter()
    for name, step, opt, keys in phases:
        for k in keys:
            params, opt, m = step(params, opt, k, obs, act)
            if name == "agreement":
                hist["agreement_curve"].append(m["agreement"])
                continue
            hist["agreement"].append(m["agreement"])
            hist["mean_return"].append(m.get("mean_return", jnp.zeros(())))
            hist["steps"].append(m.get("steps", jnp.zeros(())))
            walls.append(time.perf_counter() - t1)
    hist = {k: np.asarray([float(x) for x in v], np.float64) for k, v in hist.items()}
    hist["env_steps"] = np.cumsum(hist.pop("steps"))
    hist["wall_s"] = np.asarray(walls)
    hist["compile_s"] = np.asarray(compile_s)
    done = config.agreement_steps * (config.agreement_coef > 0) + cfg.iterations
    new = state.replace(params=params, step=state.step + done)
    return new, hist


def evaluate(env, program: Callable, state: pc.PerceptorState, *, key: jax.Array,
             num_episodes: int = 100, episode_length: int = 200, params=None) -> np.ndarray:
    """Greedy returns `[num_episodes]` of `program o mode(perceptor)` (numpy).

    `params`: other parameters of the same network (default `state.params`).
    """
    w = "loop.evaluate"
    _v.check_key(w, "key", key)
    n = _v.check_int(w, "num_episodes", num_episodes, min=1)
    t = _v.check_int(w, "episode_length", episode_length, min=1)
    roll = evaluator(env, program, state.network, state.symbols, n, t)
    return np.asarray(roll(state.params if params is None else params, key))


def evaluator(env, program, network, symbols, n, t) -> Callable:
    """`roll(params, key) -> returns [n]`, jitted (one compile for several evaluations)."""
    return jax.jit(lambda p, k: pc.rollout(env, program, network, symbols, p, k, num_episodes=n,
                                           episode_length=t, greedy=True).reward.sum(0))
