"""The end-to-end report: one self-contained HTML file, read top to bottom.

Sections: dataset; vision quality per configuration; hand-eye with its consistency checks;
excluded configurations; identification (convergence of every method, paper Fig. 7-8 and
12-14; the parameter table with units and 1-sigma); residuals before/after (Fig. 6 and 15)
and their structure per configuration and per joint angle; validation on the true arm and
on held-out payloads; the model lab.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib.utils.fileio import read_json
from pipeline.context import StageContext
from pipeline.html import HtmlReport

METHOD_LABELS = {"default": "default (ours)", "adaptive": "M1 adaptive (paper)",
                 "iterative": "M2 iterative", "lm": "M3 Levenberg-Marquardt", "gn": "plain GN"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(m: str) -> str:
    return METHOD_LABELS.get(m, m)


def _read(path: Path):
    return read_json(path) if path.is_file() else None


# ----------------------------------------------------------------------------- sections
def _dataset_section(rep, ctx, robot):
    man = ctx.manifest
    rep.section("Dataset")
    rows = [
        ("folder", str(ctx.dataset)),
        ("robot", f"{robot.name}: {robot.k} joints"),
        ("synthetic", str(man.get("synthetic", False))),
        ("frames per configuration", man.get("frames_per_config", "?")),
        ("payloads (kg)", ", ".join(f"{m:g}" for m in man.get("loads_kg", [])) or "?"),
        ("configuration design", (man.get("design") or {}).get("method", "?")),
    ]
    rep.table(["item", "value"], rows, left_cols=2)


def _intrinsics_section(rep, ctx):
    """The camera of the run: calibrated from the board images, or the dataset's as given."""
    s = ctx.summary("intrinsics")
    rep.section("Camera intrinsics")
    if not s.get("calibrated"):
        rep.paragraph(s["headline"], "warn")
        rep.paragraph("Every marker pose below rests on the camera.json of the dataset as it "
                      "is. A datasheet's focal length and principal point are off by tenths of "
                      "a per cent and tens of pixels, and it has no distortion: calibrate the "
                      "camera (calibration/board.json and calibration/images/, docs/DATASET.md).")
        return
    rep.paragraph(s["headline"])
    cam, given, std = s["camera"], s["given_camera"], s["std"]
    names = ["fx", "fy", "cx", "cy"]
    rows = [(n, cam[n], std.get(n), given[n]) for n in names]
    rows += [(n, cam["dist"][i], std.get(n), (given["dist"] + [0.0] * 5)[i])
             for i, n in enumerate(("k1", "k2", "p1", "p2", "k3")) if i < len(cam["dist"])]
    rep.table(["parameter", "calibrated", "1-sigma", "dataset camera.json"], rows, left_cols=1,
              caption="The camera every later stage uses (intrinsics/camera.json), next to the "
                      "camera.json of the dataset")
    for n in s.get("notes", []):
        rep.paragraph(n, "warn")
    png = ctx.stage_dir("intrinsics") / "calibration.png"
    if png.is_file():
        rep.figure(png, "Projection uncertainty of the calibrated camera over the image and the "
                        "reprojection RMS of every board frame.")


