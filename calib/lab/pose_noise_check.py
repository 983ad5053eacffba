"""The lab's check for a measuring-side error: pose errors that turn about a pivot.

A camera that reads its pose from a board errs by a rotation about the board
(:mod:`calib.identify.pose_noise`); no robot model removes that. The lab tests for it on
the residuals of the **richest model it tried** (most parameters: on the UR10 the full
geometry, although the lab keeps the registration): robot structure a model lacks turns
the camera about points too (a joint offset turns it about that joint's axis), so the
residuals of a poorer model mix both, and those of the richest one show the measuring side
best. That model is refitted on every row by plain least squares, and
:func:`calib.identify.pivot_test.pivot_test` gives the p-value against independent noise.

    >>> check = lab_pivot_check(robot, poses, lab)              # doctest: +SKIP
    >>> print("\\n".join(finding_lines(check)))
"""

from __future__ import annotations

import logging

import numpy as np

from calib.calibration import build_model, calibrate
from calib.identify.pivot_test import MIN_ROWS, P_THRESHOLD, pivot_test
from calib.lab.cv import cut_label
from calib.utils.errors import ElastocalError

log = logging.getLogger(__name__)


def richest_tried(lab) -> tuple[str | None, tuple[str, ...], int] | None:
    """(geometry, effects, n_params) of the model with the most parameters that the lab's
    cross-validation scored, or None (no CV selection: the lab's final model is its richest)."""
    sel = lab.cv_selection
    if sel is None:
        return None
    best = max((s for c in sel.choices for s in c.scores), key=lambda s: s.n_params)
    return best.geometry, tuple(best.effects), best.n_params


def lab_pivot_check(robot, poses, lab, *, sigma_pos_mm=None, sigma_rot_rad=None,
                    order: int = 2, seed: int = 0) -> dict | None:
    """The pivot test (:func:`calib.identify.pivot_test.pivot_test`) on the richest model
    the lab tried, refitted by plain least squares on every row of ``poses``; None for a
    table with too few rows with a measured rotation, or when that fit fails.

    Returns the test's figures plus ``model`` (its label), ``n_params``, ``named`` (the
    finding passes, p below ``P_THRESHOLD``) and the lab's final held-out RMS (mm).
    """
    if int(np.asarray(poses.observed, bool).all(axis=1).sum()) < MIN_ROWS:
        return None  # point rows (no rotation): nothing to turn, no extra fit
    richest = richest_tried(lab)
    fit = {"loss": "linear", "sigma_pos_mm": sigma_pos_mm, "sigma_rot_rad": sigma_rot_rad}
    try:
        if richest is None:
            cal = calibrate(robot, poses, model=lab.final.model, x0=lab.final.params, **fit)
            label = "the lab's final model"
        else:
            geometry, effects, _ = richest
            model = build_model(robot, ",".join(effects) or None, geometry=geometry, data=poses,
                                chebyshev=lab.chebyshev, order=order)
            cal = calibrate(robot, poses, model=model, reduce=True, **fit)
            label = " + ".join([geometry or "mdh", *effects])
        test = pivot_test(cal, poses, sigma_pos_mm, sigma_rot_rad, seed=seed)
    except (ElastocalError, ValueError, np.linalg.LinAlgError) as e:
        log.warning("could not test the pose errors for a pivot: %s", e)
        return None
    if test is None:
        return None
    out = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in test.items()}
    return {**out, "model": label, "n_params": int(cal.model.n_params),
            "named": bool(test["significant"]), "p_threshold": P_THRESHOLD,
            "lab_heldout_rms_mm": float(lab.steps[-1].heldout_rms_mm)}


def finding_lines(check: dict | None) -> list[str]:
    """The console lines of a named finding (each under 160 characters), else []."""
    if not check or not check["named"]:
        return []
    c = np.asarray(check["pivot_mm"])
    ahead = " ahead of it (+z)" if c[2] > 0.8 * check["distance_mm"] else ""
    p = check["p_value"]
    p_txt = f"p <= {p:.1e}" if p <= 1.0 / check["draws"] + 1e-12 else f"p {p:.1e}"
    turn = 1e3 * np.sqrt(3) * check["sigma_turn_noise_rad"]
    turn_se = turn / np.sqrt(6 * check["rows"])
    return [
        f"measuring side: pose errors turn about a point {check['distance_mm']:.0f} +/- "
        f"{check['distance_std_mm']:.0f} mm from the tool frame{ahead} (at "
        f"{', '.join(f'{v:.0f}' for v in c)} mm), {p_txt} against independent noise",
        f"  tested on the residuals of {cut_label(check['model'], 90)} ({check['n_params']} parameters, "
        "the richest tried):",
        f"  the turn explains {100 * check['share']:.0f} % of the position errors' squares (chance: "
        f"{100 * check['null_share_p99']:.0f} % at p 0.01)",
        f"  orientation noise {turn:.1f} +/- {turn_se:.1f} mrad RMS about it puts "
        f"{check['turn_mm']:.2f} mm on every held-out tool position ({check['floor_mm']:.2f} mm if what "
        "is left at the point is noise too):",
        "  a measuring-side error no robot model removes (calibrate --pose-pivot-mm estimate "
        "weighs the rows there)"]

