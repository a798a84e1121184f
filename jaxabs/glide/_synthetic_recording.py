"""Synthetic tracker recordings: the demonstrator's scene rendered into a scene video, with
gaze written in a vendor's export format, and the truth to score readers, fixation detectors
and the end-to-end pipeline against.

The head trajectory, cubes and tags are `simulate`'s; each scene frame is drawn with the
ceiling renderer's geometry (`render_scene`) from the glasses' true pose (the cubes stay where
they start: the renderer has no hand). Gaze is restructured into fixations: inside each dwell
on an item, runs of `fixation_s` seconds look at one point with the tracker's noise: the
first at the mean of the simulator's targets of the dwell, each later one a saccade of 2-3 cm
(`refixation_m`) away, joined by one-sample saccades; transitions between items are the
simulator's fast paths (saccades). Blinks (gaze missing, worn 0) start during transitions;
frames are dropped at random (their timestamps skip); time 0 of the recording is
`clock_offset_s` before the first frame and gaze sample; Pupil Core gets a negative
Pupil-Time epoch. Frames run on their own clock (`frame_hz` need not divide `gaze_hz`), each
rendered from the head pose interpolated to its time.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from jaxabs import _validate as V
from jaxabs.glide._headpose import HeadPoses, poses_at
from jaxabs.glide._recording import Intrinsics, Recording, TrackerFixations
from jaxabs.glide._render import render_scene, tag_texture
from jaxabs.glide._simulate import DemoConfig, SceneConfig, _rng, simulate
from jaxabs.glide._write_recording import write_recording

__all__ = ["SyntheticRecording", "synthetic_recording"]


@dataclasses.dataclass
class SyntheticRecording:
    """A written synthetic recording and its truth."""

    folder: Path
    demo: object                    # the `glide.Demo` it was made from
    tag_map: dict                   # {tag_id: black-square corners [4, 3]}
    fixations: TrackerFixations     # true fixations (s from the recording's start)
    frame_poses: np.ndarray         # [F, 4, 4] true poses of the written frames
    gaze_poses: np.ndarray          # [G, 4, 4] true poses at the gaze samples
    recording: Recording            # what was written (video None)


def _project(poses, targets, k):
    pc = np.einsum("nji,nj->ni", poses[:, :3, :3], targets - poses[:, :3, 3])
    return pc[:, :2] / pc[:, 2:3] * np.array([k[0, 0], k[1, 1]]) + k[:2, 2][None]


def synthetic_recording(key, folder, format: str = "neon-cloud", *,  # noqa: A002
                        scene: SceneConfig | None = None, gaze_hz: float = 120.0,
                        frame_hz: float = 30.0, fixation_s=(0.3, 0.7),
                        noise_px: float = 1.0, outlier_rate: float = 0.002,
                        blink_rate: float = 0.5, blink_s=(0.1, 0.25),
                        drop_rate: float = 0.02, clock_offset_s: float | None = None,
                        start_time_ns: int = 1_760_676_788_219_000_000,
                        refixation_m=(0.02, 0.03), head_smooth_s: float = 0.05,
                        duration_s: float | None = None,
                        order=None,
                        tracker_fixations: bool = False) -> SyntheticRecording:
    """Simulates a demonstration and writes it as a tracker export with a rendered video.

    Args:
      key: JAX PRNG key.
      folder: where to write (must be empty or absent).
      format: one of `glide.FORMATS` (tobii-g3 frame times are the video's presentation
        times: dropped frames leave gaps in them).
      gaze_hz, frame_hz: gaze and scene-video rates (any pair, e.g. 200 Hz and 30 fps: each
        frame is rendered from the head pose interpolated to its time).
      fixation_s: range of a fixation's duration inside a dwell.
      refixation_m: range of the amplitude (m on the table) of a refixation saccade inside a
        dwell; refixations stay within its upper end of the dwell's first fixation.
      noise_px, outlier_rate: tracker noise per axis and one-sample jump rate.
      blink_rate: probability per transition of a blink; `blink_s` its duration range.
      drop_rate: fraction of scene frames dropped.
      clock_offset_s: time of the first frame and gaze sample after the recording's start
        (default 0.8 s; tobii-g3 only 0: its frame times are presentation times from 0).
      head_smooth_s: Gaussian low-pass (s) of the demonstrator's head position (0: as is).
      duration_s: keep only the first this many seconds (small fixtures).
      tracker_fixations: also write the true fixations as the tracker's own.

    Returns:
      a `SyntheticRecording`.
    """
    fn = "synthetic_recording"
    gaze_hz = V.check_float(fn, "gaze_hz", gaze_hz, min=0.0, min_open=True)
    frame_hz = V.check_float(fn, "frame_hz", frame_hz, min=0.0, min_open=True)
    drop_rate = V.check_float(fn, "drop_rate", drop_rate, min=0.0, max=1.0, max_open=True)
    scene = SceneConfig() if scene is None else scene
    if clock_offset_s is None:
        clock_offset_s = 0.0 if format == "tobii-g3" else 0.8
    cfg = DemoConfig(rate_hz=gaze_hz, noise_px=noise_px, outlier_rate=outlier_rate)
    demo = simulate(key, scene, cfg, order=order, render=False)
    rng = _rng(key)
    rng = np.random.default_rng(rng.integers(2**63))
    k = demo.intrinsics
    poses, targets, labels = demo.camera_to_world.copy(), demo.targets.copy(), demo.labels
    if head_smooth_s > 0:
        # the demonstrator's head sway is a random walk, rough from sample to sample (about
        # 3 mm per 120 Hz sample); a real head is smooth at that scale: low-pass the position
        from scipy.ndimage import gaussian_filter1d

        poses[:, :3, 3] = gaussian_filter1d(poses[:, :3, 3], head_smooth_s * gaze_hz, axis=0,
                                            mode="nearest")
    n = labels.size
    gaze_target = targets.copy()
    fix_runs = []
    for seg in np.unique(labels):
        if seg % 2:
            continue
        idx = np.nonzero(labels == seg)[0]
        a, centre = idx[0], targets[idx].mean(0)
        point = centre
        while a <= idx[-1]:
            m = max(int(round(rng.uniform(*fixation_s) * gaze_hz)), 2)
            b = min(a + m, idx[-1] + 1)
            if idx[-1] + 1 - b < 0.1 * gaze_hz:   # a short remainder joins this fixation
                b = idx[-1] + 1
            # the first fixation at the item's anchor; each refixation a saccade of
            # `refixation_m` from the fixation before (about 1.3-2.2 degrees at 0.8 m) that
            # stays within that distance of the anchor. (Points drawn around the anchor alone
            # put 12% of the refixations between two later points within 1 cm of each other:
            # no saccade a detector could see, yet a true onset.)
            if a > idx[0]:
                step_m = rng.uniform(*refixation_m)
                for _ in range(16):
                    ang = rng.uniform(0, 2 * np.pi)
                    cand = point + step_m * np.array([np.cos(ang), np.sin(ang), 0.0])
                    if np.linalg.norm(cand - centre) <= refixation_m[1]:
                        break
                else:
                    back = centre - point
                    cand = point + step_m * back / max(np.linalg.norm(back), 1e-12)
                point = cand
            gaze_target[a:b] = point
            fix_runs.append((a, b - 1))
            a = b
    gaze = _project(poses, gaze_target, k) + rng.normal(0, noise_px, (n, 2))
    jump = rng.uniform(size=n) < outlier_rate
    gaze[jump] += rng.normal(0, 120.0, (int(jump.sum()), 2))
    valid = np.ones(n, bool)
    for seg in np.unique(labels):
        idx = np.nonzero(labels == seg)[0]
        if seg % 2 and rng.uniform() < blink_rate:
            m = int(round(rng.uniform(*blink_s) * gaze_hz))
            s = idx[0] + int(rng.integers(0, max(idx.size - 1, 1)))
            valid[s:s + m] = False
    # fixations a blink cut into: keep the part before the blink, if long enough
    runs = []
    for a, b in fix_runs:
        bad = np.nonzero(~valid[a:b + 1])[0]
        if bad.size:
            b = a + bad[0] - 1
        if b - a + 1 >= 0.1 * gaze_hz:
            runs.append((a, b))
    gaze[~valid] = np.nan
    if duration_s is not None:
        n = min(n, max(int(duration_s * gaze_hz), 2))
        gaze, valid, poses = gaze[:n], valid[:n], poses[:n]
        runs = [(a, b) for a, b in runs if b < n]
    t_rel = np.arange(n) / gaze_hz
    t_gaze = clock_offset_s + t_rel
    # frames on their own clock (k / frame_hz), each from the head pose at its time
    t_fr = np.arange(int(np.floor(t_rel[-1] * frame_hz + 1e-6)) + 1) / frame_hz
    keep = rng.uniform(size=t_fr.size) >= drop_rate
    keep[[0, -1]] = True
    t_fr = t_fr[keep]
    frame_poses, _ = poses_at(HeadPoses(t_rel, poses, np.full(n, 2, np.int8),
                                        np.zeros(n, np.int32), np.zeros(n)), t_fr)
    t_frame = clock_offset_s + t_fr
    truth = TrackerFixations(t_gaze[[a for a, _ in runs]], t_gaze[[b for _, b in runs]],
                             np.array([np.nanmean(gaze[a:b + 1], 0) for a, b in runs]))
    intr = Intrinsics(np.asarray(k, np.float64), np.zeros(5), "radial")
    h, w = cfg.image_size
    rec = Recording(format, str(folder), int(start_time_ns), t_frame, t_gaze, gaze, valid,
                    np.where(valid, 1.0, 0.0), intr, truth if tracker_fixations else None,
                    (w, h), None)
    colours = dict(scene.colours)
    cube_render = {c: (demo.cube_positions[c], float(rng.uniform(0, np.pi / 2)), colours[c],
                       0.0) for c in scene.cubes}
    _, black = tag_texture(0)
    tex_tags = [(i, c.mean(0) + (c - c.mean(0)) / black) for i, c in demo.tags]
    frame_rng = np.random.default_rng(rng.integers(2**63))
    # sensor noise (2 grey levels): a bank of fields, one drawn per frame (fast to add)
    bank = np.round(frame_rng.normal(0, 2.0, (6, h, w, 3))).astype(np.int16)

    def frames():
        for pose in frame_poses:
            img = render_scene(k, pose, (h, w), table_radius=scene.table_radius,
                               cubes=cube_render, cube_size=scene.cube_size, tags=tex_tags)
            noisy = img.astype(np.int16) + bank[frame_rng.integers(bank.shape[0])]
            yield np.clip(noisy, 0, 255).astype(np.uint8)

    out = write_recording(folder, rec, format, frames=frames())
    return SyntheticRecording(Path(out), demo, {i: c for i, c in demo.tags}, truth,
                              frame_poses, poses, rec)
