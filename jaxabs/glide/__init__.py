"""GLIDE (thesis ch. 3): grounding plan symbols to locations and appearances from eye tracking.

Pipeline: gaze pixels + head poses -> 3D fixations by ray casting (`ray_to_plane`, AprilTag
calibration of an up-to-scale SLAM trajectory) -> plans (`enumerate_plans`) -> segmentation of
the fixation program (`infer_segments`: the thesis's importance sampling, the same sampler with
the exact DP posterior as proposal, the exact DP, or the better-specified mixture model; one
file per method, `_infer_alg1.py` is the thesis's Alg. 1) ->
parallax correction (`correct_parallax`) -> item locations (`localise`) -> appearances and a
detector (`learn_instances`). `simulate` is a synthetic demonstrator with ground truth.

Real recordings: `read_recording(folder)` reads a wearable tracker's export (Pupil Cloud
Neon/Invisible, Neon native, Pupil Core Player export, Tobii Pro Glasses 3) into one
`Recording` (errors name the file, row and column); `detect_fixations` / `fixations_of` turn
raw gaze into fixations (I-DT, I-VT; head-motion compensated with `camera_to_world`);
`estimate_head_poses` gives per-frame scene-camera poses from AprilTags (no SLAM needed);
`from_recording(folder, plans, tag_map=..., key=...)` runs the whole pipeline.
`synthetic_recording` writes a demonstration as a complete export with rendered scene video.
`glide.engine` is the low-level namespace: a prepared problem and each method on its own.
Every public function checks its arguments and raises `TypeError`/`ValueError` naming itself,
the argument and what was expected.

Example:
  >>> import jax
  >>> from jaxabs import glide
  >>> demo = glide.simulate(jax.random.key(0))
  >>> seg = glide.infer_segments(demo.fixations, demo.plans, key=jax.random.key(1),
  ...                            num_samples=10_000, lambda_m=90.0, lambda_s=0.9, d_max=1.2)
  >>> locations = glide.localise(demo.fixations, seg)
"""

