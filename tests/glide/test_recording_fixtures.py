"""The small synthetic recordings in data/recordings (rendered scene video + gaze export per
format, made by data/make_recordings.py): reader, head poses and fixations against truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jaxabs import glide

DATA = Path(__file__).parent / "data" / "recordings"
FORMATS = ("neon-cloud", "neon-native", "core-export", "tobii-g3")


def _truth(fmt):
    with np.load(DATA / f"{fmt}.truth.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("fmt", FORMATS)
def test_fixture_reads_with_truth(fmt):
    truth = _truth(fmt)
    rec = glide.read_recording(DATA / fmt)
    assert rec.format == fmt and rec.frame_size == (640, 480)
    assert rec.gaze_times_s.shape == (360,)                       # 3 s at 120 Hz
    np.testing.assert_allclose(rec.gaze_times_s, truth["gaze_times_s"], atol=2e-6)
    np.testing.assert_allclose(rec.frame_times_s, truth["frame_times_s"], atol=2e-6)
    assert np.array_equal(rec.gaze_valid, truth["gaze_valid"]) and not rec.gaze_valid.all()
    if fmt != "tobii-g3":   # 5% of frames dropped: the timestamps skip
        assert rec.num_frames < 45 and np.diff(rec.frame_times_s).max() > 0.1
    frames = list(rec.frames(indices=[0, rec.num_frames - 1]))
    assert frames[0][1].shape == (480, 640, 3)


@pytest.mark.parametrize("fmt", FORMATS)
def test_fixture_head_poses_and_fixations(fmt):
    truth = _truth(fmt)
    rec = glide.read_recording(DATA / fmt)
    tags = dict(zip(truth["tag_ids"].tolist(), truth["tag_corners"], strict=True))
    head = glide.estimate_head_poses(rec, tags)
    good = head.quality > 0
    assert good.mean() > 0.9
    err = np.linalg.norm(head.camera_to_world[good, :3, 3] - truth["frame_poses"][good, :3, 3],
                         axis=1)
    assert np.median(err) < 0.03                                    # camera centre, ~1 m away
    # what gaze mapping needs: where a ray lands on the table (here the image centre's ray)
    k = rec.intrinsics.camera_matrix
    centre = np.tile(k[:2, 2], (int(good.sum()), 1))
    est = glide.ray_to_plane(centre, k, head.camera_to_world[good], np.zeros(3),
                             np.array([0.0, 0.0, 1.0]))
    tru = glide.ray_to_plane(centre, k, truth["frame_poses"][good], np.zeros(3),
                             np.array([0.0, 0.0, 1.0]))
    assert np.median(np.linalg.norm(np.asarray(est) - np.asarray(tru), axis=1)) < 0.01
    poses, ok = glide.poses_at(head, rec.gaze_times_s)
    fx = glide.detect_fixations(rec.gaze_times_s, rec.gaze_px, rec.gaze_valid & ok,
                                intrinsics=rec.intrinsics,
                                camera_to_world=np.where(ok[:, None, None], poses, np.nan))
    d = np.abs(truth["fix_start_s"][:, None] - fx.start_s[None]).min(1)
    assert truth["fix_start_s"].size >= 3 and np.mean(d <= 0.05) >= 0.7


def test_from_recording_argument_errors():
    truth = _truth("neon-cloud")
    tags = dict(zip(truth["tag_ids"].tolist(), truth["tag_corners"], strict=True))
    plans = glide.enumerate_plans(glide.TowerTask(cubes=("red", "green"),
                                                  order=("red", "green")))
    with pytest.raises(TypeError, match=r"from_recording: `folder_or_recording` must be a path "
                                        r"or a glide.Recording"):
        glide.from_recording(3, plans, tag_map=tags, key=None)
    far = {i: c + np.array([5.0, 0.0, 0.0]) for i, c in tags.items()}   # a wrong map: no pose
    with pytest.raises(ValueError, match=r"from_recording: only 0 gaze samples with a head "
                                         r"pose"):
        glide.from_recording(DATA / "neon-cloud", plans, tag_map={99: far[0]}, key=None)


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["neon-cloud", "core-export"])
def test_from_recording_end_to_end(tmp_path, fmt):
    import jax

    s = glide.synthetic_recording(jax.random.key(4), tmp_path / fmt, fmt)
    res = glide.from_recording(tmp_path / fmt, s.demo.plans, tag_map=s.tag_map,
                               key=jax.random.key(0))
    assert res.segmentation.plan == s.demo.plan
    for cube, xy in s.demo.cube_positions.items():
        assert np.linalg.norm(res.locations[glide.cube_location(cube)][0] - xy) < 0.10, cube


def test_synthetic_tobii_with_drops_at_30_fps_and_200_hz(tmp_path):
    # frame rate not dividing the gaze rate, and dropped frames in a format whose frame times
    # are the video's presentation times
    import jax

    s = glide.synthetic_recording(jax.random.key(2), tmp_path / "g3", "tobii-g3", gaze_hz=200.0,
                                  frame_hz=30.0, drop_rate=0.2, duration_s=1.0)
    rec = glide.read_recording(s.folder)
    assert rec.gaze_times_s.size == 200
    np.testing.assert_allclose(np.diff(rec.gaze_times_s), 0.005, atol=2e-6)
    slots = np.round(rec.frame_times_s * 30.0)
    np.testing.assert_allclose(rec.frame_times_s, slots / 30.0, atol=1e-4)   # on a 30 fps grid
    assert rec.num_frames == s.recording.num_frames < 30                      # some dropped
    assert np.diff(slots).max() >= 2
    # each frame is rendered from the head pose interpolated to its own time (k / 30 s lies
    # between gaze samples unless 3 divides k): linear in position
    pos = s.gaze_poses[:, :3, 3]
    i = np.floor(slots * 200.0 / 30.0 + 1e-9).astype(int)
    w = (slots * 200.0 / 30.0 - i)[:, None]
    assert np.any(w > 0.1)
    np.testing.assert_allclose(s.frame_poses[:, :3, 3], pos[i] + w * (pos[i + 1] - pos[i]),
                               atol=1e-9)
    head = glide.estimate_head_poses(rec, s.tag_map)
    assert np.all(head.quality == 2)
