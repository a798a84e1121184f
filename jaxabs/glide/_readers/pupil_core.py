"""Pupil Core: a recording's Pupil Player "Raw Data Exporter" folder (`exports/NNN/`).

Files (`design/eye-tracker-formats.md` section 3): `gaze_positions.csv` (`gaze_timestamp` in
Pupil Time: float seconds of an arbitrary, possibly negative epoch; `norm_pos_x/y` in [0, 1]
with the origin BOTTOM-left; `confidence`), the exported `world.mp4` with
`world_timestamps.csv` (header `# timestamps [seconds],pts`) or `world_timestamps.npy`,
`fixations.csv` (`start_timestamp` s, `duration` ms, `norm_pos_x/y`) (without an exported
video, the recording's `world.mp4` and `world_timestamps.npy` are used), and in the recording
folder two levels up `world.intrinsics` (msgpack: `{"(W, H)": {camera_matrix, dist_coefs,
resolution, cam_type}}`, fisheye coefficients stored 4x1) and `info.player.json`
(`start_time_synced_s` in Pupil Time and `start_time_system_s` in Unix seconds at the same
instant). Pixel = `(x W, (1 - y) H)`.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from jaxabs.glide._readers import _common as C
from jaxabs.glide._recording import Recording, TrackerFixations

_RES = re.compile(r"^\(?\s*(\d+)\s*,\s*(\d+)\s*\)?$")


def export_folder(folder: Path) -> Path:
    """The folder holding `gaze_positions.csv`: `folder` itself or its newest `exports/NNN`."""
    if (folder / "gaze_positions.csv").is_file():
        return folder
    found = sorted(p.parent for p in folder.glob("exports/*/gaze_positions.csv"))
    if not found:
        raise C.error(folder / "gaze_positions.csv", "", "missing: a core-export folder needs "
                      "it (here or in exports/NNN/)")
    return found[-1]


def _up(export: Path, name: str) -> Path | None:
    for d in (export, export.parent.parent):
        if (d / name).is_file():
            return d / name
    return None


def _resolution(path: Path, key, value) -> tuple[int, int] | None:
    for cand in (value, key):
        if isinstance(cand, (list, tuple)) and len(cand) == 2 and all(
                isinstance(v, int) and not isinstance(v, bool) for v in cand):
            return int(cand[0]), int(cand[1])
        if isinstance(cand, str) and (m := _RES.match(cand.strip())):
            return int(m.group(1)), int(m.group(2))
    return None


def world_intrinsics(path: Path, size_wh) -> tuple:
    """`(Intrinsics, (W, H))` of the entry matching the video size (or the only entry)."""
    import msgpack

    try:
        obj = msgpack.unpackb(path.read_bytes(), raw=False, strict_map_key=False)
    except (ValueError, msgpack.UnpackException) as e:
        raise C.error(path, "", f"not a msgpack intrinsics file ({e})") from None
    if not isinstance(obj, dict):
        raise C.error(path, "", "expected a msgpack map")
    entries = [(k, v) for k, v in obj.items() if isinstance(v, dict) and "camera_matrix" in v]
    if not entries:
        raise C.error(path, "key 'camera_matrix'", "missing in every entry")
    chosen = None
    for k, v in entries:
        res = _resolution(path, k, v.get("resolution"))
        if size_wh is None or res == tuple(size_wh):
            chosen = (k, v, res)
            break
    if chosen is None:
        raise C.error(path, "", f"no intrinsics for the video size {tuple(size_wh)}; entries "
                                f"{[k for k, _ in entries]}")
    k, v, res = chosen
    model = v.get("cam_type", "radial")
    if model not in ("radial", "fisheye"):
        raise C.error(path, f"key '{k}.cam_type'", f"expected radial or fisheye, got {model!r}")
    if "dist_coefs" not in v:
        raise C.error(path, f"key '{k}.dist_coefs'", "missing")
    try:
        kmat = np.asarray(v["camera_matrix"], np.float64)
        dist = np.asarray(v["dist_coefs"], np.float64)
    except (TypeError, ValueError):
        raise C.error(path, f"key '{k}'", "camera_matrix / dist_coefs are not numbers") from None
    if kmat.size != 9:
        raise C.error(path, f"key '{k}.camera_matrix'", f"expected 3x3, got shape {kmat.shape}")
    return C.intrinsics(path, kmat, dist, model), res


def read(folder: Path, fmt: str, min_confidence: float) -> Recording:
    ex = export_folder(folder)
    gp = ex / "gaze_positions.csv"
    g, rows = C.read_csv(gp, {"gaze_timestamp": "float", "confidence": "float",
                              "norm_pos_x": "float", "norm_pos_y": "float"})
    C.check_clock(gp, "gaze_timestamp", g["gaze_timestamp"], rows, strict=False)
    bad = np.nonzero((g["confidence"] < 0) | (g["confidence"] > 1))[0]
    if bad.size:
        raise C.error(gp, f"row {rows[bad[0]]}, column 'confidence'",
                      f"expected a value in [0, 1], got {g['confidence'][bad[0]]}")
    # the exported world video and its timestamps; without them, the recording's own
    # (`world.mp4` + `world_timestamps.npy` two levels up, the same Pupil Time clock)
    root = ex.parent.parent
    src = ex if ((ex / "world.mp4").is_file() or not (root / "world.mp4").is_file()) else root
    wcsv, wnpy = src / "world_timestamps.csv", src / "world_timestamps.npy"
    if wcsv.is_file():
        w, wrows = C.read_csv(wcsv, {"timestamps [seconds]": "float"}, header_prefix="#")
        frames, frame_file = w["timestamps [seconds]"], wcsv
        C.check_clock(wcsv, "timestamps [seconds]", frames, wrows, strict=True)
    elif wnpy.is_file():
        try:
            frames = np.load(wnpy, allow_pickle=False).astype(np.float64).reshape(-1)
        except ValueError as e:
            raise C.error(wnpy, "", f"not a numpy float array ({e})") from None
        frame_file = wnpy
        C.check_clock(wnpy, "timestamps", frames, None, strict=True)
    else:
        frames, frame_file = np.zeros(0), wcsv
    video = src / "world.mp4" if (src / "world.mp4").is_file() else None
    size = C.match_video(video, frame_file, frames.size)
    ipath = _up(ex, "world.intrinsics")
    intr = None
    if ipath is not None:
        intr, res = world_intrinsics(ipath, size)
        size = size or res
    if size is None:
        raise C.error(ex, "", "the scene size is unknown: core-export needs world.mp4 or "
                              "world.intrinsics to turn norm_pos into pixels")
    wd, ht = size
    info_path = _up(ex, "info.player.json")
    start_ns = None
    if info_path is not None:
        info = C.read_json(info_path)
        t0 = C.json_value(info_path, info, "start_time_synced_s")
        start_ns = round(C.json_value(info_path, info, "start_time_system_s") * 1e9)
    else:
        firsts = [a[0] for a in (frames, g["gaze_timestamp"]) if a.size]
        t0 = float(min(firsts)) if firsts else 0.0
    px = np.stack([g["norm_pos_x"] * wd, (1.0 - g["norm_pos_y"]) * ht], 1)
    fix = None
    fpath = ex / "fixations.csv"
    if fpath.is_file():
        f, frows = C.read_csv(fpath, {"start_timestamp": "float", "duration": "float",
                                      "norm_pos_x": "float", "norm_pos_y": "float"})
        C.check_clock(fpath, "start_timestamp", f["start_timestamp"], frows, strict=False)
        s = f["start_timestamp"] - t0
        fix = TrackerFixations(s, s + f["duration"] / 1000.0,
                               np.stack([f["norm_pos_x"] * wd, (1 - f["norm_pos_y"]) * ht], 1))
    return C.build(fmt, folder, start_time_ns=start_ns, frame_times_s=frames - t0,
                   gaze_times_s=g["gaze_timestamp"] - t0, gaze_px=px,
                   gaze_valid=np.ones(rows.size, bool), confidence=g["confidence"],
                   intrinsics=intr, fixations=fix, frame_size=size, video=video,
                   min_confidence=min_confidence)
