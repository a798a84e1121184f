"""PPO from pixels (PureJaxRL-style, one jitted iteration): the perceptor's strongest baseline,
and PPO's update rule applied to a perceptor through a program.

Letters: T time steps, N episodes, O observation shape, S symbol shape.

The policy is the perceptor's own network (`PerceptorNet`, the Fig. 24 CNN with
its baseline head as the value function) with a categorical action head, so PPO
and perceptor gradients differ only in the learning rule and the program. Each
iteration rolls out N fresh episodes of T steps (the same `rollout` as
perceptor gradients), computes GAE advantages, then runs `epochs` passes of
`minibatches` clipped-surrogate updates over the valid (not-yet-done) steps.

With a `program` and `symbols`, the same update trains a perceptor: Thm 4.1 shows
that the policy gradient of `rho o psi_theta` only involves `log psi_theta(sigma | s)`,
so the program can be folded into the environment and PPO's clipped surrogate is
taken on the likelihood ratio of the sampled *symbols* (the program stays a black
box). This isolates what the program's structure buys from what the optimiser does.

References: Schulman et al. 2017 (PPO); Lu et al. 2022 (PureJaxRL).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxabs import _validate as _v
from jaxabs.perceptor._checks import check_env, check_program
from jaxabs.perceptor._symbols import CategoricalSymbols, GaussianSymbols
from jaxabs.perceptor._train import (
    PerceptorState,
    TrainConfig,
    _check_key,
    _key_data,
    _wrap,
    default_network,
    gae_advantages,
    rollout,
    run_iterations,
)
from jaxabs.perceptor._train import init as _init
from jaxabs.perceptor.programs._identity import identity

__all__ = ["PPOConfig", "train_ppo"]


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Static PPO settings (PureJaxRL's defaults for discrete control where sensible).

    `checkpoint_dir` / `checkpoint_every` resume and checkpoint as in `pc.TrainConfig`.
    """

    iterations: int = 500
    num_episodes: int = 16
    episode_length: int = 200
    learning_rate: float = 2.5e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    epochs: int = 4
    minibatches: int = 4
    vf_coef: float = 0.5
    ent_coef: float = 0.01
    max_grad_norm: float = 0.5
    num_actions: int = 2
    conv_features: tuple[int, ...] = (16, 32, 32)
    hidden: int = 256
    chunk_size: int = 10
    checkpoint_dir: str | None = None
    checkpoint_every: int = 0
    verbose: bool | None = None

    def __post_init__(self):
        for name in ("iterations", "num_episodes", "episode_length", "epochs", "minibatches",
                     "chunk_size"):
            object.__setattr__(self, name, _v.check_int(
                "PPOConfig", name, getattr(self, name), min=0 if name == "iterations" else 1))
        for name in ("num_actions", "hidden"):
            object.__setattr__(self, name, _v.check_int("PPOConfig", name, getattr(self, name),
                                                        min=1))
        for name, lo, hi, lo_open in (("learning_rate", 0, None, True), ("gamma", 0, 1, False),
                                      ("gae_lambda", 0, 1, False), ("clip_eps", 0, None, True),
                                      ("vf_coef", None, None, False),
                                      ("ent_coef", None, None, False),
                                      ("max_grad_norm", 0, None, True)):
            _v.check_float("PPOConfig", name, getattr(self, name), min=lo, max=hi,
                           min_open=lo_open)
        if self.verbose is not None:
            _v.check_bool("PPOConfig", "verbose", self.verbose)
        if isinstance(self.conv_features, (str, bytes)):
            _v.fail("PPOConfig", "conv_features", "a tuple of positive ints", self.conv_features,
                    exc=TypeError)
        for i, f in enumerate(self.conv_features):
            _v.check_int("PPOConfig", f"conv_features[{i}]", f, min=1)
        if (self.num_episodes * self.episode_length) % self.minibatches:
            raise ValueError("PPOConfig: `minibatches` must divide num_episodes * episode_length.")
        object.__setattr__(self, "conv_features", tuple(self.conv_features))


def _gae(reward, value, mask, gamma, lam):
    """GAE over `[T, N]` arrays; episodes end where `mask` drops to 0 (value 0 after)."""
    adv = gae_advantages(reward, value, mask, gamma, lam)
    return adv, adv + value


def _ppo_loss(network, symbols, config: PPOConfig) -> Callable:
    """`loss(params, obs, act, old_logp, adv, ret, mask) -> (loss, (pg, vf, ent))` over a
    flat minibatch: the clipped surrogate on standardised advantages, the value regression
    on the GAE returns and the entropy bonus (all means over `mask`)."""

    def loss_fn(params, obs, act, old_logp, adv, ret, mask):
        head, value = network.apply(params, obs)
        logp = symbols.log_prob(head, act)
        ratio = jnp.exp(logp - old_logp)
        count = jnp.maximum(mask.sum(), 1.0)
        mean = lambda x: jnp.sum(x * mask) / count
        a_mu = mean(adv)
        adv = (adv - a_mu) / (jnp.sqrt(mean((adv - a_mu) ** 2)) + 1e-8)
        pg = -mean(jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - config.clip_eps,
                                                     1 + config.clip_eps) * adv))
        vf = mean((value - ret) ** 2)
        ent = mean(symbols.entropy(head))
        return pg + config.vf_coef * vf - config.ent_coef * ent, (pg, vf, ent)

    return loss_fn


