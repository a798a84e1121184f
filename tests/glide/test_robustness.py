"""GLIDE at its boundary: impossible plans, extreme magnitudes, mismatched lengths, bad arguments.

Known answers: a plan of prior probability 0 gets posterior exactly 0 and the others are what
they are without it; the thesis model's cuts do not depend on the unit of length and its exact
evidence changes by exactly `-(T - K) log c` (one density factor per scored pair).
"""

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxabs import glide
from tests.glide.test_fuzz import _arrays, _keys, _numbers, draw_args, faults, good_fixations

A = (("pick", "a", "a-location"), ("place", "a", "building-area"))
B = A + (("pick", "b", "b-location"), ("place", "b", "atop-a"))
RATES = {"lambda_m": 60.0, "lambda_s": 5.0, "d_max": 1.2}
KW = dict(bucket=32, num_samples=256, **RATES)
FUZZ_EXAMPLES = 60  # fuzz examples of infer_segments (about half of them valid calls)


@pytest.fixture(scope="module")
def fix():
    """30 fixations: a dwell, a 6-fixation transition, a dwell (the plan A is right)."""
    rng = np.random.default_rng(0)
    a, b = np.array([0.2, 0.3]), np.array([0.7, 0.6])
    return np.concatenate([a + 0.01 * rng.standard_normal((12, 2)),
                           np.linspace(a, b, 6) + 0.01 * rng.standard_normal((6, 2)),
                           b + 0.01 * rng.standard_normal((12, 2))]).astype(np.float32)


def _finite_posterior(seg):
    probs = np.asarray(seg.plan_probs)
    assert np.all(np.isfinite(probs)) and np.all(probs >= 0)
    np.testing.assert_allclose(probs.sum(), 1.0, rtol=1e-5)
    assert np.all(np.isfinite(np.asarray(seg.mean_cuts)))
    assert not np.isnan(float(seg.ess))
    assert not np.any(np.isnan(np.asarray(seg.log_evidence)))


@pytest.mark.parametrize("method", ["dp", "mixture"])
def test_exact_methods_drop_an_impossible_plan_exactly(fix, method, key):
    """Prior -inf on the plan the data favour: posterior [0, 1], and the cuts, their mean and
    the evidence are those of running on the possible plan alone."""
    seg = glide.infer_segments(fix, [A, B], key=key, method=method,
                               plan_log_prior=[-np.inf, 0.0], **KW)
    alone = glide.infer_segments(fix, [B], key=key, method=method, **KW)
    np.testing.assert_array_equal(np.asarray(seg.plan_probs), [0.0, 1.0])
    assert int(seg.plan_index) == 1 and seg.plan == B
    np.testing.assert_array_equal(np.asarray(seg.cuts), np.asarray(alone.cuts))
    np.testing.assert_allclose(np.asarray(seg.mean_cuts), np.asarray(alone.mean_cuts), rtol=1e-6)
    np.testing.assert_allclose(float(seg.log_evidence[1]), float(alone.log_evidence[0]),
                               rtol=1e-6)
    # without the prior the data choose A (so the prior, not the data, decided above)
    free = glide.infer_segments(fix, [A, B], key=key, method=method, **KW)
    assert int(free.plan_index) == 0
    _finite_posterior(seg)


@pytest.mark.parametrize("method", ["is", "is-dp"])
def test_importance_samplers_never_draw_an_impossible_plan(fix, method, key):
    seg = glide.infer_segments(fix, [A, B], key=key, method=method,
                               plan_log_prior=[-np.inf, 0.0], **KW)
    _finite_posterior(seg)
    np.testing.assert_array_equal(np.asarray(seg.plan_probs), [0.0, 1.0])
    assert np.all(np.asarray(seg.extras.sample_plans) == 1)
    cuts = np.asarray(seg.cuts)
    assert cuts.shape == (8,) and cuts[0] == 0 and cuts[-1] == 30 and np.all(np.diff(cuts) >= 0)
    if method == "is":  # no sample of plan A: its evidence estimate is -inf, not NaN
        assert float(seg.log_evidence[0]) == -np.inf


def test_plan_prior_errors(fix, key):
    call = lambda prior: glide.infer_segments(fix, [A], key=key, method="dp",  # noqa: E731
                                              plan_log_prior=prior, **KW)
    with pytest.raises(ValueError, match=r"infer_segments: `plan_log_prior` gives every plan "
                                         r"probability 0 \(all -inf\)"):
        call([-np.inf])
    for bad in ([np.nan], [np.inf]):
        with pytest.raises(ValueError, match=r"`plan_log_prior` must be finite or -inf"):
            call(bad)
    with pytest.raises(TypeError, match=r"infer_segments: `plan_log_prior` must be a numeric"):
        call(["0"])


