"""Stage 6, budget: the predicted contribution of every error source to the error at the
held-out configurations, next to the measured one (``budget/budget.json``; the method is
pipeline/budget.py). Off when the dataset has no held-out configurations."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib.utils import se3
from calib.utils.fileio import atomic_write_json, read_json
from pipeline import cache
from pipeline.budget import (
    SOURCES,
    BudgetRow,
    camera_rows,
    handeye_rows,
    identification_sensitivity,
    marker_pose_response,
    modes_of,
    predicted_rms,
)
from pipeline.context import StageContext, StagePlan

READS = ("intrinsics", "vision", "handeye", "poses", "identify", "validate")


def plan(ctx: StageContext) -> StagePlan | None:
    if ctx.configurations.validation is None:
        return None
    fp = {**{s: ctx.digest_of_stage(s) for s in READS},
          "markers": cache.file_digest(ctx.files.path("markers", "markers.json")),
          "validation": cache.file_digest(ctx.files.validation_configs),
          "method": ctx.options.method}
    return StagePlan(fp, lambda work: _run(ctx, work))


class _Chain:
    """What the run measured, as the budget needs it: the camera and its covariance, the
    marker-1 camera poses and their spread, the hand-eye transforms with their covariance
    by source and their sensitivity to the camera poses, and the marker sizes."""

    def __init__(self, ctx: StageContext):
        from handeye.chain import marker_size_sigma_rel
        from handeye.poses_cam import read_poses_cam
        from vision.markers import MarkerSet

        self.camera = ctx.camera()
        cov_path = (ctx.output_path("intrinsics", "covariance")
                    if ctx.has_output("intrinsics", "covariance") else None)
        self.cam_cov = read_json(cov_path) if cov_path else None
        self.markers = MarkerSet.load(ctx.files.path("markers", "markers.json"))
        self.size_sigma = marker_size_sigma_rel(self.markers)
        self.poses_cam = read_poses_cam(ctx.output_path("vision", "poses_cam"))
        he = ctx.transforms()
        self.T_c_0, self.T_K_m1 = he.T_c_0, he.T_K_m1
        b = read_json(ctx.output_path("handeye", "handeye")).get("budget", {})
        self.he_cov = {k: np.asarray(v) for k, v in b.get("covariance_by_source", {}).items()}
        self.sens = {k: np.asarray(v) for k, v in b.get("sensitivity_to_body_twist", {}).items()}

    def T_c_m1(self, configs) -> np.ndarray:
        m1 = self.poses_cam.by_role("marker-1")
        return np.array([m1[c].T_c_m for c in configs])

    def handeye_response(self, cam_twists: dict) -> np.ndarray:
        """[xi(T_c_0), xi(T_K_m1)] (12, m) for body twists of the camera poses
        {sensitivity key: (6, m)}."""
        out = 0.0
        for key, tw in cam_twists.items():
            if key in self.sens:
                out = out + self.sens[key] @ tw
        return np.asarray(out) if not np.isscalar(out) else None


def _intrinsics_modes(ch: _Chain, configs, T_0_K) -> tuple[np.ndarray, str] | None:
    """Row twists (n, 6, m) of the calibration's modes, or None without a covariance."""
    if ch.cam_cov is None:
        return None
    from vision.camera import Camera

    names, C = ch.cam_cov["names"], np.asarray(ch.cam_cov["matrix"], float)
    cam = ch.camera
    theta = np.array([cam.fx, cam.fy, cam.cx, cam.cy, *list(cam.dist)[:len(names) - 4]])
    L = modes_of(C)
    size1 = ch.markers.by_role("marker-1").size_mm
    size2 = ch.markers.by_role("marker-2").size_mm
    T1 = ch.T_c_m1(configs)
    setup = [k.split(":", 1)[1] for k in ch.sens if k.startswith("T_c_m1:")]
    T_setup = ch.T_c_m1(setup) if setup else np.zeros((0, 4, 4))
    m2 = list(ch.poses_cam.by_role("marker-2").values())
    T2 = se3.make_T(se3.chordal_mean_rotation(np.array([p.T_c_m[:3, :3] for p in m2])),
                    np.mean([p.T_c_m[:3, 3] for p in m2], axis=0)) if m2 else None
    h = 1e-3  # the modes are 1-sigma directions; the response is linear well beyond
    out = np.zeros((len(configs), 6, L.shape[1]))
    for k in range(L.shape[1]):
        t = theta + h * L[:, k]
        moved = Camera(cam.width, cam.height, *t[:4], tuple(t[4:]), cam.pixel_size_um,
                       cam.focal_length_mm)
        a = marker_pose_response(cam, moved, T1, size1) / h
        rows = a @ camera_rows(ch.T_K_m1).T
        tw = {}
        if setup:
            resp = marker_pose_response(cam, moved, T_setup, size1) / h
            tw.update({f"T_c_m1:{c}": resp[i][:, None] for i, c in enumerate(setup)})
        if T2 is not None:
            tw["T_c_m2"] = (marker_pose_response(cam, moved, T2[None], size2) / h)[0][:, None]
        he = ch.handeye_response(tw)
        if he is not None:
            rows = rows + (handeye_rows(T_0_K, ch.T_K_m1) @ he)[:, :, 0]
        out[:, :, k] = rows
    return out


