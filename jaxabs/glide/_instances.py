"""Instance learning (thesis 3.4.4, Fig. 20): appearance of plan symbols from grounded fixations.

For each `pick` action segment, the fixations projected into a camera viewing the scene (e.g.
the ceiling camera) give crops centred on them, sized from the segment's fitted covariance.
Pixels on which crops of *different* symbols agree are background, which gives the background
colour; each crop is then reduced to its largest foreground object (near the crop centre;
achromatic regions such as the AprilTags and the floor are not objects), and
the colour (CIE Lab) and size (pixel area) of those objects give a distribution per symbol.
`InstanceModels.detect` finds each learnt instance in a new image of the scene.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from jaxabs.glide import _checks
from jaxabs.glide._segmentation import check_covers

__all__ = ["Appearance", "InstanceModels", "learn_instances"]


@dataclasses.dataclass
class Appearance:
    """Appearance distribution of one symbol instance."""

    colour_mean: np.ndarray    # [3] CIE Lab (OpenCV 8-bit scale)
    colour_cov: np.ndarray     # [3, 3]
    size_mean: float           # foreground area in pixels
    size_std: float
    mean_image: np.ndarray     # [S, S, 3] BGR mean of the object crops (Fig. 20b)
    crops: list                # BGR crops centred at the fixations (Fig. 20a)
    num_crops: int


@dataclasses.dataclass
class InstanceModels:
    """Learnt appearance per symbol plus the background colour, with a detector."""

    models: dict               # {symbol: Appearance}
    background_bgr: np.ndarray  # [3]
    fg_threshold: float

    def _components(self, image):
        img = np.asarray(image)
        lab = cv2.cvtColor(img, cv2.COLOR_BGR2LAB).astype(np.float32)
        fg = _foreground(img, self.background_bgr, self.fg_threshold)
        n, lbl, stats, cents = cv2.connectedComponentsWithStats(fg, connectivity=8)
        comps = []
        for i in range(1, n):
            area = int(stats[i, cv2.CC_STAT_AREA])
            if area < 10:
                continue
            pix = lab[lbl == i]
            comps.append((cents[i], area, pix.mean(0)))
        return comps

    def detect(self, image) -> dict:
        """Finds each learnt instance in a new image.

        Returns:
          `{symbol: (centroid_px [2], cost)}`: the foreground blobs matched one-to-one to the
          symbols (Hungarian assignment on colour Mahalanobis distance plus a size term).
        """
        comps = self._components(image)
        syms = list(self.models)
        if not comps or not syms:
            return {}
        cost = np.zeros((len(syms), len(comps)))
        for i, s in enumerate(syms):
            m = self.models[s]
            inv = np.linalg.inv(m.colour_cov + np.eye(3) * 25.0)
            for j, (_, area, col) in enumerate(comps):
                d = col - m.colour_mean
                size = np.log(max(area, 1) / max(m.size_mean, 1)) / 0.5
                cost[i, j] = float(d @ inv @ d) + size ** 2
        rows, cols = linear_sum_assignment(cost)
        return {syms[r]: (np.asarray(comps[c][0]), float(cost[r, c]))
                for r, c in zip(rows, cols, strict=True)}


MIN_CHROMA = 15.0


def _foreground(img, bg, thr, min_chroma=MIN_CHROMA):
    """Pixels far from the background colour and not achromatic (tags, floor, shadows)."""
    diff = np.linalg.norm(img.astype(np.float32) - np.asarray(bg, np.float32)[None, None], axis=-1)
    lab = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2LAB).astype(np.float32)
    chroma = np.hypot(lab[..., 1] - 128.0, lab[..., 2] - 128.0)
    fg = ((diff > thr) & (chroma > min_chroma)).astype(np.uint8) * 255
    return cv2.morphologyEx(fg, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))


def _crop(img, centre, side):
    h, w = img.shape[:2]
    half = side // 2
    x, y = int(round(centre[0])), int(round(centre[1]))
    pad = cv2.copyMakeBorder(img, half, half, half, half, cv2.BORDER_REPLICATE)
    x, y = min(max(x, 0), w - 1) + half, min(max(y, 0), h - 1) + half
    return pad[y - half:y + half, x - half:x + half]


def learn_instances(image, fixations_px, segmentation, *, actions=("pick",),
                    max_crops: int = 16, crop_sigmas: float = 6.0, min_crop: int = 96,
                    max_crop: int = 160, fg_threshold: float = 45.0,
                    rng_seed: int = 0) -> InstanceModels:
    """Learns a colour and size distribution per object symbol from grounded fixations.

    Args:
      image: `[H, W, 3]` BGR image of the scene (e.g. the ceiling camera).
      fixations_px: `[T, 2]` the segmented fixations projected into `image` (`project_points`).
      segmentation: a `Segmentation` of the same fixations.
      actions: which actions' segments ground an object symbol.
      max_crops: crops per segment (evenly spaced fixations).
      crop_sigmas: crop side in standard deviations of the segment's fixations.
      min_crop, max_crop: crop side limits in pixels.
      fg_threshold: BGR distance from the background colour that counts as foreground.
      rng_seed: seed for the choice of crop pairs.

    Returns:
      `InstanceModels` with `.models[symbol]` and `.detect(new_image)`.

    References: thesis 3.4.4, Fig. 20.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"learn_instances: `image` must be [H, W, 3] uint8, got {img.shape} "
                         f"{img.dtype}.")
    fpx = np.asarray(fixations_px, np.float64)
    if fpx.ndim != 2 or fpx.shape[1] != 2:
        raise ValueError(f"learn_instances: `fixations_px` must be [T, 2], got {fpx.shape}.")
    check_covers("learn_instances", segmentation, fpx.shape[0], "fixations_px")
    for name, v in (("max_crops", max_crops), ("min_crop", min_crop), ("max_crop", max_crop)):
        _checks.integer("learn_instances", name, v, lo=1)
    _checks.integer("learn_instances", "rng_seed", rng_seed, lo=0)
    for name, v in (("crop_sigmas", crop_sigmas), ("fg_threshold", fg_threshold)):
        _checks.real("learn_instances", name, v, positive=True)
    per_symbol: dict[str, list[np.ndarray]] = {}
    for (act, obj, _), a, b in segmentation.action_segments():
        if act not in actions or b <= a:
            continue
        pts = fpx[a:b]
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if pts.shape[0] == 0:
            continue
        med = np.median(pts, axis=0)
        sd = 1.4826 * np.median(np.abs(pts - med), axis=0)
        side = int(np.clip(crop_sigmas * np.max(sd), min_crop, max_crop)) // 2 * 2
        idx = np.linspace(0, pts.shape[0] - 1, min(max_crops, pts.shape[0])).round().astype(int)
        per_symbol.setdefault(obj, []).extend(_crop(img, pts[i], side) for i in idx)
    if not per_symbol:
        raise ValueError("learn_instances: the segmentation has no segments of `actions`.")
    # Background colour: pixels where crops of different symbols agree.
    rng = np.random.default_rng(rng_seed)
    syms = list(per_symbol)
    agree = []
    for _ in range(200):
        if len(syms) < 2:
            break
        s1, s2 = rng.choice(len(syms), 2, replace=False)
        c1, c2 = (cv2.resize(per_symbol[syms[j]][rng.integers(len(per_symbol[syms[j]]))],
                             (64, 64), interpolation=cv2.INTER_AREA).astype(np.float32)
                  for j in (s1, s2))
        m = np.linalg.norm(c1 - c2, axis=-1) < 12.0
        agree.append(((c1 + c2) / 2)[m])
    pool = np.concatenate(agree) if agree and sum(len(a) for a in agree) else np.concatenate(
        [c.reshape(-1, 3) for v in per_symbol.values() for c in v]).astype(np.float32)
    bg = np.median(pool.reshape(-1, 3), axis=0)
    models = {}
    for s, crops in per_symbol.items():
        cols, sizes, objs = [], [], []
        for c in crops:
            fg = _foreground(c, bg, fg_threshold)
            n, lbl, stats, cents = cv2.connectedComponentsWithStats(fg, connectivity=8)
            best, best_area = -1, 0
            half = c.shape[0] / 2
            for i in range(1, n):
                cx, cy = cents[i]
                central = abs(cx - half) < 0.6 * half and abs(cy - half) < 0.6 * half
                area = int(stats[i, cv2.CC_STAT_AREA])
                if central and area > best_area:
                    best, best_area = i, area
            if best < 0:
                continue
            lab = cv2.cvtColor(c, cv2.COLOR_BGR2LAB).astype(np.float32)
            cols.append(lab[lbl == best].mean(0))
            sizes.append(best_area)
            x, y, w, h = (int(v) for v in stats[best, :4])
            objs.append(cv2.resize(c[y:y + h, x:x + w], (32, 32), interpolation=cv2.INTER_AREA))
        if not cols:
            continue
        cols = np.asarray(cols)
        sizes = np.asarray(sizes, np.float64)
        med = np.median(cols, axis=0)
        keep = np.linalg.norm(cols - med, axis=1) <= np.percentile(
            np.linalg.norm(cols - med, axis=1), 80) + 1e-6
        models[s] = Appearance(
            colour_mean=cols[keep].mean(0),
            colour_cov=np.cov(cols[keep].T) if keep.sum() > 3 else np.eye(3) * 50.0,
            size_mean=float(np.median(sizes)), size_std=float(np.std(sizes)),
            mean_image=np.mean(np.asarray(objs, np.float32), axis=0).astype(np.uint8),
            crops=crops, num_crops=len(cols))
    return InstanceModels(models, bg, fg_threshold)