@pytest.mark.parametrize("scale", [1e30, 1e-30])
def test_thesis_model_is_scale_invariant(fix, scale, key):
    """Fixations and d_max times c, rates over c: the same cuts, and the exact evidence, a
    density over T - K scored pairs, moves by exactly -(T - K) log c."""
    rates = dict(lambda_m=60.0 / scale, lambda_s=5.0 / scale, d_max=1.2 * scale)
    for method in ("dp", "is-dp"):
        ref = glide.infer_segments(fix, [A], key=key, method=method, **KW)
        seg = glide.infer_segments(fix.astype(np.float64) * scale, [A], key=key, method=method,
                                   bucket=32, num_samples=256, **rates)
        np.testing.assert_array_equal(np.asarray(seg.cuts), np.asarray(ref.cuts))
        np.testing.assert_allclose(np.asarray(seg.mean_cuts), np.asarray(ref.mean_cuts),
                                   rtol=1e-3)
        want = float(ref.log_evidence[0]) - (30 - 3) * np.log(scale)
        np.testing.assert_allclose(float(seg.log_evidence[0]), want, rtol=1e-4)
    with pytest.raises(ValueError, match=r"infer_segments: the log-likelihood scale .* exceeds "
                                         r"1e\+20.*same units"):
        glide.infer_segments(fix * 1e30, [A], key=key, method="dp", **KW)


def test_mixture_refuses_other_units_and_ignores_far_outliers():
    rng = np.random.default_rng(1)
    c1, c2 = np.array([0.1, 0.2]), np.array([0.5, -0.3])
    f = np.concatenate([c1 + 0.005 * rng.standard_normal((40, 2)),
                        c2 + 0.005 * rng.standard_normal((40, 2)), [[1e4, -1e4]]])
    peaks = glide.density_peaks(f, 2)
    # the one far outlier is dropped from the histogram; the two dwells are the two modes
    assert sorted(np.linalg.norm(peaks[:, None] - np.stack([c1, c2])[None], axis=-1).min(0)) \
        < [0.01, 0.01]
    with pytest.raises(ValueError, match=r"density_peaks: the fixations span .* give fixations "
                                         r"in metres"):
        glide.density_peaks(f * 1e3, 2)


def test_consumers_of_a_segmentation_refuse_other_lengths(fix):
    seg = glide.Segmentation.from_cuts([A], [0, 12, 18, 30])
    msg = r"`segmentation` covers 30 fixations \(its last cut\) but `{}` has 20"
    with pytest.raises(ValueError, match="localise: " + msg.format("fixations")):
        glide.localise(fix[:20], seg)
    with pytest.raises(ValueError, match="learn_instances: " + msg.format("fixations_px")):
        glide.learn_instances(np.zeros((8, 8, 3), np.uint8), fix[:20], seg)
    with pytest.raises(ValueError, match="correct_parallax: " + msg.format("gaze_px")):
        glide.correct_parallax(fix[:20], np.eye(3), np.broadcast_to(np.eye(4), (20, 4, 4)), seg,
                               cube_size=0.065)
    with pytest.raises(TypeError, match=r"localise: `segmentation` must be a "
                                        r"glide.Segmentation, got dict"):
        glide.localise(fix, {})
    loc = glide.localise(fix, seg)  # the right length: the two dwells
    np.testing.assert_allclose(loc["a-location"][0], fix[:12].mean(0), rtol=1e-5)


