"""Tests of `jaxabs.infer.Importance` on models with exact answers (thesis Appendix A)."""

import functools
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
import pytest
from scipy import special, stats

from jaxabs import infer
from jaxabs.testing import assert_trees_close, check_jit_vmap

EXACT_SINGLE = 1.0 - stats.beta.cdf(0.7, 6, 3)  # 0.44823
EXACT_MANY = 1.0 - stats.beta.cdf(0.7, 7, 5)  # 0.21030
FLIPS = jnp.array([1.0, 0.0, 0.0, 1.0])


def _log_beta_fn(a, b):
    return special.betaln(a, b)


def _normal_model(ys):
    """mu ~ N(0, 1), ys_i ~ N(mu, 1): cheap to compile (no rejection sampler)."""
    mu = numpyro.sample("mu", dist.Normal(0.0, 1.0))
    with numpyro.plate("data", ys.shape[0]):
        numpyro.sample("ys", dist.Normal(mu, 1.0), obs=ys)
    return mu > 0.0


def test_exact_answers_are_the_thesis_numbers():
    assert abs(EXACT_SINGLE - 0.44823) < 1e-5
    assert abs(EXACT_MANY - 0.21030) < 1e-5


@pytest.fixture(scope="module")
def coin_result():
    """10^5 prior-proposal samples of the single-flip model (shared by two tests)."""
    return infer.Importance(infer.coin_flip_model, num_samples=100_000).run(
        jax.random.key(0), 1.0)


def test_single_coin_flip_within_three_standard_errors(coin_result):
    res = coin_result
    p, se = res.expectation(lambda z, ret: ret, with_stderr=True)
    assert abs(float(p) - EXACT_SINGLE) < 3 * float(se), (p, se)
    assert 0.0005 < float(se) < 0.005
    # Evidence p(y = 1) = E[theta] = 5 / 8 under the Beta(5, 3) prior.
    assert abs(float(res.log_evidence) - np.log(5 / 8)) < 3 * float(res.log_evidence_stderr)
    assert res.samples["theta"].shape == (100_000,)
    assert res.returns.shape == (100_000,) and res.returns.dtype == jnp.bool_
    assert 0.8 * 100_000 < float(res.ess) <= 100_000


def test_many_coin_flips_within_three_standard_errors(key):
    res = infer.Importance(infer.many_flips_model, num_samples=100_000).run(key, FLIPS)
    p, se = res.expectation(lambda z, ret: ret, with_stderr=True)
    assert abs(float(p) - EXACT_MANY) < 3 * float(se), (p, se)
    log_z = _log_beta_fn(7, 5) - _log_beta_fn(5, 3)
    assert abs(float(res.log_evidence) - log_z) < 3 * float(res.log_evidence_stderr)
    # Posterior quantiles of theta ~ Beta(7, 5).
    q = res.quantile("theta", jnp.array([0.25, 0.5, 0.75]))
    np.testing.assert_allclose(q, stats.beta.ppf([0.25, 0.5, 0.75], 7, 5), atol=0.01)


def test_exact_guide_with_params_gives_equal_weights(key):
    """With the posterior Beta(6, 3) as the guide every weight equals p(y) = 5/8."""

    def guide(y):
        a = numpyro.param("a", 1.0)
        b = numpyro.param("b", 1.0)
        numpyro.sample("theta", dist.Beta(a, b))

    imp = infer.Importance(infer.coin_flip_model, guide, num_samples=20_000,
                           params={"a": jnp.array(6.0), "b": jnp.array(3.0)})
    res = imp.run(key, 1.0)
    np.testing.assert_allclose(res.log_weights, np.log(5 / 8), atol=2e-5)
    np.testing.assert_allclose(res.ess, 20_000.0, rtol=1e-4)
    assert float(res.log_evidence_stderr) < 1e-3
    mean, se = res.expectation(with_stderr=True)
    assert abs(float(mean["theta"]) - 6 / 9) < 3 * float(se["theta"])


@pytest.mark.slow
def test_autoguide_after_svi_init(key):
    """An AutoNormal guide (unconstrained Normal + transform, params from SVI) is accepted."""
    import optax
    from numpyro.infer import SVI, Trace_ELBO
    from numpyro.infer.autoguide import AutoNormal

    guide = AutoNormal(infer.many_flips_model)
    svi = SVI(infer.many_flips_model, guide, optax.adam(1e-2), Trace_ELBO())
    params = svi.get_params(svi.init(key, FLIPS))  # sets the guide up; then a logit-normal
    assert set(params) == {"theta_auto_loc", "theta_auto_scale"}  # proposal near Beta(7, 5):
    params = {"theta_auto_loc": jnp.array(np.log(7 / 5)), "theta_auto_scale": jnp.array(0.7)}
    res = infer.Importance(infer.many_flips_model, guide, num_samples=50_000,
                           params=params).run(jax.random.fold_in(key, 1), FLIPS)
    p, se = res.expectation(lambda z, ret: ret, with_stderr=True)
    assert abs(float(p) - EXACT_MANY) < 3 * float(se)
    log_z = _log_beta_fn(7, 5) - _log_beta_fn(5, 3)
    assert abs(float(res.log_evidence) - log_z) < 3 * float(res.log_evidence_stderr) + 1e-3


