"""The consistency checks of the hand-eye chain, each as a :class:`handeye.trust.Check`.

What each compares (docs/handeye.md, "Trust"):

- **tracker noise**: the touches of all plate fits about their plates against the tracker's
  declared sigma -- the instrument's noise level, from the median of the fits' chi2 / dof
  (one bad plate does not move it) on their pooled dof; a noise-level check, whose factor
  scales every tracker input (plates and nests);
- **marker fit**: the RMS of one plate's touches about the fitted plate against that level
  (chi2 = RSS / (factor sigma)^2, n - 6 dof; a noise-level check: a plate that moved, a
  mislabelled feature);
- **plate size**: the rims' distance beyond the declared plate size, where both opposite
  rims were touched, against its noise (sigma sqrt(1/n+ + 1/n-));
- **arc** (per swept joint): the axial and radial residuals of the arc points about the
  fitted axis against their first-order covariance (whitened, rank from the Jacobian);
- **angles**: the per-angle ``T_K_m1`` (position along Z_K, tilts about x_K, y_K -- the
  parts that are not a convention) against theirs;
- **dual-target configurations**: the per-configuration dual-target ``T_c_0`` against
  theirs;
- **routes**: the dual-target minus the direct ``T_c_0`` against its covariance (6 dof).

The covariances of the last four are blocks of the chain's propagated covariance
(:func:`handeye.uncertainty.output_layout`), so a check and the reported sigma rest on the
same noise model; without uncertainty propagation they are not evaluated.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from calib.utils import se3
from handeye.trust import Check, TrustPolicy, judge, quadratic_form
from handeye.uncertainty import angle_deviations, dual_deviations

__all__ = ["angle_check", "arc_check", "dual_scatter_check", "marker_fit_checks",
           "route_check"]


def _check(name, subject, chi2, dof, policy, inflates, message, scatter=False, **detail):
    """A Check; ``message(ratio, stat)`` writes its sentence from the Birge ratio and the
    "chi2 = .. for .. dof, p = .." text."""
    level, p, ratio = judge(chi2, dof, policy, scatter)
    stat = f"chi2 = {chi2:.1f} for {dof} dof, p = {p:.2g}"
    return Check(name, subject, float(chi2), int(dof), p, ratio, level, tuple(inflates),
                 message(ratio, stat), detail)


def _tracker_check(fits: dict, sigma_of, policy: TrustPolicy) -> Check | None:
    """The tracker's noise level from every plate fit (median chi2 / dof, pooled dof)."""
    r2 = [(f.rms_mm / sigma_of(k)) ** 2 * f.n / (f.n - 6) for k, f in fits.items() if f.n > 6]
    dof = sum(f.n - 6 for f in fits.values() if f.n > 6)
    if not r2:
        return None
    chi2 = float(np.median(r2)) * dof

    def msg(ratio, stat):
        return (f"the plate touches of the {len(r2)} fits scatter {ratio:.2f} x the tracker's "
                f"declared noise (median over the fits; {stat}): the instrument is noisier "
                "than its MPE / 2 (instrument.mpe_um / sigma_um in tracker.json), or the SMR "
                "radius or the plate sizes are wrong")
    return _check("tracker noise", "all plate fits", chi2, dof, policy,
                  ("every tracker input",), msg, scatter=True)


def _scatter_check(f, sig: float, policy: TrustPolicy) -> Check:
    n = f.n
    chi2 = (f.rms_mm / sig) ** 2 * n
    def msg(ratio, stat):
        return (f"{f.label}: the touches scatter {1e3 * f.rms_mm:.1f} um RMS about the plate, "
                f"{ratio:.2f} x the tracker's {1e3 * sig:.1f} um ({stat}): a tracker noisier "
                "than declared, or a wrong plate size or SMR radius, a mislabelled feature, a "
                "plate that moved")

    return _check("marker fit", f.label, chi2, n - 6, policy, ("this plate fit",), msg,
                  scatter=True, rms_um=1e3 * f.rms_mm, sigma_um=1e3 * sig)


def _plate_check(f, sig: float, policy: TrustPolicy) -> Check | None:
    errs = f.plate_size_error_mm
    if not errs:
        return None
    chi2, parts = 0.0, []
    for axn, e in errs.items():
        ax = "x" if axn == "x" else "y"
        npos, nneg = f.n_by_feature[f"edge+{ax}"], f.n_by_feature[f"edge-{ax}"]
        s_e = sig * math.sqrt(1.0 / npos + 1.0 / nneg)
        chi2 += (e / s_e) ** 2
        parts.append(f"{1e3 * e:+.1f} um along {axn} (noise {1e3 * s_e:.1f} um)")
    def msg(ratio, stat):
        return (f"{f.label}: the rims are {', '.join(parts)} from the declared plate size "
                f"({stat}): check plate_size_mm and smr_radius_mm -- as an SMR radius error "
                "would, half of it is added to the fit's 1-sigma along the plate normal")

    return _check("plate size", f.label, chi2, len(errs), policy, (), msg,
                  plate_size_error_um={k: 1e3 * v for k, v in errs.items()})


