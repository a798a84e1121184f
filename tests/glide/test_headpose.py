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


def _inward_px(corners, true):
    out = true - true.mean(0)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return -np.sum((corners - true) * out, axis=1)


def test_edge_refined_corners_remove_the_inward_bias():
    import cv2

    from jaxabs.glide._headpose import refine_corners
    from jaxabs.glide._render import project_np

    tags = _tags()
    pose = np.asarray(glide.look_at(np.array([0.05, -0.9, 0.75]), np.zeros(3)), np.float64)
    grey = cv2.cvtColor(_image(pose, tags), cv2.COLOR_BGR2GRAY)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(
        cv2.aruco.DICT_APRILTAG_36h11), params)
    corners, ids, _ = det.detectMarkers(grey)
    assert sorted(ids.reshape(-1).tolist()) == [0, 1, 2, 3]   # 35 px tags at 1.2 m
    sub, edge = [], []
    for c, i in zip(corners, ids.reshape(-1), strict=True):
        true = project_np(tags[int(i)], K, pose)
        sub.append(_inward_px(c.reshape(4, 2), true))
        edge.append(_inward_px(refine_corners(grey, c), true))
    # OpenCV's per-corner SUBPIX pulls the outer corners of the black square inward
    # (measured 0.39 px here); the edge fits do not (0.04 px)
    assert np.mean(sub) > 0.25
    assert abs(np.mean(edge)) < 0.12
    # a corner the edges cannot explain keeps its input (no edge: a flat image)
    flat = np.full((480, 640), 128, np.uint8)
    quad = np.array([[100.0, 100], [140, 100], [140, 140], [100, 140]])
    np.testing.assert_array_equal(refine_corners(flat, quad), quad)


def test_poses_at_bridges_a_dropped_frame_at_20_fps():
    # 20 fps with the frame at 0.10 s dropped: its neighbours are 0.1 s apart
    times = np.array([0.0, 0.05, 0.15, 0.2])
    poses = np.tile(np.eye(4), (4, 1, 1))
    poses[:, 0, 3] = times                   # x = t metres
    head = glide.HeadPoses(times, poses, np.full(4, 2, np.int8), np.full(4, 4, np.int32),
                           np.zeros(4))
    at, ok = glide.poses_at(head, [0.1, 0.125, 0.3])
    assert ok.tolist() == [True, True, False]             # 0.3 s: after the last frame
    np.testing.assert_allclose(at[:2, 0, 3], [0.1, 0.125], atol=1e-12)
    _, ok = glide.poses_at(head, [0.1], max_gap_s=0.06)
    assert ok.tolist() == [False]
    with pytest.raises(ValueError, match=r"poses_at: `max_gap_s`"):
        glide.poses_at(head, [0.1], max_gap_s=-1.0)


def test_gap_fill_follows_a_turning_head():
    # the head turns faster and faster (yaw = 20 t^2 deg) and moves on a parabola; no tag is
    # seen for 0.4 s: the cubic fill uses the motion on both sides, SLERP only the ends
    from scipy.spatial.transform import Rotation

    from jaxabs.glide._headpose import _slerp_fill

    t = np.arange(0, 1.5, 1 / 30)
    poses = np.tile(np.eye(4), (t.size, 1, 1))
    poses[:, :3, :3] = Rotation.from_euler("z", 20.0 * t[:, None] ** 2, degrees=True).as_matrix()
    poses[:, :3, 3] = np.stack([0.1 * t, 0.2 * t**2, np.zeros_like(t)], 1)
    measured = (t < 0.5) | (t > 0.9)
    filled, q = _slerp_fill(t, np.where(measured[:, None, None], poses, np.nan), measured, 1.0)
    gap = ~measured
    assert q[gap].tolist() == [1] * int(gap.sum()) and np.all(q[measured] == 2)
    ends = np.nonzero(measured)[0]
    a, b = ends[ends < np.argmax(gap)][-1], ends[ends > np.argmax(gap)][0]
    s = (t[gap] - t[a]) / (t[b] - t[a])
    linear = Rotation.from_euler("z", 20.0 * (t[a] ** 2 + s[:, None] * (t[b] ** 2 - t[a] ** 2)),
                                 degrees=True)
    truth = Rotation.from_matrix(poses[gap, :3, :3])
    err = np.degrees((Rotation.from_matrix(filled[gap, :3, :3]).inv() * truth).magnitude())
    err_linear = np.degrees((linear.inv() * truth).magnitude())
    assert err_linear.max() > 0.7                   # the chord of the turn: 0.8 deg
    assert err.max() < 0.25 * err_linear.max()
    pos_err = np.linalg.norm(filled[gap, :3, 3] - poses[gap, :3, 3], axis=1)
    assert pos_err.max() < 0.0035                   # linear: 8 mm at the middle
