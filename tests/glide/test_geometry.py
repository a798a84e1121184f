"""3D eye tracking: ray casting, projection, AprilTag poses, Umeyama calibration."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import glide
from jaxabs.glide._render import render_planar_texture, tag_texture
from jaxabs.testing import check_jit_vmap

K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]], np.float32)


def _random_pose(rng):
    eye = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.8, -0.5), rng.uniform(0.4, 0.8)])
    target = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), 0.0])
    return np.asarray(glide.look_at(eye, target), np.float32)


def test_ray_to_plane_closed_form():
    rng = np.random.default_rng(0)
    pose = _random_pose(rng)
    px = rng.uniform([0, 0], [640, 480], (50, 2)).astype(np.float32)
    n = np.array([0.1, -0.2, 1.0], np.float32)
    p0 = np.array([0.0, 0.0, 0.03], np.float32)
    pts, valid = glide.ray_to_plane(px, K, pose, p0, n, return_valid=True)
    # closed form in float64: X = o + t d, t = n.(p0 - o) / n.d
    o = pose[:3, 3].astype(np.float64)
    d = (pose[:3, :3].astype(np.float64) @ np.linalg.solve(
        K.astype(np.float64), np.c_[px, np.ones(50)].T)).T
    t = ((p0 - o) @ n) / (d @ n)
    want = o + t[:, None] * d
    assert np.all(np.asarray(valid))
    np.testing.assert_allclose(np.asarray(pts), want, atol=2e-5)
    np.testing.assert_allclose((np.asarray(pts) - p0) @ n, 0.0, atol=2e-5)
    # projecting the hits back gives the pixels
    back = glide.project_points(pts, K, pose)
    np.testing.assert_allclose(np.asarray(back), px, atol=2e-2)


def test_ray_to_plane_parallel_and_behind_are_nan():
    pose = np.asarray(glide.look_at(np.array([0.0, 0, 1]), np.array([1.0, 0, 1])), np.float32)
    # camera looks horizontally: centre ray parallel to z=0, upper rays go up (behind the plane)
    px = np.array([[320.0, 240.0], [320.0, 0.0], [320.0, 479.0]], np.float32)
    pts, valid = glide.ray_to_plane(px, K, pose, np.zeros(3), np.array([0, 0, 1.0]),
                                    return_valid=True)
    pts, valid = np.asarray(pts), np.asarray(valid)
    np.testing.assert_array_equal(valid, [False, False, True])
    assert np.all(np.isnan(pts[:2])) and np.all(np.isfinite(pts[2]))
    np.testing.assert_allclose(pts[2, 2], 0.0, atol=1e-5)


def test_ray_to_plane_per_ray_poses_and_jit_vmap():
    rng = np.random.default_rng(1)
    poses = np.stack([_random_pose(rng) for _ in range(6)])
    px = rng.uniform([100, 100], [540, 380], (6, 2)).astype(np.float32)
    one = np.stack([np.asarray(glide.ray_to_plane(px[i:i + 1], K, poses[i], np.zeros(3),
                                                  np.array([0, 0, 1.0])))[0] for i in range(6)])
    many = glide.ray_to_plane(px, K, poses, np.zeros(3), np.array([0, 0, 1.0]))
    np.testing.assert_allclose(np.asarray(many), one, atol=1e-5)
    fn = lambda g, p: glide.ray_to_plane(g, jnp.asarray(K), p, jnp.zeros(3),  # noqa: E731
                                         jnp.array([0.0, 0, 1]))
    check_jit_vmap(fn, [(px, poses), (px + 5.0, poses)], atol=1e-5)


def test_ray_to_plane_bad_shapes():
    with pytest.raises(ValueError, match="gaze_px"):
        glide.ray_to_plane(np.zeros((3, 3)), K, np.eye(4), np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match="camera_to_world"):
        glide.ray_to_plane(np.zeros((3, 2)), K, np.eye(3), np.zeros(3), np.ones(3))


def _rot_angle_deg(r1, r2):
    c = (np.trace(r1.T @ r2) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def test_apriltag_pose_on_synthetic_warped_image():
    rng = np.random.default_rng(2)
    size = 0.08
    tex, black = tag_texture(7)
    h = size / 2 / black
    # tag on the table (z = 0) centred at (0.05, 0.02); tag frame x = world x, y = -world y.
    c = np.array([0.05, 0.02, 0.0])
    corners = np.array([[c[0] - h, c[1] + h, 0], [c[0] + h, c[1] + h, 0],
                        [c[0] + h, c[1] - h, 0], [c[0] - h, c[1] - h, 0]])
    tag_to_world = np.eye(4)
    tag_to_world[:3, :3] = np.diag([1.0, -1.0, -1.0])
    tag_to_world[:3, 3] = c
    errs_r, errs_t = [], []
    for _ in range(3):
        eye = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.35, -0.2), rng.uniform(.3, .45)])
        pose = np.asarray(glide.look_at(eye, c + rng.normal(0, 0.02, 3) * [1, 1, 0]), np.float64)
        img = np.full((480, 640, 3), 120, np.uint8)
        render_planar_texture(img, tex, corners, K, pose)
        img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
        found = glide.detect_tag_poses(img, K, size)
        assert [p.tag_id for p in found] == [7]
        tag_to_cam = found[0].tag_to_camera
        est_cam_to_world = tag_to_world @ np.linalg.inv(tag_to_cam)
        errs_r.append(_rot_angle_deg(est_cam_to_world[:3, :3], pose[:3, :3]))
        errs_t.append(np.linalg.norm(est_cam_to_world[:3, 3] - pose[:3, 3]))
        assert found[0].reprojection_px < 1.0
    assert np.median(errs_r) < 0.5 and np.median(errs_t) < 0.005, (errs_r, errs_t)
    # the joint-PnP helper on a known tag map agrees
    est = glide.camera_pose_from_tags(img, K, {7: c + (corners - c) * black})
    assert np.linalg.norm(est[:3, 3] - pose[:3, 3]) < 0.005


def test_umeyama_and_slam_calibration():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(20, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    s, t = 2.7, np.array([0.3, -1.0, 0.5])
    dst = s * src @ rot.T + t
    s_e, r_e, t_e = glide.umeyama(src, dst)
    np.testing.assert_allclose(s_e, s, rtol=1e-9)
    np.testing.assert_allclose(r_e, rot, atol=1e-9)
    np.testing.assert_allclose(t_e, t, atol=1e-9)
    # camera poses in a SLAM frame (up to scale) -> world
    world = np.stack([np.asarray(glide.look_at(rng.normal(size=3) + [0, 0, 2], np.zeros(3)),
                                 np.float64) for _ in range(5)])
    slam = world.copy()
    slam[:, :3, :3] = rot.T @ world[:, :3, :3]
    slam[:, :3, 3] = ((world[:, :3, 3] - t) @ rot) / s
    cal = glide.calibrate_slam(slam, world)
    np.testing.assert_allclose([cal.scale, cal.scale_pairwise], [s, s], rtol=1e-9)
    np.testing.assert_allclose(glide.apply_similarity(cal, slam), world, atol=1e-9)
    with pytest.raises(ValueError, match="poses"):
        glide.calibrate_slam(slam[:2], world[:2])


def test_projection_into_ceiling_camera_roundtrip():
    pose = np.asarray(glide.look_at(np.array([0.0, 0, 1.6]), np.zeros(3), up=(0.0, 1.0, 0.0)))
    pts = np.array([[0.1, 0.2, 0.0], [-0.3, 0.1, 0.0]], np.float32)
    px = glide.project_points(pts, K, pose)
    back = glide.ray_to_plane(px, K, pose, np.zeros(3), np.array([0.0, 0, 1]))
    np.testing.assert_allclose(np.asarray(back), pts, atol=1e-5)
    assert jax.numpy.all(jnp.isfinite(px))
    assert cv2.__version__  # OpenCV available
