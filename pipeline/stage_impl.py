"""The stages of ``elastocal run``. Each ``stage_<name>(ctx)`` returns the parts of its
fingerprint and a function that does the work and returns ``(summary, outputs)``:
``summary`` a JSON-able dict (with a one-line ``headline``), ``outputs`` the files it wrote
(relative to its stage folder)."""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

import numpy as np

from calib.errors import IdentifiabilityError, InputError
from calib.fileio import atomic_write_json, read_json

from . import stages as st

log = logging.getLogger(__name__)


#: the marker-on-flange error the identification adds when there are no tracker files
#: (translation along / rotation about the last axis are already d_K and z0_K)
FALLBACK_MARKER_EFFECT = "marker:dofs=tx+ty+rx+ry"


def _load_tag(m: float) -> str:
    return f"{m:g}kg".replace(".", "p")


# --------------------------------------------------------------------------- vision
def _vision_task(args):
    from vision.folder import process_config

    return process_config(*args)


def stage_vision(ctx):
    from vision.folder import Issue as VIssue
    from vision.folder import VisionResult, dataset_inputs

    inp = dataset_inputs(ctx.dataset)
    if _manifest(ctx.dataset).get("validation_images") is False:
        # held-out configurations without pictures: validated on the true arm only
        _, _, val = _tables(ctx)
        if val is not None and inp.configs:
            skip = set(val.config)
            inp = replace(inp, configs=[c for c in inp.configs if c not in skip])
    fp = {
        "images": st.tree_digest(inp.images_dir),
        "camera": st.file_digest(ctx.dataset / "camera.json"),
        "markers": st.file_digest(ctx.dataset / "markers.json"),
        "configs": inp.configs,
    }

    def run():
        images = inp.images_dir
        if not images.is_dir():
            raise InputError("image folder not found", path=images)
        folders = sorted(p.name for p in images.iterdir() if p.is_dir())
        configs = list(inp.configs or folders)
        known = set(configs)
        tasks = [(c, images / c, inp.camera, inp.markers, None, True) for c in configs]
        extra = [f for f in folders if f not in known]
        tasks += [(f, images / f, inp.camera, inp.markers, None, False) for f in extra]
        results = ctx.executor.map(_vision_task, tasks, desc="vision (configurations)")
        issues = [VIssue("not-in-table", f, "image folder is in no configuration table")
                  for f in extra]
        vr = VisionResult(results, issues)
        d = ctx.stage_dir("vision")
        vr.write(d / "poses_cam.csv")
        per_config = []
        for c in vr.configs:
            for m in c.markers:
                r = m.row()
                per_config.append({k: r.get(k) for k in (
                    "config", "role", "frames_found", "frames_used", "frames_rejected",
                    "std_x_mm", "std_y_mm", "std_z_mm", "std_rot_rad", "reproj_rms_px", "flags")})
        n_frames = sum(c.n_frames for c in vr.configs)
        summary = {
            "headline": f"{len(vr.configs)} configurations, {n_frames} frames, "
                        f"{len(vr.unusable())} without a usable marker",
            "n_configs": len(vr.configs), "n_frames": n_frames,
            "unusable": vr.unusable(),
            "issues": [str(i) for i in vr.all_issues()],
            "per_marker": per_config,
        }
        atomic_write_json(d / "vision.json", summary)
        return summary, {"poses_cam": "poses_cam.csv", "summary": "vision.json"}

    return fp, run


