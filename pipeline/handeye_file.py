"""The hand-eye stage's ``handeye.json``: the tracker route's file (``elastocal handeye``
format), or, without tracker files, the fallback written here: ``^cT_0`` from the camera's
view of marker-2 and the design value of ``^KT_m1``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib.utils.errors import InputError
from calib.utils.fileio import read_json


def fallback_handeye(setup_path: Path, poses_cam_path: Path) -> dict:
    """``T_c_0`` from the camera's view of marker-2 (chordal mean over configurations) and
    the design value of ``T_K_m1`` (both 4x4, mm), as the JSON-able dict of a fallback
    ``handeye.json``."""
    from calib.utils import se3
    from handeye.poses_cam import read_poses_cam

    setup = read_json(setup_path, "set-up file")
    pc = read_poses_cam(poses_cam_path)
    Ts = [p.T_c_m for p in pc.by_role("marker-2").values() if p.ok]
    if not Ts:
        raise InputError("there are no tracker files and no configuration shows marker-2: "
                         "the camera-to-base transform cannot be found", path=poses_cam_path)
    Ts = np.array(Ts)
    T_c_m2 = se3.make_T(se3.chordal_mean_rotation(Ts[:, :3, :3]), Ts[:, :3, 3].mean(0))
    T_c_0 = T_c_m2 @ np.array(setup["T_m2_0"], dtype=float)
    return {"fallback": True, "T_c_0": T_c_0.tolist(),
            "T_K_m1": np.array(setup["T_K_m1_nominal"], dtype=float).tolist(),
            "n_marker2_views": int(len(Ts))}


def read_transforms(path: Path, k: int):
    """The :class:`handeye.result.HandEyeTransforms` of a hand-eye stage's file (tracker
    result or fallback; ``k`` joints); a fallback has no covariance (NaN) and is untrusted."""
    from handeye.result import HandEyeTransforms, load_handeye

    d = read_json(path, "hand-eye file")
    if d.get("fallback"):
        return HandEyeTransforms(np.array(d["T_c_0"]), np.array(d["T_K_m1"]),
                                 np.full((12, 12), np.nan), k, "marker-2 (fallback)",
                                 False, str(path))
    return load_handeye(path)
