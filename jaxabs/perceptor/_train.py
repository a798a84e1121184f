"""Perceptor gradients (Alg. 2-3, eq. 39-45): rollouts, loss, one jitted iteration, `train`.

Letters: T time steps per episode, N episodes per iteration, O observation shape,
S symbol shape, E noise size, A action shape.

One iteration (a single jitted function, `make_iteration`):

1. reset N episodes and roll the policy `pi = rho o psi_theta` out for T steps as a
   `lax.scan` (Alg. 2): perceive `psi_theta(sigma | s_t)`, sample `sigma_t`, run the
   program `a_t = rho(sigma_t)` on the whole batch (one host call per step for a
   host program), step the vmapped env;
2. causal discounted returns `R_t = sum_{i >= t} gamma^{i-t} r_i` (masked after `done`);
3. loss (eq. 39-41, plus eq. 44-45 when autoencoding): REINFORCE through the
   perceptor's log-likelihood only (Thm 4.1) with the learnt baseline b_phi as
   control variate, the squared baseline error, and the decoder's reconstruction
   of the observation from the reparameterised sample of the same sigma_t;
4. one optax update of (theta, phi, v).

Deviations from Alg. 3, all monotone rescalings or standard variance reductions:
the losses are averaged over valid (not-yet-done) steps rather than summed per
episode, the baseline regresses returns scaled by `1 / sum_t gamma^t` (so it is
O(1)), advantages are optionally normalised per batch, and gradients are clipped.

References: thesis sec. 4.4 (Thm 4.1, eq. 39-45, Alg. 2-3).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxabs import _validate as _v
from jaxabs._checkpoint import latest_checkpoint, restore_checkpoint, save_checkpoint
from jaxabs._progress import run_chunked
from jaxabs.perceptor._checks import (
    check_env,
    check_program,
    check_resume,
    stop_if_nonfinite,
    training_fingerprint,
)
from jaxabs.perceptor._networks import PerceptorNet
from jaxabs.perceptor._symbols import CategoricalSymbols, GaussianSymbols, MixedSymbols

__all__ = ["PerceptorState", "TrainConfig", "Trajectory", "discounted_returns", "init",
           "gae_advantages", "make_iteration", "make_loss", "normalize_advantages", "perceive",
           "rollout", "run_iterations", "time_centred", "train"]

Symbols = GaussianSymbols | CategoricalSymbols | MixedSymbols


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Static settings of perceptor-gradient training (changing any of them recompiles).

    Attributes:
        iterations: number of updates (Alg. 3's outer loop).
        num_episodes: N, episodes rolled out per update.
        episode_length: T, steps per episode (the env's horizon, e.g. 200).
        learning_rate: Adam step size.
        gamma: discount of the causal returns.
        baseline_coef: weight of the baseline loss (eq. 41).
        entropy_coef: weight of an entropy bonus (0 in the thesis).

        The defaults are the robust rule chosen on the `perceptor-zoo` suite (issue 23):
        an entropy bonus of 0.01, standardised advantages with a std floor of 0.1 x the
        return scale, a per-time-step baseline on top of the learnt one, and a learning
        rate decaying linearly to 1/10; with `GaussianSymbols`' default std floor of 0.1.
        `TrainConfig.thesis()` is the literal eq. 39-41.

        normalize_advantages: standardise advantages per batch.
        advantage_floor: with `normalize_advantages`, the advantages' std is floored at
            `advantage_floor * rms(baseline target)` before dividing (0: plain
            standardisation). When nearly every episode earns the same return, the
            advantages are only the baseline's regression noise, and plain
            standardisation blows that noise up to unit size.
        lr_end_fraction: the learning rate decays linearly from `learning_rate` to
            `lr_end_fraction * learning_rate` over `iterations` (1: constant). The schedule
            depends on `iterations`, so resuming a checkpoint with another `iterations` is
            another training (refused); resume in pieces with the same `iterations`.
        epochs: updates per batch (1: the thesis's single step). With more, every
            update after the first maximises PPO's clipped surrogate on the ratio of
            symbol likelihoods to those that sampled the batch.
        clip_eps: the ratio clip of those updates.
        time_baseline: also subtract, at each time step, the batch mean of the advantages
            at that step (over the episodes still running): a baseline that knows the
            time left, which an observation-only `b_phi` cannot on a finite horizon.
        gae_lambda: lambda of GAE advantages on the learnt baseline (1: Monte Carlo
            returns minus the baseline, the thesis's estimator). The rollout's last step
            bootstraps from nothing: the horizon is the episode's end.
        max_grad_norm: global gradient-norm clip (0 disables).
        autoencode: train the decoder too (eq. 44-45).
        recon_coef: weight of the per-pixel reconstruction loss.
        temperature: Gumbel-softmax temperature (categorical symbols, autoencoding).
        conv_features, hidden: the default network's sizes.
        chunk_size: iterations per jitted call between progress reports.
        checkpoint_dir: directory of `ckpt_<step>.msgpack` files (None: no checkpoints);
            an existing checkpoint there is resumed from.
        checkpoint_every: iterations between checkpoints (rounded to chunks; 0: at the end).
        verbose: progress line (None: only on a terminal).
    """

    iterations: int = 1000
    num_episodes: int = 16
    episode_length: int = 200
    learning_rate: float = 1e-3
    gamma: float = 0.99
    baseline_coef: float = 0.5
    entropy_coef: float = 0.01
    normalize_advantages: bool = True
    advantage_floor: float = 0.1
    lr_end_fraction: float = 0.1
    epochs: int = 1
    clip_eps: float = 0.2
    time_baseline: bool = True
    gae_lambda: float = 1.0
    max_grad_norm: float = 1.0
    autoencode: bool = False
    recon_coef: float = 1.0
    temperature: float = 1.0
    conv_features: tuple[int, ...] = (16, 32, 32)
    hidden: int = 256
    chunk_size: int = 10
    checkpoint_dir: str | None = None
    checkpoint_every: int = 0
    verbose: bool | None = None

    def __post_init__(self):
        for name in ("iterations", "num_episodes", "episode_length", "chunk_size", "hidden",
                     "checkpoint_every", "epochs"):
            v = getattr(self, name)
            low = 0 if name in ("iterations", "checkpoint_every") else 1
            object.__setattr__(self, name, _v.check_int("TrainConfig", name, v, min=low))
        for name in ("learning_rate", "gamma", "baseline_coef", "entropy_coef", "max_grad_norm",
                     "recon_coef", "temperature", "advantage_floor", "lr_end_fraction",
                     "clip_eps", "gae_lambda"):
            object.__setattr__(self, name, _v.check_float("TrainConfig", name,
                                                          getattr(self, name)))
        for name in ("normalize_advantages", "autoencode", "time_baseline"):
            _v.check_bool("TrainConfig", name, getattr(self, name))
        if self.verbose is not None:
            _v.check_bool("TrainConfig", "verbose", self.verbose)
        if self.checkpoint_dir is not None and (
                not isinstance(self.checkpoint_dir, (str, os.PathLike)) or not self.checkpoint_dir):
            _v.fail("TrainConfig", "checkpoint_dir", "a directory path (str) or None",
                    self.checkpoint_dir, exc=TypeError)
        if not isinstance(self.conv_features, (tuple, list)):
            _v.fail("TrainConfig", "conv_features", "a tuple of positive ints",
                    self.conv_features, exc=TypeError)
        if not all(
                isinstance(f, int) and f > 0 for f in self.conv_features):
            raise ValueError("TrainConfig: `conv_features` must be a sequence of positive ints, "
                             f"got {self.conv_features!r}.")
        if self.temperature <= 0 or self.max_grad_norm < 0:
            raise ValueError("TrainConfig: `temperature` must be > 0 and `max_grad_norm` >= 0, "
                             f"got {self.temperature} and {self.max_grad_norm}.")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"TrainConfig: `gamma` must be in [0, 1], got {self.gamma}.")
        if self.learning_rate <= 0:
            raise ValueError(f"TrainConfig: `learning_rate` must be > 0, got "
                             f"{self.learning_rate}.")
        if not 0.0 < self.lr_end_fraction <= 1.0 or self.advantage_floor < 0 \
                or self.clip_eps <= 0 or not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError("TrainConfig: `lr_end_fraction` must be in (0, 1], "
                             "`advantage_floor` >= 0, `clip_eps` > 0 and `gae_lambda` in [0, 1], "
                             f"got {self.lr_end_fraction}, {self.advantage_floor}, "
                             f"{self.clip_eps}, {self.gae_lambda}.")
        object.__setattr__(self, "conv_features", tuple(self.conv_features))

    @classmethod
    def thesis(cls, **overrides) -> TrainConfig:
        """The thesis's literal eq. 39-41 (Alg. 3): one plain REINFORCE step per batch.

        No advantage standardisation, no gradient clip, no entropy bonus, a constant
        learning rate, one update per batch. Pair it with `GaussianSymbols(dim)`
        (`std_floor=0`, the clipped log-std) for the literal Gaussian perceptor.
        `overrides` set any other field (sizes, learning rate, discount...).
        """
        literal = dict(normalize_advantages=False, advantage_floor=0.0, max_grad_norm=0.0,
                       entropy_coef=0.0, lr_end_fraction=1.0, epochs=1, time_baseline=False,
                       gae_lambda=1.0)
        return cls(**{**literal, **overrides})

    def __fingerprint__(self):
        """The settings that change what training computes (not its length or logging)."""
        run = ("iterations", "chunk_size", "checkpoint_dir", "checkpoint_every", "verbose")
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name not in run}


