"""Scene video to head (scene-camera) poses without SLAM: AprilTags + PnP per frame.

Letters: F frames, G gaze samples, M tag corners seen in a frame.

Each frame (or every k-th) is searched for AprilTags 36h11 with OpenCV's ArUco detector;
each tag's corners are refined by fitting lines to its four edges (`refine_corners`: OpenCV's
per-corner SUBPIX refinement pulled them 0.26 px inward, which cost 0.56 deg median head
rotation error on the synthetic recordings against 0.28 deg with edge fits). The corners of
all tags of the known map seen in the frame go into one PnP, robust to outlier tags
(misdetected, or moved since the map was made): RANSAC over tags, with one hypothesis from all
tags (`SOLVEPNP_SQPNP`) and one per tag (`SOLVEPNP_IPPE`), each refined (Levenberg-Marquardt)
on the tags it explains; the hypothesis explaining most tags within `ransac_px` (every corner)
wins. (OpenCV's `solvePnPRansac` over corners found no model on these coplanar tag corners in
OpenCV 5.1, hence the tag-level RANSAC.) Lens distortion is removed from the corners first
(radial or fisheye model). Measured camera centres are then combined with their neighbours'
(`centre_window_s`) and the rotations re-solved given them (`_centre_prior`). Frames without a
good pose are filled by interpolation between the nearest detections (cubic Hermite in
position and rotation, with the head's velocity on either side) when those are at most
`max_gap_s` apart, and poses are averaged over `smooth_s` (off by default). `quality` per
frame: 2 = measured in this frame, 1 = interpolated, 0 = no pose (NaN).
The thesis's path (a SLAM trajectory scaled by tags, `calibrate_from_tags`) stays for users who
have a SLAM trajectory.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from jaxabs import _validate as V

__all__ = ["HeadPoses", "pose_from_tags", "estimate_head_poses", "poses_at"]

MEASURED, INTERPOLATED, MISSING = 2, 1, 0
# longest span (s) between two frames with poses that is interpolated, by `estimate_head_poses`
# between measured frames and by `poses_at` between frames: one rule for both, in seconds, so
# dropped frames (their timestamps skipped: 0.1 s between neighbours at 20 fps) are bridged,
# and so are short spans with no tag in view: a gaze sample without a pose is left out, and a
# run of them can empty a short action, which shifts the segmentation's labels. (A held-out
# synthetic recording lost all tags for 0.57 s while the person looked at the near table edge:
# with 0.5 s its cubes were 21-58 cm off; bridged, 2-6 cm, the interpolated frames 2.4 deg off.)
MAX_GAP_S = 1.0


class HeadPoses(NamedTuple):
    """Per-frame scene-camera poses in the tag map's (world) frame."""

    times_s: np.ndarray          # [F] float64 frame times
    camera_to_world: np.ndarray  # [F, 4, 4] float64 (NaN where quality is 0)
    quality: np.ndarray          # [F] int8: 2 measured, 1 interpolated, 0 missing
    num_tags: np.ndarray         # [F] int32 tags used (inlier tags) in measured frames
    reprojection_px: np.ndarray  # [F] float64 RMS inlier reprojection error (NaN if none)


def _detector():
    params = cv2.aruco.DetectorParameters()
    # corners are refined by `refine_corners` (edge fits); OpenCV's SUBPIX biased them inward
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    return cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)


