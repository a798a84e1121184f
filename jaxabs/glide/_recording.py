"""A wearable eye tracker's recording as one value: `Recording`, and `read_recording`.

Letters: F scene-video frames, G gaze samples, K tracker fixations, D distortion coefficients.

Every reader (`jaxabs/glide/_readers/`) returns the same `Recording`: times in float64 seconds
from the recording's start, gaze in pixels of the distorted scene image (origin top-left, y
down), validity and confidence per sample, the scene camera's intrinsics, the tracker's own
fixations when it wrote them, and the scene video, read lazily with OpenCV. Where a file is
malformed the reader raises `RecordingError` (a `ValueError`) naming the file, the row (1-based
line of the file, the header being line 1) and the column.

Formats (sources in `design/eye-tracker-formats.md`):
  "neon-cloud", "invisible-cloud": Pupil Cloud "Timeseries Data (+ Scene Video)" folders.
  "neon-native": the folder the Neon Companion phone writes (binary streams + `.dtype` files).
  "core-export": a Pupil Core recording's Pupil Player "Raw Data Exporter" folder.
  "tobii-g3": a Tobii Pro Glasses 3 recording folder (SD card).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["Intrinsics", "TrackerFixations", "Recording", "RecordingError", "FORMATS",
           "read_recording", "detect_format"]

FORMATS = ("neon-cloud", "neon-native", "invisible-cloud", "core-export", "tobii-g3")


class RecordingError(ValueError):
    """A tracker export that cannot be read; the message names the file, row and column."""


class Intrinsics(NamedTuple):
    """The scene camera: OpenCV camera matrix and distortion (of the distorted video)."""

    camera_matrix: np.ndarray   # [3, 3] float64
    dist_coeffs: np.ndarray     # [D] float64 (radial: OpenCV 4/5/8 coefs; fisheye: 4)
    model: str                  # "radial" (cv2 pinhole) or "fisheye" (cv2.fisheye)


class TrackerFixations(NamedTuple):
    """Fixations the tracker's own software detected."""

    start_s: np.ndarray   # [K] float64 seconds from the recording's start
    end_s: np.ndarray     # [K] float64
    px: np.ndarray        # [K, 2] float64 mean gaze pixel


@dataclasses.dataclass(frozen=True)
class Recording:
    """One recording of a wearable eye tracker, in one format-independent value.

    Attributes:
      format: one of `FORMATS`.
      folder: the folder read.
      start_time_ns: UTC nanoseconds since the Unix epoch of time 0, or None where the export
        carries no wall clock.
      frame_times_s: `[F]` scene frame times (s from the start), strictly increasing.
      gaze_times_s: `[G]` gaze sample times (s from the start), non-decreasing.
      gaze_px: `[G, 2]` gaze in scene-camera pixels of the distorted image, origin top-left,
        y down (NaN where the tracker wrote no gaze).
      gaze_valid: `[G]` bool: a sample is present, the glasses are worn, not in a blink the
        tracker marked, and the confidence is at least the reader's `min_confidence`.
      confidence: `[G]` float64 in [0, 1] (1.0 where the tracker gives none).
      intrinsics: the scene camera's `Intrinsics`, or None where the export has none.
      fixations: the tracker's own `TrackerFixations`, or None.
      frame_size: `(width, height)` of the scene video in pixels, or None where unknown.
      video: path of the scene video, or None where the export has none.
    """

    format: str
    folder: str
    start_time_ns: int | None
    frame_times_s: np.ndarray   # [F] float64
    gaze_times_s: np.ndarray    # [G] float64
    gaze_px: np.ndarray         # [G, 2] float64
    gaze_valid: np.ndarray      # [G] bool
    confidence: np.ndarray      # [G] float64
    intrinsics: Intrinsics | None
    fixations: TrackerFixations | None
    frame_size: tuple[int, int] | None
    video: str | None

    @property
    def num_frames(self) -> int:
        return int(self.frame_times_s.shape[0])

    def frames(self, indices=None, *, grey: bool = False) -> Iterator[tuple[int, np.ndarray]]:
        """Reads scene-video frames lazily, in order: yields `(frame index, image)`.

        Args:
          indices: increasing frame indices to read (default all); skipped frames are
            grabbed without being decoded into arrays.
          grey: yield `[H, W]` grey images instead of `[H, W, 3]` BGR.
        """
        import cv2

        if self.video is None:
            raise RecordingError(f"Recording.frames: the {self.format} recording in "
                                 f"{self.folder} has no scene video.")
        want = None if indices is None else np.asarray(indices, np.int64).reshape(-1)
        if want is not None and (np.any(np.diff(want) <= 0) or (want.size and want[0] < 0)):
            raise ValueError("Recording.frames: `indices` must be increasing and >= 0.")
        cap = cv2.VideoCapture(self.video)
        if not cap.isOpened():
            raise RecordingError(f"Recording.frames: cannot open the video {self.video}.")
        try:
            pos, j = 0, 0
            last = self.num_frames - 1 if want is None else (int(want[-1]) if want.size else -1)
            while pos <= last:
                if want is not None and want[j] != pos:
                    if not cap.grab():
                        break
                    pos += 1
                    continue
                ok, img = cap.read()
                if not ok:
                    raise RecordingError(f"Recording.frames: {self.video} ends at frame {pos}, "
                                         f"its timestamps list {self.num_frames} frames.")
                yield pos, (cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if grey else img)
                pos += 1
                j += 1
        finally:
            cap.release()


