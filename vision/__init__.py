"""elastocal.vision: image folders to marker poses (camera model, marker detection,
unbiased edge-based corners, PnP, multi-frame averaging, folder processing)."""

from .average import AveragedPose, FrameCorners, average_marker, average_target
from .camera import Camera, paper_camera
from .corners import EdgeCorners, RefinementError, refine_corners
from .detect import DetectorSettings, FrameDetections, MarkerDetector, MarkerObservation
from .folder import (
    ConfigResult,
    Issue,
    PosesCam,
    VisionResult,
    process_config,
    process_dataset,
    process_images,
    read_poses_cam,
)
from .markers import MarkerDef, MarkerSet, default_markers
from .pose import PoseSolution, SquarePose, solve_planar, solve_pycolmap, solve_square

__all__ = [
    "AveragedPose", "Camera", "ConfigResult", "DetectorSettings", "EdgeCorners", "FrameCorners",
    "FrameDetections", "Issue", "MarkerDef", "MarkerDetector", "MarkerObservation", "MarkerSet",
    "PoseSolution", "PosesCam", "RefinementError", "SquarePose", "VisionResult",
    "average_marker", "average_target", "default_markers", "paper_camera", "process_config",
    "process_dataset", "process_images", "read_poses_cam", "refine_corners", "solve_planar",
    "solve_pycolmap", "solve_square",
]
