"""The robot: the nominal MDH arm, its kinematics, URDF import/export and inverse kinematics.

Modules:

- ``nominal``: :class:`Robot` (MDH parameters, joint limits, tool), robot.toml read/write,
  the paper's 8- and 12-joint arms;
- ``kinematics``: batched MDH forward kinematics and the twist Jacobian (paper eq. 1-4);
- ``urdf``: read a URDF, pick the chain from a base link to a tip link;
- ``urdf_convert``: a URDF chain to the MDH robot (and back);
- ``urdf_export``: write a calibration back into the user's URDF;
- ``ik``: damped least-squares inverse kinematics, vectorised over targets.

Names are imported on first use (see :mod:`calib.utils.lazy`).
"""

from calib.utils.lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "Robot": ".nominal",
    "load_robot": ".nominal",
    "save_robot": ".nominal",
    "paper8_robot": ".nominal",
    "paper12_robot": ".nominal",
    "forward_kinematics": ".kinematics",
    "frames_and_jacobian": ".kinematics",
    "read_urdf": ".urdf",
    "robot_from_urdf": ".urdf_convert",
    "load_robot_description": ".urdf_convert",
    "export_urdf": ".urdf_export",
    "solve_ik": ".ik",
})