BAD = [  # (argument overrides of infer_segments, error type, message)
    (dict(key=jax.random.split(jax.random.key(0), 3)), ValueError,
     r"`key` must be one PRNG key, not a batch of keys .*shape \(3,\)"),
    (dict(key=0), TypeError, r"`key` must be a PRNG key"),
    (dict(num_samples="100"), TypeError, r"`num_samples` must be an int, got str"),
    (dict(num_samples=2.7), TypeError, r"`num_samples` must be an int \(a float is never"),
    (dict(num_samples=True), TypeError, r"`num_samples` must be an int, not a bool"),
    (dict(num_samples=0), ValueError, r"`num_samples` must be an int >= 1, got int 0"),
    (dict(bucket=32.0), TypeError, r"`bucket` must be an int \(a float is never truncated"),
    (dict(lambda_m="0.1"), TypeError, r"`lambda_m` must be a real number, got str"),
    (dict(lambda_s=True), TypeError, r"`lambda_s` must be a real number, not a bool"),
    (dict(d_max=1 + 2j), TypeError, r"`d_max` must be a real number, not complex"),
    (dict(d_max=np.nan), ValueError, r"`d_max` must be a finite real number"),
    (dict(lambda_m=1e-40), ValueError, r"`lambda_m` must be in \[1e-35, 1e\+35\]"),
    (dict(fixations=np.zeros((30, 2), np.complex64)), TypeError,
     r"`fixations` must be a real array \(complex is never truncated.*complex64"),
    (dict(fixations=np.zeros((30, 2), bool)), TypeError,
     r"`fixations` must be a numeric .* got dtype bool"),
    (dict(fixations=np.zeros((0, 2))), ValueError,
     r"`fixations` must be an array without zero-width axes"),
    (dict(fixations=[[0.0, 1.0], [2.0]]), TypeError,
     r"`fixations` must be an array \(a rectangular"),
    (dict(fixations="fixations"), TypeError, r"`fixations` must be an array, got str"),
    (dict(plans=[A, "pick"]), ValueError, r"each plan must be a non-empty sequence"),
    (dict(plans=[[("pick", "a", 3)]]), ValueError, r"each plan .* triples of str"),
    (dict(method=None), ValueError, r"`method` must be 'is', 'is-dp', 'dp' or 'mixture'"),
    (dict(mixture={"sigma": 0.01}), TypeError, r"`mixture` must be a glide.MixtureConfig"),
]


@pytest.mark.parametrize("override,err,msg", BAD, ids=[next(iter(b[0])) + str(i)
                                                       for i, b in enumerate(BAD)])
def test_infer_segments_names_the_bad_argument(fix, override, err, msg):
    kw = dict(fixations=fix, plans=[A], key=jax.random.key(0), method="dp", **KW)
    kw.update(override)
    with pytest.raises(err, match="^infer_segments: " + msg):
        glide.infer_segments(kw.pop("fixations"), kw.pop("plans"), **kw)


def test_other_entry_points_name_the_bad_argument():
    cases = [
        (lambda: glide.MixtureConfig(sigma=0.0), ValueError,
         r"MixtureConfig: `sigma` must be a positive finite number"),
        (lambda: glide.MixtureConfig(glance_weight=0.6, outlier_weight=0.5), ValueError,
         r"MixtureConfig: `glance_weight \+ outlier_weight` must be < 1"),
        (lambda: glide.MixtureConfig(iterations=2.0), TypeError,
         r"MixtureConfig: `iterations` must be an int"),
        (lambda: glide.Segmentation.from_cuts([A], [0, 20, 10, 30]), ValueError,
         r"Segmentation.from_cuts: `cuts` must be non-decreasing from 0"),
        (lambda: glide.Segmentation.from_cuts([A], [0.0, 10.0, 20.0, 30.0]), TypeError,
         r"Segmentation.from_cuts: `cuts` must be an integer array, got dtype float64"),
        (lambda: glide.labels_from_cuts([0, 3, 5], 5.0), TypeError,
         r"labels_from_cuts: `num_fixations` must be an int"),
        (lambda: glide.fit_rates(np.zeros((10, 2)), np.repeat([0, 1], 5)), ValueError,
         r"fit_rates: consecutive fixations inside actions never move"),
        (lambda: glide.fit_rates(np.ones((4, 2)), np.zeros(4), d_max="1"), TypeError,
         r"fit_rates: `d_max` must be a real number, got str"),
        (lambda: glide.fit_diagonal_normal(np.zeros((0, 2))), ValueError,
         r"fit_diagonal_normal: `points` must be an array without zero-width axes"),
        (lambda: glide.fit_diagonal_normal(np.full((3, 2), np.inf)), ValueError,
         r"fit_diagonal_normal: `points` must be finite"),
        (lambda: glide.ray_to_plane(np.zeros((2, 2), np.complex64), np.eye(3), np.eye(4),
                                    np.zeros(3), np.ones(3)), TypeError,
         r"ray_to_plane: `gaze_px` must be a real array \(complex"),
        (lambda: glide.ray_to_plane(np.zeros((2, 2)), np.full((3, 3), np.nan), np.eye(4),
                                    np.zeros(3), np.ones(3)), ValueError,
         r"ray_to_plane: `intrinsics` must be finite"),
        (lambda: glide.simulate(jax.random.split(jax.random.key(0), 2)), ValueError,
         r"simulate: `key` must be one PRNG key"),
        (lambda: glide.plan_log_prior([A], length_bias="1"), TypeError,
         r"plan_log_prior: `length_bias` must be a real number"),
        (lambda: glide.surface_heights(A, cube_size=-1.0), ValueError,
         r"surface_heights: `cube_size` must be a positive finite number"),
        (lambda: glide.TowerTask(max_detours=1.0), TypeError, r"TowerTask: `max_detours` must be "
         r"an int"),
        (lambda: glide.TowerTask(cubes="red"), TypeError, r"TowerTask: `cubes` must be a tuple"),
        (lambda: glide.umeyama(np.zeros((4, 3), np.complex64), np.zeros((4, 3))), TypeError,
         r"umeyama: `src` must be a real array"),
        (lambda: glide.apply_similarity(None, np.zeros((2, 4, 4))), TypeError,
         r"apply_similarity: `calib` must be a glide.SlamCalibration"),
        (lambda: glide.thesis_scores(np.zeros(5), 0, 1.0, 1.0, 1.0), ValueError,
         r"thesis_scores: `num_segments` must be an int >= 1"),
        (lambda: glide.tag_object_points("0.1"), TypeError,
         r"tag_object_points: `size` must be a real number"),
    ]
    for call, err, msg in cases:
        with pytest.raises(err, match=msg):
            call()


