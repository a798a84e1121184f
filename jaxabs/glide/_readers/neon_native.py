"""The Neon native recording folder (what the Companion phone writes).

Files (`design/eye-tracker-formats.md` section 2, from `pl-neon-recording`): `<stream> psN.time`
(little-endian int64 UTC ns) and `<stream> psN.raw` (packed records described by
`<stream>.dtype`), parts N = 1, 2, ... in order; the post-hoc `gaze_200hz.raw/.time` and
`worn_200hz.raw` are preferred when present; `worn` has no own clock (it shares gaze's) and
is 255 (or 1) when worn; `fixations psN.raw` has `event_type` 1 for fixations, 0 for
saccades; `blinks psN.raw` gives blink intervals; the scene video is
`Neon Scene Camera v1 psN.mp4` with its `.time`; `calibration.bin` holds the scene camera's
matrix and 8 rational distortion coefficients; `info.json` the `start_time` (UTC ns).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from jaxabs.glide._readers import _common as C
from jaxabs.glide._recording import Recording, TrackerFixations

SCENE = "Neon Scene Camera v1"
_NS = np.dtype("<i8")
# calibration.bin layouts: Neon (pl-neon-recording calib.py) and Pupil Invisible (glassesTools)
_NEON_CALIB = np.dtype([("version", "u1"), ("serial", "S6"),
                        ("scene_k", "<f8", (3, 3)), ("scene_d", "<f8", (8,)),
                        ("scene_x", "<f8", (4, 4)),
                        ("right_k", "<f8", (3, 3)), ("right_d", "<f8", (8,)),
                        ("right_x", "<f8", (4, 4)),
                        ("left_k", "<f8", (3, 3)), ("left_d", "<f8", (8,)),
                        ("left_x", "<f8", (4, 4)), ("crc", "<u4")])
_PI_CALIB = np.dtype([("serial", "S5"), ("scene_k", "<f8", (3, 3)), ("scene_d", "<f8", (8,)),
                      ("scene_x", "<f8", (3, 3))])


def parts(folder: Path, stream: str, ext: str) -> list[Path]:
    pat = re.compile(re.escape(stream) + r" ps(\d+)\." + re.escape(ext) + "$")
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := pat.match(p.name))]
    return [p for _, p in sorted(found)]


def times(paths) -> tuple[np.ndarray, list[Path]]:
    out = [C.read_records(p, _NS) for p in paths]
    t = np.concatenate(out) if out else np.zeros(0, np.int64)
    return t.astype(np.int64), paths


def check_pair(raw: Path, time: Path, n_raw: int, n_time: int) -> None:
    if n_raw != n_time:
        raise C.error(raw, f"record {min(n_raw, n_time)}",
                      f"{n_raw} records but {time.name} has {n_time} timestamps (truncated or "
                      f"mixed-up files)")


def check_clock_parts(paths, t: np.ndarray, strict: bool) -> None:
    """Clock check, the error naming the part file and the record in it."""
    off = 0
    for p in paths:
        n = p.stat().st_size // 8
        C.check_clock(p, "timestamp", t[off:off + n], None, strict=strict)
        off += n
    C.check_clock(paths[-1] if paths else "", "timestamp", t, None, strict=strict)


def calibration(path: Path):
    raw = path.read_bytes()
    if len(raw) == _NEON_CALIB.itemsize:
        rec = np.frombuffer(raw, _NEON_CALIB)[0]
    elif len(raw) == _PI_CALIB.itemsize:
        rec = np.frombuffer(raw, _PI_CALIB)[0]
    else:
        raise C.error(path, "", f"{len(raw)} B: expected the Neon layout ({_NEON_CALIB.itemsize} "
                                f"B) or the Pupil Invisible one ({_PI_CALIB.itemsize} B)")
    return C.intrinsics(path, rec["scene_k"], rec["scene_d"], "radial")


def read(folder: Path, fmt: str, min_confidence: float) -> Recording:
    dtype = C.read_dtype(C.need(folder, "gaze.dtype", fmt))
    for name in ("x", "y"):
        if name not in (dtype.names or ()):
            raise C.error(folder / "gaze.dtype", f"column '{name}'", "missing")
    if (folder / "gaze_200hz.raw").is_file():
        raws = [folder / "gaze_200hz.raw"]
        tpaths = [C.need(folder, "gaze_200hz.time", fmt)]
        worn_paths = [folder / "worn_200hz.raw"] if (folder / "worn_200hz.raw").is_file() else []
    else:
        raws = parts(folder, "gaze", "raw")
        if not raws:
            raise C.error(folder / "gaze ps1.raw", "", "missing: a neon-native recording needs it")
        tpaths = [p.with_suffix(".time") for p in raws]
        worn_paths = [p for p in (folder / p.name.replace("gaze", "worn") for p in raws)
                      if p.is_file()]
    gaze, t_ns = [], []
    for raw, tp in zip(raws, tpaths, strict=True):
        if not tp.is_file():
            raise C.error(tp, "", f"missing: the clock of {raw.name}")
        g = C.read_records(raw, dtype)
        t = C.read_records(tp, _NS)
        check_pair(raw, tp, g.size, t.size)
        gaze.append(g)
        t_ns.append(t)
    g = np.concatenate(gaze)
    t_ns = np.concatenate(t_ns).astype(np.int64)
    check_clock_parts(tpaths, t_ns, strict=False)
    valid = np.ones(g.size, bool)
    if worn_paths:
        wdt = (C.read_dtype(folder / "worn.dtype") if (folder / "worn.dtype").is_file()
               else np.dtype([("worn", "u1")]))
        worn = np.concatenate([C.read_records(p, wdt) for p in worn_paths])
        check_pair(worn_paths[0], tpaths[0], worn.size, g.size)
        valid &= worn[wdt.names[0]] > 0
    info_path = folder / "info.json"
    t0 = (C.json_value(info_path, C.read_json(info_path), "start_time", kind=int)
          if info_path.is_file() else int(t_ns[0]) if t_ns.size else 0)
    blinks = parts(folder, "blinks", "raw")
    if blinks and (folder / "blinks.dtype").is_file():
        bdt = C.read_dtype(folder / "blinks.dtype")
        b = np.concatenate([C.read_records(p, bdt) for p in blinks])
        for s, e in zip(b["start_timestamp_ns"], b["end_timestamp_ns"], strict=True):
            valid &= ~((t_ns >= s) & (t_ns < e))  # [start, end), as Cloud's blink ids
    fix = None
    fparts = parts(folder, "fixations", "raw")
    if fparts and (folder / "fixations.dtype").is_file():
        fdt = C.read_dtype(folder / "fixations.dtype")
        f = np.concatenate([C.read_records(p, fdt) for p in fparts])
        f = f[f["event_type"] == 1]
        fix = TrackerFixations((f["start_timestamp_ns"].astype(np.int64) - t0) / 1e9,
                               (f["end_timestamp_ns"].astype(np.int64) - t0) / 1e9,
                               np.stack([f["mean_gaze_x"], f["mean_gaze_y"]], 1)
                               .astype(np.float64))
    ftimes = parts(folder, SCENE, "time")
    f_ns, _ = times(ftimes)
    if ftimes:
        check_clock_parts(ftimes, f_ns, strict=True)
    videos = [p.with_suffix(".mp4") for p in ftimes if p.with_suffix(".mp4").is_file()]
    video = videos[0] if len(ftimes) == 1 and videos else None
    size = C.match_video(video, ftimes[0], f_ns.size) if video is not None else None
    calib = folder / "calibration.bin"
    intr = calibration(calib) if calib.is_file() else None
    return C.build(fmt, folder, start_time_ns=t0,
                   frame_times_s=(f_ns - t0) / 1e9, gaze_times_s=(t_ns - t0) / 1e9,
                   gaze_px=np.stack([g["x"], g["y"]], 1).astype(np.float64), gaze_valid=valid,
                   confidence=np.ones(g.size), intrinsics=intr, fixations=fix, frame_size=size,
                   video=video, min_confidence=min_confidence)
