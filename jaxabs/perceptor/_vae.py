"""The beta-VAE baseline (eq. 52) on observations collected by a trained perceptor.

Letters: B batch, D dataset size, O observation shape, Z latent size.

Encoder and decoder are the perceptor's own architecture (`PerceptorNet` with a
Gaussian head and its transposed-convolution decoder), so the only difference
from the (autoencoding) perceptor is the objective: Bernoulli reconstruction plus
`beta` times the KL divergence to a standard normal prior, with no program.

References: thesis sec. 4.5.1.5, eq. 52; Higgins et al. 2017.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxabs import _validate as _v
from jaxabs.perceptor._checks import stop_if_nonfinite
from jaxabs.perceptor._networks import PerceptorNet
from jaxabs.perceptor._symbols import GaussianSymbols

__all__ = ["VAEConfig", "VAEState", "train_beta_vae", "vae_encode"]


@dataclasses.dataclass(frozen=True)
class VAEConfig:
    """Static beta-VAE settings."""

    latent_dim: int = 4
    beta: float = 0.1
    steps: int = 2000
    batch_size: int = 64
    learning_rate: float = 1e-3
    conv_features: tuple[int, ...] = (16, 32, 32)
    hidden: int = 256

    def __post_init__(self):
        for name in ("latent_dim", "steps", "batch_size", "hidden"):
            object.__setattr__(self, name, _v.check_int("VAEConfig", name, getattr(self, name)))
        for name in ("beta", "learning_rate"):
            _v.check_float("VAEConfig", name, getattr(self, name), min=0)
        if not isinstance(self.conv_features, (tuple, list)):
            _v.fail("VAEConfig", "conv_features", "a tuple of positive ints",
                    self.conv_features, exc=TypeError)
        if self.latent_dim <= 0 or self.steps < 0 or self.batch_size <= 0:
            raise ValueError("VAEConfig: `latent_dim`, `batch_size` must be > 0, `steps` >= 0.")
        object.__setattr__(self, "conv_features", tuple(self.conv_features))


class VAEState(NamedTuple):
    params: Any
    network: Any  # the PerceptorNet (static)
    symbols: GaussianSymbols
    history: dict  # "loss", "recon", "kl": [steps]
    seconds: float


def train_beta_vae(obs: jax.Array, *, key: jax.Array, config: VAEConfig = VAEConfig()
                   ) -> VAEState:
    """Fits a beta-VAE (eq. 52) to `obs [D, *O]` (values in [0, 1]) by minibatch Adam.

    The reconstruction term is the Bernoulli log-likelihood summed over pixels and
    the KL term is weighted by `beta` (the thesis uses 0.1). The whole loop is one
    jitted `lax.scan`.

    Returns:
        `VAEState` with the params and the loss history.
    """
    if not isinstance(config, VAEConfig):
        _v.fail("train_beta_vae", "config", "a VAEConfig", config, exc=TypeError)
    _v.check_key("train_beta_vae", "key", key)
    obs = jnp.asarray(_v.check_array("train_beta_vae", "obs", obs, kind="any"), jnp.float32)
    if obs.ndim < 2:
        raise ValueError(f"train_beta_vae: `obs` must be [D, *O], got shape {obs.shape}.")
    sym = GaussianSymbols(config.latent_dim)
    net = PerceptorNet(obs_shape=tuple(obs.shape[1:]), num_outputs=sym.num_outputs,
                       conv_features=config.conv_features, hidden=config.hidden, decoder=True,
                       latent_size=config.latent_dim, head_scale=1.0)
    k_init, k_loop = jax.random.split(key)
    params = net.init(k_init, obs[:1])
    tx = optax.adam(config.learning_rate)

    def loss_fn(params, x, k):
        head, _ = net.apply(params, x)
        mean, log_std = sym.params(head)
        z = mean + jnp.exp(log_std) * jax.random.normal(k, mean.shape)
        logits = net.apply(params, z, method="decode")
        recon = optax.sigmoid_binary_cross_entropy(logits, x).reshape((x.shape[0], -1)).sum(-1)
        kl = 0.5 * jnp.sum(mean**2 + jnp.exp(2 * log_std) - 1.0 - 2 * log_std, axis=-1)
        return jnp.mean(recon + config.beta * kl), (recon.mean(), kl.mean())

    def step(carry, k):
        params, opt_state = carry
        k_idx, k_z = jax.random.split(k)
        idx = jax.random.randint(k_idx, (config.batch_size,), 0, obs.shape[0])
        (loss, (recon, kl)), g = jax.value_and_grad(loss_fn, has_aux=True)(params, obs[idx], k_z)
        updates, opt_state = tx.update(g, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), (loss, recon, kl)

    @jax.jit
    def fit(params, k):
        return jax.lax.scan(step, (params, tx.init(params)), jax.random.split(k, config.steps))

    t0 = time.perf_counter()
    (params, _), (loss, recon, kl) = jax.block_until_ready(fit(params, k_loop))
    hist = {"loss": np.asarray(loss), "recon": np.asarray(recon), "kl": np.asarray(kl)}
    stop_if_nonfinite("train_beta_vae", config.steps, VAEState(params, net, sym, hist, 0.0),
                      hist)
    return VAEState(params, net, sym, hist, time.perf_counter() - t0)


def vae_encode(state: VAEState, obs: jax.Array, *, batch_size: int = 512
               ) -> tuple[np.ndarray, np.ndarray]:
    """Posterior means and standard deviations `([D, Z], [D, Z])` of `obs [D, *O]`."""
    obs = jnp.asarray(obs, jnp.float32)
    enc = jax.jit(lambda x: state.network.apply(state.params, x)[0])
    means, stds = [], []
    for i in range(0, obs.shape[0], batch_size):
        head = enc(obs[i : i + batch_size])
        means.append(np.asarray(state.symbols.mode(head)))
        stds.append(np.asarray(state.symbols.std(head)))
    return np.concatenate(means), np.concatenate(stds)
