"""Malformed tracker exports (issue 29): each must be rejected by `glide.read_recording` with
a `RecordingError` naming the file, the row (or record) and the column.

Each case writes a small synthetic export (`glide.write_recording`, no video) into a
temporary folder, breaks one file the way real ones break (a truncated row or stream, a
renamed column, a value that is not a number, two files swapped, a clock that runs
backwards, a file of another stream), and reads it back.
"""

from __future__ import annotations

import gzip
import tempfile
from pathlib import Path

import numpy as np

FAULT = "program / file fault"


def _recording(glide):
    t = np.arange(60) / 200.0
    px = np.stack([100 + 10 * np.sin(t), 50 + 10 * np.cos(t)], 1)
    k = np.array([[150.0, 0, 80], [0, 150.0, 60], [0, 0, 1]])
    return glide.Recording("neon-cloud", "", 1_700_000_000_000_000_000, np.arange(10) / 30.0,
                           t, px, np.ones(t.size, bool), np.ones(t.size),
                           glide.Intrinsics(k, np.zeros(5), "radial"), None, (160, 120), None)


def _lines(path: Path, edit) -> None:
    lines = path.read_text().splitlines()
    edit(lines)
    path.write_text("\n".join(lines) + "\n")


def _field(line: str, i: int, value: str) -> str:
    f = line.split(",")
    f[i] = value
    return ",".join(f)


def _swap(a: Path, b: Path) -> None:
    tmp = a.with_name("swap.tmp")
    a.rename(tmp)
    b.rename(a)
    tmp.rename(b)


def _truncate(path: Path, nbytes: int) -> None:
    path.write_bytes(path.read_bytes()[:-nbytes])


def _gz_lines(path: Path, edit) -> None:
    lines = gzip.open(path, "rt").read().splitlines()
    edit(lines)
    with gzip.open(path, "wt") as fh:
        fh.write("\n".join(lines) + "\n")


def _case(fmt, breaker):
    """A call that writes a `fmt` export, breaks it with `breaker(folder)` and reads it."""
    def run():
        from jaxabs import glide

        with tempfile.TemporaryDirectory() as d:
            folder = glide.write_recording(Path(d) / "rec", _recording(glide), fmt)
            breaker(folder)
            return glide.read_recording(folder)
    return run


def recording_cases(Case) -> list:
    from jaxabs import glide

    err = glide.RecordingError
    c = [
        ("neon-cloud", "gaze.csv row truncated",
         lambda f: _lines(f / "gaze.csv", lambda ls: ls.__setitem__(4, ls[4][:40])),
         r"gaze.csv, row 5: has \d+ fields, the header has 10"),
        ("neon-cloud", "gaze.csv column renamed",
         lambda f: _lines(f / "gaze.csv", lambda ls: ls.__setitem__(
             0, ls[0].replace("gaze x [px]", "gaze_x"))),
         r"gaze.csv, row 1, column 'gaze x \[px\]': missing from the header"),
        ("neon-cloud", "gaze.csv value not a number",
         lambda f: _lines(f / "gaze.csv", lambda ls: ls.__setitem__(6, _field(ls[6], 4, "n/a"))),
         r"gaze.csv, row 7, column 'gaze y \[px\]': expected a number, got 'n/a'"),
        ("neon-cloud", "gaze.csv and world_timestamps.csv swapped",
         lambda f: _swap(f / "gaze.csv", f / "world_timestamps.csv"),
         r"gaze.csv, row 1, column 'gaze x \[px\]': missing"),
        ("neon-cloud", "gaze clock runs backwards",
         lambda f: _lines(f / "gaze.csv", lambda ls: ls.__setitem__(
             slice(10, 12), [ls[11], ls[10]])),
         r"gaze.csv, row 12, column 'timestamp \[ns\]': the clock runs backwards"),
        ("neon-native", "gaze stream truncated mid-record",
         lambda f: _truncate(f / "gaze ps1.raw", 3),
         r"gaze ps1.raw, record 59: file size 477 B is not a multiple of the 8-byte record"),
        ("neon-native", "gaze stream shorter than its clock",
         lambda f: _truncate(f / "gaze ps1.raw", 16),
         r"gaze ps1.raw, record 58: 58 records but gaze ps1.time has 60"),
        ("neon-native", "dtype file with code in it",
         lambda f: (f / "gaze.dtype").write_text('[("x", __import__("os").getcwd())]'),
         r"gaze.dtype: expected a list of \(\"name\", \"numpy type\"\) pairs"),
        ("core-export", "confidence outside [0, 1]",
         lambda f: _lines(f / "exports/000/gaze_positions.csv",
                          lambda ls: ls.__setitem__(3, _field(ls[3], 2, "7"))),
         r"gaze_positions.csv, row 4, column 'confidence': expected a value in \[0, 1\]"),
        ("tobii-g3", "gazedata.gz cut short",
         lambda f: _truncate(f / "gazedata.gz", (f / "gazedata.gz").stat().st_size // 2),
         r"gazedata.gz, row \d+: (the gzip stream is broken|not a JSON object)"),
        ("tobii-g3", "IMU lines in gazedata.gz",
         lambda f: _gz_lines(f / "gazedata.gz", lambda ls: ls.__setitem__(
             2, '{"type":"imu","timestamp":0.01,"data":{"accelerometer":[0,0,9.8]}}')),
         r"gazedata.gz, row 3, column 'type': expected \"gaze\", got 'imu'"),
    ]
    return [Case("glide.read_recording", name, err, pattern, _case(fmt, brk), cls=FAULT)
            for fmt, name, brk, pattern in c]
