"""elastocal.calib: kinematics, the elasto-geometric model, identification and the model lab.

The library, by concept (each folder's ``__init__`` is its index):

- ``robot/``: the nominal robot, kinematics (eq. 1-4), URDF import and export, IK;
- ``tables/``: pose and point tables, where they are read and written; importers;
- ``model``: the elasto-geometric model (MDH errors + a sum of effects);
- ``effects/``: the library of physical effects, Chebyshev deflection (eq. 5-9) included;
- ``identify/``: the identification methods (the paper's M1-M3 and ours);
- ``calibration``: the public API around them (:func:`calibrate`) and model.json;
- ``design/``: measurement design (DETMAX), several payloads, compensation;
- ``lab/``: the model lab (loop, selection, diagnosis);
- ``utils/``: infrastructure every package may use (errors, file io, SE(3), threads).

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
    "ElastocalError": ".utils.errors",
    "IdentifiabilityError": ".utils.errors",
    "InputError": ".utils.errors",
    "Model": ".model",
    "PoseTable": ".tables.posetable",
    "read_pose_table": ".tables.posetable",
    "write_pose_table": ".tables.posetable",
    "Robot": ".robot.nominal",
    "load_robot": ".robot.nominal",
    "paper8_robot": ".robot.nominal",
    "paper12_robot": ".robot.nominal",
    "save_robot": ".robot.nominal",
})
