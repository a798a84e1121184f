"""3D eye tracking (thesis 3.4.1): ray casting, projection, AprilTag poses, SLAM calibration.

Letters: N points / fixations, F frames. Cameras follow OpenCV's axes (x right, y down, z
forward); `camera_to_world` is a 4x4 rigid transform mapping camera coordinates to world ones.
Lengths are in metres throughout GLIDE.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from jaxabs import _validate as V
from jaxabs.glide import _checks

__all__ = [
    "ray_to_plane",
    "project_points",
    "TagPose",
    "detect_tag_poses",
    "tag_object_points",
    "umeyama",
    "SlamCalibration",
    "calibrate_slam",
    "apply_similarity",
    "look_at",
]


def ray_to_plane(gaze_px, intrinsics, camera_to_world, plane_point, plane_normal, *,
                 return_valid: bool = False):
    """Casts gaze rays from a pinhole camera and intersects them with a plane.

    Args:
      gaze_px: `[N, 2]` gaze points in pixels of the glasses' scene camera.
      intrinsics: `[3, 3]` camera matrix `K`.
      camera_to_world: `[4, 4]` (one pose for all rays) or `[N, 4, 4]` (a pose per ray).
      plane_point: `[3]` a point on the plane (world frame).
      plane_normal: `[3]` the plane's normal (need not be unit length).
      return_valid: also return the `[N]` boolean mask of rays that hit the plane.

    Returns:
      `[N, 3]` world points; rays parallel to the plane or hitting it behind the camera, and
      NaN gaze rows (missing samples), give NaN rows (and `False` in the mask when `return_valid`).

    Example:
      >>> K = jnp.array([[500., 0, 320], [0, 500, 240], [0, 0, 1]])
      >>> pose = look_at(jnp.array([0., 0, 1]), jnp.zeros(3))
      >>> ray_to_plane(jnp.array([[320., 240]]), K, pose, jnp.zeros(3), jnp.array([0., 0, 1]))

    References: thesis 3.4.1, Fig. 13.
    """
    fn = "ray_to_plane"
    gaze_px = _checks.real_dtype(fn, "gaze_px", gaze_px)
    intrinsics = _checks.real_dtype(fn, "intrinsics", intrinsics)
    pose = _checks.real_dtype(fn, "camera_to_world", camera_to_world)
    plane_point = _checks.real_dtype(fn, "plane_point", plane_point)
    plane_normal = _checks.real_dtype(fn, "plane_normal", plane_normal)
    if not jnp.issubdtype(gaze_px.dtype, jnp.floating):
        gaze_px = gaze_px.astype(jnp.float32)
    for name, v in (("intrinsics", intrinsics), ("camera_to_world", pose),
                    ("plane_point", plane_point), ("plane_normal", plane_normal)):
        _checks.finite_if_concrete(fn, name, v)
    if gaze_px.ndim != 2 or gaze_px.shape[-1] != 2:
        raise ValueError(f"ray_to_plane: `gaze_px` must be [N, 2], got {gaze_px.shape}.")
    if intrinsics.shape != (3, 3):
        raise ValueError(f"ray_to_plane: `intrinsics` must be [3, 3], got {intrinsics.shape}.")
    if pose.shape == (4, 4):
        pose = jnp.broadcast_to(pose[None], (gaze_px.shape[0], 4, 4))
    if pose.shape != (gaze_px.shape[0], 4, 4):
        raise ValueError("ray_to_plane: `camera_to_world` must be [4, 4] or [N, 4, 4], got "
                         f"{pose.shape}.")
    for name, v in (("plane_point", plane_point), ("plane_normal", plane_normal)):
        if jnp.shape(v) != (3,):
            raise ValueError(f"ray_to_plane: `{name}` must be [3], got shape {jnp.shape(v)}.")
    try:  # a value check only where the normal is concrete (not under jit)
        zero_normal = not np.any(np.asarray(plane_normal, np.float64))
    except jax.errors.TracerArrayConversionError:
        zero_normal = False
    if zero_normal:
        raise ValueError("ray_to_plane: `plane_normal` must be non-zero, got [0, 0, 0].")
    p0 = jnp.asarray(plane_point, dtype=gaze_px.dtype).reshape(3)
    n = jnp.asarray(plane_normal, dtype=gaze_px.dtype).reshape(3)
    pts, valid = _ray_to_plane(gaze_px, intrinsics.astype(gaze_px.dtype), pose, p0, n)
    return (pts, valid) if return_valid else pts


@jax.jit
def _ray_to_plane(gaze_px, intrinsics, pose, p0, n):
    ones = jnp.ones(gaze_px.shape[:1] + (1,), gaze_px.dtype)
    pix = jnp.concatenate([gaze_px, ones], axis=-1)                    # [N, 3]
    d_cam = jnp.linalg.solve(intrinsics, pix.T).T                       # [N, 3]
    rot, origin = pose[:, :3, :3], pose[:, :3, 3]
    d_world = jnp.einsum("nij,nj->ni", rot, d_cam)                     # [N, 3]
    denom = d_world @ n                                                 # [N]
    num = (p0[None, :] - origin) @ n                                    # [N]
    scale = jnp.linalg.norm(d_world, axis=-1) * jnp.linalg.norm(n)
    ok_dir = jnp.abs(denom) > 1e-9 * scale
    t = num / jnp.where(ok_dir, denom, 1.0)
    valid = ok_dir & (t > 0)
    pts = origin + t[:, None] * d_world
    pts = jnp.where(valid[:, None], pts, jnp.nan)
    return pts, valid


def project_points(points, intrinsics, camera_to_world):
    """Projects `[N, 3]` world points into a pinhole camera; returns `[N, 2]` pixels.

    Points behind the camera give NaN. Used to put 3D fixations into any other camera (e.g. the
    ceiling camera, thesis Fig. 17).
    """
    points = _checks.real_dtype("project_points", "points", points)
    camera_to_world = _checks.real_dtype("project_points", "camera_to_world", camera_to_world)
    intrinsics = _checks.real_dtype("project_points", "intrinsics", intrinsics)
    if intrinsics.shape != (3, 3):
        raise ValueError(f"project_points: `intrinsics` must be [3, 3], got {intrinsics.shape}.")
    if points.ndim != 2 or points.shape[-1] != 3:
        raise ValueError(f"project_points: `points` must be [N, 3], got {points.shape}.")
    pose = jnp.asarray(camera_to_world)
    if pose.shape != (4, 4):
        raise ValueError(f"project_points: `camera_to_world` must be [4, 4], got {pose.shape}.")
    rot, t = pose[:3, :3], pose[:3, 3]
    pc = (points - t[None, :]) @ rot                                    # R^T (p - t)
    uvw = pc @ jnp.asarray(intrinsics).T
    z = uvw[:, 2:3]
    uv = uvw[:, :2] / jnp.where(z > 0, z, 1.0)
    return jnp.where(z > 0, uv, jnp.nan)


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """`[4, 4]` OpenCV camera-to-world pose at `eye` looking at `target` (image y down)."""
    eye = jnp.asarray(eye, jnp.float32)
    target = jnp.asarray(target, jnp.float32)
    up = jnp.asarray(up, jnp.float32)
    z = target - eye
    z = z / jnp.linalg.norm(z)
    x = jnp.cross(z, up)
    nx = jnp.linalg.norm(x)
    x = jnp.where(nx > 1e-6, x / jnp.maximum(nx, 1e-12), jnp.array([1.0, 0.0, 0.0]))
    y = jnp.cross(z, x)
    rot = jnp.stack([x, y, z], axis=1)
    pose = jnp.eye(4).at[:3, :3].set(rot).at[:3, 3].set(eye)
    return pose


# ----------------------------------------------------------------------------- AprilTags


class TagPose(NamedTuple):
    """One detected tag and the camera pose it implies."""

    tag_id: int
    corners_px: np.ndarray        # [4, 2] refined image corners (OpenCV order)
    tag_to_camera: np.ndarray     # [4, 4] tag frame -> camera frame
    reprojection_px: float        # RMS reprojection error


def tag_object_points(size: float) -> np.ndarray:
    """`[4, 3]` tag corners in the tag frame (x right, y down on the tag, z into the tag plane),
    in OpenCV's ArUco corner order (top-left, top-right, bottom-right, bottom-left)."""
    h = _checks.real("tag_object_points", "size", size, positive=True) / 2.0
    return np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], np.float64)