# --------------------------------------------------------------------------- hand-eye
def stage_handeye(ctx):
    from handeye.chain import compute_handeye, dataset_files
    from vision.markers import MarkerSet

    poses_cam = ctx.stage_dir("vision") / "poses_cam.csv"
    man = _manifest(ctx.dataset)
    fp = {
        "vision": ctx.digest_of_stage("vision"),
        "tracker": st.tree_digest(ctx.dataset / man.get("tracker", "tracker")),
        "force": ctx.options.force_handeye,
        "setup": st.file_digest(ctx.dataset / man.get("setup", "setup.json")),
        "robot": st.file_digest(ctx.dataset / man.get("robot", "robot.toml")),
    }

    def run():
        d = ctx.stage_dir("handeye")
        tracker_dir = ctx.dataset / man.get("tracker", "tracker")
        has_tracker = tracker_dir.is_dir() and any(tracker_dir.iterdir())
        if has_tracker:
            # an untrusted result stops the run with its own message (--force-handeye to go on)
            try:
                markers_path = dataset_files(ctx.dataset).markers
                markers = MarkerSet.load(markers_path) if markers_path.is_file() else None
                res = compute_handeye(ctx.dataset, poses_cam,
                                      _handeye_options(ctx.options.force_handeye), markers)
            except InputError as e:
                raise InputError(f"hand-eye: {e} (in 'elastocal run' the option is "
                                 "--force-handeye)") from e
            res.save(d / "handeye.json")
            summary = {"headline": f"T_c_0 by the {res.T_c_0.method} route; T_8_m1 from the "
                                   "tracker" + ("" if res.trusted else " (FORCED, untrusted)"),
                       "fallback": False, "trusted": res.trusted,
                       "warnings": list(res.warnings) + list(res.untrusted_reasons),
                       "summary_text": res.summary()}
        else:
            fb = _fallback_handeye(ctx, poses_cam)
            atomic_write_json(d / "handeye.json", fb)
            summary = {"headline": "NO TRACKER DATA: T_c_0 from the camera's view of marker-2, "
                                   "T_8_m1 from its design value (its error is identified with "
                                   "the 'marker' effect)",
                       "fallback": True, "trusted": False,
                       "warnings": [f"no tracker files in {tracker_dir}: the marker-on-flange "
                                    "transform is only known by design; the identification "
                                    "adds the 'marker' effect to absorb its error"],
                       "summary_text": ""}
        atomic_write_json(d / "summary.json", summary)
        return summary, {"handeye": "handeye.json", "summary": "summary.json"}

    return fp, run


def _handeye_options(force: bool):
    from handeye.chain import HandEyeOptions

    return HandEyeOptions(force=True) if force else None


def _fallback_handeye(ctx, poses_cam: Path) -> dict:
    """T_c_0 from the camera's view of marker-2 (chordal mean over configurations) and the
    design value of T_8_m1, in the handeye.json layout that the poses stage reads."""
    from calib import se3
    from handeye.poses_cam import read_poses_cam

    man = _manifest(ctx.dataset)
    setup = read_json(ctx.dataset / man.get("setup", "setup.json"), "set-up file")
    pc = read_poses_cam(poses_cam)
    Ts = [p.T_c_m for p in pc.by_role("marker-2").values() if p.ok]
    if not Ts:
        raise InputError("there are no tracker files and no configuration shows marker-2: "
                         "the camera-to-base transform cannot be found", path=poses_cam)
    Ts = np.array(Ts)
    T_c_m2 = se3.make_T(se3.chordal_mean_rotation(Ts[:, :3, :3]), Ts[:, :3, 3].mean(0))
    T_c_0 = T_c_m2 @ np.array(setup["T_m2_0"], dtype=float)
    return {"fallback": True, "T_c_0": T_c_0.tolist(),
            "T_K_m1": np.array(setup["T_8_m1_nominal"], dtype=float).tolist(),
            "n_marker2_views": int(len(Ts))}


# --------------------------------------------------------------------------- helpers
def _manifest(dataset: Path) -> dict:
    p = dataset / "dataset.json"
    return read_json(p, "dataset manifest") if p.is_file() else {}


def _robot(ctx):
    from calib.robot import load_robot

    return load_robot(ctx.dataset / _manifest(ctx.dataset).get("robot", "robot.toml"))


