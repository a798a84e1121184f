"""Head poses from AprilTags in scene video: accuracy, outlier tags, interpolation, quality."""

from __future__ import annotations

import numpy as np
import pytest

from jaxabs import glide
from jaxabs.glide._render import render_scene, tag_texture

K = np.array([[560.0, 0, 320], [0, 560.0, 240], [0, 0, 1]])


def _tags():
    # four 8 cm tags on the table (z = 0), black-square corners in OpenCV order
    out = {}
    h = 0.04
    for i, (x, y) in enumerate([(-0.2, 0.1), (0.2, 0.12), (-0.15, -0.15), (0.18, -0.12)]):
        out[i] = np.array([[x - h, y + h, 0], [x + h, y + h, 0], [x + h, y - h, 0],
                           [x - h, y - h, 0]])
    return out


def _image(pose, tags):
    _, black = tag_texture(0)
    tex = [(i, c.mean(0) + (c - c.mean(0)) / black) for i, c in tags.items()]
    return render_scene(K, pose, (480, 640), table_radius=0.6, cubes={}, cube_size=0.065,
                        tags=tex, rng=np.random.default_rng(0))


POSE = np.asarray(glide.look_at(np.array([0.05, -0.45, 0.55]), np.array([0.0, 0.0, 0.0])),
                  np.float64)


def _rot_err_deg(a, b):
    c = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def test_pose_from_all_tags_is_accurate():
    tags = _tags()
    pose, n, rms = glide.pose_from_tags(_image(POSE, tags), K, tags)
    assert n == 4 and rms < 1.0
    assert np.linalg.norm(pose[:3, 3] - POSE[:3, 3]) < 0.005     # 5 mm at 0.7 m
    assert _rot_err_deg(pose, POSE) < 0.3


def test_outlier_tag_rejected():
    import cv2

    tags = _tags()
    img = _image(POSE, tags)
    wrong = dict(tags)
    wrong[1] = tags[1] + np.array([0.12, 0.0, 0.0])   # the map has tag 1 12 cm off
    pose, n, _ = glide.pose_from_tags(img, K, wrong)
    assert n == 3
    assert np.linalg.norm(pose[:3, 3] - POSE[:3, 3]) < 0.005
    # one joint PnP over all corners (no RANSAC) is pulled away by the moved tag
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(
        cv2.aruco.DICT_APRILTAG_36h11))
    corners, ids, _ = det.detectMarkers(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    obj = np.concatenate([wrong[int(i)] for i in ids.reshape(-1)])
    im = np.concatenate([c.reshape(4, 2) for c in corners]).astype(np.float64)
    _, rvec, tvec = cv2.solvePnP(obj, im, K, np.zeros(5), flags=cv2.SOLVEPNP_SQPNP)
    rot = cv2.Rodrigues(rvec)[0]
    naive = -rot.T @ tvec.reshape(3)
    assert np.linalg.norm(naive - POSE[:3, 3]) > 0.02


def test_no_known_tag_gives_none():
    tags = _tags()
    assert glide.pose_from_tags(_image(POSE, tags), K, {99: tags[0]}) is None
    assert glide.pose_from_tags(np.full((480, 640), 128, np.uint8), K, tags) is None


def test_interpolation_and_quality_flags(tmp_path):
    tags = _tags()
    shift = [np.array([dx, 0, 0]) for dx in (0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06)]
    poses = [POSE.copy() for _ in shift]
    for p, s in zip(poses, shift, strict=True):
        p[:3, 3] += s
    blank = np.full((480, 640, 3), 60, np.uint8)
    # frames 1, 3, 4 show no tag; frames 4-6 are 1 s apart (too long a gap to interpolate)
    frames = [_image(poses[0], tags), blank, _image(poses[2], tags), blank,
              blank, _image(poses[5], tags), _image(poses[6], tags)]
    times = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 1.2, 1.3])
    rec = glide.Recording("neon-cloud", "", 1_000, times, np.array([0.0, 0.15, 0.9]),
                          np.zeros((3, 2)), np.ones(3, bool), np.ones(3),
                          glide.Intrinsics(K, np.zeros(5), "radial"), None, (640, 480), None)
    out = glide.write_recording(tmp_path / "r", rec, "neon-cloud", frames=frames)
    rec = glide.read_recording(out)
    head = glide.estimate_head_poses(rec, tags, max_gap_s=0.5)
    assert head.quality.tolist() == [2, 1, 2, 0, 0, 2, 2]
    assert head.num_tags.tolist() == [4, 0, 4, 0, 0, 4, 4]
    # frame 1 lies halfway between two measured frames: the interpolated position is there
    np.testing.assert_allclose(head.camera_to_world[1, :3, 3], poses[1][:3, 3], atol=0.005)
    assert np.all(np.isnan(head.camera_to_world[3]))
    at, ok = glide.poses_at(head, [0.05, 0.35, 1.25], max_gap_s=0.15)
    assert ok.tolist() == [True, False, True]
    np.testing.assert_allclose(at[2, :3, 3], (poses[5][:3, 3] + poses[6][:3, 3]) / 2,
                               atol=0.005)
    with pytest.raises(TypeError, match=r"estimate_head_poses: `tag_map` must be a non-empty"):
        glide.estimate_head_poses(rec, {})
