"""Readers of eye-tracker exports: the real exports in ../shared, synthetic round trips per
format, and each malformed-file case rejected with the file, row and column named."""

from __future__ import annotations

import csv
import gzip
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from jaxabs import glide

ROOT = Path(__file__).resolve().parents[2]


def _shared() -> Path | None:
    for d in (ROOT, *ROOT.parents):
        p = d / "shared" / "data" / "eye-trackers"
        if p.is_dir():
            return p
    return None


SHARED = _shared()
needs_shared = pytest.mark.skipif(
    SHARED is None, reason="the real exports (../shared/data/eye-trackers) are not beside this "
                           "checkout; they are shared data, never copied into the repository")


def real(name: str) -> Path:
    p = SHARED / name
    if not p.is_dir():
        pytest.skip(f"{p} is absent")
    return p


# ----------------------------------------------------------------------------- real exports


@needs_shared
def test_invisible_cloud_real_export():
    folder = real("invisible-cloud-trampoline")
    rec = glide.read_recording(folder)
    assert rec.format == "invisible-cloud" and glide.detect_format(folder) == "invisible-cloud"
    assert rec.gaze_times_s.shape == (8567,) and rec.gaze_px.shape == (8567, 2)
    # no info.json, no world_timestamps: time 0 is the first gaze sample (a UTC clock)
    assert rec.start_time_ns == 1650316509598345895
    assert rec.gaze_times_s[:2].tolist() == [0.0, 0.004025]
    np.testing.assert_allclose(rec.gaze_px[0], [284.451, 772.249])
    assert rec.frame_times_s.shape == (0,) and rec.video is None and rec.intrinsics is None
    assert np.all(rec.confidence == 1.0)
    with open(folder / "gaze.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    ok = [r["worn"] == "1" and r["blink id"] == "" for r in rows]
    assert rec.gaze_valid.tolist() == ok
    # blinks.csv (a separate file) covers exactly the samples gaze.csv marks as in a blink
    with open(folder / "blinks.csv", newline="") as fh:
        blinks = [(int(r["start timestamp [ns]"]), int(r["end timestamp [ns]"]))
                  for r in csv.DictReader(fh)]
    t = np.array([int(r["timestamp [ns]"]) for r in rows])
    in_blink = np.zeros(t.size, bool)
    for s, e in blinks:
        in_blink |= (t >= s) & (t < e)  # [start, end): the end sample is out
    assert np.array_equal(in_blink, [r["blink id"] != "" for r in rows])
    with pytest.raises(glide.RecordingError, match="has no scene video"):
        next(rec.frames())


@needs_shared
def test_neon_native_real_recording():
    folder = real("neon-native-demo")
    rec = glide.read_recording(folder)
    assert rec.format == "neon-native"
    assert rec.start_time_ns == 1760676788219000000  # info.json start_time
    assert rec.gaze_times_s.shape == (1788,)          # gaze_200hz: 14304 B / 8 B
    assert rec.frame_times_s.shape == (292,)          # scene .time: 2336 B / 8 B
    # first gaze 2.25 s and first scene frame 1.47 s after start_time (SOURCE.txt)
    assert abs(rec.gaze_times_s[0] - 2.24696553) < 1e-8
    assert abs(rec.frame_times_s[0] - 1.46691853) < 1e-8
    assert np.all(np.diff(rec.frame_times_s) > 0)
    raw = np.fromfile(folder / "gaze_200hz.raw", "<f4").reshape(-1, 2)
    np.testing.assert_array_equal(rec.gaze_px, raw.astype(np.float64))
    worn = np.fromfile(folder / "worn_200hz.raw", "u1")
    assert set(np.unique(worn)) <= {0, 255} and rec.gaze_valid.sum() <= (worn == 255).sum()
    b = np.fromfile(folder / "blinks ps1.raw", np.dtype([("e", "<i4"), ("s", "<i8"),
                                                         ("t", "<i8")]))
    t_ns = np.fromfile(folder / "gaze_200hz.time", "<i8")
    blink = np.zeros(t_ns.size, bool)
    for s, e in zip(b["s"], b["t"], strict=True):
        blink |= (t_ns >= s) & (t_ns < e)
    assert np.array_equal(rec.gaze_valid, (worn == 255) & ~blink)
    k = rec.intrinsics.camera_matrix
    assert rec.intrinsics.model == "radial" and rec.intrinsics.dist_coeffs.shape == (8,)
    assert 880 < k[0, 0] < 900 and 880 < k[1, 1] < 900 and 780 < k[0, 2] < 820
    assert k[2].tolist() == [0.0, 0.0, 1.0]
    # fixations raw: 45 events (2700 B / 60 B), event_type 1 = fixation
    ev = np.fromfile(folder / "fixations ps1.raw", "<i4").reshape(45, 15)[:, 0]
    assert rec.fixations.start_s.shape == ((ev == 1).sum(),) == (23,)
    assert np.all(rec.fixations.end_s > rec.fixations.start_s)
    assert np.all((rec.fixations.px >= 0) & (rec.fixations.px <= [1600, 1200]))


@needs_shared
def test_tobii_g3_real_gazedata(tmp_path):
    folder = real("tobii-g3-calibration")
    rec = glide.read_recording(folder)
    assert rec.format == "tobii-g3" and rec.start_time_ns is None and rec.intrinsics is None
    assert rec.gaze_times_s.shape == (6547,)
    assert int((~rec.gaze_valid).sum()) == 412          # lines with "data":{}
    assert abs(np.median(np.diff(rec.gaze_times_s)) - 0.01) < 1e-3   # 100 Hz
    assert rec.gaze_times_s[0] == 0.006684
    assert rec.frame_size == (1920, 1080)
    np.testing.assert_allclose(rec.gaze_px[0], [0.5722 * 1920, 0.5182 * 1080], atol=1e-6)
    # gaze2d leaves [0, 1]: kept as it is (off-image pixels), not clipped
    assert np.nanmin(rec.gaze_px[:, 1]) < 0 and np.nanmax(rec.gaze_px[:, 1]) > 1080
    # imudata.gz put where gazedata.gz belongs: rejected, naming the file, row and column
    shutil.copy(folder / "imudata.gz", tmp_path / "gazedata.gz")
    with pytest.raises(glide.RecordingError,
                       match=r"gazedata.gz, row 1, column 'type': expected \"gaze\", got 'imu'"):
        glide.read_recording(tmp_path)


@needs_shared
def test_tobii_recording_g3_calibration(tmp_path):
    shutil.copy(real("tobii-g3-recording-g3") / "recording.g3", tmp_path / "recording.g3")
    with gzip.open(tmp_path / "gazedata.gz", "wt") as fh:
        fh.write('{"type":"gaze","timestamp":0.01,"data":{"gaze2d":[0.5,0.25]}}\n')
    rec = glide.read_recording(tmp_path)
    k, d = rec.intrinsics.camera_matrix, rec.intrinsics.dist_coeffs
    np.testing.assert_allclose(k, [[910.7569580078125, 0.0, 956.2117309570312],
                                   [0.0, 910.1578369140625, 515.8535766601562], [0, 0, 1]])
    np.testing.assert_allclose(d, [-0.05416072905063629, 0.0821881964802742,
                                   9.620040509616956e-05, 0.0002607638016343117,
                                   -0.0512770377099514])  # k1 k2 p1 p2 k3
    assert rec.start_time_ns == 1735732800 * 10**9  # created 2025-01-01T12:00:00Z
    np.testing.assert_allclose(rec.gaze_px, [[960.0, 270.0]])


@needs_shared
def test_neon_scene_camera_json_real_key(tmp_path):
    shutil.copy(real("neon-scene-camera") / "scene_camera.json", tmp_path)
    (tmp_path / "gaze.csv").write_text(
        "section id,recording id,timestamp [ns],gaze x [px],gaze y [px],worn,fixation id,"
        "blink id,azimuth [deg],elevation [deg]\ns,r,1000,10.5,20.5,1.0,,,0,0\n")
    rec = glide.read_recording(tmp_path, "neon-cloud")
    assert rec.intrinsics.dist_coeffs.tolist()[:2] == [-0.13110726891325175,
                                                       0.10974512445442669]
    assert rec.intrinsics.dist_coeffs.shape == (8,)
    assert rec.intrinsics.camera_matrix[0, 2] == 831.4476377196283


# ----------------------------------------------------------------------------- round trips


def _base(n_frames=12, with_fix=True, even=False) -> glide.Recording:
    rng = np.random.default_rng(3)
    ft = np.arange(n_frames) / 30.0
    if not even:
        ft = np.delete(np.arange(n_frames + 1) / 30.0, 5)  # a dropped frame
    gt = np.arange(0, ft[-1], 1 / 200.0)
    px = np.stack([100 + 50 * np.sin(gt), 60 + 30 * np.cos(gt)], 1) + rng.normal(0, 1, (gt.size, 2))
    valid = np.ones(gt.size, bool)
    valid[20:30] = False
    px[20:30] = np.nan
    fix = glide.TrackerFixations(np.array([0.05, 0.2]), np.array([0.15, 0.3]),
                                 np.array([[100.0, 60.0], [110.0, 70.0]])) if with_fix else None
    k = np.array([[150.0, 0, 80], [0, 150.0, 60], [0, 0, 1]])
    return glide.Recording("neon-cloud", "", 1_700_000_000_123_456_789, ft, gt, px, valid,
                           np.ones(gt.size), glide.Intrinsics(k, np.zeros(5), "radial"), fix,
                           (160, 120), None)


def _frames(n):
    return [np.full((120, 160, 3), 10 * i, np.uint8) for i in range(n)]


@pytest.mark.parametrize("fmt", glide.FORMATS)
def test_round_trip_each_format(tmp_path, fmt):
    base = _base(even=fmt == "tobii-g3", with_fix=fmt != "tobii-g3")
    out = glide.write_recording(tmp_path / fmt, base, fmt, frames=_frames(base.num_frames))
    assert glide.detect_format(out) == fmt
    rec = glide.read_recording(out)
    assert rec.format == fmt and rec.frame_size == (160, 120)
    np.testing.assert_allclose(rec.frame_times_s, base.frame_times_s, atol=2e-6)
    np.testing.assert_allclose(rec.gaze_times_s, base.gaze_times_s, atol=2e-6)
    assert np.array_equal(rec.gaze_valid, base.gaze_valid)
    np.testing.assert_allclose(rec.gaze_px[base.gaze_valid], base.gaze_px[base.gaze_valid],
                               atol=2e-3)
    np.testing.assert_allclose(rec.intrinsics.camera_matrix, base.intrinsics.camera_matrix)
    if fmt == "core-export":
        assert rec.start_time_ns == pytest.approx(base.start_time_ns, abs=1e3)
    else:
        assert rec.start_time_ns == (base.start_time_ns if fmt != "tobii-g3" else
                                     base.start_time_ns // 10**9 * 10**9)
    if base.fixations is not None and fmt != "invisible-cloud" and fmt != "neon-native":
        np.testing.assert_allclose(rec.fixations.start_s, base.fixations.start_s, atol=1e-6)
        np.testing.assert_allclose(rec.fixations.end_s, base.fixations.end_s, atol=1e-3)
        np.testing.assert_allclose(rec.fixations.px, base.fixations.px, atol=1e-3)
    got = list(rec.frames(indices=[0, 3, base.num_frames - 1]))
    assert [i for i, _ in got] == [0, 3, base.num_frames - 1]
    assert got[0][1].shape == (120, 160, 3)
    assert abs(got[1][1].mean() - 30) < 5  # frame 3 was drawn at grey 30 (frames 10 apart)


# ----------------------------------------------------------------------------- malformed files


@pytest.fixture
def cloud(tmp_path):
    base = _base()
    return glide.write_recording(tmp_path / "rec", base, "neon-cloud",
                                 frames=_frames(base.num_frames))


def _edit_line(path: Path, line: int, fn):
    lines = path.read_text().splitlines()
    lines[line - 1] = fn(lines[line - 1])
    path.write_text("\n".join(lines) + "\n")


def test_truncated_row_names_file_and_row(cloud):
    _edit_line(cloud / "gaze.csv", 5, lambda s: ",".join(s.split(",")[:4]))
    with pytest.raises(glide.RecordingError, match=r"gaze.csv, row 5: has 4 fields, the header "
                                                   r"has 10"):
        glide.read_recording(cloud)


def test_renamed_column_names_column(cloud):
    _edit_line(cloud / "gaze.csv", 1, lambda s: s.replace("gaze x [px]", "gaze_x"))
    with pytest.raises(glide.RecordingError, match=r"gaze.csv, row 1, column 'gaze x \[px\]': "
                                                   r"missing from the header"):
        glide.read_recording(cloud)


def test_bad_value_names_row_and_column(cloud):
    def bad(s):
        f = s.split(",")
        f[4] = "abc"
        return ",".join(f)

    _edit_line(cloud / "gaze.csv", 7, bad)
    with pytest.raises(glide.RecordingError, match=r"gaze.csv, row 7, column 'gaze y \[px\]': "
                                                   r"expected a number, got 'abc'"):
        glide.read_recording(cloud)


def test_swapped_files_rejected(cloud):
    g, w = cloud / "gaze.csv", cloud / "world_timestamps.csv"
    tmp = cloud / "x"
    g.rename(tmp)
    w.rename(g)
    tmp.rename(w)
    with pytest.raises(glide.RecordingError, match=r"gaze.csv, row 1, column 'gaze x \[px\]'"):
        glide.read_recording(cloud)


@pytest.mark.parametrize("name, edit, pattern", [
    ("gaze.csv", lambda ls: ls.__setitem__(slice(10, 12), [ls[11], ls[10]]),   # rows 11, 12
     r"gaze.csv, row 12, column 'timestamp \[ns\]': the clock runs backwards"),
    ("world_timestamps.csv", lambda ls: ls.__setitem__(3, ls[2]),              # a repeated frame
     r"world_timestamps.csv, row 4, column 'timestamp \[ns\]': the clock runs backwards"),
])
def test_backwards_clock_names_row(cloud, name, edit, pattern):
    lines = (cloud / name).read_text().splitlines()
    edit(lines)
    (cloud / name).write_text("\n".join(lines) + "\n")
    with pytest.raises(glide.RecordingError, match=pattern):
        glide.read_recording(cloud)


def test_video_of_another_recording_rejected(cloud):
    lines = (cloud / "world_timestamps.csv").read_text().splitlines()
    (cloud / "world_timestamps.csv").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(glide.RecordingError, match=r"\.mp4: has 12 frames but "
                                                   r"world_timestamps.csv lists 11 timestamps"):
        glide.read_recording(cloud)


@pytest.fixture
def native(tmp_path):
    return glide.write_recording(tmp_path / "nat", _base(with_fix=False), "neon-native")


def test_native_truncated_stream(native):
    raw = native / "gaze ps1.raw"
    raw.write_bytes(raw.read_bytes()[:-3])
    with pytest.raises(glide.RecordingError, match=r"gaze ps1.raw, record \d+: file size \d+ B "
                                                   r"is not a multiple of the 8-byte record"):
        glide.read_recording(native)


def test_native_stream_and_clock_disagree(native):
    raw = native / "gaze ps1.raw"
    raw.write_bytes(raw.read_bytes()[:-8 * 4])
    n = (native / "gaze ps1.time").stat().st_size // 8
    with pytest.raises(glide.RecordingError, match=rf"gaze ps1.raw, record {n - 4}: {n - 4} "
                                                   rf"records but gaze ps1.time has {n}"):
        glide.read_recording(native)


def test_native_backwards_clock(native):
    t = np.fromfile(native / "gaze ps1.time", "<i8")
    t[7] = t[3]
    t.tofile(native / "gaze ps1.time")
    with pytest.raises(glide.RecordingError, match=r"gaze ps1.time, record 7, column "
                                                   r"'timestamp': the clock runs backwards"):
        glide.read_recording(native)


def test_native_dtype_file_is_parsed_never_evaluated(native):
    (native / "gaze.dtype").write_text('[("x", __import__("os").getcwd()), ("y", "float32")]')
    with pytest.raises(glide.RecordingError, match=r"gaze.dtype: expected a list"):
        glide.read_recording(native)
    (native / "gaze.dtype").write_text('[("x", "complex64"), ("y", "float32")]')
    with pytest.raises(glide.RecordingError, match=r"gaze.dtype, field 1: unknown type"):
        glide.read_recording(native)


def test_native_calibration_wrong_size(native):
    (native / "calibration.bin").write_bytes(b"\0" * 100)
    with pytest.raises(glide.RecordingError, match=r"calibration.bin: 100 B: expected the Neon "
                                                   r"layout \(803 B\)"):
        glide.read_recording(native)


@pytest.fixture
def core(tmp_path):
    return glide.write_recording(tmp_path / "core", _base(), "core-export")


def test_core_pixels_are_y_flipped_and_confidence_checked(core):
    gp = core / "exports" / "000" / "gaze_positions.csv"
    rows = gp.read_text().splitlines()
    f = rows[1].split(",")
    f[3], f[4] = "0.25", "0.75"   # norm x, y (origin bottom-left)
    rows[1] = ",".join(f)
    gp.write_text("\n".join(rows) + "\n")
    rec = glide.read_recording(core)
    np.testing.assert_allclose(rec.gaze_px[0], [0.25 * 160, 0.25 * 120])
    assert rec.gaze_times_s[0] == pytest.approx(0.0, abs=1e-6)  # Pupil Time -3500.25 is t=0
    f[2] = "1.5"
    rows[1] = ",".join(f)
    gp.write_text("\n".join(rows) + "\n")
    with pytest.raises(glide.RecordingError, match=r"gaze_positions.csv, row 2, column "
                                                   r"'confidence': expected a value in \[0, 1\]"):
        glide.read_recording(core)


def test_core_min_confidence_filters(core):
    gp = core / "exports" / "000" / "gaze_positions.csv"
    rows = gp.read_text().splitlines()
    f = rows[3].split(",")
    f[2] = "0.4"
    rows[3] = ",".join(f)
    gp.write_text("\n".join(rows) + "\n")
    assert not glide.read_recording(core).gaze_valid[2]
    assert glide.read_recording(core, min_confidence=0.3).gaze_valid[2]


def test_core_world_timestamps_swapped_with_gaze(core):
    ex = core / "exports" / "000"
    shutil.copy(ex / "world_timestamps.csv", ex / "gaze_positions.csv")
    with pytest.raises(glide.RecordingError, match=r"gaze_positions.csv, row 1, column "
                                                   r"'gaze_timestamp': missing from the header"):
        glide.read_recording(core)


@pytest.fixture
def tobii(tmp_path):
    return glide.write_recording(tmp_path / "g3", _base(even=True, with_fix=False), "tobii-g3")


def test_tobii_truncated_line_and_stream(tobii):
    gz = tobii / "gazedata.gz"
    good = gz.read_bytes()
    lines = gzip.open(gz, "rt").read().splitlines()
    lines[4] = lines[4][:25]
    with gzip.open(gz, "wt") as fh:
        fh.write("\n".join(lines) + "\n")
    with pytest.raises(glide.RecordingError, match=r"gazedata.gz, row 5: not a JSON object"):
        glide.read_recording(tobii)
    data = good
    gz.write_bytes(data[: len(data) // 2])
    with pytest.raises(glide.RecordingError, match=r"gazedata.gz, row \d+: the gzip stream is "
                                                   r"broken"):
        glide.read_recording(tobii)


def test_tobii_backwards_clock_and_bad_gaze2d(tobii):
    gz = tobii / "gazedata.gz"
    lines = gzip.open(gz, "rt").read().splitlines()
    objs = [json.loads(s) for s in lines]
    objs[9]["timestamp"] = objs[2]["timestamp"]
    with gzip.open(gz, "wt") as fh:
        fh.write("\n".join(json.dumps(o) for o in objs) + "\n")
    with pytest.raises(glide.RecordingError, match=r"gazedata.gz, row 10, column 'timestamp': "
                                                   r"the clock runs backwards"):
        glide.read_recording(tobii)
    objs[9]["timestamp"] = objs[8]["timestamp"] + 1e-4
    objs[3]["data"]["gaze2d"] = [0.5]
    with gzip.open(gz, "wt") as fh:
        fh.write("\n".join(json.dumps(o) for o in objs) + "\n")
    with pytest.raises(glide.RecordingError, match=r"row 4, column 'data.gaze2d': expected "
                                                   r"\[x, y\]"):
        glide.read_recording(tobii)


def test_unknown_folder_and_arguments(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(glide.RecordingError, match="no known eye-tracker export here"):
        glide.read_recording(tmp_path)
    with pytest.raises(TypeError, match=r"read_recording: `folder` must be a path"):
        glide.read_recording(3)
    with pytest.raises(ValueError, match=r"read_recording: `folder` must be an existing folder"):
        glide.read_recording(tmp_path / "nope")
    with pytest.raises(ValueError, match=r"read_recording: .*format"):
        glide.read_recording(tmp_path, "smi")


def test_core_recording_world_video_used_without_an_exported_one(core, tmp_path):
    # a Player export without the world video exporter: the recording's own world.mp4 and
    # world_timestamps.npy (same Pupil Time clock) are used
    ex = core / "exports" / "000"
    base = _base()
    (ex / "world_timestamps.csv").unlink()
    np.save(core / "world_timestamps.npy", base.frame_times_s - 3500.25)
    glide.write_recording(tmp_path / "v", base, "neon-native", frames=_frames(base.num_frames))
    shutil.copy(tmp_path / "v" / "Neon Scene Camera v1 ps1.mp4", core / "world.mp4")
    rec = glide.read_recording(core)
    assert rec.video == str(core / "world.mp4") and rec.num_frames == base.num_frames
    np.testing.assert_allclose(rec.frame_times_s, base.frame_times_s, atol=1e-9)
