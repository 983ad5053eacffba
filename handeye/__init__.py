"""elastocal.handeye: laser-tracker geometry, joint axes, F_K, ``T_K_m1`` and ``T_c_0``.

Python API (for the pipeline):

- :func:`compute_handeye` ``(dataset_dir, poses_cam) -> HandEyeResult``;
  ``result.transforms()`` gives what the pose table needs, ``result.save(path)`` writes
  handeye.json, :func:`load_handeye` reads it back.
- :func:`pose_table` ``(configs, poses_cam, transforms, robot) -> PoseTableResult``.
- :func:`read_tracker`, :func:`read_poses_cam`, the fits in :mod:`handeye.geometry`,
  :func:`fit_marker_frame`, :func:`classic_hand_eye`.
"""

from .axes import JointAxis, LastFrame, ShortArcError, joint_axis, mdh_last_frame
from .chain import HandEyeOptions, compute_handeye, load_setup, solve_handeye
from .classic import ClassicResult, classic_hand_eye
from .geometry import (
    AxisFit,
    CircleFit,
    DegenerateFitError,
    LineFit,
    PlaneFit,
    RigidFit,
    common_normal,
    fit_circle,
    fit_coaxial_circles,
    fit_line,
    fit_plane,
    fit_rigid,
)
from .markerframe import MarkerFrameFit, fit_marker_frame
from .posechain import PoseTableResult, pose_table
from .poses_cam import CamPose, PosesCam, read_poses_cam, write_poses_cam
from .result import Estimate, HandEyeResult, HandEyeTransforms, load_handeye
from .trackerfile import TrackerData, read_tracker

__all__ = [
    "AxisFit", "CamPose", "CircleFit", "ClassicResult", "DegenerateFitError", "Estimate",
    "HandEyeOptions", "HandEyeResult", "HandEyeTransforms", "JointAxis", "LastFrame",
    "LineFit", "MarkerFrameFit", "PlaneFit", "PoseTableResult", "PosesCam", "RigidFit",
    "ShortArcError", "TrackerData", "classic_hand_eye", "common_normal", "compute_handeye",
    "fit_circle", "fit_coaxial_circles", "fit_line", "fit_marker_frame", "fit_plane",
    "fit_rigid", "joint_axis", "load_handeye", "load_setup", "mdh_last_frame", "pose_table",
    "read_poses_cam", "read_tracker", "solve_handeye", "write_poses_cam",
]
