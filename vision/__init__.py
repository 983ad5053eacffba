"""elastocal.vision: image folders to marker poses, and camera calibration from board images.

Modules:

- ``average``: Multi-frame averaging of one marker in one configuration;
- ``board``: Calibration boards (``board.json``): ChArUco and plain chessboards;
- ``board_poses``: Board poses from a folder of images with a calibrated camera, with
  covariance (the everyday hand-eye);
- ``bundle``: Intrinsic calibration from planar-board observations: OpenCV start, own
  bundle refinement with covariance, outlier frames, projection uncertainty;
- ``camera``: Pinhole camera with Brown-Conrady distortion, stored as ``camera.json``;
- ``corners``: Unbiased marker corners from the four edges of the black square (partial-
  area method);
- ``detect``: Coarse-to-fine marker detection on full frames;
- ``folder``: Image folders to marker poses: one configuration (:func:`process_config`, a
  pure function of picklable arguments, usable from a process pool or Dask) and a whole
  dataset (:func:`process_dataset` / :func:`process_images`, parallel over
  configurations);
- ``gate``: Self-consistency gate of the edge corners, and the corner route it selects;
- ``intrinsics``: Camera intrinsics from a folder of board images (``elastocal
  intrinsics``);
- ``markers``: Marker definitions (``markers.json``) and the marker frame convention;
- ``misfit``: the intrinsics' model misfit: the difference to a richer model, in the
  covariance and the projection-uncertainty map;
- ``pose``: Marker pose from its four corners: IPPE_SQUARE (both planar solutions) +
  Gauss-Newton refinement in ideal pixels, flip detection, covariance from the corner
  covariance, and pycolmap's absolute pose as an independent second backend;
- ``repeatability``: Pooled repeatability: one frame-to-frame scatter per marker, from all
  configurations;
- ``response``: The camera's measured response: digital numbers against light, to
  linearise frames;
- ``unverified``: ``noise-unverified`` markers over a configuration's frames: pooled
  asymmetry evidence, the response bias added once to the averaged pose;
- ``xcorner``: Unbiased chessboard (X-) corners: least-squares fit of a blurred two-line
  corner model.

Names are imported on first use (see :mod:`calib.utils.lazy`).
"""

from calib.utils.lazy import attach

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
    "GateLimits": ".gate",
    "GateValues": ".gate",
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
    "edge_gate": ".gate",
    "paper_camera": ".camera",
    "process_config": ".folder",
    "process_dataset": ".folder",
    "process_images": ".folder",
    "refine_corners": ".corners",
    "solve_planar": ".pose",
    "solve_pycolmap": ".pose",
    "solve_square": ".pose",
})