def test_factor_and_deterministic_sites(key):
    """theta ~ N(0, 1), factor -theta^2 / (2 s^2): Z = sqrt(s^2 / (1 + s^2)), Var = s^2/(1+s^2)."""
    s2 = 0.5

    def model():
        theta = numpyro.sample("theta", dist.Normal(0.0, 1.0))
        numpyro.deterministic("theta_sq", theta**2)
        numpyro.factor("soft_obs", -0.5 * theta**2 / s2)
        return {"abs": jnp.abs(theta)}

    res = infer.Importance(model, num_samples=50_000).run(key)
    assert set(res.samples) == {"theta", "theta_sq"}
    assert res.returns["abs"].shape == (50_000,)
    var, se = res.expectation(lambda z, ret: z["theta_sq"], with_stderr=True)
    exact_var = s2 / (1 + s2)
    assert abs(float(var) - exact_var) < 3 * float(se)
    assert abs(float(res.log_evidence) - 0.5 * np.log(exact_var)) < \
        3 * float(res.log_evidence_stderr)


def test_chunked_equals_unchunked_and_no_recompile(key):
    calls = []

    def model(ys):
        calls.append(1)
        return _normal_model(ys)

    n = 200
    full = infer.Importance(_normal_model, num_samples=n).run(key, FLIPS)
    chunked = infer.Importance(model, num_samples=n, batch_size=60)  # ragged: 4 chunks of 60
    assert_trees_close(chunked.run(key, FLIPS), full, rtol=1e-6, atol=1e-6, what="chunked")
    n_traces = len(calls)
    other = chunked.run(jax.random.fold_in(key, 1), jnp.array([1.0, 1.0, 1.0, 1.0]))
    assert len(calls) == n_traces  # new data and key of the same shapes: no retrace
    assert float(other.log_evidence) != float(full.log_evidence)


def test_jit_vmap_and_no_retrace(key):
    imp = infer.Importance(_normal_model, num_samples=8)
    k1, k2 = jax.random.split(key)
    check_jit_vmap(lambda k, ys: imp.draw(k, ys),
                   [(k1, FLIPS), (k2, jnp.array([0.0, 1.0, 1.0, 1.0]))])


def test_resample_from_result(key, coin_result):
    samples, returns = coin_result.resample(key, 10_000)
    assert samples["theta"].shape == (10_000,) and returns.shape == (10_000,)
    # Resampled draws follow the posterior Beta(6, 3).
    ks = stats.kstest(np.asarray(samples["theta"]), stats.beta(6, 3).cdf)
    assert ks.statistic < 0.03


def test_bad_arguments():
    with pytest.raises(ValueError, match="num_samples"):
        infer.Importance(infer.coin_flip_model, num_samples=0)
    with pytest.raises(ValueError, match="batch_size"):
        infer.Importance(infer.coin_flip_model, num_samples=10, batch_size=-1)
    with pytest.raises(TypeError, match="model"):
        infer.Importance("not a model", num_samples=10)
    with pytest.raises(TypeError, match="key"):
        infer.Importance(infer.coin_flip_model, num_samples=10).run(jnp.zeros(3), 1.0)


# -- curve fitting with model selection (A.3.4) ----------------------------------------------


def _one_hot_m(z, ret):
    return jax.nn.one_hot(z["m"], infer.MAX_DEGREE + 1)


@pytest.mark.parametrize("noise_std", [pytest.param(2.0, marks=pytest.mark.slow), 4.0])
def test_curve_fitting_posterior_over_degree(key, noise_std):
    """The guided estimate of p(m | y) matches the exact posterior; its mode is m = 3.

    noise_std 4 is the thesis's Anglican code (`(normal 0 4)`, std 4) with data key 8,
    the first of keys 0, 1, ... whose exact mode is m = 3: for the model as stated
    (likelihood std 1) the exact mode is m = 3 for 21 of 40 data keys at std 4 and 39
    of 40 at std 2 (the N(0, 4)-as-variance reading).
    """
    data_key = jax.random.key(0 if noise_std == 2.0 else 8)
    xs, ys = infer.curve_fitting_data(data_key, noise_std=noise_std)
    log_post, log_z = infer.curve_fitting_exact(xs, ys)
    assert int(np.argmax(log_post)) == 3
    guide = infer.curve_fitting_guide(xs, ys)
    res = infer.Importance(infer.curve_fitting_model, guide, num_samples=10_000).run(
        key, xs, ys)
    post, se = res.expectation(_one_hot_m, with_stderr=True)
    assert int(np.argmax(post)) == 3
    np.testing.assert_array_less(np.abs(post - np.exp(log_post)), 3 * np.asarray(se) + 2e-3)
    assert abs(float(res.log_evidence) - log_z) < 3 * float(res.log_evidence_stderr) + 0.01
    # The posterior-mean curve is close to the true one where the data are.
    curve = res.expectation(lambda z, ret: ret)
    rmse = float(jnp.sqrt(jnp.mean((curve - infer.curve_fitting_true_curve(xs)) ** 2)))
    assert rmse < noise_std


