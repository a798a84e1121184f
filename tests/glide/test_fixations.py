"""Fixation detection (I-DT, I-VT) on hand-made gaze traces with known fixations."""

from __future__ import annotations

import numpy as np
import pytest

from jaxabs import glide
from jaxabs.glide import detect_fixations, fixations_of, gaze_angles

PPD = 20.0  # pixels per degree of the hand-made traces


def trace(points, durations, *, rate=200.0, saccade_s=0.03, noise_deg=0.05, seed=0):
    """Fixations at `points` (px) for `durations` (s) joined by linear saccades.

    Returns `(t, px, onsets, offsets)` (true onsets/offsets in seconds).
    """
    rng = np.random.default_rng(seed)
    t, px, on, off = [], [], [], []
    now = 0.0
    dt = 1.0 / rate
    for k, (p, d) in enumerate(zip(points, durations, strict=True)):
        n = int(round(d * rate))
        on.append(now)
        tt = now + dt * np.arange(n)
        t.append(tt)
        px.append(np.asarray(p, float)[None] + rng.normal(0, noise_deg * PPD, (n, 2)))
        now = tt[-1] + dt
        off.append(tt[-1])
        if k + 1 < len(points):
            m = int(round(saccade_s * rate))
            s = (np.arange(1, m + 1) / (m + 1))[:, None]
            t.append(now + dt * np.arange(m))
            px.append((1 - s) * np.asarray(p, float) + s * np.asarray(points[k + 1], float))
            now += dt * m
    return np.concatenate(t), np.concatenate(px), np.array(on), np.array(off)


POINTS = [(100.0, 100.0), (400.0, 150.0), (250.0, 380.0)]


@pytest.mark.parametrize("method", ["idt", "ivt"])
def test_three_fixations_found_with_onsets(method):
    t, px, on, off = trace(POINTS, [0.3, 0.4, 0.25])
    fx = detect_fixations(t, px, px_per_degree=PPD, method=method)
    assert fx.start_s.shape == (3,)
    # onsets within one 200 Hz sample (I-VT's 20 ms window can move it by one more)
    np.testing.assert_allclose(fx.start_s, on, atol=0.0101)
    np.testing.assert_allclose(fx.end_s, off, atol=0.0101)
    np.testing.assert_allclose(fx.px, POINTS, atol=1.5)  # mean of ~60 samples, sd 1 px
    assert np.all(fx.first <= fx.last) and np.all(t[fx.first] == fx.start_s)


@pytest.mark.parametrize("method", ["idt", "ivt"])
def test_blink_gap_bridged_or_splitting(method):
    t, px, _, _ = trace([(200.0, 200.0)], [0.6], noise_deg=0.02)
    valid = np.ones(t.size, bool)
    valid[40:50] = False                  # 50 ms blink: bridged (max_gap_s 75 ms)
    px[40:50] = np.nan
    fx = detect_fixations(t, px, valid, px_per_degree=PPD, method=method)
    assert fx.start_s.shape == (1,) and fx.end_s[0] == pytest.approx(t[-1])
    valid[40:70] = False                  # 150 ms: two fixations
    fx = detect_fixations(t, px, valid, px_per_degree=PPD, method=method)
    np.testing.assert_allclose(fx.start_s, [0.0, t[70]])
    np.testing.assert_allclose(fx.end_s, [t[39], t[-1]])


def test_idt_dispersion_threshold_exact():
    # 0.2 s at x = 0, then 0.2 s at x = d (no noise): one fixation iff d <= 1.5 degrees
    t = np.arange(80) / 200.0
    for d_deg, count in ((1.4, 1), (1.6, 2)):
        px = np.zeros((80, 2))
        px[40:, 0] = d_deg * PPD
        fx = detect_fixations(t, px, px_per_degree=PPD, method="idt")
        assert fx.start_s.shape == (count,), d_deg
    fx = detect_fixations(t, px, px_per_degree=PPD, method="idt", max_dispersion_deg=1.7)
    assert fx.start_s.shape == (1,)


@pytest.mark.parametrize("method", ["idt", "ivt"])
def test_short_fixation_dropped(method):
    t, px, on, _ = trace(POINTS, [0.3, 0.05, 0.3])    # the middle one is 50 ms
    fx = detect_fixations(t, px, px_per_degree=PPD, method=method, min_duration_s=0.08)
    np.testing.assert_allclose(fx.start_s, on[[0, 2]], atol=0.0101)


def test_ivt_velocity_threshold():
    # a slow drift of 20 deg/s is a (pursuit-like) fixation under 30 deg/s, not under 10
    t = np.arange(60) / 200.0
    px = np.stack([20.0 * t * PPD, np.zeros(60)], 1)
    assert detect_fixations(t, px, px_per_degree=PPD, method="ivt").start_s.shape == (1,)
    assert detect_fixations(t, px, px_per_degree=PPD, method="ivt",
                            velocity_deg_s=10.0).start_s.shape == (0,)