class PerceptorState(struct.PyTreeNode):
    """Training state; `network` and `symbols` are static (not checkpointed)."""

    params: Any  # flax params of the network
    opt_state: Any  # optax state
    step: jax.Array  # [] int32, iterations done
    key: jax.Array  # [2] uint32, raw PRNG key data for the next iteration
    network: nn.Module = struct.field(pytree_node=False)
    symbols: Any = struct.field(pytree_node=False)


class Trajectory(NamedTuple):
    """N episodes of T steps (time-major)."""

    obs: jax.Array  # [T, N, *O] observations s_t
    symbols: jax.Array  # [T, N, *S] sampled sigma_t
    noise: jax.Array  # [T, N, E] the noise that produced sigma_t
    actions: jax.Array  # [T, N, *A] rho(sigma_t)
    reward: jax.Array  # [T, N] r_t (0 after done)
    mask: jax.Array  # [T, N] 1.0 while the episode is running at step t
    true_symbols: jax.Array  # [T, N, ...] env's info["symbols"] (zeros [T, N, 0] if absent)


def _key_data(key: jax.Array) -> jax.Array:
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return jnp.asarray(key, jnp.uint32)


def _wrap(data: jax.Array) -> jax.Array:
    return jax.random.wrap_key_data(data)


def _obs_shape(env) -> tuple[int, ...]:
    shape = env.observation_size
    return (int(shape),) if isinstance(shape, int) else tuple(int(d) for d in shape)