def test_curve_fitting_prior_proposal_is_degenerate(key):
    """Sampling the prior (the thesis's Anglican inference) gives a tiny ESS on this model.

    Also: a smaller capacity closed over with `functools.partial`; degrees above it get
    weight zero (the truncation factor).
    """
    xs, ys = infer.curve_fitting_data(jax.random.key(8))
    model = functools.partial(infer.curve_fitting_model, max_degree=6)
    res = infer.Importance(model, num_samples=10_000).run(key, xs, ys)
    assert res.samples["w"].shape == (10_000, 7)
    assert bool(jnp.all(jnp.isfinite(res.log_weights) == (res.samples["m"] <= 6)))
    assert float(res.ess) < 5.0
    _, log_z = infer.curve_fitting_exact(xs, ys, max_degree=6)
    assert float(res.log_evidence) < log_z  # Jensen: log Z_hat is biased low


def test_enumerate_masked_model_matches_exact_marginals(key):
    xs, ys = infer.curve_fitting_data(jax.random.key(8))
    log_post, log_z = infer.curve_fitting_exact(xs, ys)
    guide = infer.curve_fitting_guide(xs, ys, inflate=1.2)
    ms = np.arange(2, 6)
    enum = infer.enumerate_site(key, infer.curve_fitting_model, "m", ms, xs, ys, guide=guide,
                                num_samples=500, vectorized=True)
    exact_joint = log_post[ms] + log_z
    np.testing.assert_array_less(np.abs(enum.log_joint_evidence - exact_joint),
                                 3 * enum.log_joint_evidence_stderr + 0.01)
    assert int(ms[np.argmax(enum.log_probs)]) == 3
    assert "m" not in enum.results[0].samples


def test_enumerate_shape_changing_model(key):
    """A model whose weight vector has m + 1 entries (the Anglican query) via enumeration."""
    xs = jnp.linspace(-1.0, 1.0, 6)
    ys = jnp.array([0.3, -0.2, 0.1, 0.4, 0.2, 0.9])

    def model(xs, ys):
        m = int(numpyro.sample("m", dist.Poisson(2.0)))  # concrete: enumerated
        w = numpyro.sample("w", dist.Normal(0.0, 1.0).expand([m + 1]).to_event(1))
        curve = jnp.vander(xs, m + 1, increasing=True) @ w
        with numpyro.plate("data", xs.shape[0]):
            numpyro.sample("y", dist.Normal(curve, 1.0), obs=ys)

    ms = np.arange(0, 3)
    enum = infer.enumerate_site(key, model, "m", ms, xs, ys, num_samples=10_000)
    assert [r.samples["w"].shape[1] for r in enum.results] == [1, 2, 3]
    log_post, log_z = infer.curve_fitting_exact(xs, ys, max_degree=2)
    np.testing.assert_array_less(np.abs(enum.log_joint_evidence - (log_post + log_z)),
                                 3 * enum.log_joint_evidence_stderr)


# -- sharding over fake CPU devices -----------------------------------------------------------

_SHARD_SCRIPT = textwrap.dedent("""
    import os
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
    os.environ["JAX_PLATFORMS"] = "cpu"
    import jax, jax.numpy as jnp, numpyro, numpyro.distributions as dist
    import jaxabs
    from jaxabs import infer
    from jaxabs.testing import assert_trees_close
    assert len(jax.devices()) == 4, jax.devices()
    key = jax.random.key(3)
    ys = jnp.array([1.0, 0.0, 0.0, 1.0])

    def model(ys):
        mu = numpyro.sample("mu", dist.Normal(0.0, 1.0))
        with numpyro.plate("data", ys.shape[0]):
            numpyro.sample("ys", dist.Normal(mu, 1.0), obs=ys)
        return mu > 0.0

    for b in (24,):
        plain = infer.Importance(model, num_samples=48, batch_size=b)
        shard = infer.Importance(model, num_samples=48, batch_size=b, shard=True)
        r0, r1 = plain.run(key, ys), shard.run(key, ys)
        assert_trees_close(r1, r0, rtol=1e-6, atol=1e-6, what=f"sharded b={b}")
        placed = jaxabs.shard_batch(shard._jit_keys(key))  # what run() feeds the jitted call
        assert len(placed.sharding.device_set) == 4, placed.sharding
    try:
        infer.Importance(model, num_samples=48, batch_size=10, shard=True)
        raise SystemExit("expected ValueError")
    except ValueError:
        pass
    print("SHARD_OK")
""")


def test_sharded_over_four_cpu_devices_equals_unsharded():
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
    env["JAX_PLATFORMS"] = "cpu"
    out = subprocess.run([sys.executable, "-c", _SHARD_SCRIPT], capture_output=True, text=True,
                         env=env, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "SHARD_OK" in out.stdout
