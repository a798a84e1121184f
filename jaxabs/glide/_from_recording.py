"""GLIDE end to end on a tracker recording: folder -> head poses -> fixations -> table points
-> segmentation -> item locations (and appearances when an overview image is given).

Letters: G gaze samples, T table points used, F frames.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from jaxabs import _validate as V
from jaxabs.glide._fixations import Fixations, fixations_of
from jaxabs.glide._headpose import HeadPoses, estimate_head_poses, poses_at
from jaxabs.glide._localise import localise
from jaxabs.glide._pipeline import correct_parallax, fixations_from_gaze
from jaxabs.glide._recording import Recording, read_recording

__all__ = ["RecordingResult", "from_recording", "undistort_gaze"]


@dataclasses.dataclass(frozen=True)
class RecordingResult:
    """What `from_recording` found, with its intermediate values."""

    locations: dict              # {location symbol group: (mean [2], cov [2, 2])}
    segmentation: object         # the `Segmentation` of the table points
    instances: object            # `InstanceModels` (None without an overview image)
    recording: Recording
    head_poses: HeadPoses        # per frame
    fixations: Fixations         # detected (or the tracker's own)
    points: np.ndarray           # [T, 2] parallax-corrected table points (metres)
    samples: np.ndarray          # [T] int64 gaze-sample index of each point


def undistort_gaze(recording: Recording) -> np.ndarray:
    """`[G, 2]` gaze pixels of the undistorted pinhole camera with the same camera matrix."""
    import cv2

    intr = recording.intrinsics
    px = recording.gaze_px
    if intr is None or not np.any(intr.dist_coeffs):
        return px.copy()
    out = np.full_like(px, np.nan)
    ok = np.all(np.isfinite(px), axis=1)
    pts = px[ok].reshape(-1, 1, 2)
    k = intr.camera_matrix
    und = (cv2.fisheye.undistortPoints(pts, k, intr.dist_coeffs.reshape(4), P=k)
           if intr.model == "fisheye" else cv2.undistortPoints(pts, k, intr.dist_coeffs, P=k))
    out[ok] = und.reshape(-1, 2)
    return out


def from_recording(folder_or_recording, plans, *, tag_map: dict, key,
                   cube_size: float = 0.065, table_radius: float = 0.6,
                   lambda_m: float = 123.0, lambda_s: float = 15.9, d_max: float | None = None,
                   method: str = "mixture", samples: str = "all", rate_hz: float = 60.0,
                   every: int = 1, use_tracker_fixations: bool = True,
                   min_confidence: float = 0.6, num_samples: int = 10_000,
                   fixation_options: dict | None = None, overview=None) -> RecordingResult:
    """Runs GLIDE on a recording folder (or a `Recording`): item locations from scene video
    and gaze, no arrays passed in.

    Steps: `read_recording` -> head poses from the AprilTags of `tag_map`
    (`estimate_head_poses`) -> fixations (`fixations_of`: the tracker's own, or I-DT
    compensated for head motion with those poses) -> every valid gaze sample with a head pose
    (or only those inside fixations, `samples="fixations"`), thinned to at most `rate_hz`
    (the segmentation model's rates
    are per sample at the thesis's 60 Hz) and ray-cast onto the plane half a cube above the
    table (`fixations_from_gaze`) -> `infer_segments` -> `correct_parallax` -> `localise`
    (robust, median/MAD) -> `learn_instances` when `overview` is given.

    Args:
      folder_or_recording: a recording folder (format detected) or a `glide.Recording`.
      plans: candidate plans (`enumerate_plans(task)`).
      tag_map: `{tag_id: black-square corners in the table frame [4, 3]}` (metres).
      key: JAX PRNG key for the segmentation.
      cube_size, table_radius: the scene (metres).
      lambda_m, lambda_s, d_max: the segmentation model's rates (1/m, thesis 3.5.1 at 60 Hz)
        and the table diameter (default `2 * table_radius`).
      method: `infer_segments` method.
      samples: "all" (every valid sample, the default) or "fixations" (samples inside
        fixations only). The segmentation model expects the transition samples between
        items: without them its transitions are empty and it put a whole action into a
        transition on 2 of 3 synthetic neon-native demos (cubes 34-43 cm off), against
        none with "all".
      rate_hz: thin the samples to at most this rate.
      every: detect tags on every k-th frame.
      use_tracker_fixations: use the tracker's fixations when the export has them.
      min_confidence: for reading a folder.
      num_samples: importance samples for the sampling methods.
      fixation_options: extra `detect_fixations` arguments.
      overview: `(image, intrinsics [3, 3], camera_to_world [4, 4])` of a view of the table
        (e.g. a ceiling camera) to learn appearance models in.

    Returns:
      a `RecordingResult`.
    """
    from jaxabs.glide._infer import infer_segments

    fn = "from_recording"
    if isinstance(folder_or_recording, Recording):
        rec = folder_or_recording
    elif isinstance(folder_or_recording, (str, Path)):
        rec = read_recording(folder_or_recording, min_confidence=min_confidence)
    else:
        raise TypeError(f"{fn}: `folder_or_recording` must be a path or a glide.Recording, got "
                        f"{type(folder_or_recording).__name__}.")
    V.check_choice(fn, "samples", samples, ("fixations", "all"))
    rate_hz = V.check_float(fn, "rate_hz", rate_hz, min=0.0, min_open=True)
    cube_size = V.check_float(fn, "cube_size", cube_size, min=0.0, min_open=True)
    table_radius = V.check_float(fn, "table_radius", table_radius, min=0.0, min_open=True)
    if rec.intrinsics is None:
        raise ValueError(f"{fn}: the {rec.format} recording in {rec.folder} has no scene-camera "
                         f"intrinsics, needed to cast gaze rays.")
    head = estimate_head_poses(rec, tag_map, every=every)
    poses, has_pose = poses_at(head, rec.gaze_times_s)
    opts = dict(fixation_options or {})
    opts.setdefault("camera_to_world", np.where(has_pose[:, None, None], poses, np.nan))
    fx = fixations_of(rec, use_tracker=use_tracker_fixations, **opts)
    use = rec.gaze_valid & has_pose
    if samples == "fixations":
        use &= fx.sample_mask(rec.gaze_times_s.size)
    idx = np.nonzero(use)[0]
    if idx.size:  # thin to at most rate_hz: keep a sample once 1/rate_hz has passed
        keep, last = [], -np.inf
        for i in idx:
            if rec.gaze_times_s[i] - last >= 1.0 / rate_hz - 1e-9:
                keep.append(i)
                last = rec.gaze_times_s[i]
        idx = np.asarray(keep, np.int64)
    if idx.size < 2 * max(len(p) for p in plans):
        raise ValueError(f"{fn}: only {idx.size} gaze samples with a head pose in "
                         f"{rec.folder}; are the tags of `tag_map` in view?")
    gaze = undistort_gaze(rec)[idx]
    k = rec.intrinsics.camera_matrix
    pts, kept = fixations_from_gaze(gaze, k, poses[idx], plane_height=cube_size / 2,
                                    table_radius=table_radius)
    seg = infer_segments(pts, plans, key=key, method=method, num_samples=num_samples,
                         lambda_m=lambda_m, lambda_s=lambda_s,
                         d_max=2 * table_radius if d_max is None else d_max)
    corrected, heights = correct_parallax(gaze[kept], k, poses[idx][kept], seg,
                                          cube_size=cube_size, base_height=cube_size / 2)
    locations = localise(corrected, seg, robust=True)
    instances = None
    if overview is not None:
        from jaxabs.glide._instances import learn_instances
        from jaxabs.glide._render import project_np

        image, k_o, pose_o = overview
        f3 = np.concatenate([corrected, heights[:, None]], 1)
        instances = learn_instances(image, project_np(f3, k_o, pose_o), seg)
    return RecordingResult(locations, seg, instances, rec, head, fx, corrected, idx[kept])
