"""Pupil Cloud "Timeseries Data (+ Scene Video)" folders of Neon and Pupil Invisible.

Files (`design/eye-tracker-formats.md` section 1): `gaze.csv` (UTC ns, scene pixels top-left,
`worn` 1/0 or 1.0/0.0, `blink id`), `world_timestamps.csv` (UTC ns per scene frame),
`scene_camera.json` (`camera_matrix` and `distortion_coefficients`, or the docs' `dist_coefs`:
the 8-coefficient OpenCV rational model), `info.json` (`start_time` UTC ns), `fixations.csv`,
and the scene video `*.mp4`. Timestamps exceed 2**53, so they are parsed as int64.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxabs.glide._readers import _common as C
from jaxabs.glide._recording import Recording, TrackerFixations

TS = "timestamp [ns]"


def one_video(folder: Path, pattern: str = "*.mp4") -> Path | None:
    vids = sorted(folder.glob(pattern))
    if len(vids) > 1:
        raise C.error(folder, "", f"several scene videos {[v.name for v in vids]}; keep one")
    return vids[0] if vids else None


def scene_camera(path: Path):
    obj = C.read_json(path)
    key = "distortion_coefficients" if "distortion_coefficients" in obj else "dist_coefs"
    k = C.json_value(path, obj, "camera_matrix", shape=(3, 3))
    d = C.json_value(path, obj, key, shape=(-1,))
    return C.intrinsics(path, k, d, "radial")


def read(folder: Path, fmt: str, min_confidence: float) -> Recording:
    gaze_path = C.need(folder, "gaze.csv", fmt)
    g, rows = C.read_csv(gaze_path, {TS: "int", "gaze x [px]": "float?", "gaze y [px]": "float?"},
                         optional={"worn": "float?", "blink id": "text?"})
    C.check_clock(gaze_path, TS, g[TS], rows, strict=False)
    info = C.read_json(folder / "info.json") if (folder / "info.json").is_file() else None
    wt_path = folder / "world_timestamps.csv"
    if wt_path.is_file():
        w, wrows = C.read_csv(wt_path, {TS: "int"})
        C.check_clock(wt_path, TS, w[TS], wrows, strict=True)
        frames_ns = w[TS]
    else:
        frames_ns = np.zeros(0, np.int64)
    if info is not None:
        t0 = C.json_value(folder / "info.json", info, "start_time", kind=int)
    elif frames_ns.size:
        t0 = int(min(frames_ns[0], g[TS][0] if g[TS].size else frames_ns[0]))
    elif g[TS].size:
        t0 = int(g[TS][0])
    else:
        raise C.error(gaze_path, "row 2", "no gaze samples and no world_timestamps.csv")
    worn = g.get("worn", np.ones(rows.size))
    valid = (np.nan_to_num(worn, nan=0.0) > 0.5)
    if "blink id" in g:
        valid &= ~g["blink id"]
    intr = None
    if (folder / "scene_camera.json").is_file():
        intr = scene_camera(folder / "scene_camera.json")
    fix = None
    fpath = folder / "fixations.csv"
    if fpath.is_file():
        f, frows = C.read_csv(fpath, {"start timestamp [ns]": "int", "end timestamp [ns]": "int",
                                      "fixation x [px]": "float", "fixation y [px]": "float"})
        C.check_clock(fpath, "start timestamp [ns]", f["start timestamp [ns]"], frows,
                      strict=False)
        fix = TrackerFixations((f["start timestamp [ns]"] - t0) / 1e9,
                               (f["end timestamp [ns]"] - t0) / 1e9,
                               np.stack([f["fixation x [px]"], f["fixation y [px]"]], 1))
    video = one_video(folder)
    size = C.match_video(video, wt_path, frames_ns.size)
    return C.build(fmt, folder, start_time_ns=t0, frame_times_s=(frames_ns - t0) / 1e9,
                   gaze_times_s=(g[TS] - t0) / 1e9,
                   gaze_px=np.stack([g["gaze x [px]"], g["gaze y [px]"]], 1),
                   gaze_valid=valid, confidence=np.ones(rows.size), intrinsics=intr,
                   fixations=fix, frame_size=size, video=video, min_confidence=min_confidence)