def detect_format(folder) -> str:
    """The format of a recording folder, from the files in it (see `read_recording`)."""
    from jaxabs.glide._readers import detect

    return detect(_folder("detect_format", folder))


def _folder(fn: str, folder) -> Path:
    if not isinstance(folder, (str, Path)):
        raise TypeError(f"{fn}: `folder` must be a path (str or pathlib.Path), got "
                        f"{type(folder).__name__}.")
    p = Path(folder)
    if not p.is_dir():
        raise ValueError(f"{fn}: `folder` must be an existing folder, got {str(p)!r}.")
    return p


def read_recording(folder, format: str | None = None, *,  # noqa: A002 - the contract's name
                   min_confidence: float = 0.6) -> Recording:
    """Reads a wearable eye tracker's export folder into a `Recording`.

    Args:
      folder: the export folder (for Pupil Core, the recording folder or its
        `exports/NNN` folder).
      format: one of `FORMATS`, or None to detect it from the files: `recording.g3` or
        `gazedata.gz` -> "tobii-g3"; `gaze_positions.csv` (here or in `exports/*/`) ->
        "core-export"; `gaze ps1.raw` or `gaze_200hz.raw` -> "neon-native"; `gaze.csv` ->
        "invisible-cloud" when `info.json` names a `glasses_serial_number` (Pupil Invisible)
        or, without `info.json`, the scene video is 1088x1080 or `imu.csv` has no yaw;
        "neon-cloud" otherwise.
      min_confidence: samples whose tracker confidence is below this are not valid (Pupil
        Labs: Core gaze is usable above about 0.6; Neon, Invisible and Tobii give none).

    Returns:
      the `Recording`.

    Raises:
      RecordingError: a file is missing, truncated, has a wrong or missing column, a value
        that does not parse, or a clock that runs backwards; the message names the file, the
        row and the column.

    Example:
      >>> rec = glide.read_recording("2024-09-17_11-06-49-171c4f52")  # doctest: +SKIP
      >>> rec.gaze_px[rec.gaze_valid].mean(0)  # doctest: +SKIP
    """
    from jaxabs import _validate as V
    from jaxabs.glide._readers import READERS, detect

    p = _folder("read_recording", folder)
    min_confidence = V.check_float("read_recording", "min_confidence", min_confidence,
                                   min=0.0, max=1.0)
    if format is None:
        format = detect(p)  # noqa: A001
    V.check_choice("read_recording", "format", format, FORMATS)
    return READERS[format](p, format, min_confidence)
