"""The measurement side of point tables: the identified frames in words, predictions per
point, and point errors in the measuring frame."""

from __future__ import annotations

import csv
import io

import numpy as np

from calib.tables.posetable import PoseTable
from calib.utils import se3


def frames_summary(model, params) -> list[str]:
    """Lines naming the identified registration and tool points (none for pose data)."""
    lines = []
    for e in model.effects:
        p = params[model.slice_of(e.label)]
        if e.name == "registration":
            xyz, rpy = se3.xyz_rpy_from_transform(e.T_meas_base(p))
            lines.append("registration T_meas_base: xyz " + " ".join(f"{v:.3f}" for v in xyz)
                         + " mm, rpy " + " ".join(f"{v:.4f}" for v in np.degrees(rpy)) + " deg")
        elif e.name == "tool-points":
            pts = "; ".join(f"{i}: " + " ".join(f"{v:.3f}" for v in t)
                            for i, t in e.positions_mm(p).items())
            lines.append(f"tool points in the measured frame (mm): {pts}")
    return lines


def expand_to_points(table: PoseTable, tool) -> tuple[PoseTable, list[str]]:
    """The rows to predict and the point ids of the table the model does not have: a point
    table's rows of the model's tool points; a configurations table once per tool point of
    ``tool`` (a bound :class:`~calib.effects.ToolPoints`)."""
    ids = list(tool.positions_mm(np.zeros(len(tool.parameters(None)))))
    if table.point is not None and any(table.point):
        keep = np.array([p in ids for p in table.point])
        other = sorted({p for p in table.point if p and p not in ids})
        return table.subset(np.flatnonzero(keep)), other
    idx = np.repeat(np.arange(table.n), len(ids))
    rows = table.subset(idx)
    return PoseTable(config=rows.config, seq=rows.seq, q_rad=rows.q_rad, load_kg=rows.load_kg,
                     time_s=rows.time_s, source=table.source, point=tuple(ids * table.n)), []


def predicted_points_text(rows: PoseTable, xyz_mm: np.ndarray) -> str:
    """CSV ``config, point, x_mm, y_mm, z_mm`` (measuring frame), one row per point."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["config", "point", "x_mm", "y_mm", "z_mm"])
    for i in range(rows.n):
        w.writerow([rows.config[i], rows.point[i], *(f"{v:.6f}" for v in xyz_mm[i])])
    return buf.getvalue()


def point_errors_mm(cal, table: PoseTable, point: str | None = None) -> np.ndarray:
    """Errors ``measured - predicted`` (m, 3) in the measuring frame (mm) of the point rows
    of ``table`` (only point ``point`` if given)."""
    keep = table.is_point if point is None else np.array([p == point for p in table.point])
    rows = table.subset(np.flatnonzero(keep))
    return rows.T_0_K[:, :3, 3] - cal.predict(rows)[:, :3, 3]


def norm_rmse_mm(errors_mm: np.ndarray) -> float:
    """``sqrt(mean |e|^2)`` (mm): FIGAROH's "norm RMSE" of a point's position error."""
    return float(np.sqrt(np.mean(np.sum(np.asarray(errors_mm) ** 2, axis=1))))


def only_points(table: PoseTable, ids) -> PoseTable:
    """The rows of ``table`` that measure the tool points ``ids`` (a list of ids)."""
    keep = set(str(i) for i in ids)
    return table.subset(np.flatnonzero([p in keep for p in (table.point or ())]))


def fit_points(robot, table: PoseTable, geometry: str, effects=None, chebyshev: bool = False,
               **options):
    """Calibrate ``robot`` on a point table at a ``geometry`` level (registration, offsets,
    full), reduced to its identifiable parameters; ``effects`` as in ``build_model``."""
    from calib.calibration import build_model, calibrate

    model = build_model(robot, effects, chebyshev=chebyshev, geometry=geometry, data=table)
    return calibrate(robot, table, model=model, reduce=True, **options)