def marker_fit_checks(fits: dict, sigma_of, policy: TrustPolicy
                      ) -> tuple[list, dict, float]:
    """The tracker-noise check, the scatter and plate-size checks of every plate fit, the
    fits with their covariance inflated where a check asks for it, and the tracker-noise
    factor (the caller scales the nest readings' sigma by it).

    fits : {(config, target): MarkerFrameFit}; sigma_of : (config, target) -> the declared
    1-sigma (mm) per coordinate of that group's touches. The tracker check's factor F and a
    fit's own scatter factor (against F sigma) scale the fit's covariance by (F f)^2; the
    plate-size check adds (max |error| / 2)^2 to its variance along the plate normal (what
    an SMR radius error of that size would do).
    """
    trk = _tracker_check(fits, sigma_of, policy)
    F = 1.0 if trk is None else trk.factor
    checks, out = ([] if trk is None else [trk]), {}
    for key, f in fits.items():
        sig = F * sigma_of(key)
        c = _scatter_check(f, sig, policy)
        checks.append(c)
        g = F * c.factor
        cov = f.cov * g ** 2 if g > 1.0 else f.cov
        pc = _plate_check(f, sig, policy)
        if pc is not None:
            checks.append(pc)
            if pc.level != "ok":
                cov = cov.copy()
                cov[2, 2] += (0.5 * max(abs(e) for e in f.plate_size_error_mm.values())) ** 2
        out[key] = f if cov is f.cov else replace(f, cov=cov)
    return checks, out, F


def _block(Sy, layout, name):
    sl = layout[name]
    return Sy[sl, sl]


def arc_check(joint: int, key: str, base: dict, Sy, layout: dict, K: int,
              policy: TrustPolicy) -> Check | None:
    """The residuals of joint ``joint``'s arc points about its fitted axis (``key``:
    "axisK" or "axisK1") against their propagated covariance."""
    ax = base[key]
    fit = ax.fit
    m = fit.radii_mm.size
    res = {"axisK": "arcK_res", "axisK1": "arcK1_res"}[key]
    chi2, dof = quadratic_form(fit.residuals_mm.ravel(), _block(Sy, layout, res),
                               2 * fit.n_points - (4 + 2 * m))
    if dof == 0:
        return None
    hint = (f"the arm moved while joint {joint} turned: glue nests on link {joint - 1}"
            if not ax.frozen_by else
            f"a nest on link {joint - 1} or a target moved, or joint {joint} does not turn about "
            "a fixed axis")
    def msg(ratio, stat):
        return (f"Z{joint}: the arc points of {', '.join(ax.moving)} lie {ratio:.1f} x farther "
                f"from circles about one axis than the tracker noise explains (RMS "
                f"{1e3 * fit.rms_mm:.1f} um; {stat}): {hint}")

    return _check("arc", f"joint {joint}", chi2, dof, policy,
                  ("T_K_m1", "axis K" if joint == K else "axis K-1"), msg,
                  rms_um=1e3 * fit.rms_mm)


def angle_check(base: dict, Sy, layout: dict, K: int, policy: TrustPolicy
                ) -> tuple[Check | None, dict]:
    """The per-angle ``T_K_m1`` against their propagated covariance, and the spread dict of
    handeye.json (std and max of the deviations, in frame K, and their expected std)."""
    per = base["TKm1_per"]
    T_K_m1 = base["TKm1"]
    dev = np.array([se3.pose_error(T_K_m1, T) for T in per.values()])
    R = T_K_m1[:3, :3]
    dpos, drot = dev[:, :3] @ R.T, dev[:, 3:] @ R.T  # in frame K
    spread = {"std_pos_mm": dpos.std(axis=0, ddof=1).tolist(),
              "std_rot_mrad": (1e3 * drot.std(axis=0, ddof=1)).tolist(),
              "max_pos_mm": float(np.max(np.linalg.norm(dpos, axis=1))),
              "max_rot_mrad": float(1e3 * np.max(np.linalg.norm(drot, axis=1))),
              "note": f"deviations of the per-angle T_K_m1 from their mean, in frame {K}; the "
                      f"rotation about z{K} includes joint {K}'s elastic angle error"}
    S = _block(Sy, layout, "TKm1_dev")
    n = len(per)
    obs = np.sqrt(np.mean(angle_deviations(base) ** 2, axis=0))
    if np.all(np.isfinite(S)):
        exp = np.sqrt(np.mean(np.diag(S).reshape(n, 3), axis=0))
        spread["expected_std_z_mm_rx_ry_rad"] = exp.tolist()
    if n < 3:
        return None, spread
    chi2, dof = quadratic_form(angle_deviations(base).ravel(), S, 3 * (n - 1))
    if dof == 0:
        return None, spread
    e = spread.get("expected_std_z_mm_rx_ry_rad", [math.nan] * 3)
    def msg(ratio, stat):
        return (f"T_K_m1 varies over the angles of joint {K} {ratio:.1f} x more than the "
                f"tracker noise explains (z {1e3 * obs[0]:.1f} um, tilts {1e3 * obs[1]:.3f} / "
                f"{1e3 * obs[2]:.3f} mrad RMS; expected {1e3 * e[0]:.1f} um, {1e3 * e[1]:.3f} / "
                f"{1e3 * e[2]:.3f} mrad; {stat}): the arm moved while joint {K} turned (nests "
                f"on link {K - 1}?), or the marker moved under the SMR")

    return _check("angles", f"joint {K}", chi2, dof, policy, ("T_K_m1", "axis K"), msg), spread