def _rt_to_matrix(rvec, tvec) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64))[0]
    m[:3, 3] = np.asarray(tvec, np.float64).reshape(3)
    return m


def detect_tag_poses(image: np.ndarray, intrinsics, tag_size: float, *,
                     dist_coeffs=None, dictionary: int = cv2.aruco.DICT_APRILTAG_36h11
                     ) -> list[TagPose]:
    """Detects AprilTags (OpenCV `cv2.aruco.ArucoDetector`) and estimates each tag's pose.

    Corners are refined to subpixel accuracy; the pose is solved with `SOLVEPNP_SQPNP` and then
    refined with `SOLVEPNP_ITERATIVE` (Levenberg-Marquardt).

    Args:
      image: `[H, W]` grey or `[H, W, 3]` BGR uint8 image.
      intrinsics: `[3, 3]` camera matrix.
      tag_size: side of the tag's black square in metres.
      dist_coeffs: OpenCV distortion coefficients (default none).
      dictionary: OpenCV predefined dictionary id.

    Returns:
      a `TagPose` per detected tag, sorted by id.
    """
    tag_size = _checks.real("detect_tag_poses", "tag_size", tag_size, positive=True)
    intrinsics = _checks.array("detect_tag_poses", "intrinsics", intrinsics, shape="[3, 3]",
                               last=3)
    img = np.asarray(V.check_array("detect_tag_poses", "image", image, kind="number",
                                   finite=False))
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim != 2:
        raise ValueError(f"detect_tag_poses: `image` must be [H, W] or [H, W, 3], got {img.shape}.")
    k = np.asarray(intrinsics, np.float64)
    dist = np.zeros(5) if dist_coeffs is None else np.asarray(dist_coeffs, np.float64)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 5
    params.cornerRefinementMinAccuracy = 0.01
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(dictionary), params)
    corners, ids, _ = detector.detectMarkers(img)
    out: list[TagPose] = []
    if ids is None:
        return out
    obj = tag_object_points(tag_size)
    for c, i in zip(corners, ids.reshape(-1), strict=True):
        c = np.asarray(c, np.float64).reshape(4, 2)
        ok, rvec, tvec = cv2.solvePnP(obj, c, k, dist, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            continue
        ok, rvec, tvec = cv2.solvePnP(obj, c, k, dist, rvec, tvec, useExtrinsicGuess=True,
                                      flags=cv2.SOLVEPNP_ITERATIVE)
        proj, _ = cv2.projectPoints(obj, rvec, tvec, k, dist)
        rms = float(np.sqrt(np.mean(np.sum((proj.reshape(4, 2) - c) ** 2, axis=-1))))
        out.append(TagPose(int(i), c, _rt_to_matrix(rvec, tvec), rms))
    return sorted(out, key=lambda p: p.tag_id)


# ----------------------------------------------------------------------------- calibration


def umeyama(src, dst, *, with_scale: bool = True):
    """Least-squares similarity `dst ≈ s R src + t` (Umeyama 1991; Kabsch when no scale).

    Args:
      src, dst: `[N, 3]` corresponding points (N >= 3, not collinear for a unique rotation).
      with_scale: estimate the scale `s` (else `s = 1`).

    Returns:
      `(s, R [3, 3], t [3])` as NumPy values.
    """
    src = _checks.array("umeyama", "src", src, shape="[N, d]")
    dst = _checks.array("umeyama", "dst", dst, shape="[N, d]")
    V.check_bool("umeyama", "with_scale", with_scale)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[0] < 3:
        raise ValueError(f"umeyama: `src` and `dst` must be equal [N>=3, d] arrays, got "
                         f"{src.shape} and {dst.shape}.")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / src.shape[0]
    u, sig, vt = np.linalg.svd(cov)
    s_mat = np.eye(src.shape[1])
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s_mat[-1, -1] = -1.0
    rot = u @ s_mat @ vt
    var_s = np.mean(np.sum(xs ** 2, axis=1))
    scale = float(np.trace(np.diag(sig) @ s_mat) / var_s) if with_scale else 1.0
    t = mu_d - scale * rot @ mu_s
    return scale, rot, t


class SlamCalibration(NamedTuple):
    """Similarity from an up-to-scale SLAM frame to the world frame."""

    scale: float            # metric scale (Umeyama)
    scale_pairwise: float   # the thesis's d_calib / d_vslam between the two farthest viewpoints
    rotation: np.ndarray    # [3, 3]
    translation: np.ndarray  # [3]
    residual: float         # RMS camera-centre residual in metres


def calibrate_slam(slam_to_camera_poses, world_camera_poses) -> SlamCalibration:
    """Metric scale and world frame of a monocular SLAM trajectory (thesis 3.4.1).

    Args:
      slam_to_camera_poses: `[F, 4, 4]` camera-to-SLAM-frame poses (translation up to scale)
        for F >= 3 calibration frames.
      world_camera_poses: `[F, 4, 4]` camera-to-world poses of the same frames from AprilTags.

    Returns:
      a `SlamCalibration`; map SLAM poses with `apply_similarity`.
    """
    a = _checks.array("calibrate_slam", "slam_to_camera_poses", slam_to_camera_poses,
                      shape="[F, 4, 4]", last=4)
    b = _checks.array("calibrate_slam", "world_camera_poses", world_camera_poses,
                      shape="[F, 4, 4]", last=4)
    if a.shape != b.shape or a.ndim != 3 or a.shape[1:] != (4, 4) or a.shape[0] < 3:
        raise ValueError("calibrate_slam: poses must be two [F>=3, 4, 4] arrays, got "
                         f"{a.shape} and {b.shape}.")
    ca, cb = a[:, :3, 3], b[:, :3, 3]
    s, rot, t = umeyama(ca, cb)
    da = np.linalg.norm(ca[:, None] - ca[None], axis=-1)
    db = np.linalg.norm(cb[:, None] - cb[None], axis=-1)
    i, j = np.unravel_index(np.argmax(db), db.shape)
    s_pair = float(db[i, j] / max(da[i, j], 1e-12))
    res = float(np.sqrt(np.mean(np.sum((s * ca @ rot.T + t - cb) ** 2, axis=1))))
    return SlamCalibration(s, s_pair, rot, t, res)


def apply_similarity(calib: SlamCalibration, slam_poses) -> np.ndarray:
    """Maps `[F, 4, 4]` camera-to-SLAM poses to metric camera-to-world poses."""
    if not isinstance(calib, SlamCalibration):
        raise TypeError(f"apply_similarity: `calib` must be a glide.SlamCalibration, got "
                        f"{type(calib).__name__}.")
    p = _checks.array("apply_similarity", "slam_poses", slam_poses, shape="[F, 4, 4]", last=4)
    if p.shape[1:] != (4, 4):
        raise ValueError(f"apply_similarity: `slam_poses` must be [F, 4, 4], got {p.shape}.")
    out = np.array(p)
    out[:, :3, :3] = calib.rotation[None] @ p[:, :3, :3]
    out[:, :3, 3] = calib.scale * p[:, :3, 3] @ calib.rotation.T + calib.translation
    return out
