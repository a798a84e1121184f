"""What the readers share: CSV and binary parsing with errors naming file, row and column,
clock checks, the scene video's size and frame times.

Rows are 1-based lines of the file (the header is line 1); records of binary files are
0-based record indices.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np

from jaxabs.glide._recording import Intrinsics, Recording, RecordingError

_NUMPY_TYPES = {"int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
                "float32", "float64"}
_DTYPE_ENTRY = re.compile(r'\(\s*"([A-Za-z_][A-Za-z0-9_]*)"\s*,\s*"([a-z0-9]+)"\s*\)')


def error(path, where: str, what: str) -> RecordingError:
    return RecordingError(f"read_recording: {Path(path)}{', ' + where if where else ''}: {what}")


def need(folder: Path, name: str, fmt: str) -> Path:
    p = folder / name
    if not p.is_file():
        raise error(p, "", f"missing: a {fmt} recording needs this file (found "
                           f"{sorted(q.name for q in folder.iterdir())[:12]}).")
    return p


def read_json(path: Path) -> dict:
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        line = getattr(e, "lineno", None)
        raise error(path, f"row {line}" if line else "", f"not valid JSON ({e})") from None
    if not isinstance(obj, dict):
        raise error(path, "", f"expected a JSON object, got {type(obj).__name__}")
    return obj


def json_value(path: Path, obj: dict, key: str, *, shape=None, kind=float):
    """`obj[key]` (dots walk into nested objects) as an array of `shape`, or a scalar."""
    cur = obj
    for part in key.split("."):
        if not isinstance(cur, dict) or part not in cur:
            raise error(path, f"key '{key}'", "missing")
        cur = cur[part]
    if shape is None:
        if kind is str:
            if not isinstance(cur, str):
                raise error(path, f"key '{key}'", f"expected a string, got {cur!r}")
            return cur
        if isinstance(cur, bool) or not isinstance(cur, (int, float)):
            raise error(path, f"key '{key}'", f"expected a number, got {cur!r}")
        return kind(cur)
    try:
        a = np.asarray(cur, np.float64)
    except (TypeError, ValueError):
        raise error(path, f"key '{key}'", f"expected numbers of shape {shape}") from None
    n = int(np.prod(shape))
    if (a.size != n if n > 0 else a.size == 0) or not np.all(np.isfinite(a)):
        raise error(path, f"key '{key}'", f"expected finite numbers of shape {shape}, got "
                                          f"shape {a.shape}")
    return a.reshape(shape)


def read_csv(path: Path, columns: dict, *, optional: dict | None = None,
             header_prefix: str = "") -> tuple[dict, np.ndarray]:
    """Reads a CSV by column names.

    Args:
      columns: `{name: kind}` required; kinds "int" (int64), "float", "float?" (empty -> NaN),
        "text?" (returns a bool array: the cell is non-empty).
      optional: `{name: kind}` read when present.
      header_prefix: stripped from the first header cell (Pupil's `# timestamps [seconds]`).

    Returns:
      `({name: array}, line numbers [N])`.
    """
    optional = optional or {}
    with open(path, newline="", encoding="utf-8") as fh:
        try:
            rows = list(csv.reader(fh))
        except (UnicodeDecodeError, csv.Error) as e:
            raise error(path, "", f"not a readable CSV ({e})") from None
    if not rows:
        raise error(path, "row 1", "empty file, expected a header")
    header = [c.strip() for c in rows[0]]
    if header and header_prefix and header[0].startswith(header_prefix):
        header[0] = header[0][len(header_prefix):].strip()
    missing = [c for c in columns if c not in header]
    if missing:
        raise error(path, f"row 1, column '{missing[0]}'",
                    f"missing from the header; found columns {header}")
    want = {**columns, **{k: v for k, v in optional.items() if k in header}}
    idx = {c: header.index(c) for c in want}
    body = [(i + 2, r) for i, r in enumerate(rows[1:]) if r and any(x.strip() for x in r)]
    out = {}
    for c, kind in want.items():
        j = idx[c]
        vals = []
        for line, r in body:
            if len(r) != len(header):
                raise error(path, f"row {line}",
                            f"has {len(r)} fields, the header has {len(header)} (truncated "
                            f"or mixed-up rows)")
            s = r[j].strip()
            if kind == "text?":
                vals.append(bool(s))
                continue
            if s == "" and kind == "float?":
                vals.append(np.nan)
                continue
            try:
                v = int(s) if kind == "int" else float(s)
            except ValueError:
                raise error(path, f"row {line}, column '{c}'",
                            f"expected {'an integer' if kind == 'int' else 'a number'}, got "
                            f"{s!r}") from None
            if kind != "int" and not np.isfinite(v):
                raise error(path, f"row {line}, column '{c}'", f"expected a finite number, "
                                                               f"got {s!r}")
            vals.append(v)
        dtype = {"int": np.int64, "text?": bool}.get(kind, np.float64)
        out[c] = np.asarray(vals, dtype)
    return out, np.asarray([line for line, _ in body], np.int64)


def check_clock(path, column: str, t: np.ndarray, rows, *, strict: bool) -> None:
    """Raises at the first row whose time is before (strict: not after) the previous one."""
    if t.size < 2:
        return
    d = np.diff(t)
    bad = np.nonzero(d <= 0 if strict else d < 0)[0]
    if bad.size:
        i = int(bad[0]) + 1
        where = f"row {int(rows[i])}" if rows is not None else f"record {i}"
        raise error(path, f"{where}, column '{column}'",
                    f"the clock runs backwards ({t[i]!r} after {t[i - 1]!r}); timestamps must "
                    f"{'increase' if strict else 'not decrease'}")


def read_dtype(path: Path) -> np.dtype:
    """A Neon `.dtype` file: a list of `("name", "numpy type")` pairs, parsed (never evaluated)."""
    text = path.read_text(encoding="utf-8")
    fields = _DTYPE_ENTRY.findall(text)
    body = re.sub(r"\s+", "", text)
    if not fields or body.count("(") != len(fields):
        raise error(path, "", "expected a list of (\"name\", \"numpy type\") pairs")
    for line, (_, t) in enumerate(fields, 1):
        if t not in _NUMPY_TYPES:
            raise error(path, f"field {line}", f"unknown type {t!r}")
    return np.dtype([(n, "<" + np.dtype(t).str[1:]) for n, t in fields])


def read_records(path: Path, dtype: np.dtype) -> np.ndarray:
    """A packed little-endian binary file of `dtype` records (size checked)."""
    size = path.stat().st_size
    if size % dtype.itemsize:
        raise error(path, f"record {size // dtype.itemsize}",
                    f"file size {size} B is not a multiple of the {dtype.itemsize}-byte record "
                    f"({', '.join(dtype.names or ())}): truncated or the wrong file")
    return np.fromfile(path, dtype)


def video_size(video: Path):
    """`(frame count, (width, height))` from the container header."""
    import cv2

    cap = cv2.VideoCapture(str(video))
    try:
        if not cap.isOpened():
            raise error(video, "", "cannot be opened as a video")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        wh = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    finally:
        cap.release()
    return n, wh


def video_times(video: Path) -> np.ndarray:
    """`[F]` presentation times (s) of every frame, grabbed without decoding to arrays."""
    import cv2

    cap = cv2.VideoCapture(str(video))
    out = []
    try:
        if not cap.isOpened():
            raise error(video, "", "cannot be opened as a video")
        while cap.grab():
            out.append(cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0)
    finally:
        cap.release()
    return np.asarray(out, np.float64)


def match_video(video: Path | None, frame_file: Path, num_frames: int):
    """The video's `(width, height)`, after checking it holds one frame per timestamp."""
    if video is None:
        return None
    n, wh = video_size(video)
    if n != num_frames:
        raise error(video, "", f"has {n} frames but {frame_file.name} lists {num_frames} "
                               f"timestamps (mixed-up files?)")
    return wh


def intrinsics(path, k, d, model="radial") -> Intrinsics:
    k = np.asarray(k, np.float64).reshape(3, 3)
    d = np.asarray(d, np.float64).reshape(-1)
    if not (np.all(np.isfinite(k)) and np.all(np.isfinite(d))) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise error(path, "", f"invalid camera matrix {k.tolist()}")
    if d.size not in ((4,) if model == "fisheye" else (4, 5, 8, 12, 14)):
        raise error(path, "", f"{d.size} distortion coefficients for a {model} camera")
    return Intrinsics(k, d, model)


def build(fmt: str, folder: Path, *, start_time_ns, frame_times_s, gaze_times_s, gaze_px,
          gaze_valid, confidence, intrinsics, fixations, frame_size, video,
          min_confidence: float) -> Recording:
    px = np.asarray(gaze_px, np.float64).reshape(-1, 2)
    conf = np.asarray(confidence, np.float64)
    valid = (np.asarray(gaze_valid, bool) & np.all(np.isfinite(px), axis=1)
             & (conf >= min_confidence))
    return Recording(fmt, str(folder), None if start_time_ns is None else int(start_time_ns),
                     np.asarray(frame_times_s, np.float64), np.asarray(gaze_times_s, np.float64),
                     px, valid, conf, intrinsics, fixations,
                     None if frame_size is None else (int(frame_size[0]), int(frame_size[1])),
                     None if video is None else str(video))
