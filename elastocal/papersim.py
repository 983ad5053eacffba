"""The paper's simulation study (Section 5) reproduced: ``elastocal paper-sim``.

k = 12 arm of Table 2 (joint limits +/-90 deg, our choice: the paper gives none), true errors
of Table 3 from the independent simulator (``synthetic_images.truth.paper12_truth``),
``n_configs`` calibration configurations chosen by DETMAX (``calib.design.detmax``) from a
random candidate pool, ``n_test`` random test configurations. For every method: the
per-parameter accuracy (eq. 30) after one linear step and after convergence, the position
residual (eq. 31) at the test configurations uncalibrated / after one step / after
convergence, iterations and time, and per-iteration ``||dU_q||`` and test residual
(Fig. 7-8). A noisy variant (camera-sized noise) shows the held-out error against the
number of configurations, DETMAX against random choice, measured against predicted.

    >>> res = run_paper_sim(PaperSimConfig(n_test=300))        # doctest: +SKIP
    >>> paths = write_outputs(res, "out/paper-sim"); print(format_table(res))
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from calib.model import Model
    from calib.robot.nominal import Robot
    from calib.tables.posetable import PoseTable
    from synthetic_images.truth import TrueRobot

#: the paper's reported figures (Section 5, MATLAB R2023b, 2.10 GHz CPU)
PAPER = {
    "accuracy_converged_max_pct": 0.025,
    "accuracy_first_step_pct": "1e3 - 9e3 for some parameters",
    "median_one_step_mm": 28.629,
    "median_converged_mm": 1.051e-4,
    "runtime_s": 40.534,
}

METHOD_LABELS = {
    "adaptive": "M1 adaptive",
    "iterative": "M2 iterative",
    "lm": "M3 LM",
    "default": "default",
    "gn": "plain GN",
}


@dataclass(frozen=True)
class PaperSimConfig:
    """Settings of the study (defaults: the paper's).

    n_configs : calibration configurations; n_test : random test configurations
    n_candidates : DETMAX candidate pool size; design : "detmax" or "random"
    methods : identification methods compared (names of ``calib.identify``)
    seed : seed of every random draw
    noisy : run the noisy variant; sigma_pos_mm, sigma_rot_rad : its 1-sigma per component
    noisy_configs : numbers of configurations of the noisy variant
    noisy_methods : methods fitted at every size of the noisy variant (all ``methods`` are
        fitted at ``n_configs``)
    limit_deg : joint limits +/- (deg)
    """

    n_configs: int = 60
    n_test: int = 1000
    n_candidates: int = 3000
    design: str = "detmax"
    methods: tuple = ("adaptive", "iterative", "lm", "default")
    seed: int = 0
    noisy: bool = True
    sigma_pos_mm: float = 0.06
    sigma_rot_rad: float = 2e-4
    noisy_configs: tuple = (60, 120, 300)
    noisy_methods: tuple = ("default", "gn")
    limit_deg: float = 90.0
    extra: dict = field(default_factory=dict)


def _stats(e: np.ndarray) -> dict:
    e = np.asarray(e, dtype=float)
    return {
        "median": float(np.median(e)),
        "mean": float(np.mean(e)),
        "p25": float(np.percentile(e, 25)),
        "p75": float(np.percentile(e, 75)),
        "p95": float(np.percentile(e, 95)),
        "max": float(np.max(e)),
        "rms": float(np.sqrt(np.mean(e**2))),
    }


def _table(prefix: str, q: np.ndarray):
    from calib.tables.posetable import PoseTable

    n = q.shape[0]
    width = max(3, len(str(n)))
    return PoseTable(config=tuple(f"{prefix}{i + 1:0{width}d}" for i in range(n)),
                     seq=np.arange(1, n + 1), q_rad=q, source=f"<paper-sim {prefix}>")


def _choose(model, pool, n, rng, design, sigma_pos_mm=None, sigma_rot_rad=None, test_q=None):
    """(q (n, k), description dict) of the calibration configurations."""
    from calib.design.detmax import detmax, predict_accuracy

    if design == "detmax":
        d = detmax(model, pool, n, rng=rng, sigma_pos_mm=sigma_pos_mm,
                   sigma_rot_rad=sigma_rot_rad, test_q=test_q)
        return d.q_rad, {
            "design": "detmax",
            "logdet": d.logdet,
            "n_candidates": d.n_candidates,
            "predicted": d.accuracy.to_dict(),
            "elapsed_s": d.elapsed_s,
            "message": d.message,
        }
    idx = rng.choice(pool.shape[0], size=n, replace=False)
    predicted = predict_accuracy(model, pool[idx], sigma_pos_mm=sigma_pos_mm,
                                 sigma_rot_rad=sigma_rot_rad, test_q=test_q)
    return pool[idx], {"design": design, "predicted": predicted.to_dict()}


def _accuracy_pct(est, true):
    return 100.0 * np.abs((np.asarray(est) - true) / true)


def _fit(model, data, method, sigma_pos_mm=None, sigma_rot_rad=None, keep_iterates=False):
    from calib.identify import Problem, get_method

    pb = Problem(model, data, sigma_pos_mm, sigma_rot_rad)
    xs = []

    def cb(rec, x):
        if keep_iterates:
            xs.append(np.array(x, copy=True))

    res = get_method(method)(pb, model.zeros(), callback=cb)
    return res, xs


def run_paper_sim(cfg: PaperSimConfig | None = None, progress: bool = False) -> dict:
    """Run the study; returns a JSON-ready dict (see :func:`write_outputs`).

    Runs with single-threaded BLAS (every matrix of the study is small, and threads that
    compete for shared cores only slow it down; see :mod:`calib.utils.threads`)."""
    from calib.utils.threads import blas_threads

    with blas_threads(1):
        return _run(cfg or PaperSimConfig(), progress)


@dataclass(frozen=True)
class _Study:
    """The fixed problem of one study: the arm, its truth, the model and the test set."""

    robot: Robot             # the k = 12 arm of Table 2
    truth: TrueRobot         # its errors of Table 3 (the independent simulator)
    model: Model             # MDH + Chebyshev order 2
    true_params: np.ndarray  # (P,) the truth in the model's parameter order
    pool: np.ndarray         # (n_candidates, k) rad, candidate configurations
    test: PoseTable          # the random test configurations
    T_test: np.ndarray       # (n_test, 4, 4) mm, true poses of the test configurations


def _check_methods(cfg: PaperSimConfig) -> None:
    from calib.identify import available_methods
    from calib.utils.errors import InputError

    unknown = [m for m in (*cfg.methods, *cfg.noisy_methods) if m not in available_methods()]
    if unknown:
        raise InputError(f"unknown method '{unknown[0]}' (available: "
                         f"{', '.join(available_methods())})")


def _study(cfg: PaperSimConfig, rng) -> _Study:
    from calib.calibration import build_model
    from calib.robot.nominal import paper12_robot
    from synthetic_images.truth import paper12_truth

    robot = paper12_robot(cfg.limit_deg)
    truth = paper12_truth(robot)
    model = build_model(robot, order=2)
    true_named = truth.named_parameters()
    pool = robot.random_configurations(cfg.n_candidates, rng)
    test = _table("t", robot.random_configurations(cfg.n_test, rng))
    return _Study(robot, truth, model, np.array([true_named[n] for n in model.param_names]),
                  pool, test, truth.flange_poses(test))


def _progress_bar(cfg: PaperSimConfig, progress: bool):
    """``(tick(what), close())`` of a tqdm bar over the study's steps (no-ops without it)."""
    if not progress:
        return (lambda what: None), (lambda: None)
    from tqdm import tqdm

    n_steps = len(cfg.methods) + (len(cfg.noisy_configs) if cfg.noisy else 0) + 1
    bar = tqdm(total=n_steps, desc="paper-sim", unit="step", leave=False, disable=None)

    def tick(what):
        bar.set_postfix_str(what)
        bar.update(1)

    return tick, bar.close


def _method_result(method: str, bound, data, st: _Study, uncal_mm: np.ndarray) -> dict:
    """One method on the noise-free data: accuracy (eq. 30), test residual (eq. 31) after
    one step and after convergence, and the per-iteration history (Fig. 7-8)."""
    from calib.calibration import position_errors_mm

    def test_err(p):
        return position_errors_mm(bound.predict(p, st.test), st.T_test)

    res, xs = _fit(bound, data, method, keep_iterates=True)
    e_conv = test_err(res.params)
    first = res.first_step if res.first_step is not None else res.params
    e_first = test_err(first)
    per_iter = [float(np.median(uncal_mm))] + [float(np.median(test_err(x))) for x in xs]
    acc_c = _accuracy_pct(res.params, st.true_params)
    acc_f = _accuracy_pct(first, st.true_params)
    return {
        "label": METHOD_LABELS.get(method, method),
        "converged": res.converged,
        "message": res.message,
        "n_iter": res.n_iter,
        "time_s": res.elapsed_s,
        "extra": dict(res.extra),
        "accuracy_converged_pct": acc_c.tolist(),
        "accuracy_first_step_pct": acc_f.tolist(),
        "accuracy_converged_max_pct": float(np.max(acc_c)),
        "accuracy_first_step_max_pct": float(np.max(acc_f)),
        "max_rel_error": float(np.max(acc_c) / 100.0),
        "test_first_step_mm": _stats(e_first),
        "test_converged_mm": _stats(e_conv),
        "test_first_step_samples_mm": e_first.tolist(),
        "test_converged_samples_mm": e_conv.tolist(),
        "history": {
            "step_norm": [h.step_norm for h in res.history],
            "train_pos_rms_mm": [h.pos_rms_mm for h in res.history],
            "test_median_mm": per_iter,
            "weights": [list(h.weights) for h in res.history],
            "damping": [h.damping for h in res.history],
            "accepted": [h.accepted for h in res.history],
            "elapsed_s": [h.elapsed_s for h in res.history],
        },
    }


def _run(cfg: PaperSimConfig, progress: bool) -> dict:
    from calib.calibration import position_errors_mm

    _check_methods(cfg)
    t_start = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    st = _study(cfg, rng)
    tick, close = _progress_bar(cfg, progress)
    q_cal, design_info = _choose(st.model, st.pool, cfg.n_configs, rng, cfg.design,
                                 test_q=st.test.q_rad)
    data = st.truth.pose_table(_table("c", q_cal))
    bound = st.model.bind(data)
    tick("design")
    uncal = position_errors_mm(bound.predict(bound.zeros(), st.test), st.T_test)
    methods = {}
    for m in cfg.methods:
        methods[m] = _method_result(m, bound, data, st, uncal)
        tick(m)
    noisy = None
    if cfg.noisy:
        noisy = _noisy_study(cfg, st.model, st.truth, st.pool, st.test, st.T_test, rng, tick)
    close()
    return {
        "format": "elastocal-paper-sim",
        "version": 1,
        "settings": {**asdict(cfg), "methods": list(cfg.methods),
                     "noisy_configs": list(cfg.noisy_configs),
                     "noisy_methods": list(cfg.noisy_methods),
                     "joint_limits": f"+/-{cfg.limit_deg:g} deg (the paper gives none)",
                     "weighting": "whitened residuals, 0.05 mm / 1e-4 rad (noise-free study)"},
        "paper": PAPER,
        "robot": st.robot.name,
        "n_params": len(st.true_params),
        "param_names": st.model.param_names,
        "true_params": st.true_params.tolist(),
        "design": design_info,
        "test_uncalibrated_mm": _stats(uncal),
        "test_uncalibrated_samples_mm": uncal.tolist(),
        "methods": methods,
        "noisy": noisy,
        "elapsed_s": time.perf_counter() - t_start,
    }


def _noisy_study(cfg, model, truth, pool, test, T_test, rng, tick) -> dict:
    """Held-out error against the number of configurations with camera-sized noise."""
    from calib.calibration import position_errors_mm

    sp, sr = cfg.sigma_pos_mm, cfg.sigma_rot_rad
    rows = []
    methods_at_n = {}
    for n in cfg.noisy_configs:
        entry = {"n_configs": int(n)}
        designs = [cfg.design, "random"] if cfg.design == "detmax" else [cfg.design]
        for design in dict.fromkeys(designs):
            q, info = _choose(model, pool, n, rng, design, sp, sr, test_q=test.q_rad)
            data = truth.pose_table(_table("c", q), sp, sr, rng=rng)
            bound = model.bind(data)
            key = "detmax" if design == "detmax" else "random"
            res_d = {"design": info.get("design"),
                     "predicted_median_mm": info.get("predicted", {}).get("pos_median_mm"),
                     "predicted_rms_mm": info.get("predicted", {}).get("pos_rms_mm")}
            which = cfg.methods if (n == cfg.n_configs and key == "detmax") else cfg.noisy_methods
            for m in dict.fromkeys([*cfg.noisy_methods, *which]):
                res, _ = _fit(bound, data, m, sp, sr)
                e = position_errors_mm(bound.predict(res.params, test), T_test)
                res_d[m] = {"median_mm": float(np.median(e)),
                            "rms_mm": float(np.sqrt(np.mean(e**2))),
                            "p95_mm": float(np.percentile(e, 95)),
                            "n_iter": res.n_iter, "time_s": res.elapsed_s,
                            "converged": res.converged}
                if n == cfg.n_configs and key == "detmax":
                    methods_at_n[m] = res_d[m]
            entry[key] = res_d
        rows.append(entry)
        tick(f"noisy n={n}")
    return {"sigma_pos_mm": sp, "sigma_rot_rad": sr, "by_n": rows,
            "methods_at_n_configs": methods_at_n}


# ------------------------------------------------------------------------------ output
def _fmt(v, spec=".4g"):
    if v is None:
        return "-"
    return format(v, spec)


def format_table(res: dict) -> str:
    """Side-by-side table of the methods (text, also valid markdown)."""
    u = res["test_uncalibrated_mm"]
    lines = [
        f"paper-sim: k=12, {res['n_params']} parameters, {res['settings']['n_configs']} "
        f"configurations ({res['design']['design']}), {res['settings']['n_test']} test "
        f"configurations; uncalibrated median {u['median']:.4g} mm",
        "",
        "| method | converged | iterations | time (s) | max accuracy err one step (%) | "
        "max accuracy err converged (%) | median one step (mm) | median converged (mm) | "
        "p95 converged (mm) |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in res["methods"].values():
        lines.append(
            f"| {r['label']} | {'yes' if r['converged'] else 'NO'} | {r['n_iter']} | "
            f"{r['time_s']:.3f} | {r['accuracy_first_step_max_pct']:.4g} | "
            f"{r['accuracy_converged_max_pct']:.3g} | {r['test_first_step_mm']['median']:.4g} | "
            f"{r['test_converged_mm']['median']:.3g} | {r['test_converged_mm']['p95']:.3g} |"
        )
    p = res["paper"]
    lines.append(
        f"| paper (M1, MATLAB) | yes | - | {p['runtime_s']} | {p['accuracy_first_step_pct']} | "
        f"< {p['accuracy_converged_max_pct']} | {p['median_one_step_mm']} | "
        f"{p['median_converged_mm']} | - |"
    )
    nz = res.get("noisy")
    if nz:
        lines += [
            "",
            f"noisy variant: {nz['sigma_pos_mm']} mm / {nz['sigma_rot_rad']} rad per component; "
            "held-out median position error (mm)",
            "",
        ]
        meths = res["settings"]["noisy_methods"]
        head = ["n configs", "design"] + [f"{m}" for m in meths] + ["predicted"]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("| " + " | ".join(["---"] * 2 + ["---:"] * (len(head) - 2)) + " |")
        for row in nz["by_n"]:
            for key in ("detmax", "random"):
                if key not in row:
                    continue
                d = row[key]
                cells = [str(row["n_configs"]), d["design"]]
                cells += [_fmt(d[m]["median_mm"]) if m in d else "-" for m in meths]
                cells.append(_fmt(d.get("predicted_median_mm")))
                lines.append("| " + " | ".join(cells) + " |")
        at = nz.get("methods_at_n_configs") or {}
        if at:
            lines += ["", f"noisy, {res['settings']['n_configs']} DETMAX configurations, "
                      "all methods on the same data:", "",
                      "| method | median (mm) | RMS (mm) | iterations | time (s) | converged |",
                      "| --- | ---: | ---: | ---: | ---: | --- |"]
            for m, d in at.items():
                lines.append(f"| {METHOD_LABELS.get(m, m)} | {d['median_mm']:.4g} | "
                             f"{d['rms_mm']:.4g} | {d['n_iter']} | {d['time_s']:.3f} | "
                             f"{'yes' if d['converged'] else 'NO'} |")
    return "\n".join(lines)


def figures(res: dict) -> dict:
    """File name -> matplotlib Figure of the study (paper Fig. 4, 6, 7, 8, noisy)."""
    from calib.utils import plotting

    out = {}
    meths = res["methods"]
    series = {}
    for m in ("default", "adaptive"):
        if m in meths:
            series[f"{meths[m]['label']}: after one step"] = meths[m]["accuracy_first_step_pct"]
            series[f"{meths[m]['label']}: converged"] = meths[m]["accuracy_converged_pct"]
    if not series:
        for r in meths.values():
            series[f"{r['label']}: converged"] = r["accuracy_converged_pct"]
    out["fig4_accuracy_per_parameter.png"] = plotting.accuracy_per_parameter(
        series, res["param_names"], threshold_pct=res["paper"]["accuracy_converged_max_pct"],
        title="Identification accuracy per parameter (eq. 30), noise-free k=12")
    groups = {"uncalibrated": res["test_uncalibrated_samples_mm"]}
    for r in meths.values():
        groups[f"{r['label']}\none step"] = r["test_first_step_samples_mm"]
    for r in meths.values():
        groups[f"{r['label']}\nconverged"] = r["test_converged_samples_mm"]
    out["fig6_residual_boxplots.png"] = plotting.residual_boxplots(
        groups, title=f"Position residual at {res['settings']['n_test']} test configurations "
        "(eq. 31; whiskers 5-95 %)")
    markers = {m: r["extra"].get("restarts_at", []) for m, r in meths.items()}
    out["fig7_step_norm.png"] = plotting.convergence(
        {r["label"]: r["history"]["step_norm"][1:] for r in meths.values()},
        "||dU_q|| (mixed units)", title="Step norm per iteration (Fig. 7)",
        markers={meths[m]["label"]: [i - 1 for i in v] for m, v in markers.items()},
        threshold=1e-5, threshold_label="eps_U = 1e-5")
    out["fig8_test_residual_per_iteration.png"] = plotting.convergence(
        {r["label"]: r["history"]["test_median_mm"] for r in meths.values()},
        "median test position residual (mm)",
        title="Test residual per iteration (Fig. 8; iteration 0 = uncalibrated)")
    nz = res.get("noisy")
    if nz:
        ns = [row["n_configs"] for row in nz["by_n"]]
        ser = {}
        for key in ("detmax", "random"):
            rows = [row.get(key) for row in nz["by_n"]]
            if not all(rows):
                continue
            for m in res["settings"]["noisy_methods"]:
                ser[f"{key} {m}"] = [r[m]["median_mm"] for r in rows]
            if all(r.get("predicted_median_mm") is not None for r in rows):
                ser[f"{key} predicted"] = [r["predicted_median_mm"] for r in rows]
        out["noisy_error_vs_configs.png"] = plotting.error_vs_configurations(
            ns, ser, ylabel="held-out median position error (mm)",
            title=f"Noise {nz['sigma_pos_mm']} mm / {nz['sigma_rot_rad']} rad: error vs "
            "number of configurations")
    return out


def summary_markdown(res: dict, command: str = "") -> str:
    lines = ["# The paper's simulation study (Section 5), reproduced", ""]
    if command:
        lines += ["Produced by:", "", f"    {command}", ""]
    lines += [format_table(res), "",
              f"Total run time {res['elapsed_s']:.1f} s. Figures: "
              + ", ".join(sorted(figures_names(res))) + "."]
    return "\n".join(lines) + "\n"


def figures_names(res: dict) -> list[str]:
    names = ["fig4_accuracy_per_parameter.png", "fig6_residual_boxplots.png",
             "fig7_step_norm.png", "fig8_test_residual_per_iteration.png"]
    if res.get("noisy"):
        names.append("noisy_error_vs_configs.png")
    return names


def write_outputs(res: dict, out_dir, command: str = "") -> list[Path]:
    """Write ``paper_sim.json``, ``summary.md`` and the PNG figures as the output folder
    ``out_dir`` of ``elastocal paper-sim`` (:func:`calib.utils.outputs.output_directory`: a new
    folder appears complete or not at all, a previous paper-sim output is replaced, any
    other non-empty folder is refused).

    Everything is rendered in memory first, so a failure leaves no half-written file.
    """
    from calib.utils import plotting
    from calib.utils.fileio import atomic_write_bytes, atomic_write_json, atomic_write_text
    from calib.utils.outputs import output_directory

    out_dir = Path(out_dir)
    pngs = {name: plotting.png_bytes(fig) for name, fig in figures(res).items()}
    md = summary_markdown(res, command)
    with output_directory(out_dir, "paper-sim") as tmp:
        names = [atomic_write_json(tmp / "paper_sim.json", res).name,
                 atomic_write_text(tmp / "summary.md", md).name]
        for name, data in pngs.items():
            names.append(atomic_write_bytes(tmp / name, data).name)
    return [out_dir / n for n in names]
