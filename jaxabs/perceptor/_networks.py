"""Perceptor networks (flax): a shared trunk with a symbol head, a baseline head, a decoder.

Letters: B batch, H, W, C image, P head outputs, Z latent size.

`PerceptorNet` is the thesis's Fig. 24 architecture: stride-2 convolutions shared
by the perceptor psi_theta (head of P raw outputs, see `_symbols`) and the
baseline b_phi (a scalar), with an optional transposed-convolution decoder
omega_v (Fig. 28) for the autoencoding perceptor. Vector observations get an
MLP trunk instead, so the same network adapts to any env's observation shape.

`PartsPerceptorNet` gives each part of a `MixedSymbols` its own `PerceptorNet`
(as the thesis's stacked perceptors give pose and wood their own networks,
sec. 4.5.2): one shared trunk lets the part with the largest score gradients
(a Gaussian, whose score grows as 1 / std) take the trunk over, and the other
parts' heads then read features of the wrong thing (issue 23: on the zoo's
shapes task the categorical symbol followed the dot's quadrant, not its shape,
and stayed at chance).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

__all__ = ["PartsPerceptorNet", "PerceptorNet"]


class PerceptorNet(nn.Module):
    """Trunk + symbol head + baseline head (+ decoder when `decoder=True`).

    Attributes:
        obs_shape: one observation's shape: `(H, W, C)` (CNN trunk) or `(D,)` (MLP trunk).
        num_outputs: P, the symbol head size.
        conv_features: filters of the stride-2 3x3 convolutions.
        hidden: width of the dense layer after the trunk.
        decoder: build the decoder (`decode` method) for an autoencoding perceptor.
        latent_size: Z, the decoder's input size.
        head_scale: scale of the symbol head's initial weights.
    """

    obs_shape: tuple[int, ...]
    num_outputs: int
    conv_features: Sequence[int] = (16, 32, 32)
    hidden: int = 256
    decoder: bool = False
    latent_size: int = 0
    head_scale: float = 0.01

    def setup(self):
        image = len(self.obs_shape) == 3
        if image:
            self.convs = [nn.Conv(f, (3, 3), strides=(2, 2), padding="SAME", name=f"conv{i}")
                          for i, f in enumerate(self.conv_features)]
        else:
            self.convs = []
        self.trunk_dense = nn.Dense(self.hidden, name="trunk_dense")
        self.head = nn.Dense(self.num_outputs, name="symbol_head",
                             kernel_init=nn.initializers.variance_scaling(
                                 self.head_scale, "fan_in", "truncated_normal"))
        self.baseline_hidden = nn.Dense(self.hidden // 2, name="baseline_hidden")
        self.baseline = nn.Dense(1, name="baseline_head")
        if self.decoder:
            if image:
                h, w, _ = self.obs_shape
                n = len(self.conv_features)
                self._dec_hw = (math.ceil(h / 2**n), math.ceil(w / 2**n))
                feats = tuple(self.conv_features)[::-1]
                self.dec_dense1 = nn.Dense(self.hidden, name="dec_dense1")
                self.dec_dense2 = nn.Dense(self._dec_hw[0] * self._dec_hw[1] * feats[0],
                                           name="dec_dense2")
                self.deconvs = [nn.ConvTranspose(f, (3, 3), strides=(2, 2), padding="SAME",
                                                 name=f"deconv{i}")
                                for i, f in enumerate(feats[1:])]
                self.dec_out = nn.ConvTranspose(self.obs_shape[-1], (3, 3), strides=(2, 2),
                                                padding="SAME", name="dec_out")
            else:
                self.dec_dense1 = nn.Dense(self.hidden, name="dec_dense1")
                self.dec_out = nn.Dense(self.obs_shape[0], name="dec_out")

    def features(self, obs: jax.Array) -> jax.Array:
        """Shared trunk: `obs [B, *obs_shape] -> [B, hidden]`."""
        x = obs.astype(jnp.float32)
        for conv in self.convs:
            x = nn.relu(conv(x))
        x = x.reshape((x.shape[0], -1))
        return nn.relu(self.trunk_dense(x))

    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """`obs [B, *obs_shape] -> (head [B, P], baseline [B])`."""
        f = self.features(obs)
        value = self.baseline(nn.relu(self.baseline_hidden(f)))[:, 0]
        out = self.head(f), value
        if self.decoder and self.is_initializing():
            self.decode(jnp.zeros((obs.shape[0], self.latent_size), jnp.float32))
        return out

    def decode(self, z: jax.Array) -> jax.Array:
        """Decoder omega_v: `z [B, Z] -> logits [B, *obs_shape]` (Bernoulli per pixel)."""
        if len(self.obs_shape) == 3:
            x = nn.relu(self.dec_dense1(z))
            x = nn.relu(self.dec_dense2(x))
            x = x.reshape((z.shape[0], *self._dec_hw, -1))
            for deconv in self.deconvs:
                x = nn.relu(deconv(x))
            x = self.dec_out(x)
            return x[:, : self.obs_shape[0], : self.obs_shape[1], :]
        return self.dec_out(nn.relu(self.dec_dense1(z)))


class PartsPerceptorNet(nn.Module):
    """One `PerceptorNet` per symbol part; the head is the parts' heads concatenated.

    The baseline b_phi is the first part's; with `decoder=True` the first part's
    network also carries the decoder of the whole (concatenated) latent.

    Attributes:
        obs_shape: one observation's shape (see `PerceptorNet`).
        part_outputs: the head size of each part, in order (P = their sum).
        conv_features, hidden, decoder, latent_size, head_scale: as in `PerceptorNet`.

    Example:
        >>> net = PartsPerceptorNet(obs_shape=(3,), part_outputs=(4, 3), hidden=8)
        >>> params = net.init(jax.random.key(0), jnp.zeros((1, 3)))
        >>> [x.shape for x in net.apply(params, jnp.zeros((5, 3)))]
        [(5, 7), (5,)]
    """

    obs_shape: tuple[int, ...]
    part_outputs: tuple[int, ...]
    conv_features: Sequence[int] = (16, 32, 32)
    hidden: int = 256
    decoder: bool = False
    latent_size: int = 0
    head_scale: float = 0.01

    @property
    def num_outputs(self) -> int:
        return sum(self.part_outputs)

    def setup(self):
        if not self.part_outputs or any(
                isinstance(p, bool) or not isinstance(p, int) or p <= 0 for p in self.part_outputs):
            raise ValueError("PartsPerceptorNet: `part_outputs` must be a non-empty tuple of "
                             f"positive ints, got {self.part_outputs!r}.")
        self.parts = [PerceptorNet(obs_shape=self.obs_shape, num_outputs=p,
                                   conv_features=self.conv_features, hidden=self.hidden,
                                   decoder=self.decoder and i == 0, latent_size=self.latent_size,
                                   head_scale=self.head_scale, name=f"part{i}")
                      for i, p in enumerate(self.part_outputs)]

    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """`obs [B, *obs_shape] -> (head [B, P], baseline [B])`."""
        outs = [part(obs) for part in self.parts]
        return jnp.concatenate([h for h, _ in outs], -1), outs[0][1]

    def decode(self, z: jax.Array) -> jax.Array:
        """The first part's decoder of the whole latent `z [B, Z]` (see `PerceptorNet.decode`)."""
        return self.parts[0].decode(z)
