"""Known answers for `ImportanceResult`'s accessors, scaled sites and raw keys, and the exact
error messages of the weight utilities and `enumerate_site` (issue 27)."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
import pytest
from scipy import stats

from jaxabs import infer

N = 64


def _tilted(scale=None):
    """theta ~ N(0, 1); y = 1 observed from N(theta, 1), its log-density times `scale`."""
    def model():
        theta = numpyro.sample("theta", dist.Normal(0.0, 1.0))
        if scale is None:
            numpyro.sample("y", dist.Normal(theta, 1.0), obs=1.0)
        else:
            with numpyro.handlers.scale(scale=scale):
                numpyro.sample("y", dist.Normal(theta, 1.0), obs=1.0)
        return 2.0 * theta
    return model


def test_result_accessors_and_scaled_observations_by_hand(key):
    # prior proposal: log w_i = scale * log N(1 | theta_i, 1), the prior cancels
    res = infer.Importance(_tilted(2.0), num_samples=N).run(key)
    theta = np.asarray(res.samples["theta"], np.float64)
    want = 2.0 * stats.norm.logpdf(1.0, theta, 1.0)
    np.testing.assert_allclose(res.log_weights, want, rtol=1e-5, atol=1e-5)  # float32
    assert res.num_samples == N
    w = np.exp(want - np.logaddexp.reduce(want))
    np.testing.assert_allclose(res.weights, w, rtol=1e-4, atol=1e-7)
    # the return value's quantiles are those of 2 theta (a monotone map of the samples)
    q = jnp.array([0.0, 0.5, 1.0])
    q_theta = np.asarray(res.quantile("theta", q))
    np.testing.assert_allclose(res.quantile("_return", q), 2.0 * q_theta, rtol=1e-6)
    assert q_theta[0] == np.float32(theta.min()) and q_theta[2] == np.float32(theta.max())
    with pytest.raises(ValueError, match=re.escape(
            "quantile: unknown `site` 'nope'; known: ['theta'] and '_return'.")):
        res.quantile("nope", 0.5)
    samples, returns = res.resample(jax.random.key(1))          # M defaults to N
    assert samples["theta"].shape == (N,) and returns.shape == (N,)
    np.testing.assert_allclose(returns, 2.0 * samples["theta"], rtol=1e-6)


def test_a_raw_uint32_key_is_the_same_key_as_a_typed_one():
    imp = infer.Importance(_tilted(), num_samples=8)
    raw = imp.run(jax.random.PRNGKey(3))
    typed = imp.run(jax.random.key(3))
    np.testing.assert_array_equal(raw.samples["theta"], typed.samples["theta"])
    np.testing.assert_array_equal(raw.log_weights, typed.log_weights)


def test_a_guide_with_a_transformed_distribution_weights_by_its_density(key):
    """A LogNormal guide (NumPyro samples it with intermediates) for a LogNormal(0, 1)
    prior: log w = log LN(s | 0, 1) - log LN(s | 0.5, 1)."""
    def model():
        numpyro.sample("s", dist.LogNormal(0.0, 1.0))

    def guide():
        numpyro.sample("s", dist.LogNormal(0.5, 1.0))
    res = infer.Importance(model, guide, num_samples=N).run(key)
    s = np.asarray(res.samples["s"], np.float64)
    want = stats.lognorm.logpdf(s, 1.0) - stats.lognorm.logpdf(s, 1.0, scale=np.exp(0.5))
    np.testing.assert_allclose(res.log_weights, want, rtol=1e-4, atol=1e-4)


def test_weight_utility_errors_by_type_and_message(key):
    with pytest.raises(TypeError, match=re.escape(
            "weight_stats: `log_weights` must be a float array [N], got")):
        infer.weight_stats("abc")
    with pytest.raises(ValueError, match=re.escape(
            "weight_stats: `log_weights` must have shape [N]; got shape (2, 2).")):
        infer.weight_stats(jnp.zeros((2, 2)))
    with pytest.raises(ValueError, match=re.escape(
            "weight_stats: `log_weights` must hold at least one weight.")):
        infer.weight_stats(jnp.zeros((0,)))
    lw = jnp.log(jnp.array([0.5, 0.25, 0.25]))
    vals = jnp.array([3.0, 1.0, 2.0])
    with pytest.raises(TypeError, match=re.escape(
            "weighted_quantile: `q` must be a level in [0, 1] or an array of them, not a "
            "bool")):
        infer.weighted_quantile(vals, lw, True)
    for bad in (1.5, -0.25):
        with pytest.raises(ValueError, match=re.escape(
                f"weighted_quantile: `q` must be levels in [0, 1], got {bad}")):
            infer.weighted_quantile(vals, lw, bad)
    # the ends are levels: the smallest and the largest value
    np.testing.assert_array_equal(infer.weighted_quantile(vals, lw, jnp.array([0.0, 1.0])),
                                  [1.0, 3.0])
    with pytest.raises(TypeError, match=re.escape(
            "resample_indices: `method` must be 'systematic' or 'multinomial', got")):
        infer.resample_indices(key, lw, 4, method=3)
    with pytest.raises(ValueError, match=re.escape(
            "resample_indices: `method` must be 'systematic' or 'multinomial'; got 'x'.")):
        infer.resample_indices(key, lw, 4, method="x")


def test_enumerate_site_errors_by_type_and_message(key):
    def model():
        m = numpyro.sample("m", dist.Bernoulli(0.5))
        numpyro.deterministic("d", 2.0 * m)
    with pytest.raises(TypeError, match=re.escape(
            "enumerate_site: `site` must be a non-empty str (a sample site's name), got")):
        infer.enumerate_site(key, model, "", [0.0, 1.0], num_samples=4)
    with pytest.raises(TypeError, match=re.escape(
            "enumerate_site: `values` must be a 1D sequence of numbers, got")):
        infer.enumerate_site(key, model, "m", "01", num_samples=4)
    for bad, shape in (([], "(0,)"), ([[0.0, 1.0]], "(1, 2)")):
        with pytest.raises(ValueError, match=re.escape(
                "enumerate_site: `values` must be a non-empty 1D sequence; got shape "
                f"{shape}.")):
            infer.enumerate_site(key, model, "m", bad, num_samples=4)
    with pytest.raises(ValueError, match=re.escape(
            "enumerate_site: site 'd' is still latent after conditioning.")):
        infer.enumerate_site(key, model, "d", [0.0, 2.0], num_samples=4)
