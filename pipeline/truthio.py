"""Reading the ground truth of a synthetic dataset (``truth/``), for validation only.

Nothing in vision, handeye or the identifier reads this; the pipeline's validation stage
uses it to apply compensated commands to the *true* arm, as the paper's Fig. 15 does with
the real one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib.utils.errors import InputError
from calib.utils.fileio import read_json


def has_truth(dataset_dir) -> bool:
    return (Path(dataset_dir) / "truth" / "truth.json").is_file()


def load_true_robot(dataset_dir):
    """The :class:`synthetic_images.truth.TrueRobot` of a synthetic dataset."""
    from synthetic_images.truth import TrueRobot

    try:  # planted effects register themselves on import
        from synthetic_images import planted  # noqa: F401
    except ImportError:
        pass
    path = Path(dataset_dir) / "truth" / "truth.json"
    d = read_json(path, "ground truth")
    try:
        return TrueRobot.from_dict(d["truth"], source=str(path))
    except ValueError as e:
        raise InputError(str(e), path=path) from e
    except KeyError as e:
        raise InputError(f"ground truth without the key {e}", path=path) from e


def measured_frame_convention(dataset_dir) -> np.ndarray:
    """Constant ``X`` with ``T_0_K(convention) = T_0_K(true) @ X`` (4x4).

    The tracker sees the joint axes but neither ``d_K`` nor the zero of ``theta_K``, so the
    hand-eye F_K is the true one turned by ``-phi`` about and shifted by ``-delta`` along
    Z_K (phi, delta at the tracker's set-up configuration; truth/tracker_truth.json). The
    identified model lives in that frame; compare true poses after this transform.
    Identity when the dataset has no tracker truth or no tracker files (then the flange
    frame is the nominal one and the comparison carries the design error of ``T_K_m1``
    about and along Z_K that the identification put into ``z0_K`` and ``d_K``).
    """
    from calib.utils import se3

    d = Path(dataset_dir)
    tpath = d / "truth" / "tracker_truth.json"
    if not tpath.is_file() or not (d / "tracker" / "tracker.json").is_file():
        return np.eye(4)
    tt = read_json(tpath, "tracker truth")
    setup = read_json(d / "tracker" / "tracker.json", "tracker file").get("setup_config")
    phi = tt["theta_K_minus_command_rad"]
    phi = float(phi[setup] if isinstance(phi, dict) else phi)
    delta = float(tt["d_K_minus_nominal_mm"])
    return se3.make_T(se3.rot_z(-phi)) @ se3.make_T(p=[0.0, 0.0, -delta])