def test_head_motion_compensation():
    # a world-fixed target while the head turns at 40 deg/s about the camera's y axis: the
    # gaze pixel sweeps across the image (no fixation in head coordinates), but the ray in
    # the world stays put (one fixation once the head poses are given)
    from scipy.spatial.transform import Rotation

    f = 500.0
    k = np.array([[f, 0, 320], [0, f, 240], [0, 0, 1]])
    t = np.arange(100) / 200.0
    yaw = np.radians(40.0 * t - 10.0)
    poses = np.tile(np.eye(4), (t.size, 1, 1))
    poses[:, :3, :3] = Rotation.from_euler("y", yaw[:, None]).as_matrix()
    ray_cam = np.einsum("nji,j->ni", poses[:, :3, :3], [0.0, 0.0, 1.0])  # R^T world z
    px = ray_cam[:, :2] / ray_cam[:, 2:] * f + [320, 240]
    intr = glide.Intrinsics(k, np.zeros(5), "radial")
    assert detect_fixations(t, px, intrinsics=intr).start_s.shape == (0,)
    fx = detect_fixations(t, px, intrinsics=intr, camera_to_world=poses)
    assert fx.start_s.tolist() == [0.0] and fx.end_s[0] == t[-1]
    with pytest.raises(ValueError, match=r"detect_fixations: `camera_to_world` must be "
                                         r"\[G, 4, 4\] with G = 100"):
        detect_fixations(t, px, intrinsics=intr, camera_to_world=poses[:5])


def test_gaze_angles_from_intrinsics():
    k = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    ang = gaze_angles([[320, 240], [820, 240], [320, 740]], glide.Intrinsics(k, np.zeros(5),
                                                                              "radial"))
    np.testing.assert_allclose(ang, [[0, 0], [45, 0], [0, 45]], atol=1e-9)
    # with barrel distortion, an off-centre pixel is farther out than the pinhole says
    d = glide.Intrinsics(k, np.array([-0.3, 0, 0, 0, 0]), "radial")
    assert gaze_angles([[720, 240]], d)[0, 0] > gaze_angles([[720, 240]], k)[0, 0] + 1.0


def _recording(fixations):
    t, px, _, _ = trace(POINTS, [0.3, 0.4, 0.25])
    k = np.array([[PPD * 57.29578, 0, 0], [0, PPD * 57.29578, 0], [0, 0, 1]])
    return glide.Recording("neon-cloud", "", 0, np.zeros(0), t, px, np.ones(t.size, bool),
                           np.ones(t.size), glide.Intrinsics(k, np.zeros(5), "radial"),
                           fixations, None, None)


def test_tracker_fixations_used_when_present():
    own = glide.TrackerFixations(np.array([0.1, 0.5]), np.array([0.2, 0.6]),
                                 np.array([[1.0, 2.0], [3.0, 4.0]]))
    fx = fixations_of(_recording(own))
    np.testing.assert_array_equal(fx.start_s, [0.1, 0.5])
    np.testing.assert_array_equal(fx.px, [[1.0, 2.0], [3.0, 4.0]])
    assert fx.first.tolist() == [20, 100] and fx.last.tolist() == [40, 120]
    # without them (or refused), the detector runs with the recording's intrinsics
    for rec in (_recording(None), _recording(own)):
        fx = fixations_of(rec, use_tracker=False)
        assert fx.start_s.shape == (3,)
    mask = fx.sample_mask(rec.gaze_times_s.size)
    assert mask.sum() == int(np.sum(fx.last - fx.first + 1))


def test_detector_argument_errors():
    t = np.arange(10) / 100.0
    with pytest.raises(ValueError, match=r"detect_fixations: `gaze_px` must be \[G, 2\] with "
                                         r"G = len\(times_s\) = 10"):
        detect_fixations(t, np.zeros((9, 2)), px_per_degree=PPD)
    with pytest.raises(ValueError, match=r"detect_fixations: give `intrinsics` or "
                                         r"`px_per_degree`"):
        detect_fixations(t, np.zeros((10, 2)))
    with pytest.raises(ValueError, match=r"detect_fixations: `times_s` must not decrease"):
        detect_fixations(t[::-1], np.zeros((10, 2)), px_per_degree=PPD)
    with pytest.raises(ValueError, match=r"detect_fixations.*method"):
        detect_fixations(t, np.zeros((10, 2)), px_per_degree=PPD, method="hmm")
    with pytest.raises(TypeError, match=r"fixations_of: `recording` must be a glide.Recording"):
        fixations_of({"t": t})
