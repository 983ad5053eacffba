"""elastocal.vision: image folders to marker poses (camera model, marker detection,
unbiased edge-based corners, PnP, multi-frame averaging, folder processing; intrinsic
calibration from board images)."""

from calib.lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "AveragedPose": ".average",
    "Board": ".board",
    "IntrinsicsResult": ".intrinsics",
    "calibrate_intrinsics": ".intrinsics",
    "fit_xcorners": ".xcorner",
    "Camera": ".camera",
    "ConfigResult": ".folder",
    "DetectorSettings": ".detect",
    "EdgeCorners": ".corners",
    "FrameCorners": ".average",
    "FrameDetections": ".detect",
    "Issue": ".folder",
    "MarkerDef": ".markers",
    "MarkerDetector": ".detect",
    "MarkerObservation": ".detect",
    "MarkerSet": ".markers",
    "PoseSolution": ".pose",
    "RefinementError": ".corners",
    "SquarePose": ".pose",
    "VisionResult": ".folder",
    "average_marker": ".average",
    "average_target": ".average",
    "default_markers": ".markers",
    "paper_camera": ".camera",
    "process_config": ".folder",
    "process_dataset": ".folder",
    "process_images": ".folder",
    "refine_corners": ".corners",
    "solve_planar": ".pose",
    "solve_pycolmap": ".pose",
    "solve_square": ".pose",
})