def _check_key(key, where: str) -> None:
    _v.check_key(where, "key", key)  # one key, typed or raw uint32[2]; a batch is refused


def _check_symbols(symbols) -> None:
    if not isinstance(symbols, (GaussianSymbols, CategoricalSymbols, MixedSymbols)):
        raise TypeError("train: `symbols` must be a GaussianSymbols or CategoricalSymbols, got "
                        f"{type(symbols).__name__} (or a MixedSymbols of them).")


def _optimizer(config: TrainConfig) -> optax.GradientTransformation:
    parts = [optax.clip_by_global_norm(config.max_grad_norm)] if config.max_grad_norm > 0 else []
    lr = config.learning_rate
    if config.lr_end_fraction < 1.0:
        lr = optax.linear_schedule(lr, lr * config.lr_end_fraction,
                                   max(config.iterations * config.epochs, 1))
    return optax.chain(*parts, optax.adam(lr))


def default_network(obs_shape: tuple[int, ...], symbols: Symbols,
                    config: TrainConfig) -> PerceptorNet:
    """The Fig. 24 network (CNN trunk for images, MLP for vectors) for `obs_shape`."""
    return PerceptorNet(obs_shape=tuple(obs_shape), num_outputs=symbols.num_outputs,
                        conv_features=config.conv_features, hidden=config.hidden,
                        decoder=config.autoencode, latent_size=symbols.latent_size)


