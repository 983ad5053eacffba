"""Measurement tables: where a pose table or a point table is read and written.

Modules:

- ``posetable``: pose and configuration tables (CSV; :func:`read_pose_table`,
  :func:`write_pose_table`, :class:`PoseTable`), the format of docs/DATASET.md;
- ``pointtable``: point tables (tool points from a motion-capture system or a tracker);
- ``importers``: common exports (FIGAROH's wide CSV, ...) into the point-table format;
- ``figaroh_poses``: FIGAROH's eye-in-hand files as pose rows in a measuring frame;
- ``mocap``: motion-capture body poses: one tracked body in another body's frame;
- ``robot_tables``: the tables of one robot: which reader and writer fit it;
- ``cells``: CSV cells to numbers, with errors that name the file, row and column.

Names are imported on first use (see :mod:`calib.utils.lazy`).
"""

from calib.utils.lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "PoseTable": ".posetable",
    "read_pose_table": ".posetable",
    "write_pose_table": ".posetable",
    "read_point_table": ".pointtable",
    "write_point_table": ".pointtable",
    "read_figaroh": ".importers",
    "read_wide": ".importers",
    "read_measurements": ".robot_tables",
    "write_configurations": ".robot_tables",
})