def refine_corners(grey, quad, *, samples: int = 12, max_shift_px: float = 1.5):
    """Corners `[4, 2]` of a tag's black square refined by fitting its four edges.

    OpenCV's corner refinement (`cornerSubPix` on each corner) pulls the outer corners of a
    small black square inward: by 0.26 px on average on the synthetic recordings' 20-40 px
    tags, a 1-2 % scale error that PnP turns into 10-20 mm of depth and, with one or two
    tags in view, about 0.5 deg of rotation. Here each edge is located along its normal at
    `samples` points between the corners as the gradient-weighted mean position of the
    dark-to-light step (unbiased for a symmetric blur), within +-0.8 of the black border's
    width of the current edge; a line is fitted to those points and adjacent lines are
    intersected (the approach of the AprilTag detector's own line fit, at a fraction of
    OpenCV's `CORNER_REFINE_APRILTAG` cost). A corner that moves more than `max_shift_px`,
    or an edge without a clear step, keeps the input.

    Args:
      grey: `[H, W]` uint8 image.
      quad: `[4, 2]` corners in image order (as `detectMarkers` returns them).

    Returns:
      `[4, 2]` float64 corners.
    """
    q = np.asarray(quad, np.float64).reshape(4, 2)
    a, b = q, np.roll(q, -1, 0)                                   # edge e runs a[e] -> b[e]
    d = (b - a) / np.maximum(np.linalg.norm(b - a, axis=1, keepdims=True), 1e-9)
    n = np.stack([d[:, 1], -d[:, 0]], 1)
    mid = (a + b) / 2
    n *= np.where(np.sum(n * (mid - q.mean(0)), axis=1) < 0, -1.0, 1.0)[:, None]  # outward
    # the black border is 1/8 of the square's width across each edge (foreshortened tags are
    # narrow one way): search within it, and as far out into the white margin
    across = np.abs(np.sum((mid - np.roll(mid, -2, 0)) * n, axis=1))
    reach = np.clip(0.8 * across / 8.0, 0.75, 4.0)                               # [4]
    unit = np.linspace(-1.0, 1.0, 17)                                            # [O]
    offs = reach[:, None] * unit[None]                                           # [4, O]
    frac = np.linspace(0.15, 0.85, samples)
    pts = a[:, None] + frac[None, :, None] * (b - a)[:, None]                   # [4, S, 2]
    grid = pts[:, :, None] + offs[:, None, :, None] * n[:, None, None]          # [4, S, O, 2]
    g = grid.reshape(4 * samples, -1, 2).astype(np.float32)
    prof = cv2.remap(grey, g[..., 0], g[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    prof = prof.reshape(4, samples, -1)
    grad = np.clip(np.diff(prof, axis=2), 0.0, None)                            # [4, S, O-1]
    mids = (offs[:, 1:] + offs[:, :-1]) / 2                                     # [4, O-1]
    wsum = grad.sum(2)
    ok = (wsum > 0) & (prof[..., -1] - prof[..., 0] > 20.0)                     # [4, S]
    shift = np.sum(grad * mids[:, None], axis=2) / np.maximum(wsum, 1e-12)
    edge = pts + shift[..., None] * n[:, None]                                  # [4, S, 2]
    w = ok.astype(np.float64)
    cnt = w.sum(1)
    mu = np.sum(edge * w[..., None], axis=1) / np.maximum(cnt, 1.0)[:, None]   # [4, 2]
    dev = (edge - mu[:, None]) * w[..., None]
    cov = np.einsum("esi,esj->eij", dev, edge - mu[:, None])
    _, vec = np.linalg.eigh(cov)
    direction = vec[:, :, 1]                                                     # [4, 2]
    good = cnt >= 3
    out = q.copy()
    for c in range(4):  # corner c joins edge c-1 (into it) and edge c (out of it)
        e1, e2 = (c - 1) % 4, c
        if not (good[e1] and good[e2]):
            continue
        m = np.stack([direction[e1], -direction[e2]], 1)
        if abs(np.linalg.det(m)) < 1e-6:
            continue
        t = np.linalg.solve(m, mu[e2] - mu[e1])
        p = mu[e1] + t[0] * direction[e1]
        if np.linalg.norm(p - q[c]) <= max_shift_px:
            out[c] = p
    return out


def _undistort(px, intrinsics):
    """Corner pixels -> pixels of the undistorted pinhole camera with the same matrix."""
    k = intrinsics.camera_matrix
    pts = np.asarray(px, np.float64).reshape(-1, 1, 2)
    if intrinsics.model == "fisheye":
        out = cv2.fisheye.undistortPoints(pts, k, intrinsics.dist_coeffs.reshape(4), P=k)
    elif np.any(intrinsics.dist_coeffs):
        out = cv2.undistortPoints(pts, k, intrinsics.dist_coeffs, P=k)
    else:
        out = pts
    return out.reshape(-1, 2)


def pose_from_tags(image, intrinsics, tag_map: dict, *, ransac_px: float = 3.0,
                   min_tags: int = 1, detector=None):
    """Camera-to-world pose from all known tags seen in one image, robust to outlier tags.

    Args:
      image: `[H, W]` grey or `[H, W, 3]` BGR uint8.
      intrinsics: a `glide.Intrinsics` (distortion removed from the corners) or `[3, 3]`.
      tag_map: `{tag_id: black-square corners in the world [4, 3]}` (OpenCV corner order).
      ransac_px: RANSAC inlier threshold on the reprojection error (pixels).
      min_tags: fewest inlier tags for a pose.

    Returns:
      `(pose [4, 4], inlier tags, RMS reprojection px)`, or None.
    """
    got = _measure(image, intrinsics, tag_map, ransac_px=ransac_px, min_tags=min_tags,
                   detector=detector)
    return None if got is None else got[:3]


def _measure(image, intrinsics, tag_map: dict, *, ransac_px: float, min_tags: int, detector,
             refine: bool = True):
    """`pose_from_tags`, with the inlier corners: `(pose, tags, rms, world [M, 3], undistorted
    pixels [M, 2], covariance of the camera centre [3, 3])`, or None."""
    from jaxabs.glide._recording import Intrinsics

    intr = intrinsics if isinstance(intrinsics, Intrinsics) else Intrinsics(
        np.asarray(intrinsics, np.float64), np.zeros(5), "radial")
    img = np.asarray(image)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    corners, ids, _ = (detector or _detector()).detectMarkers(grey)
    if ids is None:
        return None
    obj, im, owner = [], [], []
    for c, i in zip(corners, ids.reshape(-1), strict=True):
        if int(i) in tag_map:
            obj.append(np.asarray(tag_map[int(i)], np.float64).reshape(4, 3))
            im.append(refine_corners(grey, c) if refine else np.asarray(c, np.float64)
                      .reshape(4, 2))
            owner += [int(i)] * 4
    if len(obj) < min_tags:
        return None
    obj, im, owner = np.concatenate(obj), _undistort(np.concatenate(im), intr), np.array(owner)
    k = intr.camera_matrix
    zero = np.zeros(5)
    ids_seen = sorted(set(owner.tolist()))

    def tag_errors(rvec, tvec):
        proj, _ = cv2.projectPoints(obj, rvec, tvec, k, zero)
        e = np.linalg.norm(proj.reshape(-1, 2) - im, axis=1)
        return np.array([e[owner == t].max() for t in ids_seen])

    # hypotheses: all tags jointly (SQPNP), and each tag alone (IPPE, planar); the one that
    # explains the most tags wins, refined on its inlier tags (RANSAC over tags)
    def hypotheses():
        ok, rvec, tvec = cv2.solvePnP(obj, im, k, zero, flags=cv2.SOLVEPNP_SQPNP)
        if ok:
            yield rvec, tvec
        if len(ids_seen) >= 2:
            for t in ids_seen:
                m = owner == t
                ok, rvec, tvec = cv2.solvePnP(obj[m], im[m], k, zero, flags=cv2.SOLVEPNP_IPPE)
                if ok:
                    yield rvec, tvec

    best = None
    for rvec, tvec in hypotheses():
        for loose in (4.0, 1.0):  # score loosely (a lone tag's pose is rough), then refine
            inl = tag_errors(rvec, tvec) <= loose * ransac_px
            if not inl.any():
                break
            keep = np.isin(owner, np.asarray(ids_seen)[inl])
            rvec, tvec = cv2.solvePnPRefineLM(obj[keep], im[keep], k, zero, rvec, tvec)
        err = tag_errors(rvec, tvec)
        inl = err <= ransac_px
        score = (int(inl.sum()), -float(np.mean(err[inl])) if inl.any() else -np.inf)
        if best is None or score > best[0]:
            best = (score, rvec, tvec, inl)
        if best[0][0] == len(ids_seen):  # every tag explained: no outlier to look for
            break
    if best is None or best[0][0] < min_tags:
        return None
    _, rvec, tvec, inl = best
    tags_in = np.asarray(ids_seen)[inl]
    keep = np.isin(owner, tags_in)
    rvec, tvec = cv2.solvePnPRefineLM(obj[keep], im[keep], k, zero, rvec, tvec)
    proj, _ = cv2.projectPoints(obj[keep], rvec, tvec, k, zero)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - im[keep]) ** 2, axis=1))))
    if rms > ransac_px:
        return None
    rot = cv2.Rodrigues(rvec)[0]
    pose = np.eye(4)
    pose[:3, :3] = rot.T
    pose[:3, 3] = -rot.T @ tvec.reshape(3)
    return (pose, int(tags_in.size), rms, obj[keep], im[keep],
            _centre_cov(obj[keep], rvec, tvec, k, max(rms, 0.3)))