def init(env, symbols: Symbols, *, key: jax.Array, config: TrainConfig = TrainConfig(),
         network: nn.Module | None = None) -> PerceptorState:
    """Initialises network parameters and the optimiser.

    Args:
        env: a Brax-protocol env (its `observation_size` gives the observation shape).
        symbols: the latent space.
        key: PRNG key.
        config: static settings.
        network: a flax module `obs [B, *O] -> (head [B, P], baseline [B])` (with a `decode`
            method when autoencoding); default: `PerceptorNet` for the env's observations.

    Returns:
        A `PerceptorState` at step 0.
    """
    _check_symbols(symbols)
    obs_shape = _obs_shape(env)
    network = network if network is not None else default_network(obs_shape, symbols, config)
    k_init, k_next = jax.random.split(key)

    def fresh(k):  # one compile, not one per initialiser and layer (eager flax init)
        params = network.init(k, jnp.zeros((1, *obs_shape), jnp.float32))
        return params, _optimizer(config).init(params)

    params, opt_state = jax.jit(fresh)(k_init)
    return PerceptorState(params=params, opt_state=opt_state, step=jnp.zeros((), jnp.int32),
                          key=_key_data(k_next), network=network, symbols=symbols)


def rollout(env, program: Callable, network: nn.Module, symbols: Symbols, params: Any,
            key: jax.Array, *, num_episodes: int, episode_length: int,
            greedy: bool = False) -> Trajectory:
    """Rolls the decomposed policy `rho o psi_theta` out for N episodes (Alg. 2).

    Args:
        env: Brax-protocol env; `reset`/`step` are vmapped over the N episodes.
        program: `rho(symbols [N, *S]) -> actions [N, *A]` (host or pure JAX).
        network, symbols, params: the perceptor.
        key: PRNG key.
        num_episodes, episode_length: N and T.
        greedy: use the most likely symbols instead of sampling.

    Returns:
        A time-major `Trajectory` `[T, N, ...]`.
    """
    k_reset, k_steps = jax.random.split(key)
    env_state = jax.vmap(env.reset)(jax.random.split(k_reset, num_episodes))
    has_truth = "symbols" in env_state.info

    def body(env_state, k):
        obs = env_state.obs
        head, _ = network.apply(params, obs)
        head = jax.lax.stop_gradient(head)
        sym, noise = symbols.sample(k, head)
        if greedy:
            sym = symbols.mode(head)
        action = program(sym)
        mask = 1.0 - env_state.done.astype(jnp.float32)
        nxt = jax.vmap(env.step)(env_state, action)
        truth = (env_state.info["symbols"] if has_truth
                 else jnp.zeros((num_episodes, 0), jnp.float32))
        out = (obs, sym, noise, action, nxt.reward.astype(jnp.float32) * mask, mask, truth)
        return nxt, out

    _, outs = jax.lax.scan(body, env_state, jax.random.split(k_steps, episode_length))
    return Trajectory(*outs)


def discounted_returns(reward: jax.Array, mask: jax.Array, gamma: float) -> jax.Array:
    """Causal returns `R_t = sum_{i >= t} gamma^(i-t) r_i` (Alg. 3 line 6) of `[T, N]` arrays."""

    def body(acc, x):
        r, m = x
        acc = r * m + gamma * acc * m
        return acc, acc

    _, ret = jax.lax.scan(body, jnp.zeros_like(reward[0]), (reward, mask), reverse=True)
    return ret


def _python_chunk(step_fn: Callable) -> Callable:
    """`chunk(state, n)`: n calls of the compiled iteration, metrics stacked to `[n]`.

    A Python loop rather than an outer `lax.scan`: on XLA:CPU a scan around the
    convolutional iteration runs about 30x slower than the same iteration called
    n times (convolutions inside while loops miss the fast path); on GPU the
    dispatch cost of n calls is negligible next to an iteration.
    """

    def chunk(state, n):
        out = []
        for _ in range(n):
            state, m = step_fn(state)
            out.append(m)
        return state, jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *out)

    return chunk


