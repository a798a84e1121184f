"""Writes a `Recording` as the files a tracker exports (for synthetic test recordings).

The inverse of the readers, file for file, in the layouts of `design/eye-tracker-formats.md`:
"neon-cloud", "invisible-cloud", "neon-native", "core-export" (the Player export in
`exports/000/` with `world.intrinsics` and `info.player.json` in the recording folder) and
"tobii-g3". The scene video is written with OpenCV (`mp4v`, constant rate). Tobii G3 has no
frame-time file: its frame times are the video's presentation times, so where they are not
evenly spaced (dropped frames) the MP4's sample-duration table is rewritten to carry them
(`_retime_mp4`); they must start at 0.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np

from jaxabs.glide._recording import FORMATS, Recording

__all__ = ["write_recording"]

_SEC, _REC = "6f3a2c1e-0000-4000-8000-000000000001", "9b1d7e55-0000-4000-8000-000000000002"


def _video(path: Path, frames, size_wh, fps: float) -> int:
    import cv2

    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps),
                        (int(size_wh[0]), int(size_wh[1])))
    if not w.isOpened():
        raise ValueError(f"write_recording: OpenCV cannot write {path}.")
    n = 0
    for img in frames:
        img = np.asarray(img, np.uint8)
        if img.shape[:2] != (size_wh[1], size_wh[0]):
            raise ValueError(f"write_recording: frame {n} is {img.shape[:2]}, expected "
                             f"(H, W) = {(size_wh[1], size_wh[0])}.")
        w.write(img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
        n += 1
    w.release()
    return n


_CONTAINERS = (b"moov", b"trak", b"mdia", b"minf", b"stbl", b"edts")


def _boxes(buf: bytes, start: int, end: int):
    """`(type, offset, size, header size)` of the ISO-BMFF boxes in `buf[start:end]`."""
    import struct

    off = start
    while off + 8 <= end:
        size, typ = struct.unpack(">I4s", buf[off:off + 8])
        hdr = 8
        if size == 1:
            size, hdr = struct.unpack(">Q", buf[off + 8:off + 16])[0], 16
        elif size == 0:
            size = end - off
        yield typ, off, size, hdr
        off += size


def _retime_mp4(path: Path, times_s) -> None:
    """Gives the (single-track, OpenCV-written) MP4 at `path` the frame presentation times
    `times_s` (from 0): its sample-duration table (`stts`) gets one duration per frame and
    the media, track, movie and edit durations follow. OpenCV writes constant-rate videos
    only; a camera that drops frames leaves gaps in the presentation times instead, which is
    all Tobii G3 exports have of frame timing. The `moov` box must follow `mdat` (as OpenCV's
    FFmpeg writer puts it), so sample offsets do not move."""
    import struct

    buf = bytearray(path.read_bytes())
    top = {t: (o, n) for t, o, n, _ in _boxes(buf, 0, len(buf))}
    if b"moov" not in top or b"mdat" not in top or top[b"moov"][0] < top[b"mdat"][0]:
        raise ValueError(f"write_recording: cannot retime {path}: expected an MP4 with its "
                         f"moov box after mdat.")
    found: dict = {}

    def walk(start, end, parents):
        for typ, off, size, hdr in _boxes(buf, start, end):
            if typ in _CONTAINERS:
                walk(off + hdr, off + size, parents + [off])
            elif typ in (b"mvhd", b"tkhd", b"mdhd", b"elst", b"stts"):
                found.setdefault(typ, (off, hdr, parents))

    walk(0, len(buf), [])
    if set(found) != {b"mvhd", b"tkhd", b"mdhd", b"elst", b"stts"}:
        raise ValueError(f"write_recording: cannot retime {path}: missing boxes "
                         f"{sorted({b'mvhd', b'tkhd', b'mdhd', b'elst', b'stts'} - set(found))}.")

    def field(typ, v0, v1):  # offset and width of a duration / timescale field (version 0/1)
        off, hdr, _ = found[typ]
        return (off + hdr + v1[0], v1[1]) if buf[off + hdr] == 1 else (off + hdr + v0[0], v0[1])

    def get(at):
        return int.from_bytes(buf[at[0]:at[0] + at[1]], "big")

    def put(at, v):
        buf[at[0]:at[0] + at[1]] = int(v).to_bytes(at[1], "big")

    media_scale = get(field(b"mdhd", (12, 4), (20, 4)))
    movie_scale = get(field(b"mvhd", (12, 4), (20, 4)))
    ticks = np.round(np.asarray(times_s, np.float64) * media_scale).astype(np.int64)
    d = np.diff(ticks)
    d = np.append(d, int(np.median(d)) if d.size else media_scale // 30)
    if np.any(d <= 0):
        raise ValueError(f"write_recording: frame times must increase by at least "
                         f"1/{media_scale} s to be written into {path}.")
    runs = []
    for v in d.tolist():
        if runs and runs[-1][1] == v:
            runs[-1][0] += 1
        else:
            runs.append([1, v])
    off, hdr, parents = found[b"stts"]
    old_size = get((off, 4))
    new = struct.pack(">I4sII", 16 + 8 * len(runs), b"stts", 0, len(runs)) + b"".join(
        struct.pack(">II", c, v) for c, v in runs)
    total = int(d.sum())
    movie = int(round(total * movie_scale / media_scale))
    put(field(b"mdhd", (16, 4), (24, 8)), total)
    put(field(b"mvhd", (16, 4), (24, 8)), movie)
    put(field(b"tkhd", (20, 4), (28, 8)), movie)
    e_off, e_hdr, _ = found[b"elst"]
    if get((e_off + e_hdr + 4, 4)) == 1:  # one edit: the whole media
        put((e_off + e_hdr + 8, 8 if buf[e_off + e_hdr] == 1 else 4), movie)
    grow = len(new) - old_size
    for p in parents:  # the containers holding stts grow with it (32-bit sizes here)
        put((p, 4), get((p, 4)) + grow)
    buf[off:off + old_size] = new
    path.write_bytes(bytes(buf))


def _fps(rec: Recording) -> float:
    d = np.diff(rec.frame_times_s)
    return float(1.0 / np.median(d)) if d.size else 30.0


def _csv(path: Path, header: list[str], columns: list) -> None:
    n = len(columns[0]) if columns else 0
    lines = [",".join(header)]
    for i in range(n):
        lines.append(",".join(c[i] if isinstance(c[i], str) else repr(c[i]) for c in columns))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _fmt(v: float, nd: int = 3) -> str:
    return "" if not np.isfinite(v) else f"{v:.{nd}f}"


def _pupil_cloud(folder: Path, rec: Recording, frames, worn_float: bool):
    t0 = int(rec.start_time_ns)
    g_ns = t0 + np.round(rec.gaze_times_s * 1e9).astype(np.int64)
    f_ns = t0 + np.round(rec.frame_times_s * 1e9).astype(np.int64)
    n = g_ns.size
    worn = ["1.0" if v else "0.0" for v in rec.gaze_valid] if worn_float else \
        ["1" if v else "0" for v in rec.gaze_valid]
    fix_id = [""] * n
    if rec.fixations is not None:
        for k, (s, e) in enumerate(zip(rec.fixations.start_s, rec.fixations.end_s,
                                       strict=True), 1):
            for i in np.nonzero((rec.gaze_times_s >= s) & (rec.gaze_times_s <= e))[0]:
                fix_id[i] = str(k)
    _csv(folder / "gaze.csv",
         ["section id", "recording id", "timestamp [ns]", "gaze x [px]", "gaze y [px]", "worn",
          "fixation id", "blink id", "azimuth [deg]", "elevation [deg]"],
         [[_SEC] * n, [_REC] * n, [str(v) for v in g_ns],
          [_fmt(v) for v in rec.gaze_px[:, 0]], [_fmt(v) for v in rec.gaze_px[:, 1]], worn,
          fix_id, [""] * n, [""] * n, [""] * n])
    m = f_ns.size
    _csv(folder / "world_timestamps.csv", ["section id", "recording id", "timestamp [ns]"],
         [[_SEC] * m, [_REC] * m, [str(v) for v in f_ns]])
    intr = rec.intrinsics
    d = np.zeros(8)
    d[:min(8, intr.dist_coeffs.size)] = intr.dist_coeffs[:8]
    (folder / "scene_camera.json").write_text(json.dumps(
        {"camera_matrix": intr.camera_matrix.tolist(), "distortion_coefficients": [d.tolist()],
         "serial_number": "000000"}, indent=4))
    info = {"start_time": t0, "duration": int(max(g_ns[-1], f_ns[-1]) - t0),
            "recording_id": _REC, "data_format_version": "2.3", "gaze_frequency": 200}
    info["module_serial_number" if worn_float else "glasses_serial_number"] = "000000"
    (folder / "info.json").write_text(json.dumps(info))
    if rec.fixations is not None:
        fx = rec.fixations
        s_ns = t0 + np.round(fx.start_s * 1e9).astype(np.int64)
        e_ns = t0 + np.round(fx.end_s * 1e9).astype(np.int64)
        k = s_ns.size
        _csv(folder / "fixations.csv",
             ["section id", "recording id", "fixation id", "start timestamp [ns]",
              "end timestamp [ns]", "duration [ms]", "fixation x [px]", "fixation y [px]",
              "azimuth [deg]", "elevation [deg]"],
             [[_SEC] * k, [_REC] * k, [str(i + 1) for i in range(k)], [str(v) for v in s_ns],
              [str(v) for v in e_ns], [str(int((e - s) // 1_000_000)) for s, e in
                                       zip(s_ns, e_ns, strict=True)],
              [_fmt(v) for v in fx.px[:, 0]], [_fmt(v) for v in fx.px[:, 1]], [""] * k,
              [""] * k])
    if frames is not None:
        _video(folder / f"{_SEC[:8]}_{f_ns[0]}-{f_ns[-1]}.mp4", frames, rec.frame_size,
               _fps(rec))


def _neon_native(folder: Path, rec: Recording, frames):
    t0 = int(rec.start_time_ns)
    g_ns = t0 + np.round(rec.gaze_times_s * 1e9).astype("<i8")
    f_ns = t0 + np.round(rec.frame_times_s * 1e9).astype("<i8")
    (folder / "gaze.dtype").write_text('[\n("x", "float32"),\n("y", "float32"),\n]\n')
    (folder / "worn.dtype").write_text('[\n("worn", "uint8"),\n]\n')
    rec.gaze_px.astype("<f4").tofile(folder / "gaze ps1.raw")
    g_ns.tofile(folder / "gaze ps1.time")
    np.where(rec.gaze_valid, 255, 0).astype("u1").tofile(folder / "worn ps1.raw")
    f_ns.tofile(folder / "Neon Scene Camera v1 ps1.time")
    (folder / "info.json").write_text(json.dumps({
        "start_time": t0, "duration": int(max(g_ns[-1], f_ns[-1]) - t0),
        "recording_id": _REC, "data_format_version": "2.5", "gaze_frequency": 200,
        "module_serial_number": "000000"}))
    from jaxabs.glide._readers.neon_native import _NEON_CALIB

    cal = np.zeros((), _NEON_CALIB)
    cal["version"] = 1
    cal["serial"] = b"000000"
    cal["scene_k"] = rec.intrinsics.camera_matrix
    d = np.zeros(8)
    d[:min(8, rec.intrinsics.dist_coeffs.size)] = rec.intrinsics.dist_coeffs[:8]
    cal["scene_d"] = d
    cal["scene_x"] = np.eye(4)
    (folder / "calibration.bin").write_bytes(cal.tobytes())
    if frames is not None:
        _video(folder / "Neon Scene Camera v1 ps1.mp4", frames, rec.frame_size, _fps(rec))


def _core(folder: Path, rec: Recording, frames, pupil_epoch: float):
    import msgpack

    ex = folder / "exports" / "000"
    ex.mkdir(parents=True, exist_ok=True)
    w, h = rec.frame_size
    t = rec.gaze_times_s + pupil_epoch
    nx = rec.gaze_px[:, 0] / w
    ny = 1.0 - rec.gaze_px[:, 1] / h
    conf = np.where(rec.gaze_valid, rec.confidence, np.minimum(rec.confidence, 0.0))
    n = t.size
    wi = np.clip(np.searchsorted(rec.frame_times_s, rec.gaze_times_s), 0,
                 max(rec.num_frames - 1, 0))
    empty = [""] * n
    _csv(ex / "gaze_positions.csv",
         ["gaze_timestamp", "world_index", "confidence", "norm_pos_x", "norm_pos_y",
          "base_data", "gaze_point_3d_x", "gaze_point_3d_y", "gaze_point_3d_z"],
         [[f"{v:.6f}" for v in t], [str(int(v)) for v in wi], [f"{v:.4f}" for v in conf],
          [_fmt(v, 6) if np.isfinite(v) else "0.5" for v in nx],
          [_fmt(v, 6) if np.isfinite(v) else "0.5" for v in ny], empty, empty, empty, empty])
    ft = rec.frame_times_s + pupil_epoch
    (ex / "world_timestamps.csv").write_text(
        "# timestamps [seconds],pts\n" + "".join(f"{v:.6f},{i}\n" for i, v in enumerate(ft)))
    intr = rec.intrinsics
    (folder / "world.intrinsics").write_bytes(msgpack.packb({
        "version": 1, f"({w}, {h})": {
            "camera_matrix": intr.camera_matrix.tolist(),
            "dist_coefs": [intr.dist_coeffs.tolist()], "resolution": [w, h],
            "cam_type": intr.model}}))
    (folder / "info.player.json").write_text(json.dumps({
        "start_time_synced_s": pupil_epoch,
        "start_time_system_s": rec.start_time_ns / 1e9, "recording_name": "synthetic",
        "min_player_version": "2.0", "meta_version": "2.3"}))
    if rec.fixations is not None:
        fx = rec.fixations
        k = fx.start_s.size
        _csv(ex / "fixations.csv",
             ["id", "start_timestamp", "duration", "start_frame_index", "end_frame_index",
              "norm_pos_x", "norm_pos_y", "dispersion", "confidence", "method"],
             [[str(i) for i in range(k)], [f"{v + pupil_epoch:.6f}" for v in fx.start_s],
              [f"{(e - s) * 1000:.3f}" for s, e in zip(fx.start_s, fx.end_s, strict=True)],
              ["0"] * k, ["0"] * k, [f"{v / w:.6f}" for v in fx.px[:, 0]],
              [f"{1 - v / h:.6f}" for v in fx.px[:, 1]], ["1.0"] * k, ["1.0"] * k,
              ["2d gaze"] * k])
    if frames is not None:
        _video(ex / "world.mp4", frames, rec.frame_size, _fps(rec))


def _tobii(folder: Path, rec: Recording, frames):
    import datetime as dt

    w, h = rec.frame_size
    intr = rec.intrinsics
    d = np.zeros(5)
    d[:min(5, intr.dist_coeffs.size)] = intr.dist_coeffs[:5]
    k = intr.camera_matrix
    created = dt.datetime.fromtimestamp(rec.start_time_ns // 1_000_000_000, dt.UTC)
    g3 = {"uuid": _REC, "name": "synthetic", "meta-folder": "meta", "version": 2,
          "duration": float(max(rec.gaze_times_s[-1], rec.frame_times_s[-1])),
          "created": created.strftime("%Y-%m-%dT%H:%M:%S.%f") + "Z", "timezone": "UTC",
          "scenecamera": {"file": "scenevideo.mp4", "snapshots": [], "camera-calibration": {
              "position": [0.0, 0.0, 0.0], "focal-length": [k[0, 0], k[1, 1]],
              "rotation": [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]],
              "skew": k[0, 1], "principal-point": [k[0, 2], k[1, 2]],
              "radial-distortion": [d[0], d[1], d[4]], "tangential-distortion": [d[2], d[3]],
              "resolution": [w, h]}, "gaze-overlay": False},
          "eyecameras": None,
          "gaze": {"file": "gazedata.gz", "samples": int(rec.gaze_times_s.size),
                   "valid-samples": int(rec.gaze_valid.sum())},
          "events": {"file": "eventdata.gz"}, "imu": {"file": "imudata.gz"}}
    (folder / "recording.g3").write_text(json.dumps(g3))
    lines = []
    for t, (x, y), ok in zip(rec.gaze_times_s, rec.gaze_px, rec.gaze_valid, strict=True):
        data = {"gaze2d": [round(x / w, 5), round(y / h, 5)]} if ok else {}
        lines.append(json.dumps({"type": "gaze", "timestamp": round(float(t), 6), "data": data},
                                separators=(",", ":")))
    with gzip.open(folder / "gazedata.gz", "wt", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
    if frames is not None:
        _video(folder / "scenevideo.mp4", frames, rec.frame_size, _fps(rec))
        d = np.diff(rec.frame_times_s)
        if d.size and np.ptp(d) > 1e-6:  # dropped frames: gaps in the presentation times
            _retime_mp4(folder / "scenevideo.mp4", rec.frame_times_s)


def write_recording(folder, recording: Recording, format: str, *,  # noqa: A002
                    frames=None, pupil_epoch: float = -3500.25) -> Path:
    """Writes `recording` into `folder` in a tracker's export layout.

    Args:
      folder: target folder (created; must be empty or absent).
      recording: the values to write (`start_time_ns`, `intrinsics` and `frame_size` set).
      format: one of `FORMATS`.
      frames: an iterable of `[H, W, 3]` BGR images, one per `frame_times_s` (None: no video).
      pupil_epoch: Pupil Time of the recording's start (core-export; Pupil Time may be
        negative).

    Returns:
      the folder.
    """
    if format not in FORMATS:
        raise ValueError(f"write_recording: `format` must be one of {FORMATS}, got {format!r}.")
    if not isinstance(recording, Recording):
        raise TypeError(f"write_recording: `recording` must be a glide.Recording, got "
                        f"{type(recording).__name__}.")
    if recording.start_time_ns is None or recording.intrinsics is None or \
            recording.frame_size is None:
        raise ValueError("write_recording: `recording` needs start_time_ns, intrinsics and "
                         "frame_size.")
    out = Path(folder)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"write_recording: `folder` {str(out)!r} is not empty.")
    out.mkdir(parents=True, exist_ok=True)
    if format == "tobii-g3":
        if recording.frame_times_s.size and abs(recording.frame_times_s[0]) > 1e-9:
            raise ValueError("write_recording: tobii-g3 frame times are the video's "
                             "presentation times; `frame_times_s` must start at 0.")
        _tobii(out, recording, frames)
    elif format == "core-export":
        _core(out, recording, frames, float(pupil_epoch))
    elif format == "neon-native":
        _neon_native(out, recording, frames)
    else:
        _pupil_cloud(out, recording, frames, worn_float=format == "neon-cloud")
    return out