def _vision_section(rep, ctx):
    v = _read(ctx.output_path("vision", "summary"))
    if v is None:
        return
    plt = _plt()
    rep.section("Vision: marker poses per configuration")
    rep.paragraph(v["headline"])
    rows = [r for r in v["per_marker"] if r["role"] == "marker-1"]
    if rows:
        fig, axes = plt.subplots(1, 2, figsize=(11, 3.2))
        x = np.arange(len(rows))
        used = np.array([r["frames_used"] or 0 for r in rows], float)
        rej = np.array([r["frames_rejected"] or 0 for r in rows], float)
        axes[0].bar(x, used, color="#4a7", label="used")
        axes[0].bar(x, rej, bottom=used, color="#c44", label="rejected")
        axes[0].set_xlabel("configuration (table order)")
        axes[0].set_ylabel("frames")
        axes[0].legend(fontsize=8)
        axes[0].set_title("marker-1 frames per configuration")
        sz = np.array([r["std_z_mm"] if r["std_z_mm"] not in (None, "") else np.nan
                       for r in rows], float) * 1e3
        sx = np.array([r["std_x_mm"] if r["std_x_mm"] not in (None, "") else np.nan
                       for r in rows], float) * 1e3
        axes[1].plot(x, sz, ".", label="depth (z_c)")
        axes[1].plot(x, sx, ".", label="lateral (x_c)")
        axes[1].set_ylabel("1-sigma of the averaged pose (um)")
        axes[1].set_xlabel("configuration")
        axes[1].legend(fontsize=8)
        axes[1].set_title("spread of the averaged marker-1 pose")
        fig.tight_layout()
        rep.figure(fig, "Frames used/rejected and the spread of the averaged marker-1 pose per "
                        "configuration.")
    if v["issues"]:
        rep.paragraph(f"{len(v['issues'])} issue(s) found while reading the images:", "warn")
        rep.bullets(v["issues"][:60] + ([f"... {len(v['issues']) - 60} more in vision.json"]
                                        if len(v["issues"]) > 60 else []))


def _handeye_section(rep, ctx):
    s = _read(ctx.output_path("handeye", "summary"))
    if s is None:
        return
    rep.section("Hand-eye: camera to base, marker-1 on the flange")
    rep.paragraph(s["headline"], "warn" if s.get("fallback") else None)
    for w in s.get("warnings", []):
        rep.paragraph(w, "warn")
    text = s.get("summary_text")
    if text:
        rep.paragraph("<pre>" + _escape(text) + "</pre>", raw=True)


def _escape(t: str) -> str:
    import html

    return html.escape(t)


def _excluded_section(rep, ctx):
    s = _read(ctx.output_path("poses", "summary"))
    if s is None:
        return
    rep.section("Pose table and excluded configurations")
    rep.paragraph(s["headline"])
    if s["excluded"]:
        rep.table(["configuration", "why it was left out"], sorted(s["excluded"].items()),
                  left_cols=2)
    else:
        rep.paragraph("Every configuration gave a usable pose.", "ok")


def _identify_section(rep, ctx, fits, summary):
    plt = _plt()
    rep.section("Identification: methods side by side")
    rows = []
    for f in summary["fits"]:
        lab = "joint fit (payload)" if f.get("load_kg") is None else f"{f['load_kg']:g} kg"
        if "error" in f:
            rows.append((_label(f["method"]), lab, "failed", "", "", "", f["error"][:120]))
            continue
        b, a = f["residuals_before"], f["residuals_after"]
        rows.append((_label(f["method"]), lab, "yes" if f["converged"] else "NO", f["n_iter"],
                     f["elapsed_s"], b["pos_rms_mm"], a["pos_rms_mm"]))
    rep.table(["method", "data", "converged", "iterations", "time (s)",
               "RMS before (mm)", "RMS after (mm)"], rows, left_cols=3)
    for w in summary.get("warnings", []):
        rep.paragraph(w, "warn")
    loads = sorted({m for per in fits.values() for m in per})
    if not loads:
        return
    m0 = loads[0]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    for method, per in fits.items():
        cal = per.get(m0)
        if cal is None or not cal.history:
            continue
        it = np.arange(len(cal.history))
        step = np.array([h.step_norm for h in cal.history])
        res = np.array([h.pos_rms_mm for h in cal.history])
        axes[0].semilogy(it[1:], np.maximum(step[1:], 1e-300), ".-", label=_label(method))
        axes[1].semilogy(it, np.maximum(res, 1e-300), ".-", label=_label(method))
    axes[0].set_xlabel("iteration q")
    axes[0].set_ylabel("||dU_q||")
    axes[0].set_title(f"step norm per iteration ({m0:g} kg)")
    axes[1].set_xlabel("iteration q")
    axes[1].set_ylabel("position residual RMS (mm)")
    axes[1].set_title("residual per iteration")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    rep.figure(fig, "Convergence of every method (paper Fig. 7-8 and 12-14): the step norm "
                    "||dU_q|| and the training residual per iteration.")