def _centre_cov(obj, rvec, tvec, k, sigma_px):
    """Covariance `[3, 3]` of the camera centre `-R^T t` of a PnP solution whose corners have
    `sigma_px` noise (Gauss-Newton: `sigma^2 (J^T J)^-1` over (rvec, tvec), mapped to the
    centre). Few or far tags leave it long along the rotation-translation ambiguity."""
    _, jac = cv2.projectPoints(obj, rvec, tvec, k, np.zeros(5))
    j = jac[:, :6]
    cov = sigma_px ** 2 * np.linalg.pinv(j.T @ j)

    def centre(x):
        r = cv2.Rodrigues(x[:3].reshape(3, 1))[0]
        return -r.T @ x[3:]

    x0 = np.concatenate([rvec.reshape(3), tvec.reshape(3)])
    c0, eps = centre(x0), 1e-6
    g = np.stack([(centre(x0 + eps * np.eye(6)[i]) - c0) / eps for i in range(6)], 1)
    return g @ cov @ g.T


def _rotation_given_centre(obj, px, k, centre):
    """Camera-to-world rotation `[3, 3]` whose rays from `centre` best point at the corners
    (Kabsch on unit bearing vectors: closed form, well posed even where the full PnP is not)."""
    b = np.linalg.solve(k, np.concatenate([px, np.ones((px.shape[0], 1))], 1).T).T
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    d = obj - centre[None]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    u, _, vt = np.linalg.svd(b.T @ d)
    sign = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, sign]) @ u.T


