"""Validation stage: how good is the calibration on configurations it never saw?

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
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from calib.errors import ElastocalError
from calib.fileio import atomic_write_json

from . import stages as st
from .stage_impl import _robot, stats_mm
from .truthio import has_truth, load_true_robot, measured_frame_convention

log = logging.getLogger(__name__)

STAGE_LABELS = ("nominal", "one step", "converged")


def _pos_err(T_a, T_b) -> np.ndarray:
    return np.linalg.norm(T_a[:, :3, 3] - T_b[:, :3, 3], axis=1)


def _rot_err(T_a, T_b) -> np.ndarray:
    from calib import se3

    return np.linalg.norm(se3.pose_error(T_a, T_b)[:, 3:], axis=1)


def _by_load(table, loads):
    return {m: np.flatnonzero(np.isclose(table.load_kg, m, atol=1e-9)) for m in loads}


def _variants(cal):
    """(label, params) for nominal, one step and converged of a Calibration."""
    out = [("nominal", cal.model.zeros())]
    if cal.first_step is not None:
        out.append(("one step", cal.first_step))
    out.append(("converged", cal.params))
    return out


def _load_fits(ctx):
    from calib.calibration import Calibration

    ident = ctx.stage_dir("identify")
    summary = ctx.records["identify"].summary
    fits: dict[str, dict[float, Calibration]] = {}
    joint = None
    for f in summary["fits"]:
        if "path" not in f:
            continue
        cal = Calibration.load(ident / f["path"])
        if f["load_kg"] is None:
            joint = cal
        else:
            fits.setdefault(f["method"], {})[float(f["load_kg"])] = cal
    return fits, joint, summary


def measured_holdout(fits, val, loads) -> dict:
    """Position/rotation errors of predicted vs measured held-out poses."""
    out = {}
    rows = _by_load(val, loads)
    for method, per_load in fits.items():
        res = {}
        for label in STAGE_LABELS:
            pe, re = [], []
            for m, idx in rows.items():
                if idx.size == 0 or m not in per_load:
                    continue
                cal = per_load[m]
                params = dict(_variants(cal)).get(label)
                if params is None:
                    continue
                sub = val.subset(idx)
                T = cal.model.predict(params, sub)
                pe.append(_pos_err(T, sub.T_0_K))
                re.append(_rot_err(T, sub.T_0_K))
            if pe:
                res[label] = {"pos_mm": stats_mm(np.concatenate(pe)),
                              "rot_rad": stats_mm(np.concatenate(re)),
                              "pos_errors_mm": np.concatenate(pe).tolist()}
        out[method] = res
    return out


def compensated_on_true_arm(fits, targets, true_robot, result_method: str, X=None) -> dict:
    """Send compensated commands for ``targets`` (true poses, already in the measured-frame
    convention of the pose table: ``T_true @ X``) to the true arm."""
    X = np.eye(4) if X is None else X
    from calib.compensation import compensate

    loads = sorted({float(np.round(m, 9)) for m in targets.load_kg})
    rows = _by_load(targets, loads)
    out = {}
    for method, per_load in fits.items():
        res = {}
        kinds = [(lab, "classified") for lab in STAGE_LABELS]
        if method == result_method:
            kinds.append(("converged (full-model IK)", "full"))
        for label, comp in kinds:
            pe, re, failed = [], [], 0
            base = "converged" if label.startswith("converged") else label
            for m, idx in rows.items():
                if idx.size == 0 or m not in per_load:
                    continue
                cal = per_load[m]
                params = dict(_variants(cal)).get(base)
                if params is None:
                    continue
                sub = targets.subset(idx)
                try:
                    cr = compensate((cal.model, params), sub, method=comp)
                except ElastocalError as e:
                    log.warning("compensation %s/%s failed: %s", method, label, e)
                    failed += idx.size
                    continue
                cmds = replace(sub, q_rad=cr.q_cmd_rad, T_0_K=None)
                T_true = true_robot.flange_poses(cmds) @ X
                pe.append(_pos_err(T_true, sub.T_0_K))
                re.append(_rot_err(T_true, sub.T_0_K))
                failed += int((~cr.ok).sum())
            if pe:
                res[label] = {"pos_mm": stats_mm(np.concatenate(pe)),
                              "rot_rad": stats_mm(np.concatenate(re)),
                              "pos_errors_mm": np.concatenate(pe).tolist(),
                              "ik_failed": failed}
        out[method] = res
    return out


def heldout_loads(ctx, fits, poses, val, targets, true_robot, order, effects, X=None) -> dict:
    """Leave each interior load out: per-load interpolation (eq. 26) vs one joint fit."""
    from calib.calibration import calibrate
    from calib.compensation import compensate
    from calib.multiload import MultiLoadCalibration

    method = ctx.options.method
    per_load = fits.get(method, {})
    loads = sorted(per_load)
    if len(loads) < 3:
        return {}
    robot = _robot(ctx)
    out = {}
    for m_out in loads[1:-1]:
        train = [m for m in loads if m != m_out]
        ml = MultiLoadCalibration.from_calibrations([per_load[m] for m in train])
        sub_poses = poses.subset(np.isin(np.round(poses.load_kg, 9), train))
        joint = calibrate(robot, sub_poses, "payload" + ("," + effects if effects else ""),
                          order=order)
        p_inter = ml.params_at(m_out)
        res = {"train_loads_kg": train}
        # measured: every pose at the held-out load (calibration and validation rows)
        meas = [t.subset(np.isclose(t.load_kg, m_out)) for t in (poses, val) if t is not None]
        meas = [t for t in meas if t.n]
        if meas:
            for label, model, p in (("per-load interpolation (eq. 26)", ml.model, p_inter),
                                    ("joint fit (payload effect)", joint.model, joint.params)):
                pe = np.concatenate([_pos_err(model.predict(p, t), t.T_0_K) for t in meas])
                res.setdefault("measured", {})[label] = stats_mm(pe)
        if targets is not None and true_robot is not None:
            tg = targets.subset(np.isclose(targets.load_kg, m_out))
            if tg.n:
                # the same (full-model) compensation for both, so that only the route differs
                for label, src in (("per-load interpolation (eq. 26)", (ml.model, p_inter)),
                                   ("joint fit (payload effect)", (joint.model, joint.params))):
                    cr = compensate(src, tg, method="full")
                    T = true_robot.flange_poses(replace(tg, q_rad=cr.q_cmd_rad, T_0_K=None)) @ X
                    res.setdefault("compensated_true_arm", {})[label] = stats_mm(
                        _pos_err(T, tg.T_0_K))
        out[f"{m_out:g}"] = res
    return out


def stage_validate(ctx):
    truth = ctx.dataset / "truth"
    fp = {"identify": ctx.digest_of_stage("identify"), "poses": ctx.digest_of_stage("poses"),
          "truth": st.file_digest(truth / "truth.json"),
          "truth_val": st.file_digest(truth / "validation_poses_true.csv")}

    def run():
        from calib.posetable import read_pose_table

        d = ctx.stage_dir("validate")
        robot = _robot(ctx)
        fits, joint, idsum = _load_fits(ctx)
        loads = [float(m) for m in idsum["loads_kg"]]
        poses = read_pose_table(ctx.stage_dir("poses") / "poses.csv", k=robot.k)
        vpath = ctx.stage_dir("poses") / "validation_poses.csv"
        val = read_pose_table(vpath, k=robot.k) if vpath.is_file() else None
        out = {"loads_kg": loads, "methods": list(fits)}
        if val is not None and val.n:
            out["measured"] = measured_holdout(fits, val, loads)
            out["n_measured"] = val.n
        targets = true_robot = None
        X = measured_frame_convention(ctx.dataset)
        tpath = truth / "validation_poses_true.csv"
        if has_truth(ctx.dataset) and tpath.is_file():
            true_robot = load_true_robot(ctx.dataset)
            targets = read_pose_table(tpath, k=robot.k)
            targets = targets.with_poses(targets.T_0_K @ X)
            out["compensated_true_arm"] = compensated_on_true_arm(
                fits, targets, true_robot, ctx.options.method, X)
            out["n_targets"] = targets.n
        out["heldout_loads"] = heldout_loads(ctx, fits, poses, val, targets, true_robot,
                                             ctx.options.order, idsum.get("effects"), X)
        headline = []
        comp = out.get("compensated_true_arm", {}).get(ctx.options.method, {})
        if "nominal" in comp and "converged" in comp:
            a, b = comp["nominal"]["pos_mm"]["median"], comp["converged"]["pos_mm"]["median"]
            headline.append(f"true-arm median error {a:.3g} -> {b:.3g} mm ({a / b:.0f}x)")
        meas = out.get("measured", {}).get(ctx.options.method, {})
        if "converged" in meas:
            headline.append(f"held-out measured median {meas['converged']['pos_mm']['median']:.3g} mm")
        out["headline"] = "; ".join(headline) or "no validation data"
        atomic_write_json(d / "validation.json", out)
        return {"headline": out["headline"]}, {"validation": "validation.json"}

    return fp, run