def _outlier_section(rep, ctx, summary):
    """The rows every fit flagged as outliers (calib.identify.robust), by configuration."""
    fits = [f for f in summary["fits"] if "error" not in f and "robust" in f]
    if not fits:
        return
    rep.section("Outliers")
    rows = []
    for f in fits:
        lab = "joint fit (payload)" if f.get("load_kg") is None else f"{f['load_kg']:g} kg"
        for r in f["outliers"]:
            z = r["z_sigma"]
            rows.append((_label(f["method"]), lab, r["config"], r["reason"],
                         ">1000" if z is None or z > 1e3 else f"{z:.1f}", r["pos_mm"], r["rot_deg"],
                         r["shift_rms_mm"], r["why"]))
    rb = fits[0]["robust"]
    how = (f"{rb['loss']} loss, threshold {rb['threshold_sigma']:g} sigma: a row is flagged when the "
           "model fitted to the other rows cannot explain it (its deletion chi-square as unlikely "
           "as that normal deviate); flagged rows are left out of the fit.")
    if not rows:
        rep.paragraph(f"No row was flagged as an outlier by any fit ({how})", "ok")
        return
    rep.paragraph(f"{len({r[2] for r in rows})} configuration(s) flagged ({how}) \"shift\" is how far "
                  "the row would move the predicted positions (RMS over the rows used) at full "
                  "weight.", "warn")
    rep.table(["method", "data", "configuration", "reason", "z (sigma)", "error (mm)",
               "error (deg)", "shift (mm)", "why"], rows, left_cols=4)


def _param_section(rep, ctx, fits):
    method = ctx.options.method
    per = fits.get(method, {})
    if not per:
        return
    rep.section("Identified parameters (units, 1-sigma)")
    loads = sorted(per)
    cal = per[loads[0]]
    ident = cal.identifiability
    if ident is not None:
        rep.paragraph(ident.describe(5).replace("\n", " | "))
    header = ["parameter", "unit"] + [f"{m:g} kg" for m in loads] + [f"1-sigma ({loads[0]:g} kg)"]
    rows = []
    std = ident.std if ident is not None else np.full(cal.params.size, np.nan)
    for i, prm in enumerate(cal.model.params):
        rows.append([prm.name, prm.unit] + [per[m].params[i] for m in loads] + [std[i]])
    rep.details(f"{len(rows)} parameters of the {_label(method)} fit per payload (click to open)",
                lambda: rep.table(header, rows, left_cols=2))


def _residual_section(rep, ctx, fits):
    method = ctx.options.method
    per = fits.get(method, {})
    if not per:
        return
    poses = ctx.pose_table()
    rep.section("Residuals on the calibration data")
    data, labels = [], []
    per_cfg, qs, loads_col = [], [], []
    for m, cal in sorted(per.items()):
        sub = poses.subset(np.isclose(poses.load_kg, m))
        for lab, p in (("nominal", cal.model.zeros()), ("one step", cal.first_step),
                       ("converged", cal.params)):
            if p is None:
                continue
            e = np.linalg.norm(cal.model.residuals(p, sub)[:, :3], axis=1)
            data.append(e)
            labels.append(f"{lab}\n{m:g} kg")
            if lab == "converged":
                per_cfg.append(e)
                qs.append(np.degrees(sub.q_rad))
                loads_col.append(np.full(sub.n, m))
    _residual_boxes(rep, data, labels, method)
    e, lc = np.concatenate(per_cfg), np.concatenate(loads_col)
    _residual_bars(rep, e, lc)
    _residual_vs_joints(rep, e, np.vstack(qs), lc, ctx.robot.k)


def _residual_boxes(rep, data, labels, method):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(data)), 3.6))
    ax.boxplot(data, tick_labels=labels)
    ax.set_yscale("log")
    ax.set_ylabel("position residual (mm)")
    ax.set_title(f"training residuals, {_label(method)} (paper Fig. 6)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    rep.figure(fig, "Position residual of the measured calibration poses before calibration, "
                    "after one linear step and after convergence, per payload.")


