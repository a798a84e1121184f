"""Regenerates the small synthetic recordings in tests/glide/data/recordings/ (a few seconds
of each format, rendered scene video + gaze export + truth.npz). Run from the repository root:

    PYTHONPATH=$PWD python tests/glide/data/make_recordings.py
"""

from __future__ import annotations

import shutil
from pathlib import Path

import jax
import numpy as np

from jaxabs import glide

OUT = Path(__file__).parent / "recordings"
FORMATS = ("neon-cloud", "neon-native", "core-export", "tobii-g3")


def main():
    shutil.rmtree(OUT, ignore_errors=True)
    for i, fmt in enumerate(FORMATS):
        s = glide.synthetic_recording(jax.random.key(11 + i), OUT / fmt, fmt, frame_hz=15.0,
                                      duration_s=3.0, blink_rate=1.0,
                                      drop_rate=0.0 if fmt == "tobii-g3" else 0.05)
        ids = np.array(sorted(s.tag_map))
        np.savez(OUT / f"{fmt}.truth.npz", frame_poses=s.frame_poses,
                 frame_times_s=s.recording.frame_times_s, gaze_times_s=s.recording.gaze_times_s,
                 gaze_valid=s.recording.gaze_valid, fix_start_s=s.fixations.start_s,
                 fix_end_s=s.fixations.end_s, fix_px=s.fixations.px, tag_ids=ids,
                 tag_corners=np.stack([s.tag_map[i] for i in ids]),
                 start_time_ns=np.int64(s.recording.start_time_ns))


if __name__ == "__main__":
    main()