# ----------------------------------------------------------------------------- fuzzing
ARGS = {  # argument: (good values, hostile values)
    "lambda_m": (st.floats(1.0, 1e3), _numbers()),
    "lambda_s": (st.floats(0.1, 100.0), _numbers()),
    "d_max": (st.floats(0.1, 10.0), _numbers()),
    "key": (st.just(jax.random.key(0)), _keys()),
    "num_samples": (st.just(256), st.sampled_from([0, 2.5, "256", True])),
    "bucket": (st.just(32), st.sampled_from([0, 32.0, -1])),
    "plan_log_prior": (st.sampled_from([None, [0.0, 0.0], [0.0, -np.inf], [-np.inf, 0.0],
                                        [1e30, 0.0]]),
                       st.sampled_from([[-np.inf, -np.inf], [np.nan, 0.0], ["0", "0"], [0.0],
                                        np.zeros((2, 1)), [np.inf, 0.0]])),
}


@settings(deadline=None, database=None, derandomize=True, max_examples=FUZZ_EXAMPLES,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data(), method=st.sampled_from(glide.engine.METHODS),
       scale=st.one_of(st.just(0), st.integers(-30, 30)),
       fault=faults(["fixations", *ARGS]))
def test_fuzz_infer_segments(data, method, scale, fault):
    """Half the calls are valid, with fixations of magnitude 10^scale (metres for the
    mixture, whose lengths are metres) and rates in that unit; the others corrupt one
    argument (or, "many", each with probability 1/2) and must be refused by name."""
    unit = 1.0 if method == "mixture" else 10.0 ** scale
    args = {"fixations": (good_fixations(unit), _arrays(rows=(0, 31))), **ARGS}
    kw = draw_args(data, args, fault)
    fix = kw.pop("fixations")
    for name, u in (("lambda_m", 1 / unit), ("lambda_s", 1 / unit), ("d_max", unit)):
        if isinstance(kw[name], float):  # a good value: in the fixations' unit
            kw[name] *= u
    try:
        seg = glide.infer_segments(fix, [A, B], method=method, **kw)
    except (TypeError, ValueError) as e:
        assert str(e).startswith("infer_segments") and "`" in str(e), f"{type(e)}: {e}"
        return
    t, k1 = len(fix), 2 * len(seg.plan)
    cuts = np.asarray(seg.cuts)
    assert cuts.shape == (k1,) and cuts.dtype == np.int32
    assert cuts[0] == 0 and cuts[-1] == t and np.all(np.diff(cuts) >= 0), cuts
    _finite_posterior(seg)
    prior = kw["plan_log_prior"]
    if prior is not None:  # an impossible plan is never chosen and has probability 0
        assert np.all(np.asarray(seg.plan_probs)[np.isneginf(prior)] == 0.0)
    mean = np.asarray(seg.mean_cuts)
    assert mean.shape == (k1,) and np.all(np.isfinite(mean))
    assert np.all(mean >= -1e-3) and np.all(mean <= t + 1e-3)
    assert float(seg.ess) >= 1.0 - 1e-3