def _residual_bars(rep, e, lc):
    """Converged residual (mm) per configuration ``e``, coloured by payload ``lc`` (kg)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(11, 3))
    ax.bar(np.arange(e.size), e * 1e3, color=plt.cm.viridis(lc / max(lc.max(), 1e-9)))
    ax.set_xlabel("configuration (grouped by payload)")
    ax.set_ylabel("residual (um)")
    ax.set_title("converged residual per configuration (colour: payload)")
    fig.tight_layout()
    rep.figure(fig, "A configuration far above the others points at a measurement problem "
                    "(vision, occlusion) rather than a model problem.")


def _residual_vs_joints(rep, e, q_deg, lc, k):
    """Converged residual (mm) ``e`` against each of the ``k`` joint angles ``q_deg``."""
    plt = _plt()
    cols = 4
    fig, axes = plt.subplots(int(np.ceil(k / cols)), cols, figsize=(11, 2.2 * np.ceil(k / cols)),
                             sharey=True)
    for j, ax in enumerate(np.ravel(axes)):
        if j >= k:
            ax.axis("off")
            continue
        ax.scatter(q_deg[:, j], e * 1e3, s=8, c=lc, cmap="viridis")
        ax.set_title(f"against q{j + 1}", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.supylabel("residual (um)")
    fig.supxlabel("joint angle (deg)")
    fig.tight_layout()
    rep.figure(fig, "Converged residual against every joint angle: a trend in one panel means "
                    "an effect of that joint the model does not have (the model lab below "
                    "tests this formally).")


def _validation_section(rep, ctx):
    plt = _plt()
    v = _read(ctx.output_path("validate", "validation"))
    if v is None:
        return
    rep.section("Validation on held-out configurations")
    rep.paragraph(v["headline"])
    for key, title, caption in (
        ("compensated_true_arm", "compensated commands sent to the true arm (paper Fig. 15)",
         "Targets are the true poses of the held-out configurations; each model's classified "
         "compensation (paper Step 6) gives the commands, the synthetic world's true arm "
         "executes them."),
        ("measured", "predicted vs measured held-out poses",
         "Measured poses of held-out configurations (from their images) against each "
         "model's prediction."),
    ):
        block = v.get(key)
        if not block:
            continue
        rows, data, labels = [], [], []
        for method, res in block.items():
            for lab, r in res.items():
                s = r["pos_mm"]
                rows.append((_label(method), lab, s["n"], s["median"], s["q1"], s["q3"], s["p95"],
                             r["rot_rad"]["median"]))
                data.append(r["pos_errors_mm"])
                labels.append(f"{_label(method).split(' ')[0]}\n{lab}")
        rep.table(["method", "stage", "n", "median (mm)", "Q1", "Q3", "95 %",
                   "rotation median (rad)"], rows, left_cols=2, caption=title)
        fig, ax = plt.subplots(figsize=(max(7, 0.9 * len(data)), 3.8))
        ax.boxplot(data, tick_labels=labels)
        ax.set_yscale("log")
        ax.set_ylabel("position error (mm)")
        ax.set_title(title)
        ax.tick_params(axis="x", labelsize=7)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        rep.figure(fig, caption)
    hl = v.get("heldout_loads")
    if hl:
        rows = []
        for m, r in hl.items():
            for kind in ("measured", "compensated_true_arm"):
                for lab, s in (r.get(kind) or {}).items():
                    rows.append((f"{m} kg (trained on {', '.join(f'{x:g}' for x in r['train_loads_kg'])})",
                                 kind.replace("_", " "), lab, s["median"], s["p95"]))
        rep.table(["held-out payload", "evaluated on", "route", "median (mm)", "95 % (mm)"],
                  rows, left_cols=3,
                  caption="Held-out payloads: the paper's per-load interpolation against one "
                          "joint fit across loads (compensation on the true arm with the "
                          "full-model IK for both)")


def _chain_section(rep, ctx):
    """Every measuring stage against the truth (synthetic datasets; validate's ``chain``)."""
    v = _read(ctx.output_path("validate", "validation"))
    chain = (v or {}).get("chain")
    if not chain:
        return
    rep.section("Measurement chain against the truth (synthetic world)")
    rows = []
    intr = chain.get("intrinsics")
    if intr:
        rows.append(("intrinsics", "largest projection difference over the image",
                     f"{intr['max_projection_difference_px']:.3f} px"
                     + (f" ({intr['max_projection_difference_rotation_free_px']:.3f} px after "
                        f"the camera-frame turn of {1e6 * intr['implied_rotation_rad']:.1f} urad "
                        "that the hand-eye absorbs)"
                        if "implied_rotation_rad" in intr else ""),
                     f"focal length {1e2 * intr['focal_error_rel']:+.4f} %, worst parameter "
                     f"{intr.get('worst_error_over_sigma') or float('nan'):.2f} sigma"))
    for role, r in (chain.get("vision") or {}).items():
        rows.append((f"vision, {role}", "depth error: bias / RMS",
                     f"{r['depth']['mean_um']:+.1f} / {r['depth']['rms_um']:.1f} um",
                     f"lateral RMS {r['lateral']['rms_um']:.1f} um, rotation "
                     f"{r['rotation_rms_mrad']:.3f} mrad; error / reported std "
                     f"{r['error_over_std_rms'] or float('nan'):.2f}"))
    for name, r in (chain.get("handeye") or {}).items():
        rows.append((f"hand-eye, {name}", "position / rotation error",
                     f"{r['position_um']:.1f} um / {r['rotation_mrad']:.4f} mrad",
                     f"{r.get('error_over_sigma_rms', float('nan')):.2f} sigma (RMS per dof)"))
    pt = chain.get("pose_table")
    if pt:
        rows.append(("pose table", "position error: median / RMS",
                     f"{pt['position']['median_abs_um']:.1f} / {pt['position']['rms_um']:.1f} um",
                     f"rotation RMS {pt['rotation_rms_mrad']:.3f} mrad"))
    rep.table(["stage", "figure", "value", "more"], rows, left_cols=4,
              caption="Each stage's output against the synthetic world's truth (no stage read "
                      "the truth). What the world still makes easier than a laboratory: "
                      "docs/synthetic.md, 'What the lab world still makes easier'.")


def _budget_section(rep, ctx):
    """The predicted error at the held-out configurations by source, next to the measured."""
    if not ctx.has_run("budget"):
        return
    b = _read(ctx.output_path("budget", "budget"))
    if not b or not b.get("rows"):
        return
    rep.section("Error budget at the held-out configurations")
    rows = [(r["source"], r["rms_mm"], r["median_mm"], r["note"]) for r in b["rows"]]
    rows.append(("measurement chain (the rows above identification)", b["chain"]["rms_mm"],
                 b["chain"]["median_mm"], "in quadrature"))
    rows.append(("predicted total", b["total"]["rms_mm"], b["total"]["median_mm"],
                 "in quadrature"))
    meas = b.get("measured")
    if meas:
        rows.append((f"measured ({meas['where']})", meas["rms_mm"], meas["median_mm"], ""))
        gap = np.sqrt(max(meas["rms_mm"] ** 2 - b["total"]["rms_mm"] ** 2, 0.0))
        rows.append(("not predicted: sqrt(measured^2 - predicted^2)", gap, None,
                     "what neither the chain nor the fit's residual accounts for"))
    rep.table(["source", "RMS (mm)", "median (mm)", "how"], rows, left_cols=1,
              caption="Predicted 1-sigma position error (RMS of the 3-D error) at every "
                      "held-out configuration of the result method's fits, by source "
                      "(pipeline/budget.py: each source's covariance through the "
                      "identification linearised at the fit).")
    rep.paragraph(budget_sentence(b))


def budget_sentence(b: dict) -> str:
    """Which term dominates, in words."""
    chain_rows = [r for r in b["rows"] if r["source"] != "identification"]
    ident = next((r for r in b["rows"] if r["source"] == "identification"), None)
    text = ""
    if chain_rows:
        top = max(chain_rows, key=lambda r: r["rms_mm"])
        text = (f"Of the measurement chain, {top['source']} dominates ({top['rms_mm']:.3g} mm of "
                f"{b['chain']['rms_mm']:.3g} mm). ")
    if ident is not None and ident["rms_mm"] > 2 * b["chain"]["rms_mm"]:
        text += (f"The fit's own covariance ({ident['rms_mm']:.3g} mm) is far above the chain's: "
                 "its residual is not the chain's noise, the model misses physics (see the "
                 "model lab).")
    elif ident is not None:
        text += (f"The fit's own covariance ({ident['rms_mm']:.3g} mm) is of the chain's size: "
                 "its residual is what the chain explains.")
    return text


def _lab_section(rep, ctx):
    if not ctx.has_run("lab"):  # switched off (a lab/ folder of an earlier run is stale)
        return
    d = ctx.stage_dir("lab")
    s = _read(ctx.output_path("lab", "lab"))
    if s is None:
        return
    rep.section("Model lab: what the model misses")
    steps = s["steps"]
    first, last = steps[0], steps[-1]
    rep.paragraph(
        f"Held-out position error (grouped cross-validation) {first['heldout_rms_mm']:.4g} mm "
        f"with the calibrated model, {last['heldout_rms_mm']:.4g} mm after "
        f"{len(steps) - 1} added effect(s); noise floor {last['noise_floor_mm']:.4g} mm. "
        f"Stopped: {s['stop_reason']}.")
    rows = [(st_["index"], st_["added"] or "start: " + " + ".join(st_["effects"]),
             st_["n_params"], st_["heldout_rms_mm"], st_["noise_floor_mm"])
            for st_ in steps]
    rep.table(["step", "model change", "parameters", "held-out RMS (mm)", "noise floor (mm)"],
              rows, left_cols=2)
    for st_ in steps[1:]:
        sug = st_.get("suggestion") or {}
        if sug:
            rep.paragraph(f"Step {st_['index']}, {st_['added']}: {sug.get('description', '')}. "
                          f"{sug.get('explanation', '')}")
    if (d / "error_fall.png").is_file():
        rep.figure(d / "error_fall.png", "Held-out error per step of the model lab, each added "
                                         "effect named; the bar line is the noise floor.")
    for sub, when in (("views_before", "with the calibrated model"),
                      ("views_after", "after the lab's additions")):
        png = d / sub / "residual_vs_joint_angles.png"
        if png.is_file():
            rep.figure(png, f"Apparent joint-angle error against every joint angle, {when}, "
                            "coloured by approach direction (all views and partial-residual "
                            f"plots: {d / sub})")
    rep.paragraph("<pre>" + _escape(last["verdict"]) + "</pre>", raw=True)
    rep.paragraph(f"The lab's final model is {d / 'model.json'}; add its effects to a "
                  "calibration with 'elastocal calibrate --effects ...'.")


def build_report(ctx: StageContext) -> HtmlReport:
    """The report of a run whose stages up to the lab are done (see the module docstring)."""
    robot = ctx.robot
    rep = HtmlReport(f"elastocal calibration report: {robot.name}")
    rep.paragraph(f"Dataset {ctx.dataset}; result method: {_label(ctx.options.method)}.")
    _dataset_section(rep, ctx, robot)
    _intrinsics_section(rep, ctx)
    _vision_section(rep, ctx)
    _handeye_section(rep, ctx)
    _excluded_section(rep, ctx)
    fits, summary = ctx.fits().per_method, ctx.summary("identify")
    _identify_section(rep, ctx, fits, summary)
    _outlier_section(rep, ctx, summary)
    _param_section(rep, ctx, fits)
    _residual_section(rep, ctx, fits)
    _validation_section(rep, ctx)
    _chain_section(rep, ctx)
    _budget_section(rep, ctx)
    _lab_section(rep, ctx)
    timing = [(r.name, "ran" if r.ran else "cached", r.elapsed_s) for r in ctx.records]
    rep.section("Run")
    rep.table(["stage", "", "time (s)"], timing, left_cols=2)
    return rep
