"""OpenCV rendering of the synthetic table-top scene (ceiling camera, glasses' camera, tags).

All functions are NumPy/OpenCV host code; images are BGR uint8 `[H, W, 3]`.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["tag_texture", "render_planar_texture", "project_np", "render_scene"]


def project_np(points, intrinsics, camera_to_world) -> np.ndarray:
    """NumPy twin of `project_points`: `[N, 3]` world -> `[N, 2]` pixels (NaN behind)."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    pose = np.asarray(camera_to_world, np.float64)
    pc = (p - pose[:3, 3]) @ pose[:3, :3]
    uvw = pc @ np.asarray(intrinsics, np.float64).T
    z = uvw[:, 2:3]
    uv = uvw[:, :2] / np.where(z > 1e-9, z, 1.0)
    return np.where(z > 1e-9, uv, np.nan)


def tag_texture(tag_id: int, module_px: int = 12, quiet_modules: int = 2) -> tuple[np.ndarray,
                                                                                     float]:
    """An AprilTag 36h11 image with a white quiet zone (`cv2.aruco.generateImageMarker`).

    Returns `(texture [S, S] uint8, black_fraction)` where `black_fraction` is the side of the
    black square over the side of the texture.
    """
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    side = 8 * module_px  # 6x6 data bits + 1-bit black border on each side
    marker = cv2.aruco.generateImageMarker(d, int(tag_id), side, borderBits=1)
    pad = quiet_modules * module_px
    tex = cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    return tex, side / tex.shape[0]


def render_planar_texture(image: np.ndarray, texture: np.ndarray, corners_world, intrinsics,
                          camera_to_world) -> np.ndarray:
    """Draws a planar texture whose 4 corners (TL, TR, BR, BL) are `corners_world [4, 3]` into
    `image` in place (perspective warp, anti-aliased by supersampling the texture)."""
    uv = project_np(corners_world, intrinsics, camera_to_world)
    if not np.all(np.isfinite(uv)):
        return image
    h, w = texture.shape[:2]
    src = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]],
                   np.float32)
    hom = cv2.getPerspectiveTransform(src, uv.astype(np.float32))
    # warp and blend only inside the quad's bounding box (same pixels as a full-image warp)
    x0, y0 = np.maximum(np.floor(uv.min(0)).astype(int) - 1, 0)
    x1 = min(int(np.ceil(uv[:, 0].max())) + 2, image.shape[1])
    y1 = min(int(np.ceil(uv[:, 1].max())) + 2, image.shape[0])
    if x1 <= x0 or y1 <= y0:
        return image
    hom = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1]], np.float64) @ hom
    tex = texture if texture.ndim == 3 else cv2.cvtColor(texture, cv2.COLOR_GRAY2BGR)
    size = (x1 - x0, y1 - y0)
    warped = cv2.warpPerspective(tex, hom, size, flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    mask = cv2.warpPerspective(np.full((h, w), 255, np.uint8), hom, size, flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    a = (mask.astype(np.float32) / 255.0)[..., None]
    roi = image[y0:y1, x0:x1]
    roi[:] = np.clip(a * warped + (1 - a) * roi, 0, 255).astype(np.uint8)
    return image


def _cube_vertices(centre_xy, size, yaw, base_z=0.0):
    h = size / 2
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    xy = local @ np.array([[c, s], [-s, c]]) + np.asarray(centre_xy)[None]
    bottom = np.concatenate([xy, np.full((4, 1), base_z)], 1)
    top = np.concatenate([xy, np.full((4, 1), base_z + size)], 1)
    return bottom, top


def render_scene(intrinsics, camera_to_world, size_hw, *, table_radius: float,
                 cubes: dict, cube_size: float, tags=(), rng=None, noise: float = 2.0,
                 table_bgr=(170, 195, 215), floor_bgr=(60, 60, 60)) -> np.ndarray:
    """Renders the table, AprilTags and cubes seen from a pinhole camera.

    Args:
      intrinsics, camera_to_world: the camera.
      size_hw: `(H, W)` of the image.
      table_radius: round table of this radius at z = 0 centred at the origin.
      cubes: `{name: (centre_xy [2], yaw, bgr, base_z)}`.
      cube_size: cube side.
      tags: `[(tag_id, corners_world [4, 3])]` textures lying on the table.
      rng: NumPy generator for sensor noise (none if `None`).
      noise: sensor noise standard deviation (grey levels).
    """
    h, w = size_hw
    img = np.zeros((h, w, 3), np.uint8)
    img[:] = floor_bgr
    ang = np.linspace(0, 2 * np.pi, 180, endpoint=False)
    circle = np.stack([table_radius * np.cos(ang), table_radius * np.sin(ang),
                       np.zeros_like(ang)], 1)
    uv = project_np(circle, intrinsics, camera_to_world)
    if np.all(np.isfinite(uv)):
        cv2.fillPoly(img, [np.round(uv * 16).astype(np.int32)], table_bgr, cv2.LINE_AA, 4)
    for tag_id, corners in tags:
        tex, _ = tag_texture(tag_id)
        render_planar_texture(img, tex, corners, intrinsics, camera_to_world)
    cam = np.asarray(camera_to_world)[:3, 3]
    order = sorted(cubes.items(), key=lambda kv: -np.linalg.norm(
        np.array([*kv[1][0], kv[1][3] + cube_size / 2]) - cam))
    for _, (xy, yaw, bgr, base_z) in order:
        bottom, top = _cube_vertices(xy, cube_size, yaw, base_z)
        faces = [(top, 1.0)]
        for i in range(4):
            j = (i + 1) % 4
            faces.append((np.stack([bottom[i], bottom[j], top[j], top[i]]), 0.6))
        centre = np.array([*xy, base_z + cube_size / 2])
        drawn = []
        for quad, shade in faces:
            normal = np.cross(quad[1] - quad[0], quad[2] - quad[0])
            fc = quad.mean(0)
            if np.dot(normal, fc - centre) < 0:
                normal = -normal
            if np.dot(normal, cam - fc) <= 0:
                continue
            drawn.append((np.linalg.norm(cam - fc), quad, shade))
        for _, quad, shade in sorted(drawn, key=lambda x: -x[0]):
            q = project_np(quad, intrinsics, camera_to_world)
            if not np.all(np.isfinite(q)):
                continue
            col = tuple(float(c * shade) for c in bgr)
            cv2.fillPoly(img, [np.round(q * 16).astype(np.int32)], col, cv2.LINE_AA, 4)
    if rng is not None and noise > 0:
        img = np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)
    return img
