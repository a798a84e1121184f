"""`enumerate_site` against a closed form: evidence, posterior and the delta-method error bar."""

import jax
import numpy as np
import numpyro
import numpyro.distributions as dist
import pytest

from jaxabs import infer

X = 0.5


def _model(x):
    """z ~ Bernoulli(0.3), mu ~ N(2 z, 1), x ~ N(mu, 1): p(x | z) = N(x; 2 z, sqrt 2)."""
    z = numpyro.sample("z", dist.Bernoulli(0.3))
    mu = numpyro.sample("mu", dist.Normal(2.0 * z, 1.0))
    numpyro.sample("x", dist.Normal(mu, 1.0), obs=x)
    return mu


# log p(x, z = v) = log P(z = v) - log(2 pi * 2) / 2 - (x - 2 v)^2 / 4, at x = 0.5:
#   v = 0: log 0.7 - 1.265512 - 0.0625 = -1.684687
#   v = 1: log 0.3 - 1.265512 - 0.5625 = -3.031985
LOG_JOINT = np.array([np.log(0.7) - 0.5 * np.log(4 * np.pi) - 0.0625,
                      np.log(0.3) - 0.5 * np.log(4 * np.pi) - 0.5625])
LOG_EVIDENCE = np.logaddexp(*LOG_JOINT)   # -1.453622
Z_MC = 4.0   # Monte Carlo checks at 4 standard errors (false alarm ~6e-5 per check)


@pytest.fixture(scope="module")
def enum():
    return infer.enumerate_site(jax.random.key(3), _model, "z", [0, 1], X, num_samples=4000,
                              vectorized=True)


def test_the_worked_numbers():
    np.testing.assert_allclose(LOG_JOINT, [-1.684687, -3.031985], atol=1e-6)
    assert LOG_EVIDENCE == pytest.approx(-1.453622, abs=1e-6)


def test_log_evidence_and_posterior_match_the_closed_form(enum):
    se = np.asarray(enum.log_joint_evidence_stderr)
    assert np.all(se > 0) and np.all(se < 0.05)      # 4000 prior draws: se ~ 0.01
    np.testing.assert_allclose(enum.log_joint_evidence, LOG_JOINT, atol=Z_MC * se.max())
    se_tot = float(enum.log_evidence_stderr)
    assert float(enum.log_evidence) == pytest.approx(LOG_EVIDENCE, abs=Z_MC * se_tot)
    np.testing.assert_allclose(np.exp(enum.log_probs), np.exp(LOG_JOINT - LOG_EVIDENCE),
                               atol=Z_MC * se.max())
    assert float(np.exp(enum.log_probs).sum()) == pytest.approx(1.0, abs=1e-6)
    for r in enum.results:   # the traced (vectorized) path keeps the model's return value
        assert r.samples["mu"].shape == (4000,)
        np.testing.assert_array_equal(r.returns, r.samples["mu"])


def test_log_evidence_stderr_is_the_delta_method(enum):
    """log Z = log sum_v Z_v, so d log Z / d log Z_v = Z_v / Z = p_v and, for independent
    runs, se(log Z)^2 = sum_v p_v^2 se_v^2 (with the runs' own se_v)."""
    log_z = np.array([float(r.log_evidence) for r in enum.results])
    se = np.array([float(r.log_evidence_stderr) for r in enum.results])
    np.testing.assert_allclose(enum.log_joint_evidence, log_z, rtol=1e-6)
    p = np.exp(log_z - np.logaddexp.reduce(log_z))
    want = np.sqrt(np.sum(p ** 2 * se ** 2))
    # float32 arithmetic on O(1e-2) numbers: 1e-5 relative is ~100 ulp
    assert float(enum.log_evidence_stderr) == pytest.approx(want, rel=1e-5)
    # the error bar is smaller than either run's (p_v < 1) and not se-weighted linearly
    assert want < se.max()
    assert abs(want - np.sqrt(np.sum(p ** 2 * se))) > 0.5 * want
