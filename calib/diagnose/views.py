"""Residual views of a diagnosis, as PNG figures in a report folder.

Views: per configuration (position and rotation error in measurement order), per
component, the *apparent joint-angle error* of every joint against its angle (split by
approach direction), against time, against load, against camera depth, and an
added-variable (partial residual) plot for each leading candidate. The apparent error of
joint j in configuration i is the angle change of joint j alone that best explains that
configuration's pose error (whitened least squares on its Jacobian column): structure in
a joint shows up as a pattern in that joint's panel.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from calib.effects.camera_scale import camera_from_T_c_0
from calib.lab.diagnose.linalg import fit
from calib.lab.diagnose.scoring import Scorer
from calib.lab.diagnose.text import diagnosis_text, format_p, full_dict, ordered_results
from calib.robot.kinematics import frames_and_jacobian
from calib.utils.fileio import atomic_write_bytes, atomic_write_text, to_json
from calib.utils.outputs import output_directory
from calib.utils.threads import blas_threads

#: colours of the approach direction (moving down, still, moving up)
DIR_COLOURS = {-1: "tab:blue", 0: "tab:gray", 1: "tab:orange"}


def _figure(w=8.0, h=4.5):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def png_bytes(fig, dpi: int = 110) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def apparent_joint_errors(d) -> np.ndarray:
    """Apparent joint-angle errors (n, k) rad of the diagnosis' residuals."""
    model, data = d.model, d.data
    _, _, J = frames_and_jacobian(model.robot, data.q_rad, model.mdh_offsets(d.params, data))
    Jt = J[:, :, :, 2] / d.fit_sigma[:, :, None]  # (n, 6, k)
    r = d.residuals / d.fit_sigma
    num = np.einsum("nck,nc->nk", Jt, r)
    den = np.einsum("nck,nck->nk", Jt, Jt)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)