def dual_scatter_check(base: dict, Sy, layout: dict, policy: TrustPolicy) -> Check | None:
    """The per-configuration dual-target ``T_c_0`` against their propagated covariance;
    the message names the configuration that stands out most."""
    per = base["dual_per"]
    n = len(per)
    S = _block(Sy, layout, "dual_dev")
    if n < 3 or not np.all(np.isfinite(S)):
        return None
    D = dual_deviations(base)
    chi2, dof = quadratic_form(D.ravel(), S, 6 * (n - 1))
    if dof == 0:
        return None
    z2 = [quadratic_form(D[i], S[6 * i:6 * i + 6, 6 * i:6 * i + 6])[0] for i in range(n)]
    i = int(np.argmax(z2))
    c = list(per)[i]
    def msg(ratio, stat):
        return (f"the dual-target T_c_0 of the {n} photographed configurations scatter "
                f"{ratio:.1f} x what their inputs explain ({stat}); most of all '{c}', "
                f"{1e3 * np.linalg.norm(D[i, :3]):.0f} um / "
                f"{1e3 * np.linalg.norm(D[i, 3:]):.3f} mrad from the mean (chi2(6) = "
                f"{z2[i]:.0f}): did marker-1 move between the pictures and the touches, or is "
                "its camera pose wrong?")

    return _check("dual-target configurations", "photographed configurations", chi2, dof,
                  policy, ("dual-target", "combined"), msg, worst_config=c,
                  worst_chi2_6=float(z2[i]))


def route_check(d: np.ndarray, Sd: np.ndarray, policy: TrustPolicy) -> tuple[Check | None, dict]:
    """The dual-target and direct ``T_c_0`` against each other (``d`` = direct minus
    dual-target, base frame, with covariance ``Sd``): the check and the consistency dict of
    handeye.json."""
    out = {"available": True,
           "diff_pos_mm": float(np.linalg.norm(d[:3])),
           "diff_rot_mrad": float(1e3 * np.linalg.norm(d[3:])),
           "diff_body_twist_mm_rad": d.tolist(),
           "note": "direct minus dual-target, in the base frame; the shared T_m2_0 cancels"}
    chi2, dof = quadratic_form(d, Sd, 6)
    if dof == 0:
        out.update({"expected_pos_mm": math.nan, "expected_rot_mrad": math.nan,
                    "chi2": math.nan, "p_value": math.nan, "consistent": True,
                    "evaluated": False})
        return None, out
    e_mm = math.sqrt(np.trace(Sd[:3, :3]))
    e_mrad = 1e3 * math.sqrt(np.trace(Sd[3:, 3:]))
    def msg(ratio, stat):
        return (f"the dual-target and direct T_c_0 disagree by {1e3 * out['diff_pos_mm']:.0f} um "
                f"and {out['diff_rot_mrad']:.3f} mrad, expected {1e3 * e_mm:.0f} um and "
                f"{e_mrad:.3f} mrad ({stat}): check T_m2_0 in setup.json, the marker-2 touches "
                "and the camera poses")

    c = _check("routes", "T_c_0", chi2, dof, policy, ("dual-target", "direct", "combined"), msg)
    out.update({"expected_pos_mm": e_mm, "expected_rot_mrad": e_mrad,
                "z_scores": (d / np.sqrt(np.diag(Sd))).tolist(),
                "covariance_mm_rad": np.asarray(Sd).tolist(), "chi2": chi2,
                "p_value": c.p_value, "birge_ratio": c.ratio, "level": c.level,
                "consistent": c.level != "refuse", "evaluated": True})
    return c, out
