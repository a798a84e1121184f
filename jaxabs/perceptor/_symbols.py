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

__all__ = ["CategoricalSymbols", "GaussianSymbols", "MixedSymbols"]

_LOG_2PI = math.log(2.0 * math.pi)


@dataclasses.dataclass(frozen=True)
class GaussianSymbols:
    """`dim` real symbols with a diagonal Gaussian `N(mu(s), diag(std(s)^2))`.

    The head emits `[mu, raw]` (P = 2 dim). With `std_floor == 0` (the thesis's
    literal parameterisation, `GaussianSymbols(dim, std_floor=0.0)`)
    `log_std = clip(raw + init_log_std, min_log_std, max_log_std)`; with `std_floor > 0`,
    `std = std_floor + softplus(raw + c)` (`c` chosen so that `raw = 0` gives
    `exp(init_log_std)`), capped at `exp(max_log_std)`:
    the std can never collapse below the floor, so `1 / std^2` in the score stays
    bounded, and its gradient never dies at a clip (the default, floor 0.1; `min_log_std`
    then plays no part).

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
    std_floor: float = 0.1

    def __post_init__(self):
        if isinstance(self.dim, bool) or not isinstance(self.dim, int) or self.dim <= 0:
            raise ValueError(f"GaussianSymbols: `dim` must be a positive int, got {self.dim!r}.")
        for name in ("init_log_std", "min_log_std", "max_log_std"):
            _v.check_float("GaussianSymbols", name, getattr(self, name))
        if not self.min_log_std <= self.init_log_std <= self.max_log_std:
            raise ValueError("GaussianSymbols: need `min_log_std` <= `init_log_std` <= "
                             f"`max_log_std`, got {self.min_log_std}, {self.init_log_std}, "
                             f"{self.max_log_std}.")
        if not (isinstance(self.std_floor, (int, float)) and 0.0 <= self.std_floor
                < math.exp(self.init_log_std)):
            raise ValueError("GaussianSymbols: `std_floor` must be in [0, exp(init_log_std)), "
                             f"got {self.std_floor!r}.")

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
        mean, raw = jnp.split(head, 2, axis=-1)
        if self.std_floor > 0:
            offset = math.log(math.expm1(math.exp(self.init_log_std) - self.std_floor))
            std = self.std_floor + jax.nn.softplus(raw + offset)
            return mean, jnp.minimum(jnp.log(std), self.max_log_std)
        log_std = jnp.clip(raw + self.init_log_std, self.min_log_std, self.max_log_std)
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


@dataclasses.dataclass(frozen=True)
class MixedSymbols:
    """Several symbol spaces side by side, e.g. Gaussian positions and a categorical shape.

    `parts` are `GaussianSymbols` / `CategoricalSymbols`; the head is their heads
    concatenated, the symbols their symbols concatenated as float32 (categorical
    indices as exact small floats), so a program sees one `[..., S]` array with
    `S = sum(len(part symbols))`.

    Example:
        >>> sp = MixedSymbols((GaussianSymbols(2), CategoricalSymbols((3,))))
        >>> sym, _ = sp.sample(jax.random.key(0), jnp.zeros((5, sp.num_outputs)))
        >>> sym.shape, sp.log_prob(jnp.zeros((5, 7)), sym).shape
        ((5, 3), (5,))
    """

    parts: tuple

    def __post_init__(self):
        parts = tuple(self.parts)
        if not parts or not all(isinstance(p, (GaussianSymbols, CategoricalSymbols))
                                for p in parts):
            raise ValueError("MixedSymbols: `parts` must be a non-empty sequence of "
                             f"GaussianSymbols / CategoricalSymbols, got {self.parts!r}.")
        object.__setattr__(self, "parts", parts)

    @property
    def num_outputs(self) -> int:
        return sum(p.num_outputs for p in self.parts)

    @property
    def symbol_shape(self) -> tuple[int, ...]:
        return (sum(p.symbol_shape[0] for p in self.parts),)

    @property
    def noise_size(self) -> int:
        return sum(p.noise_size for p in self.parts)

    @property
    def latent_size(self) -> int:
        return sum(p.latent_size for p in self.parts)

    def _cut(self, x: jax.Array, sizes: list[int], what: str) -> list[jax.Array]:
        if x.shape[-1] != sum(sizes):
            raise ValueError(f"MixedSymbols: `{what}` must end in {sum(sizes)}, got shape "
                             f"{x.shape}.")
        cuts = [sum(sizes[:i]) for i in range(1, len(sizes))]
        return jnp.split(x, cuts, axis=-1)

    def _heads(self, head):
        return self._cut(head, [p.num_outputs for p in self.parts], "head")

    def _syms(self, symbols):
        return self._cut(symbols, [p.symbol_shape[0] for p in self.parts], "symbols")

    def sample(self, key: jax.Array, head: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Draws `(symbols [..., S] float32, noise [..., E])`, each part with its own key."""
        outs = [p.sample(k, h) for p, k, h in zip(
            self.parts, jax.random.split(key, len(self.parts)), self._heads(head), strict=True)]
        return (jnp.concatenate([s.astype(jnp.float32) for s, _ in outs], -1),
                jnp.concatenate([n for _, n in outs], -1))

    def log_prob(self, head: jax.Array, symbols: jax.Array) -> jax.Array:
        return sum(p.log_prob(h, s) for p, h, s in zip(
            self.parts, self._heads(head), self._syms(symbols), strict=True))

    def entropy(self, head: jax.Array) -> jax.Array:
        return sum(p.entropy(h) for p, h in zip(self.parts, self._heads(head), strict=True))

    def mode(self, head: jax.Array) -> jax.Array:
        return jnp.concatenate([p.mode(h).astype(jnp.float32) for p, h in zip(
            self.parts, self._heads(head), strict=True)], -1)

    def relaxed(self, head: jax.Array, noise: jax.Array, temperature: float = 1.0) -> jax.Array:
        noises = self._cut(noise, [p.noise_size for p in self.parts], "noise")
        return jnp.concatenate([p.relaxed(h, n, temperature) for p, h, n in zip(
            self.parts, self._heads(head), noises, strict=True)], -1)