def train_ppo(env, program: Callable | None = None, *, key: jax.Array,
              config: PPOConfig = PPOConfig(), symbols=None,
              callback: Callable | None = None) -> tuple[PerceptorState, dict[str, np.ndarray]]:
    """Trains a pixel policy with PPO; with a program, a perceptor with PPO's update.

    Args:
        env: a Brax-protocol env. Without a program its action is an int in
            `[0, num_actions)` (e.g. `pc.envs.CartPoleTwin()`).
        program: optional `rho(symbols [N, *S]) -> actions [N, *A]` (host or pure JAX);
            `None` is plain PPO (the symbols are the actions).
        key: PRNG key.
        config: `PPOConfig`.
        symbols: the perceptor's latent space (required with a program; default
            `CategoricalSymbols((num_actions,))` without one).
        callback: `callback(step, state, metrics)` after every chunk.

    Returns:
        `(state, history)` with the same history keys as `pc.train` (`mean_return`,
        `mean_length`, `env_steps`, `wall_s`, `compile_s`, `iteration`, losses).
        `pc.perceive(state, obs)` gives the greedy action.
    """
    if not isinstance(config, PPOConfig):
        raise TypeError(f"train_ppo: `config` must be a PPOConfig, got {type(config).__name__}.")
    if program is None:
        if symbols is not None:
            raise ValueError("train_ppo: `symbols` needs a `program` (plain PPO acts with "
                             "CategoricalSymbols((num_actions,))).")
        symbols, program = CategoricalSymbols((config.num_actions,)), identity()
    else:
        if not callable(program):
            raise TypeError(f"train_ppo: `program` must be callable, got "
                            f"{type(program).__name__}.")
        if not isinstance(symbols, (GaussianSymbols, CategoricalSymbols)):
            raise TypeError("train_ppo: with a `program`, `symbols` must be a GaussianSymbols or "
                            f"CategoricalSymbols, got {type(symbols).__name__}.")
    _check_key(key, "train_ppo")
    check_env(env, where="train_ppo")
    check_program(env, program, symbols, num_episodes=config.num_episodes, where="train_ppo")
    tcfg = TrainConfig(iterations=config.iterations, num_episodes=config.num_episodes,
                       episode_length=config.episode_length, conv_features=config.conv_features,
                       hidden=config.hidden, chunk_size=config.chunk_size,
                       checkpoint_dir=config.checkpoint_dir,
                       checkpoint_every=config.checkpoint_every, verbose=config.verbose)
    obs_shape = tuple(env.observation_size) if not isinstance(env.observation_size, int) else (
        env.observation_size,)
    network = default_network(obs_shape, symbols, tcfg)
    tx = optax.chain(optax.clip_by_global_norm(config.max_grad_norm),
                     optax.adam(config.learning_rate, eps=1e-5))
    state = _init(env, symbols, key=key, config=tcfg, network=network)
    state = state.replace(opt_state=tx.init(state.params))
    sym_shape = tuple(symbols.symbol_shape)
    n, t = config.num_episodes, config.episode_length
    size = n * t
    mb = size // config.minibatches

    loss_fn = _ppo_loss(network, symbols, config)

    def iteration(state: PerceptorState):
        key, k_roll, k_perm = jax.random.split(_wrap(state.key), 3)
        traj = rollout(env, program, network, symbols, state.params, k_roll, num_episodes=n,
                       episode_length=t)
        obs = traj.obs.reshape((size, *obs_shape))
        head, value = network.apply(state.params, obs)
        old_logp = symbols.log_prob(head, traj.symbols.reshape((size, *sym_shape)))
        scale = 1.0 - config.gamma if config.gamma < 1 else 1.0 / t  # O(1) value targets
        adv, ret = _gae(traj.reward * scale, value.reshape((t, n)), traj.mask, config.gamma,
                        config.gae_lambda)
        data = (obs, traj.symbols.reshape((size, *sym_shape)), old_logp, adv.reshape(size),
                ret.reshape(size), traj.mask.reshape(size))

        # Epochs and minibatches are unrolled (static, small counts): on XLA:CPU convolutions
        # inside a `lax.scan` run far slower than the same ops unrolled.
        params, opt_state = state.params, state.opt_state
        stats = []
        for k in jax.random.split(k_perm, config.epochs):
            perm = jax.random.permutation(k, size).reshape((config.minibatches, mb))
            for j in range(config.minibatches):
                batch = jax.tree_util.tree_map(lambda x, j=j, perm=perm: x[perm[j]], data)
                (lval, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, *batch)
                updates, opt_state = tx.update(grads, opt_state, params)
                params = optax.apply_updates(params, updates)
                stats.append(jnp.stack([lval, *aux]))
        loss, pg, vf, ent = jnp.stack(stats).T
        metrics = {"mean_return": traj.reward.sum(0).mean(), "mean_length": traj.mask.sum(0).mean(),
                   "loss": loss.mean(), "policy_loss": pg.mean(), "baseline_loss": vf.mean(),
                   "entropy": ent.mean()}
        return state.replace(params=params, opt_state=opt_state, step=state.step + 1,
                             key=_key_data(key)), metrics

    return run_iterations(iteration, state, tcfg, desc="ppo", caller="train_ppo",
                          callback=callback)
