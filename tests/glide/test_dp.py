"""Exact semi-Markov DP against brute force; IS posterior == DP posterior."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import glide


def _compositions(t, k):
    for inner in itertools.combinations(range(1, t), k - 1):
        yield np.array([0, *inner, t])


def _brute(fix, k, lam_m, lam_s, d_max):
    prefix = glide.pair_prefix(jnp.asarray(fix, jnp.float32))
    alpha = k + 1
    all_cuts = np.stack(list(_compositions(len(fix), k)))
    ll = np.asarray(glide.segmentation_loglik(jnp.asarray(all_cuts), prefix, lam_m, lam_s, d_max))
    lp = (alpha - 1) * np.log(np.diff(all_cuts, axis=1)).sum(1)
    return all_cuts, ll + lp, lp


@pytest.fixture(scope="module")
def small():
    rng = np.random.default_rng(0)
    fix = np.concatenate([rng.normal(0, 0.01, (5, 2)), rng.uniform(-0.3, 0.3, (2, 2)),
                          rng.normal(0.2, 0.01, (4, 2))])
    return fix


@jax.jit
def _passes(prefix, num_valid):
    """Every DP pass of the 3-segment thesis chain in one compiled call."""
    sc = glide.thesis_scores(prefix, 3, 60.0, 3.0, 1.2)
    fb = glide.chain_forward_backward(sc, num_valid)
    best, score = glide.chain_viterbi(sc, num_valid)
    prior_z = glide.chain_log_z(glide.thesis_scores(prefix, 3, 60.0, 3.0, 1.2,
                                                    with_likelihood=False), num_valid)
    return fb, best, score, prior_z


def test_forward_backward_and_viterbi_match_brute_force(small):
    """On inputs padded by 5 repeated fixations (as `infer_segments` pads to a bucket) with
    the last cut pinned at the real T, every pass equals brute force over the real T."""
    k = 3
    cuts, joint, prior = _brute(small, k, 60.0, 3.0, 1.2)
    prefix = glide.pair_prefix(jnp.asarray(small, jnp.float32))
    padded = glide.pair_prefix(jnp.asarray(np.concatenate([small, np.repeat(small[-1:], 5, 0)]),
                                           jnp.float32))
    fb, best, score, prior_z = _passes(padded, len(small))
    log_z = np.logaddexp.reduce(joint)
    np.testing.assert_allclose(float(fb.log_z), log_z, rtol=1e-5)
    post = np.exp(joint - log_z)
    for j in range(k + 1):
        marg = np.zeros(len(small) + 6)
        np.add.at(marg, cuts[:, j], post)
        np.testing.assert_allclose(np.exp(np.asarray(fb.log_marginals[j])), marg, atol=1e-5)
    np.testing.assert_allclose(np.asarray(fb.mean_cuts), post @ cuts, rtol=1e-4)
    np.testing.assert_array_equal(np.asarray(best), cuts[np.argmax(joint)])
    np.testing.assert_allclose(float(score), joint.max(), rtol=1e-5)
    np.testing.assert_allclose(float(prior_z), np.logaddexp.reduce(prior), rtol=1e-5)
    # the joint score of every segmentation, minus log Z, is its log posterior
    sc = glide.thesis_scores(prefix, k, 60.0, 3.0, 1.2)
    np.testing.assert_allclose(np.asarray(glide.chain_score(sc, jnp.asarray(cuts))), joint,
                               rtol=1e-5)


def test_forward_filter_backward_sample_frequencies(small, key):
    k = 3
    cuts, joint, _ = _brute(small, k, 60.0, 3.0, 1.2)
    post = np.exp(joint - np.logaddexp.reduce(joint))
    sc = glide.thesis_scores(glide.pair_prefix(jnp.asarray(small, jnp.float32)), k, 60.0, 3.0,
                             1.2)
    s = np.asarray(jax.jit(glide.chain_sample, static_argnums=2)(key, sc, 20_000))
    assert s.shape == (20_000, k + 1) and np.all(s[:, 0] == 0) and np.all(s[:, -1] == 11)
    emp = s[:, 1:-1].mean(0)
    want = (post @ cuts)[1:-1]
    sd = np.sqrt(post @ cuts ** 2 - (post @ cuts) ** 2)[1:-1]
    assert np.all(np.abs(emp - want) < 4 * sd / np.sqrt(20_000) + 1e-3), (emp, want)


def _weak_problem():
    rng = np.random.default_rng(4)
    fix = np.concatenate([rng.normal(0, 0.02, (12, 2)), rng.uniform(-0.2, 0.2, (3, 2)),
                          rng.normal(0.1, 0.02, (9, 2))])
    plans = [(("pick", "a", "a-location"), ("place", "a", "building-area"))]
    return fix, plans, dict(lambda_m=4.0, lambda_s=1.0, d_max=0.4, bucket=32)


def test_importance_sampling_posterior_equals_dp(key):
    """Prior-proposal IS converges to the exact posterior on a small, weakly informative
    problem: posterior means of the cuts agree within Monte Carlo error (the IS prior is the
    rounded continuous Dirichlet, the DP's its integer restriction, equal to O(1/T^2))."""
    fix, plans, kw = _weak_problem()
    seg_is = glide.infer_segments(fix, plans, key=key, num_samples=100_000, method="is", **kw)
    seg_dp = glide.infer_segments(fix, plans, key=key, method="dp", **kw)
    ess = float(seg_is.ess)
    assert ess > 1000  # weakly informative: the prior proposal keeps >= 1% of the samples
    w = np.exp(np.asarray(seg_is.extras.log_weights, np.float64))
    np.testing.assert_allclose(w.sum(), 1.0, rtol=1e-4)  # float32 log-weights, 1e5 terms
    np.testing.assert_allclose(ess, 1.0 / np.sum(w**2), rtol=1e-3)  # Kish's ESS, float32
    c = np.asarray(seg_is.extras.sample_cuts, np.float64)
    mean = w @ c
    sd = np.sqrt(np.maximum(w @ c ** 2 - mean ** 2, 1e-12))
    err = np.abs(mean - np.asarray(seg_dp.mean_cuts))[1:-1]
    # Tolerances: Z = 4 Monte Carlo standard errors (sd / sqrt(ESS)). Over seeds 0-4 the IS
    # means differ from the DP's by at most 2.7 SE (0.14 fixations), including the bias of the
    # rounded continuous prior against its integer restriction (about -0.1 on the second cut).
    z = 4.0
    assert np.all(err < z * sd[1:-1] / np.sqrt(ess)), (mean, seg_dp.mean_cuts, ess)
    # ... and the data moved the posterior far from the prior mean (8, 16)
    assert np.all(np.abs(np.asarray(seg_dp.mean_cuts)[1:3] - [8.0, 16.0]) > 1.0)
    # float32 weighted sums over 1e5 samples: at most 3.1e-3 from the float64 ones (5 seeds).
    np.testing.assert_allclose(np.asarray(seg_is.mean_cuts), mean, rtol=0, atol=6e-3)
    # The DP's evidence against the IS estimate log mean(weights): IS's delta-method SE is
    # sqrt(1/ESS - 1/N) = 0.022; the continuous prior's normalisation puts the IS value
    # 0.07 to 0.13 above the DP's over 5 seeds (a bias, always positive), so 0 < d < 0.13 + 3 SE.
    se_is = np.sqrt(1 / ess - 1 / 100_000)
    d = float(seg_is.log_evidence[0]) - float(seg_dp.log_evidence[0])
    assert 0.0 < d < 0.134 + 3 * se_is, (d, se_is)
    # IS with the DP posterior as proposal targets the same (continuous-Dirichlet) posterior
    # with a far higher ESS per sample
    seg_q = glide.infer_segments(fix, plans, key=key, num_samples=4000, method="is-dp", **kw)
    assert float(seg_q.ess) > 0.8 * 4000 and ess / 100_000 < 0.1
    wq = np.exp(np.asarray(seg_q.extras.log_weights, np.float64))
    cq = np.asarray(seg_q.extras.sample_cuts, np.float64)
    mq = wq @ cq
    sdq = np.sqrt(np.maximum(wq @ cq ** 2 - mq ** 2, 1e-12))
    # Same target, two independent estimates: Z SE of the difference (worst of 5 seeds 1.3 SE).
    tol = z * np.sqrt(sd ** 2 / ess + sdq ** 2 / float(seg_q.ess))
    assert np.all(np.abs(mq - mean)[1:-1] < tol[1:-1]), (mq, mean, tol)
    se_q = np.sqrt(1 / float(seg_q.ess) - 1 / 4000)
    np.testing.assert_allclose(float(seg_q.log_evidence[0]), float(seg_is.log_evidence[0]),
                               atol=z * np.hypot(se_is, se_q))  # worst of 5 seeds 0.052


def test_thesis_is_is_the_general_importance_engine(key):
    """`infer_segments(method="is")` is `jaxabs.infer.Importance` on `fixation_model`:
    the same key gives the same samples and weights."""
    import functools

    from jaxabs import infer

    fix, plans, kw = _weak_problem()  # same shapes and S as above: no new glide compile
    seg = glide.infer_segments(fix, plans, key=jax.random.fold_in(key, 1), num_samples=100_000,
                               method="is", **kw)
    model = functools.partial(glide.fixation_model, plan_num_actions=np.array([2]))
    prefix = glide.pair_prefix(jnp.asarray(fix, jnp.float32))
    res = infer.Importance(model, num_samples=100_000).run(
        jax.random.fold_in(key, 1), prefix, jnp.zeros(1), lambda_m=4.0, lambda_s=1.0, d_max=0.4)
    np.testing.assert_array_equal(np.asarray(seg.extras.sample_cuts),
                                  np.asarray(res.samples["cuts"]))
    np.testing.assert_allclose(np.asarray(seg.extras.log_weights),
                               np.asarray(res.log_normalized_weights), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(float(seg.ess), float(res.ess), rtol=1e-4)
    np.testing.assert_allclose(float(seg.log_evidence[0]), float(res.log_evidence), rtol=1e-5)


def test_dp_jit_vmap(small):
    from jaxabs.testing import check_jit_vmap

    p1 = glide.pair_prefix(jnp.asarray(small, jnp.float32))
    p2 = glide.pair_prefix(jnp.asarray(small[::-1].copy(), jnp.float32))

    def f(prefix):
        fb = glide.chain_forward_backward(glide.thesis_scores(prefix, 3, 60.0, 3.0, 1.2))
        return fb.log_z, fb.mean_cuts

    # Eager, jit and vmap give bit-identical results here; rtol 1e-6 (8 float32 eps) leaves room
    # for XLA's optimised programs (JAX_DISABLE_MOST_OPTIMIZATIONS=0).
    check_jit_vmap(f, [(p1,), (p2,)], rtol=1e-6, atol=0)