from jaxabs.glide import engine as engine  # the low-level namespace (see its docstring)
from jaxabs.glide._dp import ChainResult as ChainResult
from jaxabs.glide._dp import SegmentScores as SegmentScores
from jaxabs.glide._dp import chain_forward_backward as chain_forward_backward
from jaxabs.glide._dp import chain_log_z as chain_log_z
from jaxabs.glide._dp import chain_sample as chain_sample
from jaxabs.glide._dp import chain_score as chain_score
from jaxabs.glide._dp import chain_viterbi as chain_viterbi
from jaxabs.glide._dp import thesis_scores as thesis_scores
from jaxabs.glide._fixations import Fixations as Fixations
from jaxabs.glide._fixations import detect_fixations as detect_fixations
from jaxabs.glide._fixations import fixations_of as fixations_of
from jaxabs.glide._fixations import gaze_angles as gaze_angles
from jaxabs.glide._from_recording import RecordingResult as RecordingResult
from jaxabs.glide._from_recording import from_recording as from_recording
from jaxabs.glide._from_recording import undistort_gaze as undistort_gaze
from jaxabs.glide._geometry import SlamCalibration as SlamCalibration
from jaxabs.glide._geometry import TagPose as TagPose
from jaxabs.glide._geometry import apply_similarity as apply_similarity
from jaxabs.glide._geometry import calibrate_slam as calibrate_slam
from jaxabs.glide._geometry import detect_tag_poses as detect_tag_poses
from jaxabs.glide._geometry import look_at as look_at
from jaxabs.glide._geometry import project_points as project_points
from jaxabs.glide._geometry import ray_to_plane as ray_to_plane
from jaxabs.glide._geometry import tag_object_points as tag_object_points
from jaxabs.glide._geometry import umeyama as umeyama
from jaxabs.glide._headpose import HeadPoses as HeadPoses
from jaxabs.glide._headpose import estimate_head_poses as estimate_head_poses
from jaxabs.glide._headpose import pose_from_tags as pose_from_tags
from jaxabs.glide._headpose import poses_at as poses_at
from jaxabs.glide._infer import infer_segments as infer_segments
from jaxabs.glide._infer_is_dp import DPCellProposal as DPCellProposal
from jaxabs.glide._infer_mixture import MixtureConfig as MixtureConfig
from jaxabs.glide._infer_mixture import density_peaks as density_peaks
from jaxabs.glide._instances import Appearance as Appearance
from jaxabs.glide._instances import InstanceModels as InstanceModels
from jaxabs.glide._instances import learn_instances as learn_instances
from jaxabs.glide._localise import fit_diagonal_normal as fit_diagonal_normal
from jaxabs.glide._localise import localise as localise
from jaxabs.glide._model import cuts_from_proportions as cuts_from_proportions
from jaxabs.glide._model import fixation_model as fixation_model
from jaxabs.glide._model import pair_prefix as pair_prefix
from jaxabs.glide._model import segmentation_loglik as segmentation_loglik
from jaxabs.glide._pipeline import calibrate_from_tags as calibrate_from_tags
from jaxabs.glide._pipeline import camera_pose_from_tags as camera_pose_from_tags
from jaxabs.glide._pipeline import correct_parallax as correct_parallax
from jaxabs.glide._pipeline import fixations_from_gaze as fixations_from_gaze
from jaxabs.glide._pipeline import surface_heights as surface_heights
from jaxabs.glide._planner import BUILDING_AREA as BUILDING_AREA
from jaxabs.glide._planner import Plan as Plan
from jaxabs.glide._planner import TowerTask as TowerTask
from jaxabs.glide._planner import cube_location as cube_location
from jaxabs.glide._planner import enumerate_plans as enumerate_plans
from jaxabs.glide._planner import location_group as location_group
from jaxabs.glide._planner import plan_log_prior as plan_log_prior
from jaxabs.glide._rates import Rates as Rates
from jaxabs.glide._rates import fit_rates as fit_rates
from jaxabs.glide._recording import FORMATS as FORMATS
from jaxabs.glide._recording import Intrinsics as Intrinsics
from jaxabs.glide._recording import Recording as Recording
from jaxabs.glide._recording import RecordingError as RecordingError
from jaxabs.glide._recording import TrackerFixations as TrackerFixations
from jaxabs.glide._recording import detect_format as detect_format
from jaxabs.glide._recording import read_recording as read_recording
from jaxabs.glide._segmentation import CutMarginals as CutMarginals
from jaxabs.glide._segmentation import ImportanceSamples as ImportanceSamples
from jaxabs.glide._segmentation import MixtureFit as MixtureFit
from jaxabs.glide._segmentation import Segmentation as Segmentation
from jaxabs.glide._segmentation import labels_from_cuts as labels_from_cuts
from jaxabs.glide._simulate import Demo as Demo
from jaxabs.glide._simulate import DemoConfig as DemoConfig
from jaxabs.glide._simulate import SceneConfig as SceneConfig
from jaxabs.glide._simulate import simulate as simulate
from jaxabs.glide._synthetic_recording import SyntheticRecording as SyntheticRecording
from jaxabs.glide._synthetic_recording import synthetic_recording as synthetic_recording
from jaxabs.glide._write_recording import write_recording as write_recording

__all__ = [
    "Appearance", "BUILDING_AREA", "FORMATS", "Intrinsics", "Recording", "RecordingError",
    "TrackerFixations", "Fixations", "detect_fixations", "fixations_of", "gaze_angles",
    "detect_format", "read_recording", "write_recording", "RecordingResult", "from_recording",
    "undistort_gaze", "HeadPoses", "estimate_head_poses", "pose_from_tags", "poses_at",
    "SyntheticRecording", "synthetic_recording", "ChainResult", "CutMarginals",
    "DPCellProposal", "Demo",
    "DemoConfig", "ImportanceSamples", "InstanceModels", "MixtureFit",
    "MixtureConfig", "Plan", "Rates", "SceneConfig", "SegmentScores", "Segmentation",
    "SlamCalibration", "TagPose", "TowerTask", "apply_similarity", "calibrate_from_tags",
    "calibrate_slam", "camera_pose_from_tags", "correct_parallax", "chain_forward_backward",
    "chain_log_z", "chain_sample", "chain_score",
    "chain_viterbi", "cube_location", "cuts_from_proportions", "density_peaks",
    "detect_tag_poses", "engine", "enumerate_plans", "fit_diagonal_normal", "fit_rates",
    "fixation_model", "fixations_from_gaze", "infer_segments", "labels_from_cuts",
    "learn_instances", "localise", "location_group", "look_at", "pair_prefix",
    "plan_log_prior", "project_points", "ray_to_plane", "segmentation_loglik", "simulate",
    "surface_heights", "tag_object_points", "thesis_scores", "umeyama",
]
