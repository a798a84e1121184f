"""From a recording to table-plane fixations: tag calibration, SLAM alignment, ray casting.

Letters: N gaze samples, F calibration frames, T kept fixations.
"""

from __future__ import annotations

import cv2
import numpy as np

from jaxabs.glide import _checks
from jaxabs.glide._geometry import SlamCalibration, calibrate_slam, ray_to_plane
from jaxabs.glide._segmentation import check_covers, labels_from_cuts

__all__ = ["camera_pose_from_tags", "calibrate_from_tags", "fixations_from_gaze",
           "surface_heights", "correct_parallax"]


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
    fn = "fixations_from_gaze"
    plane_height = _checks.real(fn, "plane_height", plane_height)
    if table_radius is not None:
        table_radius = _checks.real(fn, "table_radius", table_radius, positive=True)
    gaze_px = _checks.array(fn, "gaze_px", gaze_px, shape="[N, 2]", last=2, finite=False)
    intrinsics = _checks.array(fn, "intrinsics", intrinsics, shape="[3, 3]", last=3)
    camera_to_world = _checks.array(fn, "camera_to_world", camera_to_world,
                                    shape="[N, 4, 4]", last=4)
    pts, valid = ray_to_plane(np.asarray(gaze_px, np.float32), np.asarray(intrinsics, np.float32),
                              np.asarray(camera_to_world, np.float32),
                              np.array([0.0, 0.0, plane_height], np.float32),
                              np.array([0.0, 0.0, 1.0], np.float32), return_valid=True)
    pts, valid = np.array(pts)[:, :2], np.array(valid)
    if table_radius is not None:
        valid &= np.linalg.norm(np.nan_to_num(pts, nan=1e9), axis=1) <= table_radius
    kept = np.nonzero(valid)[0]
    return pts[kept].astype(np.float64), kept



def surface_heights(plan, cube_size: float) -> np.ndarray:
    """`[L]` height above the table of the surface looked at during each action of a tower plan.

    A `pick` looks at the top face of the cube (`cube_size`); the j-th `place` (0-based) at the
    top of the tower it builds on (`j * cube_size`, the table for the first one).
    """
    plan = _checks.plans("surface_heights", [plan])[0]
    cube_size = _checks.real("surface_heights", "cube_size", cube_size, positive=True)
    out, level = [], 0
    for act, _, _ in plan:
        if act == "pick":
            out.append(cube_size)
        else:
            out.append(level * cube_size)
            level += 1
    return np.asarray(out, np.float64)


def correct_parallax(gaze_px, intrinsics, camera_to_world, segmentation, *, cube_size: float,
                     base_height: float = 0.0, heights=None):
    """Re-casts each action segment's gaze rays onto the surface its item presents (beyond 3.4.1).

    Ray casting every fixation onto one plane `z = base_height` (the thesis uses the table top)
    moves a fixation on a surface at height `h` by `(h - base_height) / (z_eye - h)` times its
    horizontal distance from the eye, away from the person: about 3.8 cm for the top of a
    6.5 cm cube seen from 0.75 m above the table and 0.8 m away with `base_height = 3.25 cm`,
    and growing with every tower level (the "diagonal cluster" of the building area, thesis
    3.5.1). Once the fixation program is segmented, the item of each action is known, so its
    rays are intersected with the plane of that item's surface (`surface_heights`); transition
    fixations stay on `z = base_height`.

    Args:
      gaze_px: `[T, 2]` gaze pixels of the kept fixations (`gaze_px[kept]`).
      intrinsics: `[3, 3]`.
      camera_to_world: `[T, 4, 4]` their metric world poses.
      segmentation: the `Segmentation` of the fixations (its chosen plan and cuts).
      cube_size: cube side (metres).
      base_height: the plane the fixations were segmented on.
      heights: `[L]` surface height per action (default `surface_heights(plan, cube_size)`).

    Returns:
      `(fixations [T, 2], heights [T])`: the re-cast fixations and the plane height used for
      each (rays that miss their plane keep their `base_height` point).
    """
    gaze = np.asarray(gaze_px, np.float32)
    poses = np.asarray(camera_to_world, np.float32)
    t = gaze.shape[0]
    if gaze.ndim != 2 or gaze.shape[1] != 2 or poses.shape != (t, 4, 4):
        raise ValueError(f"correct_parallax: `gaze_px` must be [T, 2] and `camera_to_world` "
                         f"[T, 4, 4], got {gaze.shape} and {poses.shape}.")
    check_covers("correct_parallax", segmentation, t, "gaze_px")
    cube_size = _checks.real("correct_parallax", "cube_size", cube_size, positive=True)
    base_height = _checks.real("correct_parallax", "base_height", base_height)
    plan = segmentation.plan
    if heights is not None:
        heights = _checks.array("correct_parallax", "heights", heights, shape="[L]")
        if heights.shape != (len(plan),):
            raise ValueError(f"correct_parallax: `heights` must be [L] = [{len(plan)}] (one "
                             f"per action), got {heights.shape}.")
    h_act = (surface_heights(plan, cube_size) if heights is None
             else np.asarray(heights, np.float64).reshape(len(plan)))
    seg = labels_from_cuts(segmentation.cuts, t)
    h = np.where(seg % 2 == 0, h_act[np.clip(seg // 2, 0, len(plan) - 1)], base_height)
    # Intersecting a ray with z = h is intersecting the ray of a camera lowered by h with z = 0:
    # one `ray_to_plane` call (one compiled shape) for all the heights.
    def cast(levels):
        lowered = poses.copy()
        lowered[:, 2, 3] -= levels.astype(np.float32)
        pts = ray_to_plane(gaze, np.asarray(intrinsics, np.float32), lowered,
                           np.zeros(3, np.float32), np.array([0.0, 0.0, 1.0], np.float32))
        return np.asarray(pts, np.float64)[:, :2]

    out = cast(h)
    miss = ~np.all(np.isfinite(out), axis=1)
    if np.any(miss):
        out[miss] = cast(np.full(t, base_height))[miss]
        h = np.where(miss, base_height, h)
    return out, h.astype(np.float64)
