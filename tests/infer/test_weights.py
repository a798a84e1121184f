"""Tests of the weight statistics, weighted quantiles and resampling against numpy references."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import infer
from jaxabs.testing import check_jit_vmap


def _np_stats(log_w):
    log_w = np.asarray(log_w, np.float64)
    w = np.exp(log_w - log_w.max())
    p = w / w.sum()
    n = log_w.shape[0]
    log_z = np.log(np.mean(np.exp(log_w - log_w.max()))) + log_w.max()
    wz = w / w.mean()  # w_i / Z_hat
    se = np.std(wz, ddof=1) / np.sqrt(n)  # relative std error of Z_hat = se of log Z_hat
    return np.log(p), 1.0 / np.sum(p**2), log_z, se


def test_weight_stats_matches_numpy(key):
    log_w = 3.0 * jax.random.normal(key, (500,)) - 40.0
    st = infer.weight_stats(log_w)
    log_p, ess, log_z, se = _np_stats(log_w)
    np.testing.assert_allclose(st.log_normalized_weights, log_p, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(st.ess, ess, rtol=1e-4)
    np.testing.assert_allclose(st.log_evidence, log_z, rtol=1e-5)
    np.testing.assert_allclose(st.log_evidence_stderr, se, rtol=1e-3)


def test_weight_stats_extremes():
    equal = infer.weight_stats(jnp.full((10,), -2.0))
    np.testing.assert_allclose(equal.ess, 10.0, rtol=1e-6)
    np.testing.assert_allclose(equal.log_evidence, -2.0, rtol=1e-6)
    np.testing.assert_allclose(equal.log_evidence_stderr, 0.0, atol=1e-3)
    one = infer.weight_stats(jnp.array([0.0, -jnp.inf, -jnp.inf, -jnp.inf]))
    np.testing.assert_allclose(one.ess, 1.0, rtol=1e-6)
    np.testing.assert_allclose(one.log_evidence, np.log(0.25), rtol=1e-6)
    np.testing.assert_allclose(one.log_evidence_stderr, 1.0, rtol=1e-6)  # sqrt((4-1)/3)


def test_weight_stats_jit_vmap(key):
    k1, k2 = jax.random.split(key)
    check_jit_vmap(infer.weight_stats,
                   [(jax.random.normal(k1, (64,)),), (jax.random.normal(k2, (64,)),)])


def test_weighted_mean_and_stderr_match_numpy(key):
    k1, k2 = jax.random.split(key)
    log_w = jax.random.normal(k1, (300,))
    vals = jax.random.normal(k2, (300, 2))
    log_p = infer.weight_stats(log_w).log_normalized_weights
    mean, se = infer.weighted_mean({"a": vals, "b": vals[:, 0] > 0}, log_p, with_stderr=True)
    p = np.exp(np.asarray(log_p, np.float64))
    v = np.asarray(vals, np.float64)
    ref = p @ v
    np.testing.assert_allclose(mean["a"], ref, rtol=1e-5)
    np.testing.assert_allclose(se["a"], np.sqrt((p**2) @ (v - ref) ** 2), rtol=1e-4)
    np.testing.assert_allclose(mean["b"], p @ (v[:, 0] > 0), rtol=1e-5)
    with pytest.raises(ValueError, match=r"must be an array of shape \[\d+, \.\.\.\]"):
        infer.weighted_mean(vals[:10], log_p)


def test_weighted_quantile_equal_weights_is_numpy_inverted_cdf(key):
    k1, k2 = jax.random.split(key)
    vals = jax.random.normal(k1, (101, 3))
    q = jax.random.uniform(k2, (7,))
    got = jax.jit(infer.weighted_quantile)(vals, jnp.full((101,), -np.log(101.0)), q)
    ref = np.quantile(np.asarray(vals), np.asarray(q), axis=0, method="inverted_cdf")
    np.testing.assert_allclose(got, ref, rtol=1e-6)
    assert infer.weighted_quantile(vals[:, 0], jnp.zeros(101), 0.5).shape == ()


def test_weighted_quantile_integer_weights_is_repetition(key):
    """Integer weights c_i equal repeating value i c_i times (brute force)."""
    k1, k2, k3 = jax.random.split(key, 3)
    vals = np.asarray(jax.random.normal(k1, (40,)))
    counts = np.array(jax.random.randint(k2, (40,), 0, 5))
    counts[0] = 1
    q = np.asarray(jax.random.uniform(k3, (9,)))
    got = jax.jit(infer.weighted_quantile)(
        jnp.asarray(vals), jnp.log(jnp.asarray(counts, jnp.float32)), jnp.asarray(q))
    ref = np.quantile(np.repeat(vals, counts), q, method="inverted_cdf")
    np.testing.assert_allclose(got, ref, rtol=1e-6)


def test_weighted_quantile_jit_vmap(key):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    q = jnp.array([0.1, 0.5, 0.9])
    check_jit_vmap(infer.weighted_quantile,
                   [(jax.random.normal(k1, (50,)), jax.random.normal(k2, (50,)), q),
                    (jax.random.normal(k3, (50,)), jax.random.normal(k4, (50,)), q)],
                   in_axes=(0, 0, None))


def test_systematic_resampling_counts_are_floor_or_ceil(key):
    k1, k2 = jax.random.split(key)
    log_p = infer.weight_stats(2.0 * jax.random.normal(k1, (30,))).log_normalized_weights
    m = 1000
    idx = infer.resample_indices(k2, log_p, m)
    assert idx.shape == (m,) and idx.dtype == jnp.int32
    counts = np.bincount(np.asarray(idx), minlength=30)
    expected = m * np.exp(np.asarray(log_p, np.float64))
    assert np.all(counts >= np.floor(expected) - 1e-6)
    assert np.all(counts <= np.ceil(expected) + 1e-6)


def test_multinomial_resampling_frequencies(key):
    log_p = jnp.log(jnp.array([0.1, 0.2, 0.3, 0.4]))
    idx = infer.resample_indices(key, log_p, 40_000, method="multinomial")
    freq = np.bincount(np.asarray(idx), minlength=4) / 40_000
    se = np.sqrt(np.array([0.1, 0.2, 0.3, 0.4]) * 0.9 / 40_000)
    np.testing.assert_array_less(np.abs(freq - [0.1, 0.2, 0.3, 0.4]), 4 * se + 1e-9)


def test_resample_jit_vmap(key):
    k1, k2 = jax.random.split(key)
    log_p = jnp.log(jnp.array([0.1, 0.2, 0.3, 0.4]))
    check_jit_vmap(lambda k, lp: infer.resample_indices(k, lp, 16), [(k1, log_p), (k2, log_p)])


def test_bad_inputs():
    with pytest.raises(ValueError, match="log_weights"):
        infer.weight_stats(jnp.zeros((3, 2)))
    with pytest.raises(TypeError, match="log_weights"):
        infer.weight_stats(jnp.zeros(3, jnp.int32))
    with pytest.raises(ValueError, match="method"):
        infer.resample_indices(jax.random.key(0), jnp.zeros(3), 4, method="stratified-ish")
    with pytest.raises(ValueError, match="num_draws"):
        infer.resample_indices(jax.random.key(0), jnp.zeros(3), 0)
    with pytest.raises(ValueError, match="`q`"):
        infer.weighted_quantile(jnp.zeros(3), jnp.zeros(3), jnp.zeros((2, 2)))
