"""One figure that shows whether a hand-eye result can be trusted (matplotlib, Agg).

Panels: the arc residuals of both joint axes; the per-angle ``T_K_m1`` in the components
that are not a convention (z, tilts about x and y) against the spread the tracker noise
explains; the dual-target ``T_c_0`` of each photographed configuration against the chosen
``T_c_0`` and the direct route; and how far the classic solvers land (log scale).
"""

from __future__ import annotations

import io
import math

import numpy as np

from calib.utils import se3
from calib.utils.fileio import atomic_write_bytes

__all__ = ["plot_handeye"]


def _arc_panel(ax, result) -> None:
    """Arc residuals (along the axis and radial) of both joint axes."""
    K = result.K
    for j, mk in ((K, "o"), (K - 1, "s")):
        a = result.axes[j]
        f = a.fit
        if f.residuals_mm is None:
            continue
        ang = np.degrees(np.concatenate([np.unwrap(x) for x in f.angles_rad]))
        ax.plot(ang, 1e3 * f.residuals_mm[0], mk, ms=4, label=f"Z{j} along the axis")
        ax.plot(ang, 1e3 * f.residuals_mm[1], mk, ms=4, mfc="none", label=f"Z{j} radial")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("position on the arc (deg)")
    ax.set_ylabel("residual (um)")
    ax.set_title("arc fits (moving points after taking out the link's motion)")
    ax.legend(fontsize=8)


def _T_K_m1_panel(ax, result) -> None:
    """Per-angle ``T_K_m1`` in z and the tilts about x, y, in units of the 1-sigma the
    tracker noise explains."""
    K = result.K
    per = result.T_K_m1_per_config
    T = result.T_K_m1.T
    R = T[:3, :3]
    ids = list(per)  # in the order of the sweep, as the arc's points
    ang = np.degrees(np.unwrap(result.axes[K].fit.angles_rad[0]))
    if ang.size != len(ids):
        ang = np.arange(len(ids), dtype=float)
    dev = np.array([se3.pose_error(T, per[c]) for c in ids])
    dpos, drot = dev[:, :3] @ R.T, dev[:, 3:] @ R.T
    exp = result.T_K_m1_spread.get("expected_std_z_mm_rx_ry_rad") or [1e-3, 1e-3, 1e-3]
    comps = ((dpos[:, 2], exp[0], f"z{K}", "o-", 1e3, "um"),
             (drot[:, 0], exp[1], f"tilt about x{K}", "s-", 1e3, "mrad"),
             (drot[:, 1], exp[2], f"tilt about y{K}", "^-", 1e3, "mrad"))
    for v, e, name, mk, scale, unit in comps:
        ax.plot(ang, v / e, mk, label=f"{name} (1-sigma {scale * e:.3g} {unit})")
    ax.axhspan(-1, 1, color="0.85")
    for y in (-3, 3):
        ax.axhline(y, color="0.5", ls=":", lw=1)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel(f"marker-1 position on the arc of joint {K} (deg)")
    ax.set_ylabel("deviation from the mean / 1-sigma of the tracker noise")
    ax.set_title(f"T_K_m1 (K = {K}) per angle (the parts that are not a convention)")
    ax.legend(fontsize=8)


def _dual_target_panel(ax, result) -> None:
    """Each photographed configuration's dual-target ``T_c_0`` against the chosen one,
    with the direct route's difference as a line."""
    sel = result.T_c_0.T
    pc = result.T_c_0_per_config
    if pc:
        names = list(pc)
        d = np.array([se3.pose_error(sel, pc[c]) for c in names])
        x = np.arange(len(names))
        ax.bar(x - 0.2, 1e3 * np.linalg.norm(d[:, :3], axis=1), 0.4, label="position (um)")
        ax.bar(x + 0.2, 1e3 * 1e2 * np.linalg.norm(d[:, 3:], axis=1), 0.4,
               label="rotation (mrad x 100)")
        ax.set_xticks(x, names, rotation=60, fontsize=7, ha="right")
        r = result.routes.get("direct")
        if r is not None:
            dd = se3.pose_error(sel, r.T)
            ax.axhline(1e3 * np.linalg.norm(dd[:3]), color="C2", ls="--",
                       label="direct route (position, um)")
        ax.legend(fontsize=8)
    ax.set_ylabel(f"difference from the chosen T_c_0 ({result.T_c_0.method})")
    ax.set_title("dual-target T_c_0 of each photographed configuration")


def _classic_panel(ax, result) -> None:
    """How far the classic solvers' ``T_c_0`` lands from the tracker route (log scale)."""
    sel = result.T_c_0.T
    cl = [c for c in result.classic if np.all(np.isfinite(c.T_c_0))]
    if not cl:
        ax.text(0.5, 0.5, "classic solvers not run", ha="center", va="center")
        ax.set_axis_off()
        return
    dp = [np.linalg.norm(se3.pose_error(sel, c.T_c_0)[:3]) for c in cl]
    y = np.arange(len(cl))
    ax.barh(y, dp, color="C3")
    ax.set_yticks(y, [c.name for c in cl], fontsize=8)
    ax.set_xscale("log")
    sig = math.sqrt(np.trace(result.T_c_0.cov[:3, :3]))
    if np.isfinite(sig) and sig > 0:
        ax.axvline(sig, color="k", ls="--", label="1-sigma of the tracker route")
        ax.legend(fontsize=8)
    ax.set_xlabel("T_c_0 position difference from the tracker route (mm)")
    ax.set_title("classic solvers fed with the nominal kinematics")


def plot_handeye(result, path=None, dpi: int = 110):
    """Draw the figure of a :class:`HandEyeResult`; write it as PNG to ``path`` (atomic)
    when given. Returns the matplotlib Figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 2, figsize=(12, 8.5))
    _arc_panel(axs[0, 0], result)
    _T_K_m1_panel(axs[0, 1], result)
    _dual_target_panel(axs[1, 0], result)
    _classic_panel(axs[1, 1], result)
    fig.suptitle(f"hand-eye: {result.dataset}" + ("" if result.trusted else "  (NOT TRUSTED)"))
    fig.tight_layout()
    if path is not None:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
        atomic_write_bytes(path, buf.getvalue())
    plt.close(fig)
    return fig
