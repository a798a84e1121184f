"""Known answers for the symbol spaces' sizes, probabilities, relaxed samples and errors
(issue 27): the pieces a perceptor's head, noise and decoder are sized by."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import perceptor as pc

LN2, LN3 = float(np.log(2.0)), float(np.log(3.0))
ATOL = 1e-6  # float32 values of order 1: a few ulp


def test_sizes_of_each_space_and_of_a_mixture():
    g, c = pc.GaussianSymbols(3), pc.CategoricalSymbols((3, 4))
    assert (g.num_outputs, g.symbol_shape, g.noise_size, g.latent_size) == (6, (3,), 3, 3)
    assert (c.num_outputs, c.symbol_shape, c.noise_size, c.latent_size) == (7, (2,), 7, 7)
    assert pc.CategoricalSymbols(5).sizes == (5,)
    m = pc.MixedSymbols((pc.GaussianSymbols(2), pc.CategoricalSymbols((3,)),
                         pc.CategoricalSymbols((2, 4))))
    # head 4 + 3 + 6, symbols 2 + 1 + 2, noise and latent 2 + 3 + 6
    assert (m.num_outputs, m.symbol_shape, m.noise_size, m.latent_size) == (13, (5,), 11, 11)


def test_categorical_probs_are_a_softmax_per_group():
    c = pc.CategoricalSymbols((3, 2))
    head = jnp.array([[0.0, LN2, LN3, 0.0, 0.0]])
    np.testing.assert_allclose(c.probs(head), [[1 / 6, 2 / 6, 3 / 6, 0.5, 0.5]], atol=ATOL)


def test_mixed_relaxed_mode_and_entropy_by_hand():
    m = pc.MixedSymbols((pc.GaussianSymbols(2), pc.CategoricalSymbols((3,)),
                         pc.CategoricalSymbols((2, 4))))
    # Gaussian head (mean 0.5, -1; raw 0: std = 0.1 + softplus(log expm1(0.9)) = 1), then
    # logits (0, 2, 1) and (3, 0 | 0, 0, 5, 1)
    head = jnp.array([[0.5, -1.0, 0.0, 0.0, 0.0, 2.0, 1.0, 3.0, 0.0, 0.0, 0.0, 5.0, 1.0]])
    noise = jnp.array([[1.0, 2.0] + [0.0] * 9])
    # mean + std noise, then straight-through one-hots of the argmax (zero Gumbel noise)
    flat = jnp.array([[0.5, -1.0, 0.0, 0.0] + [0.0] * 9])  # uniform categoricals
    relaxed, mode, entropy = jax.jit(  # one compile, not one per eager op
        lambda h, n, f: (m.relaxed(h, n), m.mode(h), m.entropy(f)))(head, noise, flat)
    want = [[1.5, 1.0, 0, 1, 0, 1, 0, 0, 0, 1, 0]]
    np.testing.assert_allclose(relaxed, want, atol=ATOL)
    np.testing.assert_allclose(mode, [[0.5, -1.0, 1.0, 0.0, 2.0]], atol=ATOL)
    want_h = 2 * 0.5 * (np.log(2 * np.pi) + 1) + LN3 + LN2 + np.log(4.0)
    np.testing.assert_allclose(entropy, [want_h], atol=4 * ATOL)
    with pytest.raises(ValueError, match=re.escape(
            "MixedSymbols: `noise` must end in 11, got shape (1, 10).")):
        m.relaxed(head, noise[:, :10])


def test_symbol_space_errors_name_the_argument():
    with pytest.raises(ValueError, match=re.escape(
            "GaussianSymbols: need `min_log_std` <= `init_log_std` <= `max_log_std`, "
            "got -5.0, 3.0, 2.0.")):
        pc.GaussianSymbols(2, init_log_std=3.0)
    with pytest.raises(TypeError, match=re.escape(
            "CategoricalSymbols: `sizes` must be an int or a tuple of ints >= 2, got")):
        pc.CategoricalSymbols("ab")
    with pytest.raises(ValueError, match=re.escape(
            "CategoricalSymbols(3, 4): `head` must end in 7, got shape (2, 5).")):
        pc.CategoricalSymbols((3, 4)).probs(jnp.zeros((2, 5)))
