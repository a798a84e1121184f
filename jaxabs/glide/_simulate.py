"""A synthetic GLIDE demonstrator: table-top scene, head trajectory, gaze and ground truth.

The thesis's recordings (5 participants x 10 tower demonstrations, SMI ETG 60 Hz, ORB-SLAM,
a ceiling camera) are not available, so `simulate` generates the same kind of data with every
parameter documented in `SceneConfig` / `DemoConfig`, defaulting to the statistics the thesis
reports (3.5.1): fixations clustered on the item with mean consecutive step 0.81 cm, sparse
transitions with mean step 6.29 cm, clusters at cube edges and grasp points rather than on the
cube centre, abrupt tracker jumps and off-table fixations. The real pipeline consumes only what
a recording gives (gaze pixels, up-to-scale SLAM poses, tag images, a ceiling image), so real
data drops in unchanged.

Lengths are metres; the world frame has the table top as z = 0, its centre at the origin and
the person standing near (0, -0.75).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import numpy as np

from jaxabs.glide import _checks
from jaxabs.glide._geometry import look_at
from jaxabs.glide._planner import (
    BUILDING_AREA,
    TowerTask,
    cube_location,
    enumerate_plans,
    location_group,
)
from jaxabs.glide._render import render_scene, tag_texture

__all__ = ["SceneConfig", "DemoConfig", "Demo", "simulate", "default_colours"]

default_colours = {
    "red": (40, 40, 220), "green": (60, 170, 50), "blue": (200, 90, 30),
    "yellow": (40, 210, 230), "magenta": (180, 50, 190),
}


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """The table-top scene.

    Attributes:
      table_radius: round table radius (the thesis's D_max is its diameter).
      cube_size: cube side (6.5 cm).
      cubes: cube names; colours from `colours`.
      colours: BGR colour per cube.
      building_area: where the tower is built.
      min_separation: minimum distance between cube centres / the building area.
      placement_radius: cubes are placed uniformly within this radius.
      tag_size: AprilTag black-square side; four tags lie near the table edge.
      ceiling_height: height of the ceiling camera above the table (looking down).
      ceiling_size: `(H, W)` of the ceiling image; `ceiling_focal` its focal length (px).
    """

    table_radius: float = 0.6
    cube_size: float = 0.065
    cubes: tuple[str, ...] = ("red", "green", "blue", "yellow", "magenta")
    colours: tuple[tuple[str, tuple[int, int, int]], ...] = tuple(default_colours.items())
    building_area: tuple[float, float] = (0.0, -0.2)
    min_separation: float = 0.14
    placement_radius: float = 0.45
    tag_size: float = 0.08
    ceiling_height: float = 1.6
    ceiling_size: tuple[int, int] = (640, 640)
    ceiling_focal: float = 780.0


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    """How the person moves their eyes and head, and the tracker.

    Attributes:
      rate_hz: gaze sampling rate (SMI ETG: 60 Hz; 30 Hz halves T).
      dwell_s: range of the dwell time on the item of one action.
      cluster_step: mean consecutive step of the gaze target inside a dwell; with the tracker
        noise the measured mean step of the fixations is about the thesis's 0.81 cm.
      transition_step_60hz: mean consecutive step in transitions at 60 Hz (thesis: 6.29 cm).
      transition_curvature: lateral bow of transition paths relative to their length.
      anchor_offset: probability that a dwell is on a cube edge or grasp point instead of the
        centre of the top face (half of it each).
      edge_probs: `(near, far, lateral)` probabilities of the top edge an edge dwell is on
        (0.45 cube sides from the centre; lateral picks a side at random). The default is
        symmetric, so edge dwells add spread but no bias; `(0.6, 0.0, 0.4)` prefers the near edge.
      grasp_height: height of a grasp-point dwell on a lateral face, as a fraction of the cube
        side above the cube's bottom. Fixations on it, like all fixations, are ray-cast onto
        planes (`fixations_from_gaze`, `correct_parallax` at the top face), so a grasp point
        below the top face moves toward the person by about `(1 - grasp_height)` cube sides
        times (horizontal distance / eye height): about -1.3 cm on average at the defaults.
      glance_rate: probability that an action (but the last) contains a look-ahead glance to
        the next item.
      glance_s: range of a glance's duration.
      noise_px: tracker noise (pixels, per axis).
      outlier_rate: probability per sample of an abrupt tracker jump.
      outlier_px: standard deviation of a jump (pixels).
      offtable_rate: probability per transition of looking off the table for a moment.
      eye_height: eye height above the table top; `head_sway` the head's random motion (m).
      focal_px, image_size: the glasses' scene camera (pixels, `(H, W)`).
      slam_noise: SLAM position noise (m) and rotation noise (rad).
    """

    rate_hz: float = 60.0
    dwell_s: tuple[float, float] = (0.8, 1.4)
    cluster_step: float = 0.0060
    transition_step_60hz: float = 0.0629
    transition_curvature: float = 0.15
    anchor_offset: float = 0.7
    edge_probs: tuple[float, float, float] = (0.25, 0.25, 0.5)
    grasp_height: float = 0.5
    glance_rate: float = 0.0
    glance_s: tuple[float, float] = (0.2, 0.35)
    noise_px: float = 1.0
    outlier_rate: float = 0.01
    outlier_px: float = 120.0
    offtable_rate: float = 0.15
    eye_height: float = 0.75
    head_sway: float = 0.03
    focal_px: float = 560.0
    image_size: tuple[int, int] = (480, 640)
    slam_noise: tuple[float, float] = (0.002, 0.001)


@dataclasses.dataclass
class Demo:
    """One simulated demonstration and its ground truth (NumPy arrays)."""

    task: TowerTask
    plan: Any                       # the demonstrated plan
    plans: list                     # all plans of the task
    intrinsics: np.ndarray          # [3, 3] glasses camera
    gaze_px: np.ndarray             # [N, 2] raw gaze in the glasses' image
    camera_to_world: np.ndarray     # [N, 4, 4] true head (camera) poses
    slam_poses: np.ndarray          # [N, 4, 4] up-to-scale SLAM poses of the same frames
    calib_images: list              # glasses images of the tags at calibration frames
    calib_slam_poses: np.ndarray    # [F, 4, 4] SLAM poses of those frames
    calib_world_poses: np.ndarray   # [F, 4, 4] true world poses of those frames (for checks)
    tags: list                      # [(tag_id, black-square corners_world [4, 3])]
    targets: np.ndarray             # [N, 3] true 3D gaze targets
    labels: np.ndarray              # [N] true segment index (2k action k, 2k+1 transition)
    kind: np.ndarray                # [N] 0 normal, 1 glance, 2 tracker jump, 3 off table
    cube_positions: dict            # {cube: [2]} true centres
    item_positions: dict            # {location symbol group: [2]} incl. the building area
    ceiling_intrinsics: np.ndarray  # [3, 3]
    ceiling_pose: np.ndarray        # [4, 4]
    ceiling_image: np.ndarray       # [H, W, 3] scene before the demonstration
    new_image: np.ndarray           # [H, W, 3] cubes rearranged (for the detector)
    new_positions: dict             # {cube: [2]} centres in `new_image`
    config: DemoConfig
    scene: SceneConfig

    @property
    def fixations(self) -> np.ndarray:
        """`[T, 2]` ground-truth-pose fixations on the mid-cube plane, on the table only."""
        from jaxabs.glide._pipeline import fixations_from_gaze
        return fixations_from_gaze(self.gaze_px, self.intrinsics, self.camera_to_world,
                                   plane_height=self.scene.cube_size / 2,
                                   table_radius=self.scene.table_radius)[0]


def _rng(key) -> np.random.Generator:
    key = _checks.prng_key("simulate", "key", key)
    typed = jax.dtypes.issubdtype(jax.numpy.asarray(key).dtype, jax.dtypes.prng_key)
    data = np.asarray(jax.random.key_data(key) if typed else key).ravel()
    return np.random.default_rng([int(x) for x in data])


def _place_cubes(rng, scene: SceneConfig, names) -> dict:
    pos: dict = {}
    ba = np.asarray(scene.building_area)
    for name in names:
        for _ in range(10_000):
            r = scene.placement_radius * np.sqrt(rng.uniform())
            a = rng.uniform(0, 2 * np.pi)
            p = np.array([r * np.cos(a), r * np.sin(a)])
            others = [*pos.values(), ba]
            if all(np.linalg.norm(p - q) >= scene.min_separation for q in others):
                pos[name] = p
                break
        else:  # pragma: no cover - configuration too crowded
            raise ValueError("simulate: cannot place the cubes; lower `min_separation`.")
    return pos


def _tags(scene: SceneConfig):
    """Black-square corners `[4, 3]` (OpenCV order) of four tags lying on the table."""
    out = []
    h = scene.tag_size / 2
    for i, ang in enumerate(np.deg2rad([60, 120, 200, 340])):
        c = 0.52 * np.array([np.cos(ang), np.sin(ang)])
        corners = np.array([[c[0] - h, c[1] + h, 0], [c[0] + h, c[1] + h, 0],
                            [c[0] + h, c[1] - h, 0], [c[0] - h, c[1] - h, 0]])
        out.append((i, corners))
    return out


def _anchor(rng, centre_xy, z_top, size, offset_prob, person_xy, config: DemoConfig):
    """3D gaze anchor on a cube (or tower top): top centre, a top edge or a grasp point."""
    c = np.array([centre_xy[0], centre_xy[1], z_top])
    u = rng.uniform()
    if u > offset_prob:
        return c
    toward = np.asarray(person_xy) - np.asarray(centre_xy)
    toward = toward / max(np.linalg.norm(toward), 1e-9)
    side = np.array([-toward[1], toward[0]])
    if u < offset_prob / 2:  # a top edge: near, far or lateral
        p = np.asarray(config.edge_probs, np.float64)
        which = rng.choice(3, p=p / p.sum())
        d = (toward, -toward, side * rng.choice([-1, 1]))[which]
        return c + np.array([*(0.45 * size * d), 0.0])
    d = side * rng.choice([-1, 1])  # a grasp point on a lateral face
    return np.array([c[0] + 0.5 * size * d[0], c[1] + 0.5 * size * d[1],
                     z_top - (1.0 - config.grasp_height) * size])


def _look_at_np(eye, target):
    """Vectorised `look_at`: `[N, 3]` eyes and targets -> `[N, 4, 4]` poses."""
    z = target - eye
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    x = np.cross(z, np.array([0.0, 0.0, 1.0])[None])
    x /= np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)
    y = np.cross(z, x)
    poses = np.tile(np.eye(4), (eye.shape[0], 1, 1))
    poses[:, :3, :3] = np.stack([x, y, z], axis=2)
    poses[:, :3, 3] = eye
    return poses


def simulate(key, scene: SceneConfig = SceneConfig(), config: DemoConfig = DemoConfig(), *,
             order: tuple[str, ...] | None = None, render: bool = True) -> Demo:
    """Simulates one tower-building demonstration with eye-tracking glasses.

    Args:
      key: JAX PRNG key (seeds NumPy's generator; same key, same demonstration).
      scene: the table-top scene.
      config: gaze, head and tracker statistics.
      order: tower order (default a random permutation of the cubes).
      render: also render the ceiling images and the tag calibration images.

    Returns:
      a `Demo` with raw inputs (gaze pixels, SLAM poses, images) and ground truth.
    """
    rng = _rng(key)
    cubes = tuple(scene.cubes)
    colours = dict(scene.colours)
    if order is None:
        order = tuple(cubes[i] for i in rng.permutation(len(cubes)))
    task = TowerTask(cubes=cubes, order=tuple(order))
    plans = enumerate_plans(task)
    plan = plans[0]
    pos = _place_cubes(rng, scene, cubes)
    ba = np.asarray(scene.building_area, np.float64)
    person = np.array([rng.normal(0, 0.05), -0.78 + rng.normal(0, 0.03)])
    dt = 1.0 / config.rate_hz
    hc = scene.cube_size

    # ---- gaze targets per sample
    targets, labels, kind = [], [], []
    sig = config.cluster_step / np.sqrt(np.pi)  # iid 2D jitter with this mean step
    height = 0
    item_xy = []
    for act, obj, _ in plan:
        if act == "pick":
            item_xy.append((pos[obj], hc))
        else:
            item_xy.append((ba, (height + 1) * hc))
            height += 1
    height = 0
    for k, (act, _, _) in enumerate(plan):
        xy, ztop = item_xy[k]
        n = max(int(round(rng.uniform(*config.dwell_s) / dt)), 3)
        anchor = _anchor(rng, xy, ztop if act == "pick" else height * hc, hc,
                         config.anchor_offset if act == "pick" else 0.3, person, config)
        if act == "place":
            height += 1
        pts = anchor[None] + rng.normal(0, sig, (n, 3)) * np.array([1, 1, 0.3])
        kd = np.zeros(n, np.int32)
        if k + 1 < len(plan) and rng.uniform() < config.glance_rate:
            g = max(int(round(rng.uniform(*config.glance_s) / dt)), 1)
            start = int(rng.integers(n // 4, max(n // 4 + 1, n - g - n // 6)))
            nxy, nz = item_xy[k + 1]
            ga = np.array([nxy[0], nxy[1], nz]) + rng.normal(0, 0.01, 3) * np.array([1, 1, 0])
            sl = slice(start, min(start + g, n))
            pts[sl] = ga[None] + rng.normal(0, sig, (pts[sl].shape[0], 3)) * np.array([1, 1, .3])
            kd[sl] = 1
        targets.append(pts)
        labels.append(np.full(n, 2 * k, np.int32))
        kind.append(kd)
        if k + 1 < len(plan):
            nxy, nz = item_xy[k + 1]
            b = np.array([nxy[0], nxy[1], nz if plan[k + 1][0] == "pick" else height * hc])
            a = pts[-1]
            dist = np.linalg.norm(b[:2] - a[:2])
            step = config.transition_step_60hz * 60.0 / config.rate_hz
            m = max(int(round(dist / step)) - 1, 1)
            s = np.linspace(0, 1, m + 2)[1:-1]
            perp = np.array([-(b - a)[1], (b - a)[0], 0.0])
            perp /= max(np.linalg.norm(perp), 1e-9)
            bow = config.transition_curvature * dist * rng.normal()
            path = a[None] + s[:, None] * (b - a)[None] + (4 * s * (1 - s) * bow)[:, None] * perp
            path += rng.normal(0, 0.004, path.shape) * np.array([1, 1, 0])
            kd = np.zeros(m, np.int32)
            if rng.uniform() < config.offtable_rate:
                ang = rng.uniform(0, 2 * np.pi)
                off = np.array([0.85 * np.cos(ang), 0.85 * np.sin(ang), 0.0])
                r = int(rng.integers(3, 9))
                path = np.concatenate([path[: m // 2], off[None] + rng.normal(0, 0.01, (r, 3)),
                                       path[m // 2:]])
                kd = np.concatenate([kd[: m // 2], np.full(r, 3, np.int32), kd[m // 2:]])
            targets.append(path)
            labels.append(np.full(path.shape[0], 2 * k + 1, np.int32))
            kind.append(kd)
    targets = np.concatenate(targets)
    labels = np.concatenate(labels)
    kind = np.concatenate(kind)
    n_s = targets.shape[0]

    # ---- head trajectory: eyes above the person, looking at a smoothed target
    kint = np.array([[config.focal_px, 0, config.image_size[1] / 2],
                     [0, config.focal_px, config.image_size[0] / 2], [0, 0, 1.0]])
    sway = np.cumsum(rng.normal(0, config.head_sway * np.sqrt(dt), (n_s, 3)), axis=0)
    sway -= np.linspace(0, 1, n_s)[:, None] * sway[-1:]
    eye = np.array([person[0], person[1], config.eye_height])[None] + sway * np.array([1, 1, .3])
    smooth = np.empty_like(targets)
    acc = targets[0].copy()
    a_s = 1 - np.exp(-dt / 0.25)
    for i in range(n_s):
        acc = acc + a_s * (targets[i] - acc)
        smooth[i] = acc
    poses = _look_at_np(eye, smooth)
    pc = np.einsum("nji,nj->ni", poses[:, :3, :3], targets - poses[:, :3, 3])
    uv = pc[:, :2] / pc[:, 2:3] * config.focal_px + np.array(
        [config.image_size[1] / 2, config.image_size[0] / 2])[None]
    gaze = uv + rng.normal(0, config.noise_px, uv.shape)
    jump = rng.uniform(size=n_s) < config.outlier_rate
    gaze[jump] += rng.normal(0, config.outlier_px, (int(jump.sum()), 2))
    kind = np.where(jump & (kind == 0), 2, kind)

    # ---- SLAM frame: unknown similarity world <- slam, plus noise
    yaw = rng.uniform(-np.pi, np.pi)
    r_ws = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1.0]])
    s_ws = rng.uniform(0.3, 3.0)
    t_ws = rng.normal(0, 0.5, 3)

    def to_slam(p):
        out = np.array(p, np.float64)
        out[..., :3, :3] = r_ws.T @ p[..., :3, :3]
        out[..., :3, 3] = ((p[..., :3, 3] - t_ws) @ r_ws) / s_ws
        return out

    def slam_noise(p):
        q = np.array(p)
        q[..., :3, 3] += rng.normal(0, config.slam_noise[0] / s_ws, q[..., :3, 3].shape)
        return q

    slam = slam_noise(to_slam(poses))

    tags = _tags(scene)
    calib_world = []
    for _, corners in tags:  # look down at each tag from ~40 cm
        c = corners.mean(0)
        back = -c[:2] / max(np.linalg.norm(c[:2]), 1e-9)
        e = np.array([c[0] + 0.18 * back[0] + rng.normal(0, 0.03),
                      c[1] + 0.18 * back[1] + rng.normal(0, 0.03), 0.36 + rng.normal(0, 0.03)])
        calib_world.append(np.asarray(look_at(e, c + rng.normal(0, 0.02, 3) * [1, 1, 0]),
                                      np.float64))
    calib_world = np.stack(calib_world)
    calib_slam = slam_noise(to_slam(calib_world))
    _, black = tag_texture(0)
    tex_tags = [(i, c.mean(0) + (c - c.mean(0)) / black) for i, c in tags]
    calib_images, ceiling, new_img = [], None, None
    cube_render = {c: (pos[c], rng.uniform(0, np.pi / 2), colours[c], 0.0) for c in cubes}
    kc = np.array([[scene.ceiling_focal, 0, scene.ceiling_size[1] / 2],
                   [0, scene.ceiling_focal, scene.ceiling_size[0] / 2], [0, 0, 1.0]])
    ceiling_pose = np.asarray(look_at(np.array([0.0, 0.0, scene.ceiling_height]),
                                      np.zeros(3), up=(0.0, 1.0, 0.0)), np.float64)
    new_pos = _place_cubes(rng, scene, cubes)
    if render:
        for p in calib_world:
            calib_images.append(render_scene(kint, p, config.image_size,
                                             table_radius=scene.table_radius, cubes=cube_render,
                                             cube_size=hc, tags=tex_tags, rng=rng))
        ceiling = render_scene(kc, ceiling_pose, scene.ceiling_size,
                               table_radius=scene.table_radius, cubes=cube_render, cube_size=hc,
                               tags=tex_tags, rng=rng)
        new_render = {c: (new_pos[c], rng.uniform(0, np.pi / 2), colours[c], 0.0) for c in cubes}
        new_img = render_scene(kc, ceiling_pose, scene.ceiling_size,
                               table_radius=scene.table_radius, cubes=new_render, cube_size=hc,
                               tags=tex_tags, rng=rng)
    items = {cube_location(c): pos[c] for c in cubes}
    items[BUILDING_AREA] = ba
    items = {location_group(k): v for k, v in items.items()}
    return Demo(task, plan, plans, kint, gaze, poses, slam, calib_images, calib_slam,
                calib_world, tags, targets, labels, kind, pos, items, kc, ceiling_pose, ceiling,
                new_img, new_pos, config, scene)