def _count_nonfinite(tree) -> jax.Array:
    """Number of NaN/inf entries over the floating leaves of `tree` (int leaves count 0)."""
    counts = [jnp.sum(~jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)
              if jnp.issubdtype(x.dtype, jnp.floating)]
    return sum(counts, jnp.zeros((), jnp.int32)).astype(jnp.int32)


def _global_norm(tree) -> jax.Array:
    return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in jax.tree_util.tree_leaves(tree)))


def _return_scale(gamma: float, horizon: int) -> float:
    return 1.0 / float(sum(gamma**t for t in range(horizon)))


def normalize_advantages(adv: jax.Array, mask: jax.Array, target: jax.Array,
                         floor: float = 0.0) -> jax.Array:
    """Standardised advantages `(A - mean) / max(std, floor * rms(target))` over valid steps.

    Args:
        adv: `[T, N]` advantages.
        mask: `[T, N]` 1.0 on valid steps.
        target: `[T, N]` the baseline's targets (scaled returns), whose root mean square
            sets the floor's scale.
        floor: relative floor of the std (0: plain standardisation, `+ 1e-6`).

    Returns:
        `[T, N]` advantages.

    Example:
        >>> a = jnp.array([[1.0, 5.0]]); m = jnp.ones((1, 2))  # std 2 < 0.5 * rms 8
        >>> np.round(normalize_advantages(a, m, jnp.full((1, 2), 8.0), 0.5), 3).tolist()
        [[-0.5, 0.5]]
    """
    count = jnp.maximum(mask.sum(), 1.0)
    mean = lambda x: jnp.sum(x * mask) / count
    mu = mean(adv)
    std = jnp.sqrt(mean((adv - mu) ** 2))
    if floor > 0:
        std = jnp.maximum(std, floor * jnp.sqrt(mean(target**2)))
    return (adv - mu) / (std + 1e-6)


def time_centred(adv: jax.Array, mask: jax.Array) -> jax.Array:
    """`A_t - mean_n A_{t,n}` over the valid episodes at each step `t` (`[T, N]` arrays).

    Example:
        >>> time_centred(jnp.array([[1.0, 3.0], [2.0, 9.0]]), jnp.array([[1., 1.], [1., 0.]]))
        Array([[-1.,  1.],
               [ 0.,  0.]], dtype=float32)
    """
    mu = jnp.sum(adv * mask, axis=1, keepdims=True) / jnp.maximum(mask.sum(1, keepdims=True), 1)
    return (adv - mu) * mask


def gae_advantages(reward: jax.Array, value: jax.Array, mask: jax.Array, gamma: float,
                   lam: float) -> jax.Array:
    """GAE(lambda) `A_t = sum_k (gamma lam)^k delta_{t+k}`, `delta_t = r_t + gamma V_{t+1} - V_t`.

    `[T, N]` arrays; `V_{t+1}` is 0 after the episode ends (`mask` drops to 0) and after
    the last step.

    Example:
        >>> r = jnp.array([[1.0], [1.0]]); v = jnp.array([[0.5], [0.25]]); m = jnp.ones((2, 1))
        >>> gae_advantages(r, v, m, 0.5, 0.5).tolist()  # delta = [0.625, 0.75]
        [[0.8125], [0.75]]
    """
    next_value = jnp.concatenate([value[1:] * mask[1:], jnp.zeros_like(value[:1])], 0)
    delta = (reward + gamma * next_value - value) * mask
    next_mask = jnp.concatenate([mask[1:], jnp.zeros_like(mask[:1])], 0)

    def body(acc, x):
        d, nm = x
        acc = d + gamma * lam * nm * acc
        return acc, acc

    _, adv = jax.lax.scan(body, jnp.zeros_like(reward[0]), (delta, next_mask), reverse=True)
    return adv * mask


