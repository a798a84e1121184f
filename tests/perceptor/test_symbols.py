"""Symbol spaces: log-probabilities vs scipy, sampling, reparameterised samples."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from jaxabs import perceptor as pc
from jaxabs.testing import check_jit_vmap

Z_MC = 4.5  # Monte Carlo tolerances: this many standard errors


def test_gaussian_log_prob_and_entropy_vs_scipy(key):
    sp = pc.GaussianSymbols(3, std_floor=0.0)  # the head's second half is log std
    k1, k2 = jax.random.split(key)
    head = jax.random.normal(k1, (5, 6))
    x = jax.random.normal(k2, (5, 3))
    mean, log_std = np.asarray(head[:, :3]), np.asarray(head[:, 3:])
    want = scipy.stats.norm(mean, np.exp(log_std)).logpdf(np.asarray(x)).sum(-1)
    np.testing.assert_allclose(sp.log_prob(head, x), want, rtol=1e-5)
    np.testing.assert_allclose(sp.entropy(head),
                               scipy.stats.norm(mean, np.exp(log_std)).entropy().sum(-1), rtol=1e-5)


def test_gaussian_sample_moments_and_relaxed(key):
    sp = pc.GaussianSymbols(2, std_floor=0.0)
    head = jnp.broadcast_to(jnp.array([1.0, -2.0, np.log(0.5), 0.0]), (20000, 4))
    sym, noise = sp.sample(key, head)
    # Monte Carlo tolerances: Z_MC = 4.5 standard errors (two-sided p = 7e-6 a comparison);
    # SE(mean) = std / sqrt(N), SE(std) / std = 1 / sqrt(2 N) (Gaussian). Seeds 0-4 pass.
    n, std = 20000, np.array([0.5, 1.0])
    assert np.all(np.abs(np.asarray(sym.mean(0)) - [1.0, -2.0]) < Z_MC * std / np.sqrt(n))
    np.testing.assert_allclose(sym.std(0), std, rtol=Z_MC / np.sqrt(2 * n))
    np.testing.assert_allclose(sp.relaxed(head, noise), sym, rtol=1e-6)
    np.testing.assert_allclose(sp.mode(head)[0], [1.0, -2.0])


def test_categorical_log_prob_sample_and_relaxed(key):
    sp = pc.CategoricalSymbols((3, 2))
    logits = jnp.array([0.0, 1.0, 2.0, 0.5, -0.5])
    head = jnp.broadcast_to(logits, (30000, 5))
    sym, noise = sp.sample(key, head)
    assert sym.shape == (30000, 2) and sym.dtype == jnp.int32
    p0 = np.exp(logits[:3]) / np.exp(logits[:3]).sum()
    freq = np.bincount(np.asarray(sym[:, 0]), minlength=3) / 30000
    se = np.sqrt(p0 * (1 - p0) / 30000)  # binomial standard error of each frequency
    assert np.all(np.abs(freq - p0) < Z_MC * se), (freq, p0, se)
    lp = sp.log_prob(head[:2], jnp.array([[2, 0], [0, 1]]))
    p1 = np.exp(logits[3:]) / np.exp(logits[3:]).sum()
    np.testing.assert_allclose(lp, [np.log(p0[2] * p1[0]), np.log(p0[0] * p1[1])], rtol=1e-5)
    ent = -(p0 * np.log(p0)).sum() - (p1 * np.log(p1)).sum()
    np.testing.assert_allclose(sp.entropy(head[:1]), [ent], rtol=1e-5)
    z = sp.relaxed(head[:100], noise[:100])
    np.testing.assert_array_equal(jnp.argmax(z[:, :3], -1), sym[:100, 0])
    np.testing.assert_allclose(z.sum(-1), 2.0, rtol=1e-5)
    g = jax.grad(lambda h: sp.relaxed(h, noise[:4])[:, 0].sum())(head[:4])
    assert float(jnp.abs(g).sum()) > 0  # straight-through: gradients reach the logits


def test_symbols_jit_vmap(key):
    sp = pc.GaussianSymbols(4)
    ks = jax.random.split(key, 2)
    check_jit_vmap(lambda k, h: sp.sample(k, h), [(ks[0], jnp.zeros((3, 8))),
                                                  (ks[1], jnp.ones((3, 8)))])


def test_bad_symbol_specs():
    with pytest.raises(ValueError, match="dim"):
        pc.GaussianSymbols(0)
    with pytest.raises(ValueError, match="sizes"):
        pc.CategoricalSymbols((1, 3))
    with pytest.raises(ValueError, match="head"):
        pc.GaussianSymbols(2).log_prob(jnp.zeros((1, 3)), jnp.zeros((1, 2)))


def test_mixed_symbols_on_time_major_batches(key):
    # make_loss calls log_prob/entropy on [T, N, P] heads: the parts are cut on the last axis.
    g, c = pc.GaussianSymbols(1, std_floor=0.0), pc.CategoricalSymbols((3,))
    sp = pc.MixedSymbols((g, c))
    head = jax.random.normal(key, (2, 4, sp.num_outputs))          # [T=2, N=4, 2 + 3]
    sym = jnp.concatenate([jnp.full((2, 4, 1), 0.5), jnp.ones((2, 4, 1))], -1)
    lp = sp.log_prob(head, sym)
    assert lp.shape == (2, 4)
    mu = np.asarray(head[..., 0])
    sd = np.exp(np.clip(np.asarray(head[..., 1]), -5.0, 2.0))  # log std clipped to [-5, 2]
    logits = np.asarray(head[..., 2:], np.float64)
    log_p1 = logits[..., 1] - np.log(np.exp(logits).sum(-1))
    np.testing.assert_allclose(lp, scipy.stats.norm(mu, sd).logpdf(0.5) + log_p1, rtol=1e-5)
    assert sp.entropy(head).shape == (2, 4)
    with pytest.raises(ValueError, match=r"MixedSymbols: `head` must end in 5, got shape "
                                         r"\(2, 4, 4\)"):
        sp.log_prob(head[..., :4], sym)
