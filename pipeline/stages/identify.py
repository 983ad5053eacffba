"""Stage 4, identify: the pose table -> one ``model.json`` per method and payload, the
multi-load interpolation per method and, with two or more payloads, one joint fit across
them (``payload`` effect). The fits are tasks of the run's executor."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from calib.utils.errors import IdentifiabilityError, InputError, NotConvergedError
from calib.utils.fileio import atomic_write_json
from pipeline.context import StageContext, StagePlan

#: the marker-on-flange error the identification adds when there are no tracker files
#: (translation along / rotation about the last axis are already d_K and z0_K)
FALLBACK_MARKER_EFFECT = "marker:dofs=tx+ty+rx+ry"


def load_tag(m_kg: float) -> str:
    """File-name tag of a payload: 0.5 -> '0p5kg'."""
    return f"{m_kg:g}kg".replace(".", "p")


def join_effects(*specs: str | None) -> str:
    """Effect specs joined with commas, empty ones left out."""
    return ",".join(x for x in specs if x)


def fit_task(task: dict) -> dict:
    """One identification (picklable, for the executor): the model.json it wrote and its
    figures, or an error message."""
    from calib.calibration import calibrate
    from calib.robot.nominal import load_robot
    from calib.tables.posetable import read_pose_table

    robot = load_robot(task["robot"])
    poses = read_pose_table(task["poses"], k=robot.k)
    if task.get("load_kg") is not None:
        poses = poses.subset(np.isclose(poses.load_kg, task["load_kg"]))
    t0 = time.perf_counter()
    try:
        cal = calibrate(robot, poses, task.get("effects"), method=task["method"],
                        order=task["order"], suspect=task.get("suspect"), **task.get("options", {}))
    except (IdentifiabilityError, InputError) as e:
        return {"error": str(e), "method": task["method"], "load_kg": task.get("load_kg")}
    out = Path(task["out"])
    cal.save(out)
    return {"path": str(out), "method": task["method"], "load_kg": task.get("load_kg"),
            "converged": cal.converged, "n_iter": cal.n_iter, "elapsed_s": cal.elapsed_s,
            "wall_s": time.perf_counter() - t0, "message": cal.message,
            "residuals_after": cal.residuals_after, "residuals_before": cal.residuals_before,
            "n_params": cal.model.n_params, "n_configurations": poses.n,
            "outliers": [r.to_dict() for r in cal.outliers.rows],
            "robust": cal.outliers.settings_dict()}


def plan(ctx: StageContext) -> StagePlan:
    o = ctx.options
    effects = o.effects
    if ctx.summary("handeye").get("fallback"):  # T_K_m1 only known by design: identify its error too
        effects = join_effects(effects, FALLBACK_MARKER_EFFECT)
    # allow_unconverged decides whether the stage may commit an unconverged fit: a cached
    # result committed under --allow-unconverged is not valid for a run without it
    fp = {"poses": ctx.digest_of_stage("poses"), "methods": o.methods(), "order": o.order,
          "effects": effects, "allow_unconverged": o.allow_unconverged}
    return StagePlan(fp, lambda work: _run(ctx, effects, work))


def _tasks(ctx: StageContext, effects: str | None, loads: list[float], work: Path) -> list[dict]:
    """A fit per method and payload, then (two payloads or more) the joint fit."""
    o = ctx.options
    common = {"robot": str(ctx.files.robot), "poses": str(ctx.output_path("poses", "poses")),
              "order": o.order, "suspect": ctx.summary("poses").get("vision_flags", {})}
    tasks = [{**common, "load_kg": m, "method": method, "effects": effects,
              "out": str(work / method / f"load_{load_tag(m)}.json")}
             for method in o.methods() for m in loads]
    if len(loads) >= 2:
        tasks.append({**common, "load_kg": None, "method": o.method,
                      "effects": join_effects("payload", effects),
                      "out": str(work / "joint_payload_fit.json")})
    return tasks


def _check_result_method(method: str, results: list[dict]) -> None:
    """Stop with one message when the result method failed at a payload."""
    for r in results:
        if "error" in r and r["method"] == method and r["load_kg"] is not None:
            raise IdentifiabilityError(
                f"the {method} method could not identify the model at {r['load_kg']:g} kg: "
                f"{r['error']}")


def check_converged(method: str, results: list[dict], allow: bool) -> list[str]:
    """NotConvergedError naming the payload when a fit of the result method (or the joint
    fit) did not converge, unless ``allow``; the warnings about every fit that did not
    (compared methods only warn: whether they converge is part of the comparison)."""
    warnings = []
    for r in results:
        if "error" in r or r["converged"]:
            continue
        where = "the joint payload fit" if r["load_kg"] is None else f"{r['load_kg']:g} kg"
        text = f"the {r['method']} fit at {where} did not converge ({r['message']})"
        if r["method"] == method and not allow:
            raise NotConvergedError(f"identify: {text}; --allow-unconverged goes on with it")
        warnings.append(text)
    return warnings


def _multiload(methods, loads, fits: list[dict], work: Path) -> dict[str, str]:
    """Per method with a fit at every payload: the multi-load interpolation (eq. 26),
    saved as ``<method>/multiload.json``; returns method -> path relative to ``work``."""
    from calib.calibration import Calibration
    from calib.design.multiload import MultiLoadCalibration

    multi = {}
    for method in methods:
        cals = [Calibration.load(r["path"]) for r in fits
                if r["method"] == method and r["load_kg"] is not None]
        if len(cals) == len(loads):
            path = work / method / "multiload.json"
            MultiLoadCalibration.from_calibrations(cals).save(path)
            multi[method] = str(path.relative_to(work))
    return multi


def _run(ctx: StageContext, effects: str | None, work: Path) -> tuple[dict, dict]:
    o = ctx.options
    poses = ctx.pose_table()
    loads = sorted({float(np.round(m, 9)) for m in poses.load_kg})
    tasks = _tasks(ctx, effects, loads, work)
    results = ctx.executor.map(fit_task, tasks, desc="identify (fits)")
    fits = [r for r in results if "path" in r]
    n_failed = sum("error" in r for r in results)
    _check_result_method(o.method, results)
    warnings = check_converged(o.method, results, o.allow_unconverged)
    multi = _multiload(o.methods(), loads, fits, work) if len(loads) >= 2 else {}
    joint = " + joint payload fit" if len(loads) >= 2 else ""
    flagged = sorted({row["config"] for r in fits if r["method"] == o.method for row in r["outliers"]})
    summary = {
        "headline": f"{len(fits)} fits ({len(o.methods())} methods x {len(loads)} loads"
                    f"{joint}), {n_failed} failed"
                    + (f"; outliers left out: {', '.join(flagged)}" if flagged else ""),
        "warnings": warnings,
        "loads_kg": loads,
        "effects": effects,
        "fits": [{k: (str(Path(v).relative_to(work)) if k == "path" else v)
                  for k, v in r.items()} for r in results],
        "multiload": multi,
    }
    atomic_write_json(work / "identify.json", summary)
    return summary, {"summary": "identify.json"}