def make_loss(network: nn.Module, symbols: Symbols, config: TrainConfig) -> Callable:
    """Builds `loss(params, traj) -> (loss, aux)` of eq. 39-41 (+ eq. 44-45 if autoencoding)."""

    def loss(params, traj: Trajectory, old_logp: jax.Array | None = None):
        t, n = traj.reward.shape
        obs = traj.obs.reshape((t * n, *traj.obs.shape[2:]))
        head, value = network.apply(params, obs)
        head = head.reshape((t, n, -1))
        value = value.reshape((t, n))
        mask = traj.mask
        count = jnp.maximum(mask.sum(), 1.0)
        mean = lambda x: jnp.sum(x * mask) / count
        target = discounted_returns(traj.reward, mask, config.gamma) * _return_scale(
            config.gamma, t)
        if config.gae_lambda < 1.0:
            adv = gae_advantages(traj.reward * _return_scale(config.gamma, t),
                                 jax.lax.stop_gradient(value), mask, config.gamma,
                                 config.gae_lambda)
        else:
            adv = jax.lax.stop_gradient(target - value)
        if config.time_baseline:
            adv = time_centred(adv, mask)
        if config.normalize_advantages:
            adv = normalize_advantages(adv, mask, target, config.advantage_floor)
        logp = symbols.log_prob(head, traj.symbols)
        if old_logp is None:
            policy_loss = -mean(logp * adv)  # eq. 40 (ascent on E[log psi * A])
        else:  # a later epoch on the same batch: PPO's clipped surrogate
            ratio = jnp.exp(logp - old_logp)
            clipped = jnp.clip(ratio, 1.0 - config.clip_eps, 1.0 + config.clip_eps)
            policy_loss = -mean(jnp.minimum(ratio * adv, clipped * adv))
        baseline_loss = mean((target - value) ** 2)  # eq. 41
        entropy = mean(symbols.entropy(head))
        total = policy_loss + config.baseline_coef * baseline_loss - config.entropy_coef * entropy
        recon = jnp.zeros((), jnp.float32)
        if config.autoencode:
            z = symbols.relaxed(head, traj.noise, config.temperature).reshape((t * n, -1))
            logits = network.apply(params, z, method="decode")
            per_px = optax.sigmoid_binary_cross_entropy(logits, obs.astype(jnp.float32))
            recon = mean(per_px.reshape((t, n, -1)).mean(-1))  # eq. 45 (per pixel)
            total = total + config.recon_coef * recon
        aux = {"policy_loss": policy_loss, "baseline_loss": baseline_loss, "entropy": entropy,
               "recon_loss": recon, "logp": jax.lax.stop_gradient(logp)}
        return total, aux

    return loss


def make_iteration(env, program: Callable, symbols: Symbols, config: TrainConfig,
                   network: nn.Module, *, tx: optax.GradientTransformation | None = None,
                   ) -> Callable[[PerceptorState], tuple[PerceptorState, dict]]:
    """One perceptor-gradient update (Alg. 3 lines 3-12) as a pure, jittable function.

    `tx` replaces the optimiser built from `config` (e.g. the stacked perceptors'
    two-rate `optax.multi_transform`); `state.opt_state` must be its state.

    Returns:
        `iteration(state) -> (state, metrics)`, metrics being scalars: `mean_return`
        (undiscounted, per episode), `mean_length`, `loss`, `policy_loss`,
        `baseline_loss`, `entropy`, `recon_loss`, `grad_norm`, `nonfinite_actions` (NaN/inf
        entries of the program's actions; `train` stops with an error when it is > 0).
    """
    tx = _optimizer(config) if tx is None else tx
    loss_fn = make_loss(network, symbols, config)

    def iteration(state: PerceptorState) -> tuple[PerceptorState, dict]:
        key, k_roll = jax.random.split(_wrap(state.key))
        traj = rollout(env, program, network, symbols, state.params, k_roll,
                       num_episodes=config.num_episodes, episode_length=config.episode_length)
        grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
        (loss, aux), grads = grad_fn(state.params, traj)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        old_logp = aux.pop("logp")
        for _ in range(config.epochs - 1):  # unrolled: convolutions in loops are slow on CPU
            (_, _), g = grad_fn(params, traj, old_logp)
            updates, opt_state = tx.update(g, opt_state, params)
            params = optax.apply_updates(params, updates)
        metrics = {"mean_return": traj.reward.sum(0).mean(), "mean_length": traj.mask.sum(0).mean(),
                   "loss": loss, "grad_norm": _global_norm(grads), **aux,
                   "nonfinite_actions": _count_nonfinite(traj.actions)}
        new = state.replace(params=params, opt_state=opt_state, step=state.step + 1,
                            key=_key_data(key))
        return new, metrics

    return iteration