def fig_per_configuration(d):
    e = d.residuals
    order = np.argsort(d.data.seq, kind="stable")
    fig = _figure(9, 4.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    pos = np.linalg.norm(e[order, :3], axis=1)
    ax1.bar(np.arange(d.data.n), pos, width=1.0, color="tab:red", label="fit")
    ax1.plot(np.arange(d.data.n), d.heldout.errors_mm[order], "k.", ms=3, label="held out")
    ax1.axhline(d.noise_floor_mm, color="k", ls="--", lw=1, label="noise floor (RMS)")
    ax1.set_ylabel("position error (mm)")
    ax1.legend(fontsize=8, loc="upper right")
    ax2.bar(np.arange(d.data.n), 1000 * np.linalg.norm(e[order, 3:], axis=1), width=1.0, color="tab:blue")
    ax2.set_ylabel("rotation error (mrad)")
    ax2.set_xlabel("configuration, in measurement order (seq)")
    fig.suptitle("Residual per configuration")
    return fig


def fig_components(d):
    e = d.residuals.copy()
    e[:, 3:] *= 1000.0
    fig = _figure(9, 4)
    axs = fig.subplots(1, 6, sharey=False)
    names = ["x (mm)", "y (mm)", "z (mm)", "rx (mrad)", "ry (mrad)", "rz (mrad)"]
    for c, ax in enumerate(axs):
        ax.hist(e[:, c], bins=25, color="tab:red" if c < 3 else "tab:blue", alpha=0.8)
        s = d.sigma_pos_mm if c < 3 else 1000 * d.sigma_rot_rad
        ax.axvline(-s, color="k", ls=":", lw=1)
        ax.axvline(s, color="k", ls=":", lw=1)
        ax.set_title(names[c], fontsize=9)
        ax.tick_params(labelsize=7)
    fig.suptitle("Residual components in the measured frame (dotted: +/- 1 sigma of the noise)")
    return fig


def fig_joint_angles(d):
    app = np.degrees(apparent_joint_errors(d)) * 3600.0  # arcsec
    q = np.degrees(d.data.q_rad)
    s = d.data.approach_direction()
    k = q.shape[1]
    cols = min(4, k)
    rows = math.ceil(k / cols)
    fig = _figure(3.0 * cols, 2.4 * rows)
    axs = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for j in range(k):
        ax = axs[j]
        for sv, colr in DIR_COLOURS.items():
            m = s[:, j] == sv
            if m.any():
                ax.plot(q[m, j], app[m, j], ".", ms=3, color=colr,
                        label={-1: "moving down", 0: "still", 1: "moving up"}[sv] if j == 0 else None)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_title(f"joint {j + 1}", fontsize=9)
        ax.tick_params(labelsize=7)
        if j % cols == 0:
            ax.set_ylabel("apparent error (arcsec)", fontsize=8)
        if j >= k - cols:
            ax.set_xlabel(f"q{j + 1} (deg)", fontsize=8)
    for ax in axs[k:]:
        ax.set_visible(False)
    fig.legend(loc="outside lower center", ncols=3, fontsize=8)
    fig.suptitle("Apparent joint-angle error against each joint's angle, by approach direction")
    return fig


def fig_time(d):
    data = d.data
    t = data.time_s if data.time_s is not None else data.seq.astype(float)
    app = np.degrees(apparent_joint_errors(d)) * 3600.0
    fig = _figure(9, 4.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t, np.linalg.norm(d.residuals[:, :3], axis=1), ".", ms=4, color="tab:red")
    ax1.set_ylabel("position error (mm)")
    k = app.shape[1]
    for j in range(k):
        ax2.plot(t, app[:, j], ".", ms=2, label=f"j{j + 1}")
    ax2.set_ylabel("apparent joint error (arcsec)")
    ax2.set_xlabel("time (s)" if data.time_s is not None else "seq")
    ax2.legend(fontsize=6, ncols=min(k, 6), loc="upper right")
    fig.suptitle("Residual against measurement time")
    return fig


def fig_load(d):
    fig = _figure(6, 4)
    ax = fig.subplots()
    ax.plot(d.data.load_kg, np.linalg.norm(d.residuals[:, :3], axis=1), ".", color="tab:red")
    ax.set_xlabel("payload (kg)")
    ax.set_ylabel("position error (mm)")
    fig.suptitle("Residual against payload")
    return fig


def camera_axis(d):
    """Camera centre and axis in the base frame: given (T_c_0) or estimated (the best
    camera-scale candidate), or (None, None)."""
    T = d.data.extra.get("T_c_0")
    if T is not None:
        c, a = camera_from_T_c_0(T)
        return np.array(c), np.array(a)
    for r in d.results:
        if r.name == "camera-scale" and r.cand.effect.axis is not None:
            return None, np.asarray(r.cand.effect.axis, dtype=float) / np.linalg.norm(r.cand.effect.axis)
    return None, None


def fig_depth(d):
    c, a = camera_axis(d)
    if a is None:
        return None
    T = d.model.predict(d.params, d.data)
    p = T[:, :3, 3]
    depth = (p - (c if c is not None else 0.0)) @ a
    along = np.einsum("nij,nj,i->n", T[:, :3, :3], d.residuals[:, :3], a)  # base-frame error along a
    fig = _figure(6, 4)
    ax = fig.subplots()
    ax.plot(depth, along, ".", color="tab:purple")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("depth along the camera axis (mm)" + ("" if c is not None else ", up to a constant"))
    ax.set_ylabel("position error along the axis (mm)")
    src = "given camera pose" if c is not None else "camera axis estimated from the residuals"
    fig.suptitle(f"Residual against camera depth ({src})", fontsize=10)
    return fig


def fig_partial(d, res):
    """Added-variable plot of a candidate: residual (both projected off the model's
    columns) against the candidate's fitted contribution, in noise units."""
    f = fit(d.model, d.data, d.params, d.fit_sigma, max_iter=1)
    sc = Scorer(f)
    C = sc.columns([res.cand])[0]
    Cp = sc.proj.perp(C)
    beta, *_ = np.linalg.lstsq(Cp, sc.r_perp, rcond=1e-8)
    x = Cp @ beta
    fig = _figure(6, 4.5)
    ax = fig.subplots()
    comp = np.tile(np.arange(6), d.data.n)
    ax.plot(x[comp < 3], sc.r_perp[comp < 3], ".", ms=3, color="tab:red", label="position rows")
    ax.plot(x[comp >= 3], sc.r_perp[comp >= 3], ".", ms=3, color="tab:blue", label="rotation rows")
    lim = np.nanmax(np.abs(x)) if x.size else 1.0
    ax.plot([-lim, lim], [-lim, lim], "k-", lw=1, label="slope 1 (the candidate)")
    ax.set_xlabel("candidate's fitted contribution (noise sigmas)")
    ax.set_ylabel("residual beyond the model (noise sigmas)")
    ax.legend(fontsize=8)
    fig.suptitle(f"Partial residual: {res.spec[:60]} (p {format_p(res.log10_p)})", fontsize=10)
    return fig


def write_report(d, folder, max_partial: int = 6, threads: int | None = 1) -> list[Path]:
    """Write the views, the table and the full diagnosis JSON as the output folder
    ``folder`` of ``elastocal diagnose --report`` (:func:`calib.utils.outputs.output_directory`:
    a new folder appears complete or not at all, a previous report is replaced, any other
    non-empty folder is refused). Returns the files written."""
    folder = Path(folder)
    with output_directory(folder, "diagnose", option="--report") as tmp:
        names = write_report_files(d, tmp, max_partial, threads)
    return [folder / n for n in names]


def write_report_files(d, folder, max_partial: int = 6, threads: int | None = 1) -> list[str]:
    """Write the views (PNG), ``diagnosis.md`` and ``diagnosis.json`` into ``folder``
    (created if needed; each file atomically). Returns the file names."""
    with blas_threads(threads):
        return _write_report(d, Path(folder), max_partial)


def _write_report(d, folder: Path, max_partial: int) -> list[str]:
    figs = [("residual_per_configuration.png", fig_per_configuration(d)),
            ("residual_components.png", fig_components(d)),
            ("residual_vs_joint_angles.png", fig_joint_angles(d)),
            ("residual_vs_time.png", fig_time(d))]
    if np.ptp(d.data.load_kg) > 0:
        figs.append(("residual_vs_load.png", fig_load(d)))
    fd = fig_depth(d)
    if fd is not None:
        figs.append(("residual_vs_camera_depth.png", fd))
    leading = ordered_results(d)[:max_partial] or d.results[:1]
    for i, r in enumerate(leading, 1):
        figs.append((f"partial_{i}_{r.name}.png", fig_partial(d, r)))
    lines = ["# Model-lab diagnosis", "", "```", diagnosis_text(d), "```", ""]
    for name, fig in figs:
        atomic_write_bytes(folder / name, png_bytes(fig))
        lines.append(f"![{name}]({name})")
    atomic_write_text(folder / "diagnosis.md", "\n".join(lines) + "\n")
    atomic_write_text(folder / "diagnosis.json", to_json(full_dict(d)) + "\n")
    return [name for name, _ in figs] + ["diagnosis.md", "diagnosis.json"]