def _centre_prior(times, poses, covs, measured, window_s, prior_m):
    """Camera centres re-estimated with a smoothness prior: each measured frame's own centre
    (covariance from its PnP) is combined with a local linear fit of the other measured
    frames' centres within +-window_s/2 (weighted by their inverse covariances), trusted to
    `prior_m` metres. A head turns faster than it translates; where a frame's tags constrain
    its centre only along some directions (one or two small tags: the centre slides with the
    rotation), the neighbours' fit fixes the rest."""
    out = poses[:, :3, 3].copy()
    idx = np.nonzero(measured)[0]
    if idx.size < 3 or window_s <= 0:
        return out
    t = times[idx]
    c = poses[idx, :3, 3]
    info = np.linalg.inv(covs[idx] + 1e-10 * np.eye(3))
    lo = np.searchsorted(t, t - window_s / 2, side="left")
    hi = np.searchsorted(t, t + window_s / 2, side="right")
    for j in range(idx.size):
        nb = [m for m in range(lo[j], hi[j]) if m != j]
        if len(nb) < 2:
            continue
        # weighted linear fit c(t) = a + (t - t_j) v over the neighbours: 6 unknowns
        a_mat = np.zeros((6, 6))
        rhs = np.zeros(6)
        for m in nb:
            basis = np.concatenate([np.eye(3), (t[m] - t[j]) * np.eye(3)], 1)   # [3, 6]
            a_mat += basis.T @ info[m] @ basis
            rhs += basis.T @ info[m] @ c[m]
        try:
            fit_cov = np.linalg.inv(a_mat)
        except np.linalg.LinAlgError:
            continue
        prior_c = (fit_cov @ rhs)[:3]
        prior_info = np.linalg.inv(fit_cov[:3, :3] + prior_m ** 2 * np.eye(3))
        out[idx[j]] = np.linalg.solve(info[j] + prior_info, info[j] @ c[j] + prior_info @ prior_c)
    return out


