"""Readers of wearable eye-tracker exports, one module per vendor format, and detection."""

from __future__ import annotations

from pathlib import Path

from jaxabs.glide._readers import neon_native, pupil_cloud, pupil_core, tobii_g3
from jaxabs.glide._readers._common import error, read_csv, read_json

READERS = {"neon-cloud": pupil_cloud.read, "invisible-cloud": pupil_cloud.read,
           "neon-native": neon_native.read, "core-export": pupil_core.read,
           "tobii-g3": tobii_g3.read}


def _is_invisible(folder: Path) -> bool:
    """Pupil Invisible vs Neon for a Cloud folder (identical gaze.csv headers)."""
    info = folder / "info.json"
    if info.is_file():
        obj = read_json(info)
        return "glasses_serial_number" in obj and "module_serial_number" not in obj
    vid = sorted(folder.glob("*.mp4"))
    if len(vid) == 1:
        from jaxabs.glide._readers._common import video_size

        return video_size(vid[0])[1] == (1088, 1080)
    imu = folder / "imu.csv"
    if imu.is_file():
        cols, _ = read_csv(imu, {}, optional={"yaw [deg]": "float?"})
        return "yaw [deg]" not in cols or not (cols["yaw [deg]"] == cols["yaw [deg]"]).any()
    return False


def detect(folder: Path) -> str:
    names = {p.name for p in folder.iterdir()}
    if "recording.g3" in names or "gazedata.gz" in names:
        return "tobii-g3"
    if "gaze_positions.csv" in names or any(folder.glob("exports/*/gaze_positions.csv")):
        return "core-export"
    if "gaze_200hz.raw" in names or "gaze ps1.raw" in names:
        return "neon-native"
    if "gaze.csv" in names:
        return "invisible-cloud" if _is_invisible(folder) else "neon-cloud"
    raise error(folder, "", f"no known eye-tracker export here (looked for recording.g3 or "
                            f"gazedata.gz, gaze_positions.csv, gaze ps1.raw or gaze_200hz.raw, "
                            f"gaze.csv; found {sorted(names)[:12]})")
