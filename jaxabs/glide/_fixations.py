"""Raw gaze samples to fixations: I-DT (dispersion) and I-VT (velocity) detectors.

Letters: G gaze samples, K fixations.

Both work on gaze directions, not pixels: each pixel is undistorted with the scene camera's
intrinsics into a ray and turned into azimuth / elevation in degrees, so thresholds mean the
same on any camera. Samples that are not valid (no gaze, not worn, blink, low confidence) are
dropped first; a run of them longer than `max_gap_s` ends a fixation.

I-DT (Salvucci & Goldberg 2000, "Identifying fixations and saccades in eye-tracking
protocols"): a window of at least `min_duration_s` whose dispersion
`(max az - min az) + (max el - min el)` is at most `max_dispersion_deg` is a fixation, grown
while the dispersion stays under it. Defaults: 1.5 deg and 80 ms (Pupil Player's defaults for
its I-DT; Salvucci & Goldberg suggest 0.5-1 deg for desktop trackers, whose noise is lower).
On 12 synthetic recordings (`synthetic_recording`, 120 Hz, 1 px noise) with head poses from
the tags, 1.5 deg with the 3-sample median and head-motion compensation matched 96% of the true
onsets within 50 ms (1.25 deg: 98%, with 16% more fixations detected; 1.0 deg: 95%; I-VT:
90%; I2MC on the same compensated angles, as in the glide benchmark: 60%).
Where the misses came from (issue 29, from 88.5%): (1) head-pose error, which head-motion
compensation turns into gaze drift and late onsets: OpenCV's SUBPIX corners were biased
inward (0.56 deg median rotation error; edge fits in `estimate_head_poses`, 0.1 deg) and the
poses were averaged over 0.1 s, blurring head turns; (2) the simulator's truth, whose
refixations inside a dwell could land within 1 cm of the one before (no saccade, yet an
onset); (3) what is left: refixation saccades of 2 cm at about 1.1 m (1 deg, less where
foreshortened) that stay under the dispersion threshold and merge into the fixation before.
Blinks and the minimum duration caused none of the misses (all were merged refixations or
late / early onsets): a blink ends a fixation (`max_gap_s`), and the truth keeps a fixation
only up to a blink inside it.

I-VT (the Tobii I-VT filter of Olsen 2012, "The Tobii I-VT fixation filter"): the angular
velocity over a `velocity_window_s` = 20 ms window; samples below `velocity_deg_s` = 30 deg/s
are fixation samples; adjacent fixations closer than 75 ms in time and 0.5 deg in angle are
merged; fixations shorter than 60 ms are dropped (the paper's defaults).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxabs import _validate as V

__all__ = ["Fixations", "gaze_angles", "detect_fixations", "fixations_of"]


class Fixations(NamedTuple):
    """Detected fixations."""

    start_s: np.ndarray   # [K] float64 onset (time of the first sample)
    end_s: np.ndarray     # [K] float64 offset (time of the last sample)
    px: np.ndarray        # [K, 2] float64 mean gaze pixel of its samples
    first: np.ndarray     # [K] int64 index of the first gaze sample
    last: np.ndarray      # [K] int64 index of the last gaze sample (inclusive)

    def sample_mask(self, num_samples: int) -> np.ndarray:
        """`[G]` bool: the sample lies inside a fixation."""
        m = np.zeros(num_samples + 1, np.int64)
        np.add.at(m, self.first, 1)
        np.add.at(m, self.last + 1, -1)
        return np.cumsum(m)[:num_samples] > 0


def gaze_angles(gaze_px, intrinsics=None, *, px_per_degree: float | None = None,
                camera_to_world=None) -> np.ndarray:
    """`[G, 2]` (azimuth, elevation) in degrees of gaze pixels (undistorted with `intrinsics`,
    a `glide.Intrinsics` or a `[3, 3]` matrix), or pixels / `px_per_degree` without one.

    With `camera_to_world` (`[G, 3, 3]` or `[G, 4, 4]` head poses) the rays are turned into
    the world frame and measured in the frame of the mean head orientation: the angles of a
    world-fixed gaze target then stay put while the head turns (head-motion compensation,
    as Pupil Labs' detector does with optic flow)."""
    import cv2

    px = np.asarray(gaze_px, np.float64).reshape(-1, 2)
    if intrinsics is None:
        if px_per_degree is None:
            raise ValueError("gaze_angles: give `intrinsics` or `px_per_degree` to measure "
                             "gaze in degrees.")
        return px / float(px_per_degree)
    k = np.asarray(getattr(intrinsics, "camera_matrix", intrinsics), np.float64)
    dist = getattr(intrinsics, "dist_coeffs", None)
    model = getattr(intrinsics, "model", "radial")
    ok = np.all(np.isfinite(px), axis=1)
    xy = np.full_like(px, np.nan)
    if ok.any():
        pts = px[ok].reshape(-1, 1, 2)
        if model == "fisheye":
            und = cv2.fisheye.undistortPoints(pts, k, np.asarray(dist, np.float64).reshape(4))
        else:
            und = cv2.undistortPoints(pts, k, None if dist is None else np.asarray(dist))
        xy[ok] = und.reshape(-1, 2)
    ray = np.concatenate([xy, np.ones((xy.shape[0], 1))], 1)
    if camera_to_world is not None:
        from scipy.spatial.transform import Rotation

        rot = np.asarray(camera_to_world, np.float64)[:, :3, :3]
        if rot.shape[0] != px.shape[0]:
            raise ValueError(f"gaze_angles: `camera_to_world` must be [G, 4, 4] with G = "
                             f"{px.shape[0]}, got {np.shape(camera_to_world)}.")
        fin = np.all(np.isfinite(rot), axis=(1, 2))
        ray[~fin] = np.nan
        if fin.any():
            ref = Rotation.from_matrix(rot[fin]).mean().as_matrix()
            ray[fin] = np.einsum("ij,nik,nk->nj", ref, rot[fin], ray[fin])
    az = np.degrees(np.arctan2(ray[:, 0], ray[:, 2]))
    el = np.degrees(np.arctan2(ray[:, 1], np.hypot(ray[:, 0], ray[:, 2])))
    return np.stack([az, el], 1)


def _check(fn, times_s, gaze_px, valid):
    t = np.asarray(V.check_array(fn, "times_s", times_s, ndim=1, allow_empty=True), np.float64)
    px = np.asarray(V.check_array(fn, "gaze_px", gaze_px, ndim=2, finite=False,
                                   allow_empty=True), np.float64)
    if px.shape != (t.size, 2):
        raise ValueError(f"{fn}: `gaze_px` must be [G, 2] with G = len(times_s) = {t.size}, "
                         f"got {px.shape}.")
    if np.any(np.diff(t) < 0):
        raise ValueError(f"{fn}: `times_s` must not decrease.")
    v = np.ones(t.size, bool) if valid is None else np.asarray(valid)
    if v.shape != (t.size,) or v.dtype != bool:
        raise ValueError(f"{fn}: `valid` must be a [G] bool array, got {v.dtype} {v.shape}.")
    return t, px, v & np.all(np.isfinite(px), axis=1)


def _idt(t, ang, max_disp, min_dur, max_gap):
    n = t.size
    out = []
    i = 0
    while i < n:
        j = int(np.searchsorted(t, t[i] + min_dur - 1e-9))
        if j >= n:
            break
        if np.any(np.diff(t[i:j + 1]) > max_gap):
            i += 1
            continue
        lo, hi = ang[i:j + 1].min(0), ang[i:j + 1].max(0)
        if np.sum(hi - lo) > max_disp:
            i += 1
            continue
        while j + 1 < n and t[j + 1] - t[j] <= max_gap:
            nlo, nhi = np.minimum(lo, ang[j + 1]), np.maximum(hi, ang[j + 1])
            if np.sum(nhi - nlo) > max_disp:
                break
            lo, hi, j = nlo, nhi, j + 1
        out.append((i, j))
        i = j + 1
    return out


def _ivt(t, ang, vel_thr, window, min_dur, max_gap, merge_s, merge_deg):
    n = t.size
    if n < 2:
        return []
    # velocity over a window centred on each sample (Olsen 2012: 20 ms)
    lo = np.searchsorted(t, t - window / 2, side="left")
    hi = np.searchsorted(t, t + window / 2, side="right") - 1
    lo = np.minimum(lo, np.maximum(hi - 1, 0))
    hi = np.maximum(hi, np.minimum(lo + 1, n - 1))
    dt = np.maximum(t[hi] - t[lo], 1e-9)
    vel = np.linalg.norm(ang[hi] - ang[lo], axis=1) / dt
    slow = vel < vel_thr
    runs, i = [], 0
    while i < n:
        if not slow[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and slow[j + 1] and t[j + 1] - t[j] <= max_gap:
            j += 1
        runs.append([i, j])
        i = j + 1
    merged: list = []
    for r in runs:
        if merged:
            p = merged[-1]
            close = t[r[0]] - t[p[1]] <= merge_s
            near = np.linalg.norm(ang[r[0]:r[1] + 1].mean(0) - ang[p[0]:p[1] + 1].mean(0))
            if close and near <= merge_deg:
                p[1] = r[1]
                continue
        merged.append(list(r))
    return [(a, b) for a, b in merged if t[b] - t[a] >= min_dur]


def detect_fixations(times_s, gaze_px, valid=None, *, intrinsics=None,
                     px_per_degree: float | None = None, camera_to_world=None,
                     method: str = "idt",
                     max_dispersion_deg: float = 1.5, min_duration_s: float = 0.08,
                     velocity_deg_s: float = 30.0, velocity_window_s: float = 0.02,
                     max_gap_s: float = 0.075, merge_gap_s: float = 0.075,
                     merge_angle_deg: float = 0.5, smooth_samples: int = 3) -> Fixations:
    """Fixations of a gaze trace by I-DT or I-VT (see the module docstring for the rules).

    Args:
      times_s: `[G]` sample times (s), non-decreasing.
      gaze_px: `[G, 2]` gaze pixels (NaN allowed where `valid` is False).
      valid: `[G]` bool (default all); invalid samples are left out.
      intrinsics: the scene camera (`glide.Intrinsics` or `[3, 3]`) to measure angles, or
      px_per_degree: pixels per degree when no intrinsics are known.
      camera_to_world: `[G, 4, 4]` head poses to compensate head motion (see
        `gaze_angles`); samples without a finite pose are left out.
      method: "idt" (dispersion) or "ivt" (velocity).
      max_dispersion_deg, min_duration_s: I-DT thresholds (min duration also I-VT's; Olsen's
        I-VT minimum is 60 ms).
      velocity_deg_s, velocity_window_s: I-VT's velocity threshold and window.
      max_gap_s: a longer run of invalid samples ends a fixation (Olsen: 75 ms gap fill).
      merge_gap_s, merge_angle_deg: I-VT merges fixations closer than both.
      smooth_samples: moving-median window over the valid samples before either detector
        (Olsen 2012's noise reduction, 3 samples; 1 turns it off).

    Returns:
      `Fixations`, in time order.

    Example:
      >>> t = np.arange(0, 1, 0.005); px = np.where(t[:, None] < 0.5, 100.0, 300.0) * [1, 1]
      >>> detect_fixations(t, px, px_per_degree=20.0).start_s  # doctest: +SKIP
      array([0. , 0.5])
    """
    fn = "detect_fixations"
    t, px, ok = _check(fn, times_s, gaze_px, valid)
    V.check_choice(fn, "method", method, ("idt", "ivt"))
    max_disp = V.check_float(fn, "max_dispersion_deg", max_dispersion_deg, min=0.0,
                             min_open=True)
    min_dur = V.check_float(fn, "min_duration_s", min_duration_s, min=0.0)
    max_gap = V.check_float(fn, "max_gap_s", max_gap_s, min=0.0)
    smooth_samples = V.check_int(fn, "smooth_samples", smooth_samples, min=1)
    if px_per_degree is not None:
        px_per_degree = V.check_float(fn, "px_per_degree", px_per_degree, min=0.0,
                                      min_open=True)
    if intrinsics is None and px_per_degree is None:
        raise ValueError(f"{fn}: give `intrinsics` or `px_per_degree` (thresholds are in "
                         f"degrees).")
    poses = None
    if camera_to_world is not None:
        if intrinsics is None:
            raise ValueError(f"{fn}: `camera_to_world` needs `intrinsics` (rays, not pixels).")
        poses = np.asarray(camera_to_world, np.float64)
        if poses.shape[:1] != (t.size,) or poses.shape[1:] not in ((4, 4), (3, 3)):
            raise ValueError(f"{fn}: `camera_to_world` must be [G, 4, 4] with G = {t.size}, "
                             f"got {poses.shape}.")
        ok &= np.all(np.isfinite(poses[:, :3, :3]), axis=(1, 2))
    idx = np.nonzero(ok)[0]
    ang = gaze_angles(px[idx], intrinsics, px_per_degree=px_per_degree,
                      camera_to_world=None if poses is None else poses[idx])
    tv = t[idx]
    if smooth_samples > 1 and ang.shape[0] >= smooth_samples:
        # Olsen 2012's noise reduction: a moving median over `smooth_samples` valid samples
        h = smooth_samples // 2
        pad = np.pad(ang, ((h, smooth_samples - 1 - h), (0, 0)), mode="edge")
        win = np.lib.stride_tricks.sliding_window_view(pad, smooth_samples, axis=0)
        ang = np.median(win, axis=-1)
    if method == "idt":
        spans = _idt(tv, ang, max_disp, min_dur, max_gap)
    else:
        vel = V.check_float(fn, "velocity_deg_s", velocity_deg_s, min=0.0, min_open=True)
        win = V.check_float(fn, "velocity_window_s", velocity_window_s, min=0.0)
        spans = _ivt(tv, ang, vel, win, min_dur, max_gap,
                     V.check_float(fn, "merge_gap_s", merge_gap_s, min=0.0),
                     V.check_float(fn, "merge_angle_deg", merge_angle_deg, min=0.0))
    a = np.asarray([s for s, _ in spans], np.int64)
    b = np.asarray([e for _, e in spans], np.int64)
    centres = np.asarray([px[idx[s:e + 1]].mean(0) for s, e in spans]).reshape(-1, 2)
    return Fixations(tv[a] if a.size else np.zeros(0), tv[b] if b.size else np.zeros(0),
                     centres, idx[a] if a.size else a, idx[b] if b.size else b)


def fixations_of(recording, *, use_tracker: bool = True, **detector) -> Fixations:
    """The fixations of a `glide.Recording`: the tracker's own when it wrote them (and
    `use_tracker`), else `detect_fixations(..., **detector)` on its valid samples.

    The tracker's fixations are matched to the recording's samples by time (`first`/`last`
    are the first and last valid samples inside each).
    """
    from jaxabs.glide._recording import Recording

    if not isinstance(recording, Recording):
        raise TypeError(f"fixations_of: `recording` must be a glide.Recording, got "
                        f"{type(recording).__name__}.")
    V.check_bool("fixations_of", "use_tracker", use_tracker)
    t = recording.gaze_times_s
    if use_tracker and recording.fixations is not None:
        fx = recording.fixations
        keep, first, last = [], [], []
        vi = np.nonzero(recording.gaze_valid)[0]
        for k, (s, e) in enumerate(zip(fx.start_s, fx.end_s, strict=True)):
            inside = vi[(t[vi] >= s) & (t[vi] <= e)]
            if inside.size:
                keep.append(k)
                first.append(inside[0])
                last.append(inside[-1])
        keep = np.asarray(keep, np.int64)
        return Fixations(fx.start_s[keep], fx.end_s[keep], fx.px[keep],
                         np.asarray(first, np.int64), np.asarray(last, np.int64))
    if recording.intrinsics is not None:
        detector.setdefault("intrinsics", recording.intrinsics)
    return detect_fixations(t, recording.gaze_px, recording.gaze_valid, **detector)
