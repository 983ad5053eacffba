"""elastocal.handeye: laser-tracker geometry, joint axes, F_K, ``T_K_m1`` and ``T_c_0``.

Python API (for the pipeline):

- :func:`compute_handeye` ``(dataset_dir, poses_cam, options, markers) -> HandEyeResult``
  (``markers``: the marker definitions, e.g. a ``vision.MarkerSet``, passed in: this
  package imports only calib); ``result.transforms()`` gives what the pose table needs,
  ``result.save(path)`` writes handeye.json, :func:`load_handeye` reads it back.
- :func:`pose_table` ``(configs, poses_cam, transforms, robot) -> PoseTableResult``.
- :func:`read_tracker`, :func:`read_poses_cam`, the fits in :mod:`handeye.geometry`,
  :func:`fit_marker_frame`, :func:`classic_hand_eye`.
- the trust checks (:class:`Check`, :class:`TrustPolicy`; docs/handeye.md, "Trust").
- the everyday hand-eye (eye-in-hand / eye-to-hand, AX = ZB with covariances):
  :func:`solve_everyday` (:mod:`handeye.everyday`), its pose files in
  :mod:`handeye.everyday_io`, its camera poses as measuring-frame pose rows for
  ``calibrate`` in :mod:`handeye.pose_rows`.
- :mod:`handeye.uncertainty` (the chain's uncertainty from its independent inputs),
  :mod:`handeye.plots` (the trust figure)."""

from calib.utils.lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "AxisFit": ".geometry",
    "CamPose": ".poses_cam",
    "Check": ".trust",
    "CircleFit": ".geometry",
    "ClassicResult": ".classic",
    "DegenerateFitError": ".geometry",
    "Estimate": ".result",
    "HandEyeOptions": ".chain",
    "HandEyeResult": ".result",
    "HandEyeTransforms": ".result",
    "JointAxis": ".axes",
    "LastFrame": ".axes",
    "LineFit": ".geometry",
    "MarkerFrameFit": ".markerframe",
    "PlaneFit": ".geometry",
    "PoseTableResult": ".posechain",
    "PosesCam": ".poses_cam",
    "RigidFit": ".geometry",
    "ShortArcError": ".axes",
    "TrackerData": ".trackerfile",
    "TrustPolicy": ".trust",
    "classic_hand_eye": ".classic",
    "common_normal": ".geometry",
    "compute_handeye": ".chain",
    "solve_everyday": ".everyday",
    "fit_circle": ".geometry",
    "fit_coaxial_circles": ".geometry",
    "fit_line": ".geometry",
    "fit_marker_frame": ".markerframe",
    "fit_plane": ".geometry",
    "fit_rigid": ".geometry",
    "joint_axis": ".axes",
    "load_handeye": ".result",
    "load_setup": ".chain",
    "mdh_last_frame": ".axes",
    "pose_table": ".posechain",
    "read_poses_cam": ".poses_cam",
    "read_tracker": ".trackerfile",
    "solve_handeye": ".chain",
    "write_poses_cam": ".poses_cam",
})