def _tables(ctx):
    from calib.posetable import read_pose_table

    man = _manifest(ctx.dataset)
    robot = _robot(ctx)
    cfg = read_pose_table(ctx.dataset / man.get("configs", "configs.csv"), k=robot.k,
                          require_poses=False)
    vpath = ctx.dataset / man.get("validation_configs", "validation_configs.csv")
    val = read_pose_table(vpath, k=robot.k, require_poses=False) if vpath.is_file() else None
    return robot, cfg, val


def stats_mm(e: np.ndarray) -> dict:
    """Median, quartiles, 95th percentile, max and RMS of errors (mm or rad)."""
    e = np.asarray(e, dtype=float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {"n": 0}
    q1, med, q3, p95 = np.percentile(e, [25, 50, 75, 95])
    return {"n": int(e.size), "median": float(med), "q1": float(q1), "q3": float(q3),
            "p95": float(p95), "max": float(e.max()), "rms": float(np.sqrt(np.mean(e**2)))}


# --------------------------------------------------------------------------- identify
def _fit_task(task):
    """One identification (picklable, for the executor): returns the model.json dict or
    an error message."""
    import time

    from calib.calibration import calibrate
    from calib.posetable import read_pose_table
    from calib.robot import load_robot

    robot = load_robot(task["robot"])
    poses = read_pose_table(task["poses"], k=robot.k)
    if task.get("load_kg") is not None:
        poses = poses.subset(np.isclose(poses.load_kg, task["load_kg"]))
    t0 = time.perf_counter()
    try:
        cal = calibrate(robot, poses, task.get("effects"), method=task["method"],
                        order=task["order"], **task.get("options", {}))
    except (IdentifiabilityError, InputError) as e:
        return {"error": str(e), "method": task["method"], "load_kg": task.get("load_kg")}
    out = Path(task["out"])
    cal.save(out)
    return {"path": str(out), "method": task["method"], "load_kg": task.get("load_kg"),
            "converged": cal.converged, "n_iter": cal.n_iter, "elapsed_s": cal.elapsed_s,
            "wall_s": time.perf_counter() - t0, "message": cal.message,
            "residuals_after": cal.residuals_after, "residuals_before": cal.residuals_before,
            "n_params": cal.model.n_params, "n_configurations": poses.n}


def stage_identify(ctx):
    o = ctx.options
    effects = o.effects
    he = read_json(ctx.stage_dir("handeye") / "summary.json", "hand-eye summary")
    if he.get("fallback"):  # T_8_m1 only known by design: identify its error too
        effects = ",".join(x for x in (effects, FALLBACK_MARKER_EFFECT) if x)
    fp = {"poses": ctx.digest_of_stage("poses"), "methods": o.methods(), "order": o.order,
          "effects": effects}

    def run():
        from calib.posetable import read_pose_table

        d = ctx.stage_dir("identify")
        poses_path = ctx.stage_dir("poses") / "poses.csv"
        robot = _robot(ctx)
        poses = read_pose_table(poses_path, k=robot.k)
        loads = sorted({float(np.round(m, 9)) for m in poses.load_kg})
        robot_path = ctx.dataset / _manifest(ctx.dataset).get("robot", "robot.toml")
        tasks = []
        for method in o.methods():
            for m in loads:
                tasks.append({
                    "robot": str(robot_path), "poses": str(poses_path), "load_kg": m,
                    "method": method, "order": o.order, "effects": effects,
                    "out": str(d / method / f"load_{_load_tag(m)}.json"),
                })
        joint = None
        if len(loads) >= 2:
            joint = {"robot": str(robot_path), "poses": str(poses_path), "load_kg": None,
                     "method": o.method, "order": o.order,
                     "effects": ",".join(x for x in ("payload", effects) if x),
                     "out": str(d / "joint_payload_fit.json")}
            tasks.append(joint)
        results = ctx.executor.map(_fit_task, tasks, desc="identify (fits)")
        fits = [r for r in results if "path" in r]
        failed = [r for r in results if "error" in r]
        main_failed = [r for r in failed if r["method"] == o.method and r["load_kg"] is not None]
        if main_failed:
            r = main_failed[0]
            raise IdentifiabilityError(
                f"the {o.method} method could not identify the model at {r['load_kg']:g} kg: "
                f"{r['error']}")
        multi = {}
        if len(loads) >= 2:
            from calib.calibration import Calibration
            from calib.multiload import MultiLoadCalibration

            for method in o.methods():
                cals = [Calibration.load(r["path"]) for r in fits
                        if r["method"] == method and r["load_kg"] is not None]
                if len(cals) == len(loads):
                    ml = MultiLoadCalibration.from_calibrations(cals)
                    path = d / method / "multiload.json"
                    ml.save(path)
                    multi[method] = str(path.relative_to(d))
        summary = {
            "headline": f"{len(fits)} fits ({len(o.methods())} methods x {len(loads)} loads"
                        + (" + joint payload fit" if joint else "") + f"), {len(failed)} failed",
            "loads_kg": loads,
            "effects": effects,
            "fits": [{k: (str(Path(v).relative_to(d)) if k == "path" else v)
                      for k, v in r.items()} for r in results],
            "multiload": multi,
        }
        atomic_write_json(d / "identify.json", summary)
        return summary, {"summary": "identify.json"}

    return fp, run


def _transforms(ctx, robot):
    from handeye.result import HandEyeTransforms, load_handeye

    path = ctx.stage_dir("handeye") / "handeye.json"
    d = read_json(path, "hand-eye file")
    if d.get("fallback"):
        return HandEyeTransforms(np.array(d["T_c_0"]), np.array(d["T_K_m1"]),
                                 np.full((12, 12), np.nan), robot.k, "marker-2 (fallback)",
                                 False, str(path))
    return load_handeye(path)


def stage_poses(ctx):
    man = _manifest(ctx.dataset)
    fp = {"vision": ctx.digest_of_stage("vision"), "handeye": ctx.digest_of_stage("handeye"),
          "configs": st.file_digest(ctx.dataset / man.get("configs", "configs.csv")),
          "validation": st.file_digest(ctx.dataset / man.get("validation_configs",
                                                             "validation_configs.csv"))}

    def run():
        from calib.posetable import write_pose_table
        from handeye.posechain import pose_table
        from handeye.poses_cam import read_poses_cam

        d = ctx.stage_dir("poses")
        robot, cfg, val = _tables(ctx)
        pc = read_poses_cam(ctx.stage_dir("vision") / "poses_cam.csv")
        he = _transforms(ctx, robot)
        res = pose_table(cfg, pc, he, robot)
        write_pose_table(d / "poses.csv", res.table)
        outputs = {"poses": "poses.csv"}
        excluded = dict(res.excluded)
        n_val = 0
        if _manifest(ctx.dataset).get("validation_images") is False:
            val = None
        if val is not None:
            try:
                vres = pose_table(val, pc, he, robot)
            except InputError as e:
                excluded.update({c: str(e) for c in val.config})
            else:
                write_pose_table(d / "validation_poses.csv", vres.table)
                outputs["validation"] = "validation_poses.csv"
                excluded.update(vres.excluded)
                n_val = vres.table.n
        summary = {
            "headline": f"{res.table.n} calibration and {n_val} validation poses, "
                        f"{len(excluded)} configurations excluded",
            "n_calibration": res.table.n, "n_validation": n_val, "excluded": excluded,
            "handeye_method": he.method, "handeye_trusted": he.trusted,
        }
        atomic_write_json(d / "summary.json", summary)
        outputs["summary"] = "summary.json"
        return summary, outputs

    return fp, run


def stage_validate(ctx):
    from .validate import stage_validate as impl

    return impl(ctx)


def stage_lab(ctx):
    from .lab_stage import stage_lab as impl

    return impl(ctx)


def stage_report(ctx):
    from .report import stage_report as impl

    return impl(ctx)

