"""NaN / +inf log-weights (issue 24): raised by default, masked and counted on request;
strict arguments of `Importance`, `enumerate_site` and the weight statistics."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
import pytest

from jaxabs import infer


def _broken(bad_value):
    def model():
        theta = numpyro.sample("theta", dist.Uniform(0.0, 1.0))
        numpyro.factor("f", jnp.where(theta > 0.75, bad_value, 0.0))
        return theta

    return model


@pytest.mark.parametrize("bad", [jnp.nan, jnp.inf])
def test_nan_or_inf_log_weights_raise_by_default(bad):
    imp = infer.Importance(_broken(bad), num_samples=64)
    with pytest.raises(ValueError, match=r"Importance\.run: \d+ of 64 log-weights are NaN or "
                       r"\+inf .*nonfinite='mask'"):
        imp.run(jax.random.key(0))
    with pytest.raises(ValueError, match=r"Importance\.draw: \d+ of 64"):
        imp.draw(jax.random.key(0))


def test_mask_drops_and_counts_them():
    res = infer.Importance(_broken(jnp.nan), num_samples=400, nonfinite="mask").run(
        jax.random.key(1))
    theta = np.asarray(res.samples["theta"])
    assert int(res.num_masked) == int((theta > 0.75).sum()) > 0
    assert np.isfinite(float(res.ess)) and np.isfinite(float(res.log_evidence))
    # The kept samples are the theta <= 0.75 ones with equal weight: the mean is theirs.
    np.testing.assert_allclose(float(res.expectation()["theta"]), theta[theta <= 0.75].mean(),
                               rtol=1e-5)
    np.testing.assert_allclose(float(res.log_evidence), np.log((theta <= 0.75).mean()),
                               rtol=1e-5)
    clean = infer.Importance(infer.coin_flip_model, num_samples=16).run(jax.random.key(0), 1.0)
    assert int(clean.num_masked) == 0


def test_strict_importance_arguments():
    m = infer.coin_flip_model
    for kw, exc, msg in [
        ({"num_samples": "100"}, TypeError, r"`num_samples` must be an int, got str '100'"),
        ({"num_samples": 2.7}, TypeError, r"`num_samples` must be an int \(a float is never"),
        ({"num_samples": True}, TypeError, r"`num_samples` must be an int, not a bool"),
        ({"num_samples": 0}, ValueError, r"`num_samples` must be an int >= 1"),
        ({"num_samples": 4, "batch_size": 1.5}, TypeError, r"`batch_size` must be an int"),
        ({"num_samples": 4, "nonfinite": "ignore"}, ValueError,
         r"`nonfinite` must be one of 'raise', 'mask'"),
        ({"num_samples": 4, "shard": 1}, TypeError, r"`shard` must be a bool"),
        ({"num_samples": 4, "params": [1]}, TypeError, r"`params` must be a dict"),
    ]:
        with pytest.raises(exc, match=r"Importance: " + msg):
            infer.Importance(m, **kw)
    imp = infer.Importance(m, num_samples=8)
    with pytest.raises(ValueError, match=r"Importance\.run: `key` must be one PRNG key, not a "
                       r"batch"):
        imp.run(jax.random.split(jax.random.key(0), 2), 1.0)
    with pytest.raises(ValueError, match="not a batch"):
        imp.run(jax.random.split(jax.random.PRNGKey(0), 2), 1.0)
    with pytest.raises(TypeError, match=r"`args\[0\]` must be real \(complex data is never"):
        imp.run(jax.random.key(0), np.complex64(1.0))
    with pytest.raises(TypeError, match=r"`args\[0\]` must be an array, a number or None"):
        imp.run(jax.random.key(0), "1.0")


def test_weight_functions_refuse_nan_and_bad_arguments():
    with pytest.raises(ValueError, match=r"weight_stats: `log_weights` must not hold NaN or "
                       r"\+inf .*got 1 of 3 \(first at index 1\)"):
        infer.weight_stats(jnp.array([0.0, jnp.nan, -jnp.inf]))
    assert float(infer.weight_stats(jnp.array([0.0, -jnp.inf])).ess) == 1.0
    lp = jnp.log(jnp.full(4, 0.25))
    with pytest.raises(ValueError, match=r"weighted_quantile: `q` must be levels in \[0, 1\]"):
        infer.weighted_quantile(jnp.arange(4.0), lp, 1.5)
    with pytest.raises(ValueError, match=r"weighted_quantile: `q` must be finite"):
        infer.weighted_quantile(jnp.arange(4.0), lp, jnp.nan)
    with pytest.raises(TypeError, match=r"resample_indices: `num_draws` must be an int, not a"):
        infer.resample_indices(jax.random.key(0), lp, True)
    with pytest.raises(ValueError, match=r"resample_indices: `key` must be one PRNG key"):
        infer.resample_indices(jax.random.split(jax.random.key(0), 3), lp, 2)
    with pytest.raises(TypeError, match=r"weighted_mean: `values` must be real arrays"):
        infer.weighted_mean(jnp.ones(4, jnp.complex64), lp)
    with pytest.raises(TypeError, match=r"weight_stats: `log_weights` must be real floating"):
        infer.weight_stats(jnp.ones(3, jnp.complex64))


def test_enumerate_site_checks_and_nonfinite():
    def model():
        z = numpyro.sample("z", dist.Bernoulli(0.5))
        theta = numpyro.sample("theta", dist.Uniform(0.0, 1.0))
        numpyro.factor("f", jnp.where(theta > 0.9, jnp.nan, 0.0) + z)

    with pytest.raises(ValueError, match=r"log-weights are NaN or \+inf"):
        infer.enumerate_site(jax.random.key(0), model, "z", [0.0, 1.0], num_samples=64)
    with pytest.raises(ValueError, match=r"log-weights are NaN or \+inf"):
        infer.enumerate_site(jax.random.key(0), model, "z", [0.0, 1.0], num_samples=64,
                             vectorized=True)
    res = infer.enumerate_site(jax.random.key(0), model, "z", [0.0, 1.0], num_samples=256,
                               nonfinite="mask")
    post = np.exp(np.asarray(res.log_probs))
    np.testing.assert_allclose(post, [1 / (1 + np.e), np.e / (1 + np.e)], atol=0.05)
    with pytest.raises(TypeError, match=r"enumerate_site: `values` must be a real array"):
        infer.enumerate_site(jax.random.key(0), model, "z", [1j], num_samples=4)
    with pytest.raises(TypeError, match=r"enumerate_site: `site` must be a non-empty str"):
        infer.enumerate_site(jax.random.key(0), model, 3, [0.0], num_samples=4)
