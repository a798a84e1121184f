"""Known answers for GLIDE: the DP's cell length prior and the mixture's hard-EM rounds."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate

from jaxabs import glide
from jaxabs.glide import _dp

# log g(l) at float32: the values are at most ~30 in magnitude (ulp 2e-6 there), so 1e-5 is
# a few float32 ulp of the result (the closed form is evaluated with expm1/log1p, no cancellation).
F32_ATOL = 1e-5


def _g_by_hand(n, p):
    """g(n) = E[(n + D)^p], D = U' - U triangular on [-1, 1]: E[D] = E[D^3] = 0, E[D^2] = 1/6,
    E[D^4] = 2 (1/5 - 1/6) = 1/15, so the binomial expansion gives these polynomials."""
    return {1: n, 3: n ** 3 + n / 2, 5: n ** 5 + 5 * n ** 3 / 3 + n / 3}[p]


def _g_by_quadrature(n, p):
    """g(n) = int_{-1}^{1} (1 - |d|) (n + d)^p dd (the density of U' - U is 1 - |d|)."""
    val, err = integrate.quad(lambda d: (1 - abs(d)) * (n + d) ** p, -1, 1, points=[0.0])
    assert err < 1e-9 * val
    return val


@pytest.mark.parametrize("p", [1, 3, 5])
def test_cell_length_prior_is_the_cell_average_of_the_dirichlet_density(p):
    ls = np.array([1, 2, 3, 7, 40], np.float32)
    got = np.asarray(_dp.length_prior(jnp.log(ls), jnp.float32(p), jnp.float32(1.0)))
    quad = np.log([_g_by_quadrature(float(n), p) for n in ls])
    hand = np.log([_g_by_hand(float(n), p) for n in ls])
    np.testing.assert_allclose(hand, quad, rtol=1e-12)       # the two references agree
    np.testing.assert_allclose(got, quad, rtol=0, atol=F32_ATOL)
    # worked cases: g(1) = 1 for p = 1, 3/2 for p = 3 (so log g(1) = 0 and log 1.5)
    assert {1: 0.0, 3: np.log(1.5)}.get(p, got[0]) == pytest.approx(got[0], abs=F32_ATOL)
    # without the cell flag it is the plain Dirichlet term p log l
    plain = np.asarray(_dp.length_prior(jnp.log(ls), jnp.float32(p), jnp.float32(0.0)))
    np.testing.assert_allclose(plain, p * np.log(ls), rtol=0, atol=F32_ATOL)


def test_chain_log_z_with_the_cell_prior_sums_over_every_segmentation():
    """Prior-only chain (no likelihood), K = 3 segments (alpha = 4, p = 3), T = 7: log Z is the
    logsumexp over all C(6, 2) = 15 compositions of sum_j log g(l_j), g(l) = l^3 + l/2."""
    t, k = 7, 3
    prefix = jnp.zeros((t + 1,), jnp.float32)
    terms = []
    for inner in itertools.combinations(range(1, t), k - 1):
        lens = np.diff([0, *inner, t])
        terms.append(sum(np.log(_g_by_hand(float(n), 3)) for n in lens))
    want = np.logaddexp.reduce(terms)
    plain_want = np.logaddexp.reduce([3 * np.log(np.diff([0, *c, t])).sum()
                                      for c in itertools.combinations(range(1, t), k - 1)])
    for cell, ref in ((True, want), (False, plain_want)):
        sc = glide.thesis_scores(prefix, k, 60.0, 3.0, 1.2, with_likelihood=False,
                                 cell_prior=cell)
        got = float(glide.chain_log_z(sc, t))
        # a sum of 15 terms of magnitude ~20 in float32: 1e-5 relative (~100 ulp) is the bound
        assert got == pytest.approx(ref, rel=1e-5), (cell, got, ref)
    assert abs(want - plain_want) > 0.1   # 0.44 here: far outside the tolerance


# Two actions at A = (0, 0) and B = (0.3, 0), 8 fixations each (jitter <= 2 mm), three
# transition fixations off the line between them: the exact segmentation is [0, 8, 11, 19].
_JITTER = np.array([[0.002, -0.001], [-0.001, 0.002], [0.001, 0.001], [-0.002, -0.002],
                    [0.0, 0.002], [0.002, 0.0], [-0.001, -0.001], [0.0, -0.002]])
_FIX = np.concatenate([_JITTER, [[0.1, 0.1], [0.15, 0.12], [0.2, 0.1]],
                       _JITTER + [0.3, 0.0]]).astype(np.float32)
_EXACT = [0, 8, 11, 19]


def test_mixture_hard_em_turns_a_wrong_initial_segmentation_into_the_exact_one():
    """The candidate peaks put B's item at (0.2, 0.06), near the transition: with no EM round
    the DP extends action 1 over the transition and starts action 2 at the last B fixation.
    One round of location updates (responsibility-weighted means, r ~ 0.999 and equal within
    1e-5 for every cluster fixation) moves both items to their cluster means (0.000125,
    -0.000125) and (0.300125, -0.000125), after which the DP gives the exact cuts."""
    from jaxabs.glide import _infer_mixture as mx

    fix = jnp.asarray(_FIX)
    # a third, far-away candidate (as `density_peaks` pads with) that no action takes
    peaks = jnp.asarray([[0.0, 0.0], [0.2, 0.06], [1e3, 1e3]], jnp.float32)
    out = {}
    for it in (0, 2):
        cfg = mx.MixtureConfig(sigma=0.03, iterations=it)
        cuts, _, _, locs = mx._mixture_run(fix, jnp.int32(19), glide.pair_prefix(fix),
                                           jnp.arange(2, dtype=jnp.int32), peaks, cfg=cfg,
                                           num_items=2)
        out[it] = np.asarray(cuts), np.asarray(locs)
    np.testing.assert_array_equal(out[0][0], [0, 11, 18, 19])
    np.testing.assert_allclose(out[0][1], peaks[:2])              # no round: locations unchanged
    np.testing.assert_array_equal(out[2][0], _EXACT)
    means = np.array([[0.000125, -0.000125], [0.300125, -0.000125]])
    np.testing.assert_allclose(out[2][1], means, rtol=0, atol=1e-5)


def test_density_peaks_keeps_modes_one_bin_beyond_the_suppression_radius():
    """Clusters of 9, 8 and 8 fixations at y = 0.05, 0 and 0.10 (x = 0): 5 bins apart with
    1 cm bins, one more than the dilation radius r = min_distance / bin = 4. Blurred (sigma 1.5
    bins), a side cluster peaks at 8 + 9 e^(-25/4.5) = 8.04 and its window's highest other
    value is at 4 bins, 9 e^(-1/4.5) + 8 e^(-16/4.5) = 7.44, so all three are modes (strongest
    first) and the fourth slot is the far-away padding; a window one bin wider would reach the
    middle peak (9.03) and drop a side mode. Each mode is a bin centre: within half a bin."""
    f = np.array([[0.0, 0.05]] * 9 + [[0.0, 0.0]] * 8 + [[0.0, 0.10]] * 8)
    peaks = glide.density_peaks(f, 4)
    np.testing.assert_allclose(peaks[0], [0.0, 0.05], atol=0.005)
    np.testing.assert_allclose(np.sort(peaks[1:3, 1]), [0.0, 0.10], atol=0.005)
    np.testing.assert_allclose(peaks[1:3, 0], 0.0, atol=0.005)
    np.testing.assert_array_equal(peaks[3], [1e3, 1e3])


def test_fit_diagonal_normal_by_hand():
    """x = 0, 1, 2, 3, 100 and y = 0, 10, 20, 30, -50. Robust: medians (2, 10), absolute
    deviations x 2, 1, 0, 1, 98 (median 1) and y 10, 0, 10, 20, 60 (median 10), so variances
    1.4826^2 = 2.19810 and 14.826^2 = 219.810. Plain: means (21.2, 2), population variances
    2002.8 - 21.2^2 = 1553.36 and 780 - 2^2 = 776. Identical points get the `min_var` floor."""
    p = np.array([[0, 0], [1, 10], [2, 20], [3, 30], [100, -50]], float)
    mu, cov = glide.fit_diagonal_normal(p, robust=True)
    np.testing.assert_allclose(mu, [2.0, 10.0], rtol=1e-12)
    np.testing.assert_allclose(cov, np.diag([1.4826 ** 2, 14.826 ** 2]), rtol=1e-12)
    mu, cov = glide.fit_diagonal_normal(p)
    np.testing.assert_allclose(mu, [21.2, 2.0], rtol=1e-12)
    np.testing.assert_allclose(cov, np.diag([1553.36, 776.0]), rtol=1e-12)
    mu, cov = glide.fit_diagonal_normal(np.ones((3, 2)), robust=True, min_var=1e-4)
    np.testing.assert_allclose(cov, np.diag([1e-4, 1e-4]), rtol=1e-12)


def test_alg1_summary_by_hand():
    """Alg. 1's summary of four weighted draws: per-plan evidence, plan posterior, boundaries.

    Weights w = [1, 3, 4, 2] (normalised [0.1, 0.3, 0.4, 0.2]) of plans [0, 0, 1, 0]; plans
    0 and 2 have 2 actions (3 segments, 4 cuts), plan 1 has one (cuts padded with T = 10).
    log p(F | plan) = log mean of that plan's weights: plan 0 log((1 + 3 + 2) / 3) = log 2,
    plan 1 log(4 / 1), plan 2 (never drawn) -inf. Plan posterior [0.6, 0.4, 0] -> plan 0; its
    boundaries average the draws of plans as long as it (weights 1, 3, 2 of 6):
    (1 [0, 2, 5, 10] + 3 [0, 4, 7, 10] + 2 [0, 3, 6, 10]) / 6 = [0, 20/6, 38/6, 10]."""
    import types

    from jaxabs.glide._infer_alg1 import _summary

    w = np.array([1.0, 3.0, 4.0, 2.0])
    res = types.SimpleNamespace(
        samples={"plan": jnp.array([0, 0, 1, 0]),
                 "cuts": jnp.array([[0, 2, 5, 10], [0, 4, 7, 10], [0, 10, 10, 10],
                                    [0, 3, 6, 10]])},
        log_weights=jnp.asarray(np.log(w), jnp.float32),
        log_normalized_weights=jnp.asarray(np.log(w / 10), jnp.float32), ess=jnp.float32(3.0))
    out = _summary(res, jnp.zeros(3), jnp.array([2, 1, 2]))
    plans, cuts, logw_n, ess, plan_probs, log_ev, chosen, mean_cuts = out
    np.testing.assert_allclose(np.asarray(log_ev)[:2], np.log([2.0, 4.0]), rtol=1e-6)
    assert np.asarray(log_ev)[2] == -np.inf
    np.testing.assert_allclose(plan_probs, [0.6, 0.4, 0.0], rtol=1e-6, atol=1e-7)
    assert int(chosen) == 0 and float(ess) == 3.0
    np.testing.assert_allclose(mean_cuts, [0.0, 20 / 6, 38 / 6, 10.0], rtol=1e-6)


def test_dp_cut_marginals_cover_every_fixation_index():
    """`extras.log_marginals` is `[K + 1, T + 1]` (a cut c_k lies in 0..T, padding cut off):
    c_0 = 0 and c_K = T surely, every row is a distribution, and its mean is `mean_cuts`.
    T = 13 fixations pads to a bucket of 16, so a slice that is too long or too short shows."""
    rng = np.random.default_rng(2)
    fix = np.concatenate([rng.normal(0, 0.02, (7, 2)), rng.normal(0.1, 0.02, (6, 2))])
    plans = [(("pick", "a", "a-location"), ("place", "a", "building-area"))]
    seg = glide.infer_segments(fix, plans, key=jax.random.key(0), method="dp", lambda_m=4.0,
                               lambda_s=1.0, d_max=0.4, bucket=16)
    p = np.exp(np.asarray(seg.extras.log_marginals, np.float64))
    assert p.shape == (4, 14)                                   # K + 1 = 4 cuts, T + 1 = 14
    np.testing.assert_allclose(p.sum(1), 1.0, rtol=1e-5)        # float32 logsumexp, 14 terms
    assert p[0, 0] > 1 - 1e-6 and p[-1, -1] > 1 - 1e-6
    np.testing.assert_allclose(p @ np.arange(14), np.asarray(seg.mean_cuts), rtol=1e-5)
