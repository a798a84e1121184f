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


@settings(FUZZ, max_examples=EXAMPLES["localise"])
@given(fix=_arrays(rows=(0, 12)), t=st.integers(3, 12), cut=st.integers(0, 12),
       robust=st.sampled_from([False, True, 1]))
def test_fuzz_localise(fix, t, cut, robust):
    cuts = [0, min(cut, t), min(cut, t), t]
    seg = glide.Segmentation.from_cuts([A], cuts)
    ok, loc = _raises_named("localise", lambda: glide.localise(fix, seg, robust=robust))
    if not ok:
        return
    assert len(fix) == t and loc  # only a segmentation of these fixations is localised
    for mean, cov in loc.values():
        assert mean.shape == (2,) and np.all(np.isfinite(mean))
        assert cov.shape == (2, 2) and np.all(np.linalg.eigvalsh(cov) > 0)


@settings(FUZZ, max_examples=EXAMPLES["fit_rates"])
@given(fix=_arrays(rows=(0, 20)), labels=st.sampled_from(["split", "cuts", "float", "short"]),
       d_max=st.one_of(st.none(), _numbers()))
def test_fuzz_fit_rates(fix, labels, d_max):
    n = len(fix) if hasattr(fix, "__len__") else 0
    lab = {"split": np.repeat([0, 1, 2], [n // 3, n // 3, n - 2 * (n // 3)]),
           "cuts": np.array([0, n // 2, n // 2 + 2, n]), "float": np.zeros(n),
           "short": np.zeros(max(n - 1, 0), int)}[labels]
    ok, r = _raises_named(("fit_rates", "labels_from_cuts"),
                          lambda: glide.fit_rates(fix, lab, d_max=d_max))
    if ok:
        for name in ("lambda_m", "lambda_s", "d_max", "sigma"):
            assert np.isfinite(r[name]) and r[name] >= 0, (name, r)


@settings(FUZZ, max_examples=EXAMPLES["fit_diagonal_normal"])
@given(points=_arrays(rows=(0, 10)), min_var=_numbers())
def test_fuzz_fit_diagonal_normal(points, min_var):
    ok, out = _raises_named("fit_diagonal_normal",
                            lambda: glide.fit_diagonal_normal(points, min_var=min_var))
    if ok:
        mean, cov = out
        assert mean.shape == (2,) and np.all(np.isfinite(mean))
        assert cov.shape == (2, 2) and np.all(np.isfinite(cov)) and np.all(np.diag(cov) > 0)


@settings(FUZZ, max_examples=EXAMPLES["density_peaks"])
@given(fix=_arrays(rows=(0, 60)), num_peaks=st.sampled_from([1, 4, 0, 2.0, "4"]))
def test_fuzz_density_peaks(fix, num_peaks):
    ok, peaks = _raises_named("density_peaks", lambda: glide.density_peaks(fix, num_peaks))
    if ok:
        assert peaks.shape == (num_peaks, 2) and np.all(np.isfinite(peaks))


@settings(FUZZ, max_examples=EXAMPLES["from_cuts"])
@given(cuts=st.one_of(st.lists(st.integers(-3, 20), min_size=0, max_size=6),
                      st.lists(st.floats(0, 20), min_size=4, max_size=4)),
       plan_index=st.sampled_from([0, 1, -1, 0.0, True]), t=st.integers(1, 20))
def test_fuzz_from_cuts_and_labels(cuts, plan_index, t):
    ok, seg = _raises_named("Segmentation.from_cuts", lambda: glide.Segmentation.from_cuts(
        [A], cuts, plan_index=plan_index))
    if not ok:
        return
    c = np.asarray(seg.cuts)
    assert c.shape == (4,) and c[0] == 0 and np.all(np.diff(c) >= 0)
    assert float(seg.ess) == np.inf and seg.num_fixations == c[-1]
    ok, lab = _raises_named("labels_from_cuts", lambda: glide.labels_from_cuts(c, t))
    assert ok and lab.shape == (t,) and np.all(np.diff(lab) >= 0) and lab.min() >= 0


@settings(FUZZ, max_examples=EXAMPLES["ray_to_plane"])
@given(gaze=_arrays(rows=(0, 4)), intrinsics=st.sampled_from(
    [np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), np.eye(3)[:2], np.full((3, 3), np.nan),
     np.eye(3, dtype=np.complex64), "K"]),
    normal=st.sampled_from([np.array([0.0, 0, 1]), np.zeros(3), np.ones(2), np.array([0, 0, 1j])]))
def test_fuzz_ray_to_plane(gaze, intrinsics, normal):
    pose = glide.look_at(np.array([0.0, 0, 1]), np.zeros(3))
    ok, pts = _raises_named("ray_to_plane", lambda: glide.ray_to_plane(
        gaze, intrinsics, pose, np.zeros(3), normal))
    if ok:
        pts = np.asarray(pts)
        assert pts.shape == (len(gaze), 3)
        g = np.asarray(gaze, np.float64)
        # a finite ray row gives a finite point or a NaN row (parallel / behind), never inf
        assert not np.any(np.isinf(pts)) and np.all(np.isnan(pts).all(1) | np.isfinite(pts).all(1))
        assert np.all(np.isnan(pts[~np.isfinite(g).all(1)]))

