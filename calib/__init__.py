"""elastocal.calib: kinematics, the elasto-geometric model, identification and the model lab.

Main entry points::

    from calib import load_robot, read_pose_table, calibrate, Calibration, Model
"""

from .calibration import Calibration, build_model, calibrate, position_errors_mm
from .errors import ElastocalError, IdentifiabilityError, InputError
from .model import Model
from .posetable import PoseTable, read_pose_table, write_pose_table
from .robot import Robot, load_robot, paper8_robot, paper12_robot, save_robot

__all__ = [
    "Calibration",
    "ElastocalError",
    "IdentifiabilityError",
    "InputError",
    "Model",
    "PoseTable",
    "Robot",
    "build_model",
    "calibrate",
    "load_robot",
    "paper12_robot",
    "paper8_robot",
    "position_errors_mm",
    "read_pose_table",
    "save_robot",
    "write_pose_table",
]
