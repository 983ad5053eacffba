"""The real TIAGo sessions (FIGAROH's mocap protocol) as the tests and benchmarks load them.

Data: tests/data/tiago (37 training and 62 validation postures, four points of a marker
body, the URDF; README there). :func:`score` is FIGAROH's figure: the norm RMSE of point BL
(point 1), ``sqrt(mean |e|^2)`` in mm.
"""

from __future__ import annotations

from pathlib import Path

from calib.measurement import norm_rmse_mm, point_errors_mm
from calib.robot.urdf import read_urdf
from calib.robot.urdf_convert import robot_from_urdf
from calib.tables.importers import read_figaroh

DATA = Path(__file__).resolve().parents[2] / "tests" / "data" / "tiago"
TRAIN = DATA / "qualisys_2021-11-30_static_postures.csv"
VALIDATION = DATA / "qualisys_2021-11-26_static_postures.csv"
#: FIGAROH's published figures (norm RMSE of point BL, mm): training, 11-26
#: the geometry rows are plain least squares, as FIGAROH fits (the default Huber loss leaves
#: out the postures that show the missing effects: 2.52 / 3.74 mm for full, 4 points)
PLAIN = "linear"
FIGAROH = {"registration": (9, 3.37, 4.87), "offsets": (14, 2.88, 4.23), "full": (31, 1.64, 3.07)}


def load():
    """(robot, training table, validation table) of the TIAGo arm (point tables)."""
    urdf = read_urdf(DATA / "tiago_arm.urdf")
    robot = robot_from_urdf(urdf.chain("base_footprint", "wrist_ft_tool_link"))
    return robot, read_figaroh(TRAIN, urdf), read_figaroh(VALIDATION, urdf)


def score(cal, train, validation) -> tuple[float, float]:
    """Norm RMSE of point BL (mm) on the training and the validation session."""
    return tuple(norm_rmse_mm(point_errors_mm(cal, t, point="1")) for t in (train, validation))