def _print_modes(ch: _Chain, configs, T_0_K) -> np.ndarray | None:
    """Row twists (n, 6, 2) of the two markers' size tolerances, or None when markers.json
    declares none."""
    if not ch.size_sigma:
        return None
    out = np.zeros((len(configs), 6, 2))
    T1 = ch.T_c_m1(configs)
    for j, role in enumerate(("marker-1", "marker-2")):
        s = ch.size_sigma.get(role, 0.0)
        if s == 0:
            continue
        if role == "marker-1":  # every picture of it: s times farther, v = R^T (s p)
            a = np.zeros((len(configs), 6))
            a[:, :3] = np.einsum("nji,nj->ni", T1[:, :3, :3], s * T1[:, :3, 3])
            out[:, :, j] += a @ camera_rows(ch.T_K_m1).T
        key = f"size:{role}"
        if key in ch.sens:
            out[:, :, j] += (handeye_rows(T_0_K, ch.T_K_m1) @ (ch.sens[key] * s))[:, :, 0]
    return out


def _rows_cov(sens, twists: np.ndarray) -> np.ndarray:
    """Per-target 1-sigma (mm) of row-twist modes (n, 6, m) through the identification
    (zero without modes: a source known exactly, e.g. T_m2_0 in the clean world)."""
    if twists.shape[2] == 0:
        return np.zeros(sens.S.shape[0] // 6)
    P = sens.S @ twists.reshape(-1, twists.shape[2])
    return np.sqrt(np.clip(np.sum(P.reshape(-1, 6, P.shape[1])[:, :3] ** 2, axis=(1, 2)),
                           0, None))


def _corner_noise(ch: _Chain, sens, configs) -> np.ndarray:
    """Per-target variance (mm^2) of the per-row vision spread."""
    m1 = ch.poses_cam.by_role("marker-1")
    A = camera_rows(ch.T_K_m1)
    var = np.zeros(sens.S.shape[0] // 6)
    for i, c in enumerate(configs):
        cov = m1[c].cov_body()
        if cov is None:
            continue
        P = sens.S[:, 6 * i:6 * i + 6] @ A @ modes_of(cov)
        var += np.sum(P.reshape(-1, 6, P.shape[1])[:, :3] ** 2, axis=(1, 2))
    return var


def _load_rows(ch: _Chain, cal, poses, targets) -> dict:
    """Per-target variances (mm^2) of every source at one payload."""
    sens = identification_sensitivity(cal, poses, targets)
    configs, T_0_K = list(poses.config), poses.T_0_K
    var = {}
    for name, modes in (("intrinsics", _intrinsics_modes(ch, configs, T_0_K)),
                        ("marker print", _print_modes(ch, configs, T_0_K))):
        if modes is not None:
            var[name] = _rows_cov(sens, modes) ** 2
    M = handeye_rows(T_0_K, ch.T_K_m1)
    for name, key in (("T_m2_0", "T_m2_0"), ("tracker fits", "tracker")):
        if key in ch.he_cov:
            var[name] = _rows_cov(sens, M @ modes_of(ch.he_cov[key])) ** 2
    var["corner noise"] = _corner_noise(ch, sens, configs)
    if "camera" in ch.he_cov:
        var["corner noise"] = var["corner noise"] + _rows_cov(
            sens, M @ modes_of(ch.he_cov["camera"])) ** 2
    var["identification"] = predicted_rms(sens.pred_cov_fit) ** 2
    return var


def _measured(ctx: StageContext) -> dict | None:
    """The measured error at the held-out configurations: on the true arm (synthetic
    data) or against the measured held-out poses, of the result method's converged fit."""
    v = read_json(ctx.output_path("validate", "validation"))
    m = ctx.options.method
    for key, label in (("compensated_true_arm", "true arm, classified compensation"),
                       ("measured", "measured held-out poses")):
        block = (v.get(key) or {}).get(m, {}).get("converged")
        if block:
            s = block["pos_mm"]
            return {"where": label, "median_mm": s["median"], "rms_mm": s["rms"]}
    return None


NOTES = {
    "intrinsics": "the calibration's covariance (camera.json std) moving every marker pose "
                  "and T_c_0",
    "corner noise": "vision's spread of every averaged pose, and the camera poses' share of "
                    "the hand-eye covariance",
    "marker print": "the printed size known to markers.json's size_sigma_mm: a marker printed "
                    "larger is seen farther away",
    "T_m2_0": "setup.json's T_m2_0 sigma through T_c_0",
    "tracker fits": "the hand-eye covariance from the tracker's plate, arc and nest fits",
    "identification": "the fit's parameter covariance scaled by its residual (it counts "
                      "anything the model cannot fit as noise)",
}


def _run(ctx: StageContext, work: Path) -> tuple[dict, dict]:
    ch = _Chain(ctx)
    fits = ctx.fits().per_method.get(ctx.options.method, {})
    poses, val = ctx.pose_table(), ctx.configurations.validation
    var = {s: [] for s in SOURCES}
    for m, cal in sorted(fits.items()):
        sub = poses.subset(np.isclose(poses.load_kg, m))
        tg = val.subset(np.isclose(val.load_kg, m))
        if not tg.n or not sub.n:
            continue
        for name, v in _load_rows(ch, cal, sub, tg).items():
            var[name].append(v)
    rows = [BudgetRow(s, np.sqrt(np.concatenate(var[s])), NOTES[s]) for s in SOURCES if var[s]]
    chain = [r for r in rows if r.source != "identification"]
    total = BudgetRow("total (in quadrature)", np.sqrt(sum(r.per_target_mm**2 for r in rows)))
    chain_total = BudgetRow("measurement chain", np.sqrt(sum(r.per_target_mm**2 for r in chain)))
    out = {"rows": [r.to_dict() for r in rows], "chain": chain_total.to_dict(),
           "total": total.to_dict(), "measured": _measured(ctx)}
    out["headline"] = _headline(out)
    atomic_write_json(work / "budget.json", out)
    return {"headline": out["headline"]}, {"budget": "budget.json"}


def _headline(out: dict) -> str:
    rows = out["rows"]
    if not rows:
        return "no budget (no fit with held-out configurations)"
    top = max(rows, key=lambda r: r["rms_mm"])
    chain_rows = [r for r in rows if r["source"] != "identification"]
    top_chain = max(chain_rows, key=lambda r: r["rms_mm"]) if chain_rows else None
    text = (f"predicted {out['total']['rms_mm']:.3g} mm RMS at the held-out configurations "
            f"(largest: {top['source']}, {top['rms_mm']:.3g} mm")
    if top_chain is not None and top_chain is not top:
        text += f"; of the measurement chain: {top_chain['source']}, {top_chain['rms_mm']:.3g} mm"
    text += ")"
    meas = out.get("measured")
    if meas:
        text += f"; measured {meas['rms_mm']:.3g} mm RMS ({meas['where']})"
    return text
