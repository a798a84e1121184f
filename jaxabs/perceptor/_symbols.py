"""Latent symbol spaces of a perceptor: diagonal Gaussian or independent categoricals.

Letters: ... any leading batch axes, P head outputs, S symbols, E noise size.

A symbol space turns the perceptor head's raw outputs `head [..., P]` into a
distribution `psi(sigma | s)`: `sample` draws symbols together with the noise
that made them, `log_prob` scores them (eq. 40), and `relaxed` rebuilds a
differentiable (reparameterised) version of the *same* sample from that noise,
which feeds the decoder of an autoencoding perceptor (eq. 44-45).

References: thesis sec. 4.4.4-4.4.5, 4.5.1.3 (Gaussian), 4.5.2.3 (categorical,
Gumbel-softmax).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from jaxabs import _validate as _v

__all__ = ["CategoricalSymbols", "GaussianSymbols"]

_LOG_2PI = math.log(2.0 * math.pi)


@dataclasses.dataclass(frozen=True)
class GaussianSymbols:
    """`dim` real symbols with a diagonal Gaussian `N(mu(s), diag(std(s)^2))`.

    The head emits `[mu, log_std]` (P = 2 dim); `log_std` is clipped to
    `[min_log_std, max_log_std]` and offset by `init_log_std`.

    Example:
        >>> sp = GaussianSymbols(4)
        >>> sym, noise = sp.sample(jax.random.key(0), jnp.zeros((3, 8)))
        >>> sym.shape, sp.log_prob(jnp.zeros((3, 8)), sym).shape
        ((3, 4), (3,))
    """

    dim: int
    init_log_std: float = 0.0
    min_log_std: float = -5.0
    max_log_std: float = 2.0

    def __post_init__(self):
        if isinstance(self.dim, bool) or not isinstance(self.dim, int) or self.dim <= 0:
            raise ValueError(f"GaussianSymbols: `dim` must be a positive int, got {self.dim!r}.")
        for name in ("init_log_std", "min_log_std", "max_log_std"):
            _v.check_float("GaussianSymbols", name, getattr(self, name))
        if not self.min_log_std <= self.init_log_std <= self.max_log_std:
            raise ValueError("GaussianSymbols: need `min_log_std` <= `init_log_std` <= "
                             f"`max_log_std`, got {self.min_log_std}, {self.init_log_std}, "
                             f"{self.max_log_std}.")

    @property
    def num_outputs(self) -> int:
        """P, the head size."""
        return 2 * self.dim

    @property
    def symbol_shape(self) -> tuple[int, ...]:
        return (self.dim,)

    @property
    def noise_size(self) -> int:
        return self.dim

    @property
    def latent_size(self) -> int:
        """Size of the decoder's input `relaxed(...)`."""
        return self.dim

    def _check(self, head: jax.Array) -> None:
        if head.shape[-1] != self.num_outputs:
            raise ValueError(f"GaussianSymbols({self.dim}): `head` must end in "
                             f"{self.num_outputs}, got shape {head.shape}.")

    def params(self, head: jax.Array) -> tuple[jax.Array, jax.Array]:
        """`(mean [..., S], log_std [..., S])`."""
        self._check(head)
        mean, log_std = jnp.split(head, 2, axis=-1)
        log_std = jnp.clip(log_std + self.init_log_std, self.min_log_std, self.max_log_std)
        return mean, log_std

    def sample(self, key: jax.Array, head: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Draws `(symbols [..., S] float32, noise [..., S])` with `symbols = mu + std * noise`."""
        mean, log_std = self.params(head)
        noise = jax.random.normal(key, mean.shape, mean.dtype)
        return mean + jnp.exp(log_std) * noise, noise

    def log_prob(self, head: jax.Array, symbols: jax.Array) -> jax.Array:
        """`log psi(symbols | s)` summed over symbols, `[...]`."""
        mean, log_std = self.params(head)
        z = (symbols - mean) * jnp.exp(-log_std)
        return jnp.sum(-0.5 * z**2 - log_std - 0.5 * _LOG_2PI, axis=-1)

    def entropy(self, head: jax.Array) -> jax.Array:
        """Differential entropy `[...]`."""
        _, log_std = self.params(head)
        return jnp.sum(log_std + 0.5 * (_LOG_2PI + 1.0), axis=-1)

    def mode(self, head: jax.Array) -> jax.Array:
        """The most likely symbols (the mean) `[..., S]`."""
        return self.params(head)[0]

    def std(self, head: jax.Array) -> jax.Array:
        """Standard deviations `[..., S]`."""
        return jnp.exp(self.params(head)[1])

    def relaxed(self, head: jax.Array, noise: jax.Array, temperature: float = 1.0) -> jax.Array:
        """Reparameterised sample `mu + std * noise` (differentiable in `head`), `[..., S]`."""
        del temperature
        mean, log_std = self.params(head)
        return mean + jnp.exp(log_std) * noise


@dataclasses.dataclass(frozen=True)
class CategoricalSymbols:
    """Independent categorical symbols with `sizes[i]` values each (e.g. `(5, 5, 4)`).

    The head emits concatenated logits (P = sum(sizes)); symbols are int32
    indices `[..., len(sizes)]`; the relaxed sample is a straight-through
    Gumbel-softmax one-hot `[..., sum(sizes)]` built from the same Gumbel noise.

    Example:
        >>> sp = CategoricalSymbols((5, 4))
        >>> sym, _ = sp.sample(jax.random.key(0), jnp.zeros((2, 9)))
        >>> sym.shape, sym.dtype
        ((2, 2), dtype('int32'))
    """

    sizes: tuple[int, ...]

    def __post_init__(self):
        if not isinstance(self.sizes, (int, tuple, list)):
            _v.fail("CategoricalSymbols", "sizes", "an int or a tuple of ints >= 2", self.sizes,
                    exc=TypeError)
        sizes = tuple(self.sizes) if not isinstance(self.sizes, int) else (self.sizes,)
        if not sizes or any(isinstance(s, bool) or (not isinstance(s, int)) or s < 2
                            for s in sizes):
            raise ValueError(f"CategoricalSymbols: `sizes` must be ints >= 2, got {self.sizes!r}.")
        object.__setattr__(self, "sizes", sizes)

    @property
    def num_outputs(self) -> int:
        return sum(self.sizes)

    @property
    def symbol_shape(self) -> tuple[int, ...]:
        return (len(self.sizes),)

    @property
    def noise_size(self) -> int:
        return sum(self.sizes)

    @property
    def latent_size(self) -> int:
        return sum(self.sizes)

    def _split(self, x: jax.Array) -> list[jax.Array]:
        if x.shape[-1] != self.num_outputs:
            raise ValueError(f"CategoricalSymbols{self.sizes}: `head` must end in "
                             f"{self.num_outputs}, got shape {x.shape}.")
        cuts = [sum(self.sizes[:i]) for i in range(1, len(self.sizes))]
        return jnp.split(x, cuts, axis=-1)

    def logits(self, head: jax.Array) -> list[jax.Array]:
        """Normalised log-probabilities, one `[..., sizes[i]]` array per symbol."""
        return [jax.nn.log_softmax(g, axis=-1) for g in self._split(head)]

    def sample(self, key: jax.Array, head: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Draws `(symbols [..., len(sizes)] int32, gumbel noise [..., sum(sizes)])`."""
        noise = jax.random.gumbel(key, head.shape, head.dtype)
        perturbed = self._split(head + noise)
        return jnp.stack([jnp.argmax(p, axis=-1) for p in perturbed], -1).astype(jnp.int32), noise

    def log_prob(self, head: jax.Array, symbols: jax.Array) -> jax.Array:
        """`log psi(symbols | s)` summed over symbols, `[...]`."""
        lps = self.logits(head)
        out = [jnp.take_along_axis(lp, symbols[..., i : i + 1].astype(jnp.int32), -1)[..., 0]
               for i, lp in enumerate(lps)]
        return sum(out)

    def entropy(self, head: jax.Array) -> jax.Array:
        return sum(-jnp.sum(jnp.exp(lp) * lp, axis=-1) for lp in self.logits(head))

    def mode(self, head: jax.Array) -> jax.Array:
        return jnp.stack([jnp.argmax(g, -1) for g in self._split(head)], -1).astype(jnp.int32)

    def probs(self, head: jax.Array) -> jax.Array:
        """Concatenated probabilities `[..., sum(sizes)]`."""
        return jnp.concatenate([jnp.exp(lp) for lp in self.logits(head)], -1)

    def relaxed(self, head: jax.Array, noise: jax.Array, temperature: float = 1.0) -> jax.Array:
        """Straight-through Gumbel-softmax one-hots `[..., sum(sizes)]` of the sampled symbols."""
        outs = []
        for g in self._split(head + noise):
            soft = jax.nn.softmax(g / temperature, axis=-1)
            hard = jax.nn.one_hot(jnp.argmax(g, -1), g.shape[-1], dtype=soft.dtype)
            outs.append(soft + jax.lax.stop_gradient(hard - soft))
        return jnp.concatenate(outs, -1)
