"""Fuzzing GLIDE's public entry points: random shapes, dtypes, magnitudes and argument types.

Each call either raises a `TypeError`/`ValueError` that names the function, or returns a
finite result of the documented shape. (`infer_segments` is fuzzed in `test_robustness.py`,
whose known-answer tests compile the same programs.)
"""

import jax
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxabs import glide

A = (("pick", "a", "a-location"), ("place", "a", "building-area"))
FUZZ = settings(deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
EXAMPLES = {"localise": 60, "fit_rates": 40, "fit_diagonal_normal": 60,
            "density_peaks": 40, "from_cuts": 60, "ray_to_plane": 30}


def _raises_named(fn_names, call):
    """`(True, result)` when `call` returns, `(False, None)` on a TypeError/ValueError whose
    message starts with one of `fn_names` (a str or a tuple) and names an argument."""
    try:
        return True, call()
    except (TypeError, ValueError) as e:
        msg = str(e)
        assert msg.startswith(fn_names) and "`" in msg, f"{type(e).__name__}: {msg}"
        return False, None


def _numbers():
    """Numbers of every kind a caller might pass: good, extreme, wrong type."""
    return st.one_of(
        st.floats(1e-3, 1e3),
        st.builds(lambda e: 10.0 ** e, st.integers(-40, 40)),
        st.sampled_from([0.0, -1.0, np.nan, np.inf, -np.inf, True, "1.0", None, 1 + 1j,
                         np.float32(2.0), np.array([1.0, 2.0]), np.int64(3)]))


@st.composite
def _arrays(draw, rows=(0, 40), cols=(2,)):
    """Arrays of random shape, dtype and magnitude (and some non-arrays)."""
    kind = draw(st.sampled_from(["float", "float", "float", "int", "complex", "bool", "str",
                                 "list", "nan", "3d", "scalar"]))
    n = draw(st.integers(*rows))
    c = draw(st.sampled_from(cols + (1, 3)))
    scale = 10.0 ** draw(st.integers(-36, 36))
    seed = draw(st.integers(0, 2 ** 16))
    x = np.random.default_rng(seed).standard_normal((n, c)) * scale
    if kind == "float":
        return x.astype(draw(st.sampled_from([np.float32, np.float64])))
    if kind == "int":
        return (x / scale * 10).astype(np.int32)
    if kind == "complex":
        return x.astype(np.complex64)
    if kind == "bool":
        return x > 0
    if kind == "str":
        return "fixations"
    if kind == "list":
        return x.tolist()
    if kind == "nan":
        return np.where(x > 1.5 * scale, np.nan, x)
    if kind == "3d":
        return x[None]
    return float(scale)


def _keys():
    return st.sampled_from([jax.random.key(0), jax.random.PRNGKey(1),
                            jax.random.split(jax.random.key(2), 2), 0, "key", None])


def good_fixations(unit=1.0, rows=(8, 31)):
    """Valid fixations: float32/64 `[T, 2]` of magnitude `unit`, with a run of repeated rows
    (zero distances) now and then."""
    @st.composite
    def build(draw):
        n = draw(st.integers(*rows))
        x = np.random.default_rng(draw(st.integers(0, 2 ** 16))).standard_normal((n, 2))
        x = x * 0.3 * unit
        if draw(st.booleans()):
            x[: n // 2] = x[0]
        return x.astype(draw(st.sampled_from([np.float32, np.float64])))
    return build()


def faults(args):
    """Which argument a call corrupts: none (half the calls), one of `args`, or "many"."""
    return st.sampled_from([None] * (len(args) + 1) + ["many"] + list(args))


def draw_args(data, args, fault):
    """`{name: value}` with each value from its good strategy, or its hostile one where
    `fault` names it (or, for "many", with probability 1/2)."""
    def bad(name):
        return fault == name or (fault == "many" and data.draw(st.booleans()))
    return {name: data.draw(hostile if bad(name) else good, label=name)
            for name, (good, hostile) in args.items()}


LOCALISE = {"fixations": (good_fixations(rows=(12, 12)), _arrays(rows=(0, 14))),
            "robust": (st.booleans(), st.sampled_from([1, "yes", None]))}


@settings(FUZZ, max_examples=EXAMPLES["localise"])
@given(data=st.data(), cut=st.integers(0, 12), fault=faults(LOCALISE))
def test_fuzz_localise(data, cut, fault):
    kw = draw_args(data, LOCALISE, fault)
    seg = glide.Segmentation.from_cuts([A], [0, cut, cut, 12])
    ok, loc = _raises_named("localise", lambda: glide.localise(kw["fixations"], seg,
                                                               robust=kw["robust"]))
    assert ok or fault is not None
    if not ok:
        return
    assert set(loc) <= {"a-location", "building-area"} and (cut == 0 or "a-location" in loc)
    for mean, cov in loc.values():
        assert mean.shape == (2,) and np.all(np.isfinite(mean))
        assert cov.shape == (2, 2) and np.all(np.linalg.eigvalsh(cov) > 0)


RATE_ARGS = {"fixations": (good_fixations(rows=(9, 20)), _arrays(rows=(0, 20))),
             "labels": (st.sampled_from(["split", "cuts"]), st.sampled_from(["float", "short"])),
             "d_max": (st.one_of(st.none(), st.floats(0.1, 10.0)), _numbers())}


@settings(FUZZ, max_examples=EXAMPLES["fit_rates"])
@given(data=st.data(), fault=faults(RATE_ARGS))
def test_fuzz_fit_rates(data, fault):
    kw = draw_args(data, RATE_ARGS, fault)
    fix = kw["fixations"]
    n = len(fix) if hasattr(fix, "__len__") else 0
    lab = {"split": np.repeat([0, 1, 2], [n // 3, n // 3, n - 2 * (n // 3)]),
           "cuts": np.array([0, n // 2, n // 2 + 2, n]), "float": np.zeros(n),
           "short": np.zeros(max(n - 1, 0), int)}[kw["labels"]]
    ok, r = _raises_named(("fit_rates", "labels_from_cuts"),
                          lambda: glide.fit_rates(fix, lab, d_max=kw["d_max"]))
    if ok:
        for name in ("lambda_m", "lambda_s", "d_max", "sigma"):
            assert np.isfinite(r[name]) and r[name] >= 0, (name, r)


NORMAL_ARGS = {"points": (good_fixations(rows=(1, 10)), _arrays(rows=(0, 10))),
               "min_var": (st.floats(1e-12, 1e-3), _numbers())}


@settings(FUZZ, max_examples=EXAMPLES["fit_diagonal_normal"])
@given(data=st.data(), fault=faults(NORMAL_ARGS))
def test_fuzz_fit_diagonal_normal(data, fault):
    kw = draw_args(data, NORMAL_ARGS, fault)
    ok, out = _raises_named("fit_diagonal_normal", lambda: glide.fit_diagonal_normal(
        kw["points"], min_var=kw["min_var"]))
    assert ok or fault is not None
    if ok:
        mean, cov = out
        assert mean.shape == (2,) and np.all(np.isfinite(mean))
        assert cov.shape == (2, 2) and np.all(np.isfinite(cov)) and np.all(np.diag(cov) > 0)


PEAK_ARGS = {"fixations": (good_fixations(rows=(1, 60)), _arrays(rows=(0, 60))),
             "num_peaks": (st.sampled_from([1, 4]), st.sampled_from([0, 2.0, "4", True]))}


@settings(FUZZ, max_examples=EXAMPLES["density_peaks"])
@given(data=st.data(), fault=faults(PEAK_ARGS))
def test_fuzz_density_peaks(data, fault):
    kw = draw_args(data, PEAK_ARGS, fault)
    ok, peaks = _raises_named("density_peaks", lambda: glide.density_peaks(**kw))
    assert ok or fault is not None
    if ok:
        assert peaks.shape == (kw["num_peaks"], 2) and np.all(np.isfinite(peaks))


CUT_ARGS = {
    "cuts": (st.lists(st.integers(0, 20), min_size=3, max_size=3).map(
        lambda c: [0, *sorted(c)]).filter(lambda c: c[-1] > 0),
             st.one_of(st.lists(st.integers(-3, 20), min_size=0, max_size=6),
                       st.lists(st.floats(0, 20), min_size=4, max_size=4))),
    "plan_index": (st.just(0), st.sampled_from([1, -1, 0.0, True])),
    "t": (st.integers(1, 20), st.sampled_from([0, 2.0, "3"])),
}


@settings(FUZZ, max_examples=EXAMPLES["from_cuts"])
@given(data=st.data(), fault=faults(CUT_ARGS))
def test_fuzz_from_cuts_and_labels(data, fault):
    kw = draw_args(data, CUT_ARGS, fault)
    ok, seg = _raises_named("Segmentation.from_cuts", lambda: glide.Segmentation.from_cuts(
        [A], kw["cuts"], plan_index=kw["plan_index"]))
    if not ok:
        return
    c = np.asarray(seg.cuts)
    assert c.shape == (4,) and c[0] == 0 and np.all(np.diff(c) >= 0)
    assert float(seg.ess) == np.inf and seg.num_fixations == c[-1]
    ok, lab = _raises_named("labels_from_cuts", lambda: glide.labels_from_cuts(c, kw["t"]))
    if ok:
        t = kw["t"]
        assert lab.shape == (t,) and np.all(np.diff(lab) >= 0) and lab.min() >= 0
        np.testing.assert_array_equal(lab[:c[-1]], np.repeat(np.arange(3), np.diff(c))[:t])


K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
RAY_ARGS = {
    "gaze": (st.lists(st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)), min_size=1,
                      max_size=4).map(np.array), _arrays(rows=(0, 4))),
    "intrinsics": (st.just(K), st.sampled_from([np.eye(3)[:2], np.full((3, 3), np.nan),
                                                np.eye(3, dtype=np.complex64), "K"])),
    "normal": (st.sampled_from([np.array([0.0, 0, 1]), np.array([0.0, 1, 0])]),
               st.sampled_from([np.zeros(3), np.ones(2), np.array([0, 0, 1j])])),
}


@settings(FUZZ, max_examples=EXAMPLES["ray_to_plane"])
@given(data=st.data(), fault=faults(RAY_ARGS))
def test_fuzz_ray_to_plane(data, fault):
    kw = draw_args(data, RAY_ARGS, fault)
    gaze = kw["gaze"]
    pose = glide.look_at(np.array([0.0, 0, 1]), np.zeros(3))
    ok, pts = _raises_named("ray_to_plane", lambda: glide.ray_to_plane(
        gaze, kw["intrinsics"], pose, np.zeros(3), kw["normal"]))
    assert ok or fault is not None
    if ok:
        pts = np.asarray(pts)
        assert pts.shape == (len(gaze), 3)
        g = np.asarray(gaze, np.float64)
        # a finite ray row gives a finite point or a NaN row (parallel / behind), never inf
        assert not np.any(np.isinf(pts)) and np.all(np.isnan(pts).all(1) | np.isfinite(pts).all(1))
        assert np.all(np.isnan(pts[~np.isfinite(g).all(1)]))
        if kw["normal"][2] == 1.0:  # the camera looks straight down at z = 0 from z = 1
            hit = np.isfinite(pts).all(1)
            assert hit.all() and np.allclose(pts[:, 2], 0.0, atol=1e-5)
