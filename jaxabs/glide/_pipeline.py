"""From a recording to table-plane fixations: tag calibration, SLAM alignment, ray casting.

Letters: N gaze samples, F calibration frames, T kept fixations.
"""

from __future__ import annotations

import cv2
import numpy as np

from jaxabs.glide._geometry import SlamCalibration, calibrate_slam, ray_to_plane

__all__ = ["camera_pose_from_tags", "calibrate_from_tags", "fixations_from_gaze"]


def camera_pose_from_tags(image: np.ndarray, intrinsics, tag_map: dict, *,
                          dist_coeffs=None) -> np.ndarray | None:
    """Camera-to-world pose `[4, 4]` from all AprilTags of a known map seen in `image`.

    Args:
      image: BGR or grey image.
      intrinsics: `[3, 3]`.
      tag_map: `{tag_id: black-square corners in the world [4, 3]}` (OpenCV corner order).

    Returns:
      the pose, or `None` when no known tag is detected. Corners are subpixel-refined and the
      joint PnP is solved with SQPNP, then refined with ITERATIVE.
    """
    img = np.asarray(image)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 5
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)
    corners, ids, _ = det.detectMarkers(grey)
    if ids is None:
        return None
    obj, im = [], []
    for c, i in zip(corners, ids.reshape(-1), strict=True):
        if int(i) in tag_map:
            obj.append(np.asarray(tag_map[int(i)], np.float64))
            im.append(np.asarray(c, np.float64).reshape(4, 2))
    if not obj:
        return None
    obj, im = np.concatenate(obj), np.concatenate(im)
    k = np.asarray(intrinsics, np.float64)
    dist = np.zeros(5) if dist_coeffs is None else np.asarray(dist_coeffs, np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, im, k, dist, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        return None
    ok, rvec, tvec = cv2.solvePnP(obj, im, k, dist, rvec, tvec, useExtrinsicGuess=True,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    rot = cv2.Rodrigues(rvec)[0]
    pose = np.eye(4)
    pose[:3, :3] = rot.T
    pose[:3, 3] = -rot.T @ tvec.reshape(3)
    return pose


def calibrate_from_tags(images, intrinsics, tag_map: dict, slam_poses) -> SlamCalibration:
    """Metric scale and world frame of a SLAM trajectory from tag images (thesis 3.4.1).

    Args:
      images: F >= 3 images of the tags from different viewpoints.
      intrinsics: `[3, 3]`.
      tag_map: `{tag_id: corners_world [4, 3]}`.
      slam_poses: `[F, 4, 4]` the SLAM poses of the same frames.

    Returns:
      a `SlamCalibration` (map the whole trajectory with `apply_similarity`).
    """
    world, slam = [], []
    for img, sp in zip(images, np.asarray(slam_poses), strict=True):
        pose = camera_pose_from_tags(img, intrinsics, tag_map)
        if pose is not None:
            world.append(pose)
            slam.append(sp)
    if len(world) < 3:
        raise ValueError(f"calibrate_from_tags: tags found in only {len(world)} of "
                         f"{len(images)} `images`; need 3 viewpoints.")
    return calibrate_slam(np.stack(slam), np.stack(world))


def fixations_from_gaze(gaze_px, intrinsics, camera_to_world, *, plane_height: float = 0.0,
                        table_radius: float | None = None):
    """Ray-casts gaze onto the plane `z = plane_height` and keeps the fixations on the table.

    Args:
      gaze_px: `[N, 2]` gaze pixels.
      intrinsics: `[3, 3]`.
      camera_to_world: `[N, 4, 4]` metric world poses.
      plane_height: height of the projection plane above the table top (the thesis projects
        on the table, 0; half a cube height halves the parallax of fixations on cubes).
      table_radius: drop fixations farther than this from the table centre (thesis 3.5.1).

    Returns:
      `(fixations [T, 2], kept [T] int indices into the N samples)`.
    """
    pts, valid = ray_to_plane(np.asarray(gaze_px, np.float32), np.asarray(intrinsics, np.float32),
                              np.asarray(camera_to_world, np.float32),
                              np.array([0.0, 0.0, plane_height], np.float32),
                              np.array([0.0, 0.0, 1.0], np.float32), return_valid=True)
    pts, valid = np.array(pts)[:, :2], np.array(valid)
    if table_radius is not None:
        valid &= np.linalg.norm(np.nan_to_num(pts, nan=1e9), axis=1) <= table_radius
    kept = np.nonzero(valid)[0]
    return pts[kept].astype(np.float64), kept