def _slerp_fill(times, poses, measured, max_gap, *, tangent_s: float = 0.1):
    """Fills the frames between two measured frames at most `max_gap` apart: a cubic Hermite
    curve in position and in rotation (in the tangent space at the first frame), its end
    velocities from the measured frames about `tangent_s` outside the gap (the secant where
    there are none within 2.5 x `tangent_s`). Head motion is smooth: over a 0.4 s span without
    tags during a head turn, SLERP between the ends was 3.9 deg off at worst."""
    from scipy.spatial.transform import Rotation

    out = poses.copy()
    q = np.where(measured, MEASURED, MISSING).astype(np.int8)
    idx = np.nonzero(measured)[0]
    if idx.size < 2:
        return out, q
    rot = {}

    def r_of(i):
        if i not in rot:
            rot[i] = Rotation.from_matrix(poses[i, :3, :3])
        return rot[i]

    def neighbour(k, step):
        """A measured frame about `tangent_s` before (step -1) or after (+1) idx[k]."""
        t0 = times[idx[k]]
        lo, hi = (0, k) if step < 0 else (k + 1, idx.size)
        if lo >= hi:
            return None
        cand = idx[lo:hi]
        dt = np.abs(times[cand] - t0)
        m = int(np.argmin(np.abs(dt - tangent_s)))
        return int(cand[m]) if dt[m] <= 2.5 * tangent_s else None

    for k in range(idx.size - 1):
        a, b = idx[k], idx[k + 1]
        span = times[b] - times[a]
        if b - a < 2 or span > max_gap + 1e-9:
            continue
        ra, rb = r_of(a), r_of(b)
        delta = (ra.inv() * rb).as_rotvec()          # rotation a -> b in a's frame
        dp = poses[b, :3, 3] - poses[a, :3, 3]
        m0r, m0p, m1r, m1p = delta, dp, delta, dp    # secant tangents (per unit s)
        pa, nb = neighbour(k, -1), neighbour(k + 1, +1)
        if pa is not None:
            h = (times[a] - times[pa]) / span
            m0r = (r_of(pa).inv() * ra).as_rotvec() / h        # body rate at a, a's frame
            m0p = (poses[a, :3, 3] - poses[pa, :3, 3]) / h
        if nb is not None:
            h = (times[nb] - times[b]) / span
            m1r = (ra.inv() * rb).apply((rb.inv() * r_of(nb)).as_rotvec()) / h
            m1p = (poses[nb, :3, 3] - poses[b, :3, 3]) / h
        mid = np.arange(a + 1, b)
        s = ((times[mid] - times[a]) / span)[:, None]
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        out[mid, :3, :3] = (ra * Rotation.from_rotvec(h10 * m0r + h01 * delta + h11 * m1r)
                            ).as_matrix()
        out[mid, :3, 3] = (h00 * poses[a, :3, 3] + h10 * m0p + h01 * poses[b, :3, 3]
                           + h11 * m1p)
        out[mid, 3] = [0, 0, 0, 1]
        q[mid] = INTERPOLATED
    return out, q


def _smooth(times, poses, quality, window_s):
    """Averages each pose with the poses within +-window_s/2 (rotation: chordal mean)."""
    from scipy.spatial.transform import Rotation

    out = poses.copy()
    has = np.nonzero(quality > 0)[0]
    if window_s <= 0 or has.size < 2:
        return out
    t = times[has]
    rots = Rotation.from_matrix(poses[has, :3, :3])
    lo = np.searchsorted(t, t - window_s / 2, side="left")
    hi = np.searchsorted(t, t + window_s / 2, side="right")
    for j, i in enumerate(has):
        sl = slice(lo[j], hi[j])
        out[i, :3, :3] = rots[sl].mean().as_matrix()
        out[i, :3, 3] = poses[has[sl], :3, 3].mean(0)
    return out