def perceive(state: PerceptorState, obs: jax.Array, *, return_std: bool = False):
    """The perceived symbols (the distribution's mode) for observations.

    Args:
        state: a trained `PerceptorState`.
        obs: `[*O]` or `[B, *O]` observations.
        return_std: also return the standard deviations (Gaussian symbols only).

    Returns:
        `symbols [B, *S]` (or `[*S]` for one observation); with `return_std`, `(mean, std)`.
    """
    obs = jnp.asarray(_v.check_array("perceive", "obs", obs, kind="any"))
    obs_shape = getattr(state.network, "obs_shape", None)
    single = obs_shape is not None and obs.ndim == len(obs_shape)
    if obs_shape is not None and (
            tuple(obs.shape[obs.ndim - len(obs_shape):]) != tuple(obs_shape)
            or obs.ndim > len(obs_shape) + 1):
        raise ValueError(f"perceive: `obs` must be [*O] or [B, *O] with O = "
                         f"{tuple(obs_shape)}, got {obs.shape}.")
    batch = obs[None] if single else obs
    head, _ = state.network.apply(state.params, batch)
    mode = state.symbols.mode(head)
    if return_std:
        if not isinstance(state.symbols, GaussianSymbols):
            raise ValueError("perceive: `return_std` needs GaussianSymbols.")
        std = state.symbols.std(head)
        return (mode[0], std[0]) if single else (mode, std)
    return mode[0] if single else mode


def train(env, program: Callable | None, *, symbols: Symbols, key: jax.Array,
          config: TrainConfig = TrainConfig(), network: nn.Module | None = None,
          callback: Callable[[int, PerceptorState, dict], None] | None = None,
          ) -> tuple[PerceptorState, dict[str, np.ndarray]]:
    """Trains a perceptor through a task program with perceptor gradients (Alg. 3).

    Args:
        env: any env following Brax's `Env` protocol (`reset(key)`, `step(state, action)`,
            `State.obs/reward/done`, `observation_size`). It must stay `done` once done
            (like `pc.envs.CartPole`), or be masked correctly by `done` alone.
        program: `rho(symbols [N, *S]) -> actions [N, *A]`: a `pc.host_program`, a pure-JAX
            function, or `None` for the identity (policy gradients: the symbols are actions).
        symbols: `pc.GaussianSymbols(dim)` or `pc.CategoricalSymbols(sizes)`.
        key: PRNG key.
        config: `pc.TrainConfig`.
        network: optional flax module (see `init`); default `PerceptorNet`.
        callback: called after every chunk as `callback(step, state, metrics)`.

    Returns:
        `(state, history)`: `history[name]` is `[iterations run]` per iteration
        (`mean_return`, `mean_length`, losses, `grad_norm`, `nonfinite_actions`), plus
        `iteration` (absolute index), `env_steps` (cumulative transitions actually taken,
        i.e. sum of episode lengths), `wall_s` (seconds since the start, compile excluded) and the
        scalar `compile_s`. When resuming from a checkpoint, history covers the
        iterations run by this call only.

    Example:
        >>> from jaxabs import perceptor as pc
        >>> env = pc.envs.CartPoleTwin()
        >>> cfg = pc.TrainConfig(iterations=2, num_episodes=2, episode_length=10)
        >>> state, hist = pc.train(env, pc.programs.lqr(), symbols=pc.GaussianSymbols(4),
        ...                        key=jax.random.key(0), config=cfg)
        >>> hist["mean_return"].shape
        (2,)
    """
    from jaxabs.perceptor.programs._identity import identity  # noqa: PLC0415

    _check_symbols(symbols)
    if not isinstance(config, TrainConfig):
        raise TypeError(f"train: `config` must be a TrainConfig, got {type(config).__name__}.")
    if program is None:
        program = identity()
    if not callable(program):
        raise TypeError(f"train: `program` must be callable, got {type(program).__name__}.")
    _check_key(key, "train")
    check_env(env, where="train")
    check_program(env, program, symbols, num_episodes=config.num_episodes, where="train")
    state = init(env, symbols, key=key, config=config, network=network)
    iteration = make_iteration(env, program, symbols, config, state.network)
    name = getattr(program, "name", None) or type(program).__name__
    return run_iterations(iteration, state, config, desc="perceptor gradients",
                          program_name=name, callback=callback)


