"""GLIDE from rendered tracker recordings (issue 29): rows of the glide suite.

Each synthetic demonstration is written as a complete export (rendered scene video + gaze
file + intrinsics) by `glide.synthetic_recording`, and `glide.from_recording` is given only
the folder, the plans and the tag map. Rows: cubes within 10 cm per format, fixation onsets
against the simulator's truth (our I-DT / I-VT, with and without head-motion compensation, and
I2MC when installed), and the time to process a recording scaled to one minute.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import jax
import numpy as np

QUICK = (("neon-cloud", 30.0, 1),)
FULL = (("neon-cloud", 30.0, 3), ("neon-native", 30.0, 3), ("core-export", 30.0, 3),
        ("tobii-g3", 30.0, 3), ("invisible-cloud", 30.0, 2))
ONSET_S = 0.05


def _match(true_on, found_on):
    """Fraction of true onsets with a distinct detected onset within 50 ms (greedy)."""
    used = np.zeros(found_on.size, bool)
    hits = 0
    for t in true_on:
        d = np.abs(found_on - t)
        d[used] = np.inf
        j = int(np.argmin(d)) if d.size else -1
        if j >= 0 and d[j] <= ONSET_S:
            used[j] = True
            hits += 1
    return hits / max(true_on.size, 1)


def _i2mc(rec, angles):
    """I2MC (Hessels et al. 2017) onsets on the same samples, or None if not installed."""
    try:
        import I2MC
        import pandas as pd
    except ImportError:
        return None
    ppd = 20.0  # degrees as pseudo-pixels so I2MC's pixel thresholds see the same geometry
    xy = np.where(np.isfinite(angles), angles * ppd, -1e4)
    xy -= np.nanmin(np.where(xy > -1e4, xy, np.nan), axis=0) - 10
    xy[~np.all(np.isfinite(angles), axis=1)] = -1e4
    df = pd.DataFrame({"time": rec.gaze_times_s * 1000.0, "average_X": xy[:, 0],
                       "average_Y": xy[:, 1]})
    res = np.nanmax(np.where(xy > -1e4, xy, np.nan), axis=0) + 10
    freq = round(1.0 / np.median(np.diff(rec.gaze_times_s)))
    opt = {"xres": float(res[0]), "yres": float(res[1]), "freq": float(freq),
           "missingx": -1e4, "missingy": -1e4, "downsamples": [2, 3], "downsampFilter": False}
    out = I2MC.I2MC(df, opt, logging=False)
    if out is False:
        return np.zeros(0)
    fix = out[0] if isinstance(out, tuple) else out
    return np.asarray(fix["startT"], np.float64) / 1000.0


def _minute(glide, tmp: Path, s) -> dict:
    """Times `from_recording` on a 1-minute 30 fps recording: the demo `s` (a 30 fps
    recording) played back to back until a minute is filled (the video is re-encoded, every
    frame's tags detected); locations are not scored (the plans cover one demo)."""
    rec = glide.read_recording(s.folder)
    span = rec.gaze_times_s[-1] + 1.0 / 120.0
    reps = int(np.ceil(60.0 / span))
    tile = lambda a: np.concatenate([a] * reps)  # noqa: E731
    shift = np.repeat(np.arange(reps) * span, rec.gaze_times_s.size)
    fshift = np.repeat(np.arange(reps) * span, rec.num_frames)
    long = glide.Recording(rec.format, "", rec.start_time_ns, tile(rec.frame_times_s) + fshift,
                           tile(rec.gaze_times_s) + shift, tile(rec.gaze_px),
                           tile(rec.gaze_valid), tile(rec.confidence), rec.intrinsics, None,
                           rec.frame_size, None)
    frames = (img for _ in range(reps) for _, img in rec.frames())
    folder = glide.write_recording(tmp / "minute", long, "neon-cloud", frames=frames)
    t0 = time.perf_counter()
    glide.from_recording(folder, s.demo.plans, tag_map=s.tag_map, key=jax.random.key(0))
    return {"recording_s": float(long.gaze_times_s[-1] - long.gaze_times_s[0]),
            "frames": int(long.num_frames), "process_s": time.perf_counter() - t0}


def run_recordings(ctx, glide) -> dict:
    plan = QUICK if ctx.quick else FULL
    rows, fix_rows, per_min = [], {}, []
    fixation_cases = {}
    figure = None
    with tempfile.TemporaryDirectory() as tmp:
        for fi, (fmt, fps, n) in enumerate(plan):
            errs, plans_ok, t_write, t_run, dur = [], [], [], [], []
            for d in range(n):
                key = jax.random.key(9000 + 31 * fi + d)
                t0 = time.perf_counter()
                s = glide.synthetic_recording(key, Path(tmp) / f"{fmt}-{d}", fmt, frame_hz=fps,
                                              drop_rate=0.02)
                t1 = time.perf_counter()
                res = glide.from_recording(s.folder, s.demo.plans, tag_map=s.tag_map,
                                           key=jax.random.fold_in(key, 1))
                t2 = time.perf_counter()
                t_write.append(t1 - t0)
                t_run.append(t2 - t1)
                dur.append(float(s.recording.gaze_times_s[-1] - s.recording.gaze_times_s[0]))
                plans_ok.append(res.segmentation.plan == s.demo.plan)
                errs += [float(np.linalg.norm(res.locations[glide.cube_location(c)][0] - p))
                         for c, p in s.demo.cube_positions.items()]
                fixation_cases.setdefault(fmt, []).append((s, res))
                if figure is None:
                    figure = (s, res)
            e = np.asarray(errs)
            rows.append({"format": fmt, "fps": fps, "demos": n,
                         "cubes<10cm": float(np.mean(e < 0.10)),
                         "median_err_cm": float(100 * np.median(e)),
                         "plan_correct": float(np.mean(plans_ok)),
                         "write_s": float(np.mean(t_write)),
                         "process_s": float(np.mean(t_run)),
                         "recording_s": float(np.mean(dur))})
            if fps == 30.0:
                # the first call compiles the segmentation: time the later ones when there are
                per_min += [60.0 * r / dt for r, dt in zip(t_run[1:] or t_run, dur[1:] or dur,
                                                            strict=True)]
        # fixation detection against the simulator's truth, on every recording above
        methods = ("I-DT (ours, head-compensated)", "I-VT (ours, head-compensated)",
                   "I-DT (pixels, no compensation)", "I2MC (compensated angles)")
        scores = {m: [] for m in methods}
        for cases in fixation_cases.values():
            for s, res in cases:
                rec = res.recording
                truth = s.fixations.start_s
                poses, ok = glide.poses_at(res.head_poses, rec.gaze_times_s)
                comp = np.where(ok[:, None, None], poses, np.nan)
                v = rec.gaze_valid & ok
                for m, kw in ((methods[0], dict(method="idt", camera_to_world=comp)),
                              (methods[1], dict(method="ivt", camera_to_world=comp)),
                              (methods[2], dict(method="idt"))):
                    fx = glide.detect_fixations(rec.gaze_times_s, rec.gaze_px, v,
                                                intrinsics=rec.intrinsics, **kw)
                    scores[m].append(_match(truth, fx.start_s))
                ang = glide.gaze_angles(rec.gaze_px, rec.intrinsics, camera_to_world=comp)
                ang[~v] = np.nan
                on = None if ctx.quick else _i2mc(rec, ang)  # ~7 s a recording: full only
                if on is not None:
                    scores[methods[3]].append(_match(truth, on))
        for m in methods:
            if scores[m]:
                fix_rows[m] = {"detector": m, "matched_onsets<50ms": float(np.mean(scores[m])),
                               "recordings": len(scores[m])}
        if figure is not None:
            _plot_recording(ctx, glide, *figure)
        minute = None if ctx.quick else _minute(glide, Path(tmp), figure[0])
    e2e = [r["cubes<10cm"] for r in rows]
    metrics = {
        "recordings_cubes_within_10cm": float(np.mean(e2e)),
        "recordings_fixations_matched_idt": fix_rows[methods[0]]["matched_onsets<50ms"],
        "recordings_fixations_matched_i2mc": (fix_rows[methods[3]]["matched_onsets<50ms"]
                                              if methods[3] in fix_rows else None),
        "recordings_process_s_per_min_30fps": float(np.median(per_min)) if per_min else None,
    }
    if minute is not None:
        metrics["recordings_one_minute_30fps_process_s"] = minute["process_s"]
    notes = [
        "recordings: each demo written as a tracker export (rendered 640x480 scene video, "
        "120 Hz gaze with blinks, 2% dropped frames, clock offset) and read back by "
        "glide.from_recording from the folder alone (tags -> head poses, no SLAM).",
        "fixation rows: true onsets matched one-to-one by a detected onset within 50 ms; "
        "I2MC (full runs only: ~7 s a recording) gets the same head-compensated angles as "
        "pseudo-pixels (20 px/deg), downsamples [2, 3] without the Chebyshev filter "
        "(its default order does not fit 120 Hz).",
        "process_s per minute: from_recording time / recording length x 60 s, 2-core CPU, "
        "first call (segmentation compile) excluded where a format has several demos.",
    ]
    if minute is not None:
        notes.append(f"one-minute 30 fps recording ({minute['frames']} frames, "
                     f"{minute['recording_s']:.0f} s, one demo played back to back): "
                     f"from_recording {minute['process_s']:.1f} s")
    return {"metrics": metrics, "rows": rows, "fixation_rows": list(fix_rows.values()),
            "notes": notes}


def _plot_recording(ctx, glide, s, res):
    """A scene frame with detected tags and gaze, beside the fixation program on the table."""
    import cv2
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = res.recording
    measured = np.nonzero(res.head_poses.quality == 2)[0]
    i = int(measured[len(measured) // 2]) if measured.size else 0
    _, img = next(iter(rec.frames(indices=[i])))
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(
        cv2.aruco.DICT_APRILTAG_36h11))
    corners, ids, _ = det.detectMarkers(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    shown = img.copy()
    if ids is not None:
        cv2.aruco.drawDetectedMarkers(shown, corners, ids)
    near = np.abs(rec.gaze_times_s - rec.frame_times_s[i]) < 0.1
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 5))
    a0.imshow(shown[..., ::-1])
    g = rec.gaze_px[near & rec.gaze_valid]
    a0.plot(g[:, 0], g[:, 1], "-", color="lime", lw=1)
    a0.scatter(g[-1:, 0], g[-1:, 1], s=80, facecolors="none", edgecolors="lime", lw=2)
    a0.set_title(f"{rec.format} scene frame {i}: detected tags, gaze of +-0.1 s", fontsize=9)
    a0.axis("off")
    f = res.points
    labels = glide.labels_from_cuts(res.segmentation.cuts, len(f))
    a1.add_patch(plt.Circle((0, 0), s.demo.scene.table_radius, color="#d8c3a5", alpha=0.5))
    a1.scatter(f[:, 0], f[:, 1], c=labels, s=4, cmap="tab20")
    for c, p in s.demo.cube_positions.items():
        mu = res.locations[glide.cube_location(c)][0]
        a1.plot(*p, "ks", mfc="none", ms=10)
        a1.plot([p[0], mu[0]], [p[1], mu[1]], "k-", lw=1)
        a1.plot(*mu, "r+", ms=10)
    a1.set_aspect("equal")
    a1.set_xlim(-0.62, 0.62)
    a1.set_ylim(-0.62, 0.62)
    a1.set_title("table points from the recording (colour: segment); squares true cubes, "
                 "+ inferred", fontsize=9)
    ctx.savefig(fig, "recording_frame_and_program")
