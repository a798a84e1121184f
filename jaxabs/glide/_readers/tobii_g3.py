"""Tobii Pro Glasses 3 recording folder (SD card).

Files (`design/eye-tracker-formats.md` section 4): `recording.g3` (JSON: `created` ISO-8601
UTC, `scenecamera.file`, `scenecamera.camera-calibration` with `focal-length`,
`principal-point`, `skew`, `radial-distortion [k1, k2, k3]`, `tangential-distortion [p1, p2]`,
`resolution`, and `gaze.file`), `gazedata.gz` (gzip JSON lines
`{"type": "gaze", "timestamp": s, "data": {"gaze2d": [x, y], ...}}`, seconds since the
recording's start; `"data": {}` where there is no gaze; `gaze2d` normalised to the scene
video, origin top-left, and may leave [0, 1]), and the scene video `scenevideo.mp4`, whose
frames have no timestamp file: their times are the container's presentation times. Without
`recording.g3` or a video, the G3 scene camera's fixed 1920x1080 is used to scale `gaze2d`.
"""

from __future__ import annotations

import datetime as dt
import gzip
import json
import zlib
from pathlib import Path

import numpy as np

from jaxabs.glide._readers import _common as C
from jaxabs.glide._recording import Recording

G3_SCENE_SIZE = (1920, 1080)


def calibration(path: Path, g3: dict):
    cal = "scenecamera.camera-calibration"
    f = C.json_value(path, g3, cal + ".focal-length", shape=(2,))
    c = C.json_value(path, g3, cal + ".principal-point", shape=(2,))
    skew = C.json_value(path, g3, cal + ".skew")
    rad = C.json_value(path, g3, cal + ".radial-distortion", shape=(3,))
    tan = C.json_value(path, g3, cal + ".tangential-distortion", shape=(2,))
    res = C.json_value(path, g3, cal + ".resolution", shape=(2,))
    k = np.array([[f[0], skew, c[0]], [0.0, f[1], c[1]], [0.0, 0.0, 1.0]])
    d = np.array([rad[0], rad[1], tan[0], tan[1], rad[2]])  # OpenCV order k1 k2 p1 p2 k3
    return C.intrinsics(path, k, d, "radial"), (int(res[0]), int(res[1]))


def gaze_lines(path: Path):
    """`(times [G], gaze2d [G, 2] with NaN where absent)` from the gzip JSON lines."""
    ts, xy, lines = [], [], []
    try:
        with gzip.open(path, "rt", encoding="utf-8") as fh:
            for line_no, line in enumerate(fh, 1):
                if not line.strip():
                    continue
                try:
                    obj = json.loads(line)
                except json.JSONDecodeError as e:
                    raise C.error(path, f"row {line_no}", f"not a JSON object ({e.msg}; "
                                                          f"truncated line?)") from None
                if not isinstance(obj, dict):
                    raise C.error(path, f"row {line_no}", "expected a JSON object")
                if obj.get("type") != "gaze":
                    if "type" not in obj:
                        raise C.error(path, f"row {line_no}, column 'type'", "missing")
                    raise C.error(path, f"row {line_no}, column 'type'",
                                  f"expected \"gaze\", got {obj['type']!r} (is this "
                                  f"{'imudata.gz' if obj['type'] == 'imu' else 'another file'}?)")
                t = obj.get("timestamp")
                if isinstance(t, bool) or not isinstance(t, (int, float)):
                    raise C.error(path, f"row {line_no}, column 'timestamp'",
                                  f"expected seconds, got {t!r}")
                data = obj.get("data")
                if not isinstance(data, dict):
                    raise C.error(path, f"row {line_no}, column 'data'",
                                  f"expected an object, got {data!r}")
                g2 = data.get("gaze2d")
                if g2 is None:
                    xy.append((np.nan, np.nan))
                elif (isinstance(g2, list) and len(g2) == 2 and all(
                        isinstance(v, (int, float)) and not isinstance(v, bool) for v in g2)):
                    xy.append((float(g2[0]), float(g2[1])))
                else:
                    raise C.error(path, f"row {line_no}, column 'data.gaze2d'",
                                  f"expected [x, y], got {g2!r}")
                ts.append(float(t))
                lines.append(line_no)
    except (OSError, EOFError, zlib.error) as e:
        raise C.error(path, f"row {len(lines) + 1}", f"the gzip stream is broken ({e}): "
                                                     f"truncated file?") from None
    return np.asarray(ts, np.float64), np.asarray(xy, np.float64).reshape(-1, 2), \
        np.asarray(lines, np.int64)


def read(folder: Path, fmt: str, min_confidence: float) -> Recording:
    g3_path = folder / "recording.g3"
    g3 = C.read_json(g3_path) if g3_path.is_file() else None
    gaze_name = video_name = None
    start_ns, intr, size = None, None, None
    if g3 is not None:
        if isinstance(g3.get("gaze"), dict) and "file" in g3["gaze"]:
            gaze_name = C.json_value(g3_path, g3, "gaze.file", kind=str)
        if isinstance(g3.get("scenecamera"), dict) and "file" in g3["scenecamera"]:
            video_name = C.json_value(g3_path, g3, "scenecamera.file", kind=str)
        created = C.json_value(g3_path, g3, "created", kind=str)
        try:
            when = dt.datetime.fromisoformat(created.replace("Z", "+00:00"))
        except ValueError:
            raise C.error(g3_path, "key 'created'", f"not an ISO-8601 time: {created!r}") from None
        if when.tzinfo is None:
            raise C.error(g3_path, "key 'created'", f"has no time zone: {created!r}")
        epoch = dt.datetime(1970, 1, 1, tzinfo=dt.UTC)
        delta = when - epoch
        start_ns = (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000
        if isinstance(g3.get("scenecamera"), dict) and "camera-calibration" in g3["scenecamera"]:
            intr, size = calibration(g3_path, g3)
    gaze_path = C.need(folder, gaze_name or "gazedata.gz", fmt)
    t, xy, lines = gaze_lines(gaze_path)
    C.check_clock(gaze_path, "timestamp", t, lines, strict=False)
    vid = folder / (video_name or "scenevideo.mp4")
    video = vid if vid.is_file() else None
    frames = np.zeros(0)
    if video is not None:
        frames = C.video_times(video)
        _, wh = C.video_size(video)
        if size is not None and tuple(wh) != tuple(size):
            raise C.error(video, "", f"is {wh[0]}x{wh[1]} but recording.g3's calibration is for "
                                     f"{size[0]}x{size[1]} (mixed-up files?)")
        size = wh
    size = size or G3_SCENE_SIZE
    px = xy * np.asarray(size, np.float64)[None]
    return C.build(fmt, folder, start_time_ns=start_ns, frame_times_s=frames, gaze_times_s=t,
                   gaze_px=px, gaze_valid=np.ones(t.size, bool), confidence=np.ones(t.size),
                   intrinsics=intr, fixations=None, frame_size=size, video=video,
                   min_confidence=min_confidence)
