"""Figures of identification results (PNG bytes, matplotlib's Agg renderer, no pyplot state).

Each function returns a :class:`matplotlib.figure.Figure`; :func:`png_bytes` renders it, so
callers can write files atomically (:func:`calib.utils.fileio.atomic_write_bytes`).

    >>> fig = convergence({"default": [9.7, 1.3, 0.05]}, "||dU_q||")   # doctest: +SKIP
    >>> atomic_write_bytes("fig7.png", png_bytes(fig))
"""

from __future__ import annotations

import io

import numpy as np

#: a fixed colour per method name, so that figures agree with each other
METHOD_COLOURS = {
    "adaptive": "tab:blue",
    "iterative": "tab:orange",
    "lm": "tab:green",
    "default": "tab:red",
    "gn": "tab:purple",
}


#: marker / line style per series index, so that coinciding curves stay visible
_STYLES = (("o", "-", 3.0), ("s", "--", 5.0), ("^", ":", 6.0), ("x", "-.", 6.0),
           ("d", "-", 4.0), ("v", "--", 5.0))


def _style(i: int):
    return _STYLES[i % len(_STYLES)]


def _figure(width_in=8.0, height_in=4.5):
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), layout="constrained")


def colour(name: str, i: int = 0) -> str:
    return METHOD_COLOURS.get(name, f"C{i % 10}")


def png_bytes(fig, dpi: int = 110) -> bytes:
    """PNG encoding of a figure."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _floor(v, floor=1e-16):
    v = np.asarray(v, dtype=float)
    return np.where(np.isfinite(v), np.maximum(v, floor), np.nan)


def accuracy_per_parameter(series: dict, names=None, title: str = "", threshold_pct=None):
    """Per-parameter identification accuracy (paper eq. 30 and Fig. 4), log scale.

    series : label -> (P,) accuracy in percent; names : (P,) parameter names (ticks at
    the first parameter of each joint block); threshold_pct : horizontal reference line.
    """
    fig = _figure(10, 4.5)
    ax = fig.add_subplot()
    P = 0
    merged: dict = {}
    for label, acc in series.items():  # identical series share one set of points
        acc = np.asarray(acc, dtype=float)
        for key, (vals, _) in merged.items():
            if vals.shape == acc.shape and np.array_equal(vals, acc):
                merged[key] = (vals, f"{merged[key][1]} = {label}")
                break
        else:
            merged[label] = (acc, label)
    for i, (acc, label) in enumerate(merged.values()):
        acc = _floor(acc)
        P = acc.size
        mk = _style(i)[0]
        ax.semilogy(np.arange(1, P + 1), acc, mk, ms=2.5, mfc="none", mew=0.7, label=label,
                    color=f"C{i}")
    if threshold_pct is not None:
        ax.axhline(threshold_pct, color="k", ls="--", lw=0.8,
                   label=f"paper's bound {threshold_pct:g} %")
    ax.set_xlabel("parameter index o (layout of model.param_names)")
    ax.set_ylabel("accuracy |(est - true) / true| (%)")
    if names is not None and P:
        blocks = _blocks(names)
        for pos, _ in blocks[1:]:
            ax.axvline(pos + 0.5, color="0.85", lw=0.6, zorder=0)
    ax.set_title(title or "Identification accuracy per parameter (eq. 30)")
    ax.legend(fontsize=8, loc="best")
    ax.grid(True, which="major", axis="y", alpha=0.3)
    return fig


def _blocks(names):
    """(index, effect label) where each effect's block of parameters starts."""
    out, last = [], None
    for i, n in enumerate(names):
        eff = n.split(".")[0]
        if eff != last:
            out.append((i, eff))
            last = eff
    return out


def residual_boxplots(groups: dict, title: str = "", ylabel: str = "position residual (mm)"):
    """Box plots of residual samples (paper Fig. 6), log scale; groups: label -> (n,)."""
    fig = _figure(max(6.0, 1.1 * len(groups) + 2), 4.8)
    ax = fig.add_subplot()
    data = [_floor(np.asarray(v, dtype=float), 1e-16) for v in groups.values()]
    ax.boxplot(data, whis=(5, 95), showfliers=True, flierprops={"markersize": 2})
    ax.set_xticks(np.arange(1, len(groups) + 1), list(groups), rotation=30, ha="right",
                  fontsize=8)
    ax.set_yscale("log")
    for i, v in enumerate(data, start=1):
        med = float(np.nanmedian(v))
        ax.annotate(f"{med:.3g}", (i, med), xytext=(4, 2), textcoords="offset points",
                    fontsize=7)
    ax.set_ylabel(ylabel)
    ax.set_title(title or "Position residual at the test configurations (eq. 31)")
    ax.grid(True, axis="y", alpha=0.3)
    return fig


def convergence(series: dict, ylabel: str, title: str = "", markers: dict | None = None,
                threshold=None, threshold_label: str = ""):
    """Per-iteration curves (paper Fig. 7-8), log scale; series: method -> values per
    iteration (index 0 = the start, or the first iteration as the caller defines).
    ``markers``: method -> iteration indices to mark (weight reductions, restarts)."""
    fig = _figure(8, 4.5)
    ax = fig.add_subplot()
    for i, (name, vals) in enumerate(series.items()):
        v = _floor(vals)
        it = np.arange(v.size)
        mk, ls, ms = _style(i)
        ax.semilogy(it, v, marker=mk, ls=ls, ms=ms, mfc="none", lw=1.0, label=name,
                    color=colour(name, i))
        if markers and markers.get(name):
            idx = [j for j in markers[name] if 0 <= j < v.size]
            ax.semilogy(idx, v[idx], "x", color=colour(name, i), ms=7)
    if threshold is not None:
        ax.axhline(threshold, color="k", ls="--", lw=0.8, label=threshold_label or None)
    ax.set_xlabel("iteration q")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(True, which="major", alpha=0.3)
    return fig


def error_vs_configurations(n_configs, series: dict, ylabel: str = "held-out position error (mm)",
                            title: str = ""):
    """Held-out error against the number of configurations; series: label -> values."""
    fig = _figure(7, 4.5)
    ax = fig.add_subplot()
    for i, (label, vals) in enumerate(series.items()):
        mk, ls, ms = _style(i)
        if "predicted" in label:
            mk, ls = "", ":"
        ax.loglog(n_configs, _floor(vals), marker=mk or None, ls=ls, ms=ms, mfc="none",
                  label=label, color=f"C{i}")
    ax.set_xlabel("number of calibration configurations")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    return fig
