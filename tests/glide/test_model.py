"""The NumPyro fixation-program model: log-densities against scipy and a transcription of Alg. 1."""

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats as st
from numpyro import handlers

from jaxabs import glide
from jaxabs.testing import check_jit_vmap


def _alg1_loglik(fix, cuts, lam_m, lam_s, d_max):
    """Alg. 1 lines 13-20, a literal O(T) transcription with scipy densities."""
    seg = np.searchsorted(cuts, np.arange(len(fix)), side="right") - 1
    total = 0.0
    for i in range(len(fix) - 1):
        if seg[i] != seg[i + 1]:
            continue
        d = np.linalg.norm(fix[i + 1] - fix[i])
        if seg[i] % 2 == 0:
            total += st.expon(scale=1 / lam_m).logpdf(d)
        else:
            total += st.expon(scale=1 / lam_s).logpdf(d_max - d)
    return total


# float32 prefix sums against a float64 transcription: the worst relative error over 5 seeds
# x 5 segmentations is 3.4e-7 (3 float32 eps) on log-likelihoods of order 300; rtol 2e-6
# (17 eps) leaves a 6x margin.
RTOL_LL = 2e-6


def test_prefix_sum_likelihood_matches_alg1(key):
    rng = np.random.default_rng(0)
    fix = rng.uniform(-0.4, 0.4, (60, 2))
    prefix = glide.pair_prefix(jnp.asarray(fix, jnp.float32))
    for _ in range(5):
        inner = np.sort(rng.choice(np.arange(1, 60), 4, replace=False))
        cuts = np.concatenate([[0], inner, [60]]).astype(np.int32)
        got = glide.segmentation_loglik(jnp.asarray(cuts), prefix, 80.0, 2.0, 1.2)
        np.testing.assert_allclose(float(got), _alg1_loglik(fix, cuts, 80.0, 2.0, 1.2),
                                   rtol=RTOL_LL)
    # empty and single-fixation segments contribute nothing
    cuts = jnp.array([0, 0, 1, 1, 30, 60], jnp.int32)
    np.testing.assert_allclose(
        float(glide.segmentation_loglik(cuts, prefix, 80.0, 2.0, 1.2)),
        _alg1_loglik(fix, np.asarray(cuts), 80.0, 2.0, 1.2), rtol=RTOL_LL)
    f = lambda c, p: glide.segmentation_loglik(c, p, 80.0, 2.0, 1.2)  # noqa: E731
    check_jit_vmap(f, [(jnp.asarray([0, 10, 20, 60]), prefix),
                       (jnp.asarray([0, 5, 40, 60]), prefix)], in_axes=(0, None),
                   rtol=RTOL_LL, atol=0)


def test_model_sites_against_scipy(key):
    fix = jnp.asarray(np.random.default_rng(1).uniform(-0.3, 0.3, (50, 2)), jnp.float32)
    prefix = glide.pair_prefix(fix)
    n_act = np.array([3, 2], np.int32)  # two plans: K = 5 and K = 3 (padded to 5)
    logits = jnp.log(jnp.array([0.3, 0.7]))
    @jax.jit
    @jax.vmap
    def sites(k):
        tr = handlers.trace(handlers.seed(glide.fixation_model, k)).get_trace(
            prefix, logits, n_act, 80.0, 2.0, 1.2)
        plan = tr["plan"]["value"]
        w = tr["proportions"]["value"]
        f = tr["fixations"]
        return (plan, tr["plan"]["fn"].log_prob(plan), w, tr["proportions"]["fn"].log_prob(w),
                tr["cuts"]["value"], f["fn"].log_prob(f["value"]))

    # 24 draws: both plans appear but with probability 0.3^24 + 0.7^24 = 2e-4 (8 draws
    # missed one on seed 3).
    out = [np.asarray(x) for x in sites(jax.random.split(key, 24))]
    assert set(out[0].tolist()) == {0, 1}
    for plan, lp_plan, w, lp_w, cuts, factor in zip(*out, strict=True):
        plan = int(plan)
        np.testing.assert_allclose(lp_plan, np.log([0.3, 0.7][plan]), rtol=1e-6)
        conc = np.where(np.arange(5) < 2 * n_act[plan] - 1, 2 * n_act[plan], 1.0)
        w = w.astype(np.float64)
        np.testing.assert_allclose(lp_w, st.dirichlet(conc).logpdf(w / w.sum()), rtol=1e-4)
        assert cuts[0] == 0 and cuts[-1] == 50 and np.all(np.diff(cuts) >= 0)
        if plan == 1:  # padded components are empty
            assert cuts[3] == cuts[4] == cuts[5] == 50
        np.testing.assert_allclose(factor, _alg1_loglik(np.asarray(fix), cuts, 80.0, 2.0, 1.2),
                                   rtol=RTOL_LL)


def test_cuts_from_proportions_rounding():
    w = jnp.array([0.25, 0.25, 0.5])
    np.testing.assert_array_equal(np.asarray(glide.cuts_from_proportions(w, 10)),
                                  [0, 2, 5, 10])  # round-half-even of 2.5 -> 2


def test_gamma_sampler_against_scipy(key):
    from jaxabs.glide._model import FastDirichlet, gamma_mt

    alphas = (0.5, 1.0, 2.0, 20.0)
    draws = np.asarray(jax.jit(gamma_mt)(key, jnp.repeat(jnp.array(alphas)[:, None], 20_000,
                                                           axis=1)))
    for a, g in zip(alphas, draws, strict=True):
        assert st.kstest(g, st.gamma(a).cdf).pvalue > 1e-3, a
    w = np.asarray(jax.jit(lambda k: FastDirichlet(jnp.array([2.0, 3.0, 5.0])).sample(
        k, (50_000,)))(key))
    np.testing.assert_allclose(w.sum(1), 1.0, rtol=1e-5)
    # Dirichlet(a) means a / a0 with Var = a (a0 - a) / (a0^2 (a0 + 1)); tolerance 4.5 SE of
    # the mean of 50 000 draws (5.4e-4 to 6.7e-4), seeds 0-4 pass.
    a = np.array([2.0, 3.0, 5.0])
    se = np.sqrt(a * (10 - a) / (100 * 11) / 50_000)
    assert np.all(np.abs(w.mean(0) - a / 10) < 4.5 * se), (w.mean(0), se)
