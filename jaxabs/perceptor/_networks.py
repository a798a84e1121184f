"""Perceptor networks (flax): a shared trunk with a symbol head, a baseline head, a decoder.

Letters: B batch, H, W, C image, P head outputs, Z latent size.

`PerceptorNet` is the thesis's Fig. 24 architecture: stride-2 convolutions shared
by the perceptor psi_theta (head of P raw outputs, see `_symbols`) and the
baseline b_phi (a scalar), with an optional transposed-convolution decoder
omega_v (Fig. 28) for the autoencoding perceptor. Vector observations get an
MLP trunk instead, so the same network adapts to any env's observation shape.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

__all__ = ["PerceptorNet"]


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
