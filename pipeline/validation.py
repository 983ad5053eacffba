"""How good is a calibration on configurations it never saw? (the validate stage's figures)

Three views, each for every identification method and for the model before calibration
(nominal), after one linear step and after convergence:

- **measured** (any dataset with validation images): predicted vs measured pose of the
  held-out configurations;
- **compensated, true arm** (synthetic datasets, like the paper's Fig. 15): target poses of
  the held-out configurations are turned into compensated joint commands (classified
  compensation, paper Step 6; also the full-model IK for the result method) and sent to the
  *true* arm; the error is where it really goes;
- **held-out payloads** (three or more loads): leave an interior load out, then predict it
  with the paper's per-load interpolation (eq. 26) and with one joint fit across loads
  (``payload`` effect).

Every error block is ``{"pos_mm": summary_stats(...), "rot_rad": summary_stats(...)}``.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from calib.utils.errors import ElastocalError

log = logging.getLogger(__name__)

STAGE_LABELS = ("nominal", "one step", "converged")
INTERPOLATION = "per-load interpolation (eq. 26)"
JOINT_FIT = "joint fit (payload effect)"


def summary_stats(values) -> dict:
    """Statistics of a set of errors in any one unit (the caller's key names the unit):
    ``n``, ``median``, quartiles ``q1``/``q3``, 95th percentile ``p95``, ``max`` and ``rms``
    of the finite values; ``{"n": 0}`` when there are none."""
    e = np.asarray(values, dtype=float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {"n": 0}
    q1, med, q3, p95 = np.percentile(e, [25, 50, 75, 95])
    return {"n": int(e.size), "median": float(med), "q1": float(q1), "q3": float(q3),
            "p95": float(p95), "max": float(e.max()), "rms": float(np.sqrt(np.mean(e**2)))}


def position_errors_mm(T_a, T_b) -> np.ndarray:
    """Distance (n,) mm between the origins of two pose stacks (n, 4, 4)."""
    return np.linalg.norm(T_a[:, :3, 3] - T_b[:, :3, 3], axis=1)


def rotation_errors_rad(T_a, T_b) -> np.ndarray:
    """Angle (n,) rad of the relative rotation of two pose stacks (n, 4, 4)."""
    from calib.utils import se3

    return np.linalg.norm(se3.pose_error(T_a, T_b)[:, 3:], axis=1)


def rows_by_load(table, loads) -> dict[float, np.ndarray]:
    """Row indices of ``table`` per payload (kg) of ``loads``."""
    return {m: np.flatnonzero(np.isclose(table.load_kg, m, atol=1e-9)) for m in loads}


def variants(cal) -> dict[str, np.ndarray]:
    """Parameters of a Calibration by stage label: nominal, one step (when recorded),
    converged."""
    out = {"nominal": cal.model.zeros()}
    if cal.first_step is not None:
        out["one step"] = cal.first_step
    out["converged"] = cal.params
    return out


def _error_block(T_pred: list, T_ref: list) -> dict:
    pe = np.concatenate([position_errors_mm(a, b) for a, b in zip(T_pred, T_ref)])
    re = np.concatenate([rotation_errors_rad(a, b) for a, b in zip(T_pred, T_ref)])
    return {"pos_mm": summary_stats(pe), "rot_rad": summary_stats(re),
            "pos_errors_mm": pe.tolist()}


def measured_holdout(per_method, val, loads) -> dict:
    """Errors of predicted vs measured held-out poses ``val`` (a PoseTable), per method
    (``per_method``: method -> kg -> Calibration) and stage label."""
    out = {}
    rows = rows_by_load(val, loads)
    for method, per_load in per_method.items():
        res = {}
        for label in STAGE_LABELS:
            pred, ref = [], []
            for m, idx in rows.items():
                params = variants(per_load[m]).get(label) if m in per_load else None
                if idx.size == 0 or params is None:
                    continue
                sub = val.subset(idx)
                pred.append(per_load[m].model.predict(params, sub))
                ref.append(sub.T_0_K)
            if pred:
                res[label] = _error_block(pred, ref)
        out[method] = res
    return out


def _compensated(cal, params, sub, comp: str, true_robot, X) -> tuple[np.ndarray, int]:
    """True-arm poses (n, 4, 4) for the compensated commands of targets ``sub``, and the
    number of targets the inverse kinematics did not reach."""
    from calib.design.compensation import compensate

    cr = compensate((cal.model, params), sub, method=comp)
    cmds = replace(sub, q_rad=cr.q_cmd_rad, T_0_K=None)
    return true_robot.flange_poses(cmds) @ X, int((~cr.ok).sum())


def _compensated_block(method, per_load, rows, targets, label, comp, true_robot,
                       X) -> dict | None:
    """Error block of one method and stage label over every payload, or None."""
    base = "converged" if label.startswith("converged") else label
    pred, ref, failed = [], [], 0
    for m, idx in rows.items():
        params = variants(per_load[m]).get(base) if m in per_load else None
        if idx.size == 0 or params is None:
            continue
        sub = targets.subset(idx)
        try:
            T, n_failed = _compensated(per_load[m], params, sub, comp, true_robot, X)
        except ElastocalError as e:
            log.warning("compensation %s/%s failed: %s", method, label, e)
            failed += idx.size
            continue
        pred.append(T)
        ref.append(sub.T_0_K)
        failed += n_failed
    if not pred:
        return None
    return {**_error_block(pred, ref), "ik_failed": failed}


def compensated_on_true_arm(per_method, targets, true_robot, result_method: str,
                            X=None) -> dict:
    """Send compensated commands for ``targets`` (true poses, already in the measured-frame
    convention of the pose table: ``T_true @ X``, X 4x4) to the true arm; errors per method
    and stage label (classified compensation; also full-model IK for ``result_method``)."""
    X = np.eye(4) if X is None else X
    loads = sorted({float(np.round(m, 9)) for m in targets.load_kg})
    rows = rows_by_load(targets, loads)
    out = {}
    for method, per_load in per_method.items():
        kinds = [(lab, "classified") for lab in STAGE_LABELS]
        if method == result_method:
            kinds.append(("converged (full-model IK)", "full"))
        res = {}
        for label, comp in kinds:
            block = _compensated_block(method, per_load, rows, targets, label, comp,
                                       true_robot, X)
            if block is not None:
                res[label] = block
        out[method] = res
    return out


def _heldout_measured(routes, poses, val, m_out) -> dict:
    """Position errors of every measured pose at the held-out load (calibration and
    validation rows) per route (label -> (model, params))."""
    meas = [t.subset(np.isclose(t.load_kg, m_out)) for t in (poses, val) if t is not None]
    meas = [t for t in meas if t.n]
    if not meas:
        return {}
    return {label: summary_stats(np.concatenate(
                [position_errors_mm(model.predict(p, t), t.T_0_K) for t in meas]))
            for label, (model, p) in routes.items()}


def _heldout_true_arm(routes, targets, true_robot, m_out, X) -> dict:
    """The same (full-model) compensation for every route, so that only the route differs."""
    from calib.design.compensation import compensate

    tg = targets.subset(np.isclose(targets.load_kg, m_out))
    if not tg.n:
        return {}
    out = {}
    for label, src in routes.items():
        cr = compensate(src, tg, method="full")
        T = true_robot.flange_poses(replace(tg, q_rad=cr.q_cmd_rad, T_0_K=None)) @ X
        out[label] = summary_stats(position_errors_mm(T, tg.T_0_K))
    return out


def heldout_loads(robot, per_load, poses, val, targets, true_robot, order, effects,
                  X=None) -> dict:
    """Leave each interior load of ``per_load`` (kg -> Calibration of the result method)
    out: per-load interpolation (eq. 26) vs one joint fit on the other loads, checked on
    the measured poses (``poses``, ``val``) and, with ``true_robot``, on the true arm."""
    from calib.calibration import calibrate
    from calib.design.multiload import MultiLoadCalibration

    X = np.eye(4) if X is None else X
    loads = sorted(per_load)
    if len(loads) < 3:
        return {}
    out = {}
    for m_out in loads[1:-1]:
        train = [m for m in loads if m != m_out]
        ml = MultiLoadCalibration.from_calibrations([per_load[m] for m in train])
        sub_poses = poses.subset(np.isin(np.round(poses.load_kg, 9), train))
        joint = calibrate(robot, sub_poses, "payload" + ("," + effects if effects else ""),
                          order=order)
        routes = {INTERPOLATION: (ml.model, ml.params_at(m_out)),
                  JOINT_FIT: (joint.model, joint.params)}
        res = {"train_loads_kg": train}
        measured = _heldout_measured(routes, poses, val, m_out)
        if measured:
            res["measured"] = measured
        if targets is not None and true_robot is not None:
            true_arm = _heldout_true_arm(routes, targets, true_robot, m_out, X)
            if true_arm:
                res["compensated_true_arm"] = true_arm
        out[f"{m_out:g}"] = res
    return out