def estimate_head_poses(recording, tag_map: dict, *, every: int = 1, ransac_px: float = 3.0,
                        min_tags: int = 1, max_gap_s: float = MAX_GAP_S,
                        smooth_s: float = 0.0, centre_window_s: float = 0.5,
                        centre_prior_m: float = 0.005) -> HeadPoses:
    """Head poses of every scene frame of a `glide.Recording` from the AprilTags in its video.

    Args:
      recording: a `glide.Recording` with a scene video and intrinsics.
      tag_map: `{tag_id: black-square corners in the world [4, 3]}`.
      every: detect on every k-th frame (the others are interpolated).
      ransac_px, min_tags: see `pose_from_tags`.
      max_gap_s: longest span between two measured frames that is interpolated.
      smooth_s: average each pose over this window (s; 0, the default, turns it off). With
        the edge-fitted corners a measured pose is within 0.1 deg (median); averaging over
        0.1 s blurred real head turns (median 0.09 -> 0.26 deg, up to 2.6 deg at 20 fps).
      centre_window_s, centre_prior_m: each measured frame's camera centre is combined with
        a linear fit of its neighbours' within this window (s), trusted to this many metres
        (`_centre_prior`), and its rotation re-solved from the tags' bearings given that
        centre (0 s turns it off). With one or two small tags in view PnP trades rotation
        against translation (about 1 deg against 14 mm at 0.8 m); on 12 synthetic
        recordings the fixation onsets matched within 50 ms went from 91 % to 94 % (rotation
        error p95 0.82 -> 0.77 deg).

    Returns:
      `HeadPoses` for all F frames.
    """
    from jaxabs.glide._recording import Recording

    fn = "estimate_head_poses"
    if not isinstance(recording, Recording):
        raise TypeError(f"{fn}: `recording` must be a glide.Recording, got "
                        f"{type(recording).__name__}.")
    if recording.intrinsics is None:
        raise ValueError(f"{fn}: the {recording.format} recording in {recording.folder} has no "
                         f"scene-camera intrinsics; PnP needs them.")
    if not isinstance(tag_map, dict) or not tag_map:
        raise TypeError(f"{fn}: `tag_map` must be a non-empty dict {{tag_id: corners [4, 3]}}.")
    every = V.check_int(fn, "every", every, min=1)
    max_gap_s = V.check_float(fn, "max_gap_s", max_gap_s, min=0.0)
    n = recording.num_frames
    poses = np.full((n, 4, 4), np.nan)
    tags = np.zeros(n, np.int32)
    rms = np.full(n, np.nan)
    centre_window_s = V.check_float(fn, "centre_window_s", centre_window_s, min=0.0)
    centre_prior_m = V.check_float(fn, "centre_prior_m", centre_prior_m, min=0.0,
                                   min_open=True)
    det = _detector()
    corr, covs = {}, np.tile(np.eye(3), (n, 1, 1))
    for i, img in recording.frames(indices=np.arange(0, n, every), grey=True):
        got = _measure(img, recording.intrinsics, tag_map, ransac_px=ransac_px,
                       min_tags=min_tags, detector=det)
        if got is not None:
            poses[i], tags[i], rms[i] = got[:3]
            corr[i], covs[i] = got[3:5], got[5]
    measured = tags > 0
    if centre_window_s > 0:
        centres = _centre_prior(recording.frame_times_s, poses, covs, measured,
                                centre_window_s, centre_prior_m)
        k = recording.intrinsics.camera_matrix
        for i, (obj, px) in corr.items():
            poses[i, :3, :3] = _rotation_given_centre(obj, px, k, centres[i])
            poses[i, :3, 3] = centres[i]
    filled, q = _slerp_fill(recording.frame_times_s, poses, measured,
                            max(max_gap_s, every * np.median(np.diff(recording.frame_times_s))
                                if n > 1 else max_gap_s))
    smooth_s = V.check_float(fn, "smooth_s", smooth_s, min=0.0)
    filled = _smooth(recording.frame_times_s, filled, q, smooth_s)
    return HeadPoses(recording.frame_times_s.copy(), filled, q, tags, rms)


def poses_at(head: HeadPoses, times_s, *, max_gap_s: float = MAX_GAP_S):
    """Poses at arbitrary times (gaze samples) by interpolating the frames' poses (linear in
    position, SLERP in rotation).

    Returns `(camera_to_world [G, 4, 4], ok [G] bool)`; a time is ok when it lies between two
    frames that both have a pose and are at most `max_gap_s` apart (the same limit as
    `estimate_head_poses`'s: a dropped frame only skips a timestamp, so at 20 fps one drop
    already leaves 0.1 s between neighbouring frames; refusing such spans removed the gaze
    samples in them, and with them whole short segments the segmentation needs).
    """
    max_gap_s = V.check_float("poses_at", "max_gap_s", max_gap_s, min=0.0)
    from scipy.spatial.transform import Rotation

    t = np.asarray(times_s, np.float64).reshape(-1)
    ft = head.times_s
    has = head.quality > 0
    out = np.full((t.size, 4, 4), np.nan)
    ok = np.zeros(t.size, bool)
    if ft.size == 0:
        return out, ok
    j = np.clip(np.searchsorted(ft, t, side="right") - 1, 0, max(ft.size - 2, 0))
    j1 = np.minimum(j + 1, ft.size - 1)
    span = ft[j1] - ft[j]
    s = np.where(span > 0, np.clip((t - ft[j]) / np.where(span > 0, span, 1.0), 0, 1), 0.0)
    good = (has[j] & has[j1] & (span <= max_gap_s + 1e-9) & (t >= ft[0] - 1e-9)
            & (t <= ft[-1] + 1e-9))
    if not np.any(good):
        return out, ok
    g = np.nonzero(good)[0]
    ra = Rotation.from_matrix(head.camera_to_world[j[g], :3, :3])
    rb = Rotation.from_matrix(head.camera_to_world[j1[g], :3, :3])
    delta = (ra.inv() * rb).as_rotvec()
    rot = ra * Rotation.from_rotvec(delta * s[g, None])
    out[g] = np.eye(4)
    out[g, :3, :3] = rot.as_matrix()
    out[g, :3, 3] = ((1 - s[g])[:, None] * head.camera_to_world[j[g], :3, 3]
                     + s[g][:, None] * head.camera_to_world[j1[g], :3, 3])
    ok[g] = True
    return out, ok