def run_iterations(iteration: Callable[[PerceptorState], tuple[PerceptorState, dict]],
                   state: PerceptorState, config: TrainConfig, *, desc: str,
                   program_name: str = "program", caller: str = "train",
                   callback: Callable[[int, PerceptorState, dict], None] | None = None,
                   ) -> tuple[PerceptorState, dict[str, np.ndarray]]:
    """The training loop shared by `train` and `train_stacked`.

    Resumes from the newest checkpoint in `config.checkpoint_dir` (if any), compiles
    `iteration` once, runs the remaining iterations in chunks of `config.chunk_size`
    with a progress line, checkpoints every `config.checkpoint_every` iterations and
    at the end, and stops with an error naming `program_name` when the program returned
    non-finite actions (if `iteration` reports `nonfinite_actions`); `caller` names the
    public function in that error.

    Returns:
        `(state, history)` as documented in `train`.
    """
    start = 0
    ckpt_dir = _v.check_checkpoint_dir(caller, "config.checkpoint_dir", config.checkpoint_dir)
    fp = None
    if ckpt_dir is not None:
        fp = training_fingerprint(caller, iteration, state)
        latest = latest_checkpoint(ckpt_dir)
        if latest is not None:
            state, start, meta = restore_checkpoint(latest, state)
            check_resume(caller, latest, meta, fp)
            state = jax.tree_util.tree_map(jnp.asarray, state)
    remaining = max(config.iterations - start, 0)
    t0 = time.perf_counter()
    step_fn = jax.jit(iteration).lower(state).compile() if remaining else None
    compile_s = time.perf_counter() - t0
    chunk = _python_chunk(step_fn)
    marks: list[tuple[int, float]] = []
    t_start = time.perf_counter()
    every = config.checkpoint_every

    def on_chunk(step, st, metrics):
        marks.append((step, time.perf_counter() - t_start))
        bad = np.asarray(metrics.get("nonfinite_actions", np.zeros(1)))
        if np.any(bad > 0):
            first = step - len(bad) + 1 + int(np.argmax(bad > 0))
            kept = latest_checkpoint(ckpt_dir) if ckpt_dir is not None else None
            raise ValueError(
                f"{caller}: `program` {program_name!r} returned {int(bad.max())} non-finite action "
                f"entries in iteration {first}; training stopped"
                + (f", last good checkpoint kept: {kept}" if kept else "") + ".")
        stop_if_nonfinite(caller, step, st, metrics,
                          kept=latest_checkpoint(ckpt_dir) if ckpt_dir is not None else None)
        if ckpt_dir is not None and ((every and step % every < config.chunk_size)
                                     or step == config.iterations):
            save_checkpoint(ckpt_dir / f"ckpt_{step}.msgpack", st, step=step,
                            meta={"fingerprint": fp})
        if callback is not None:
            callback(step, st, metrics)

    state, history = run_chunked(chunk, state, remaining,
                                 chunk_size=config.chunk_size, desc=desc,
                                 verbose=config.verbose, start_step=start, callback=on_chunk)
    history = dict(history)
    iters = np.arange(start + 1, start + remaining + 1)
    history["iteration"] = iters
    lengths = history.get("mean_length", np.zeros(remaining))
    history["env_steps"] = np.cumsum(lengths * config.num_episodes)
    if marks:
        steps, secs = zip(*marks, strict=True)
        history["wall_s"] = np.interp(iters, [start, *steps], [0.0, *secs])
    else:
        history["wall_s"] = np.zeros(0)
    history["compile_s"] = np.asarray(compile_s)
    return state, history
