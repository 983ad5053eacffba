"""elastocal.calib: kinematics, the elasto-geometric model, identification and the model lab.

Main entry points::

    from calib import load_robot, read_pose_table, calibrate, Calibration, Model

Names are imported on first use, so that ``elastocal --help`` and light commands start
without loading SciPy.
"""

from calib.utils.lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "Calibration": ".calibration",
    "build_model": ".calibration",
    "calibrate": ".calibration",
    "position_errors_mm": ".calibration",
    "ElastocalError": ".errors",
    "IdentifiabilityError": ".errors",
    "InputError": ".errors",
    "Model": ".model",
    "PoseTable": ".posetable",
    "read_pose_table": ".posetable",
    "write_pose_table": ".posetable",
    "Robot": ".robot",
    "load_robot": ".robot",
    "paper8_robot": ".robot",
    "paper12_robot": ".robot",
    "save_robot": ".robot",
})
