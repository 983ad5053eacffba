"""Hand-eye results: the dataclasses, ``handeye.json`` (written for people and for
``elastocal poses``) and the printed summary.

Uncertainties: every transform carries the covariance of its body twist ``[v (mm), w (rad)]``
(``T_true = T exp(xi)``, so in the frame of the transform's *child*: the base for ``T_c_0``,
marker-1 for ``T_K_m1``); the JSON also gives 1-sigma per axis of the *parent* frame
(``sigma_xyz_mm``, ``sigma_rot_mrad``), which is what people usually want to read.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_text, read_json, to_json

__all__ = ["Estimate", "HandEyeResult", "HandEyeTransforms", "load_handeye", "pose_json"]

FORMAT = "elastocal-handeye"
VERSION = 1


def pose_json(T, cov=None, extra=None) -> dict:
    """People-readable pose: matrix, xyz (mm), fixed-axis roll-pitch-yaw (deg), quaternion,
    and, with ``cov`` (6x6 body twist), 1-sigma per parent axis."""
    T = np.asarray(T, float)
    xyz, rpy = se3.xyz_rpy_from_transform(T)
    d = {"matrix": np.round(T, 12).tolist(),
         "xyz_mm": xyz.tolist(),
         "rpy_deg": np.degrees(rpy).tolist(),
         "quat_wxyz": se3.quat_wxyz_from_matrix(T[:3, :3]).tolist()}
    if cov is not None and np.all(np.isfinite(cov)):
        R = T[:3, :3]
        d["sigma_xyz_mm"] = np.sqrt(np.clip(np.diag(R @ cov[:3, :3] @ R.T), 0, None)).tolist()
        d["sigma_rot_mrad"] = (1e3 * np.sqrt(np.clip(np.diag(R @ cov[3:, 3:] @ R.T), 0, None))
                               ).tolist()
        d["covariance_body_twist_mm_rad"] = np.asarray(cov).tolist()
    if extra:
        d.update(extra)
    return d


def _T_from_json(d, what, path):
    try:
        T = np.asarray(d["matrix"], float)
    except (KeyError, TypeError, ValueError):
        raise InputError(f"'{what}' has no 4x4 'matrix'", path=path) from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"'{what}.matrix' must be a finite 4x4 matrix", path=path)
    if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6) or \
            not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputError(f"'{what}.matrix' is not a rigid transform", path=path)
    return T


@dataclass(frozen=True)
class Estimate:
    """A transform with the covariance (6, 6) of its body twist and how it was obtained."""

    T: np.ndarray
    cov: np.ndarray
    method: str
    n: int = 1
    note: str = ""

    @property
    def sigma_pos_mm(self) -> np.ndarray:
        """1-sigma of the translation per parent axis."""
        R = self.T[:3, :3]
        return np.sqrt(np.clip(np.diag(R @ self.cov[:3, :3] @ R.T), 0, None))

    @property
    def sigma_rot_rad(self) -> np.ndarray:
        R = self.T[:3, :3]
        return np.sqrt(np.clip(np.diag(R @ self.cov[3:, 3:] @ R.T), 0, None))

    def to_json(self) -> dict:
        return pose_json(self.T, self.cov, {"method": self.method, "n_sources": self.n,
                                            **({"note": self.note} if self.note else {})})


@dataclass(frozen=True)
class HandEyeTransforms:
    """What ``elastocal poses`` needs: ``T_c_0`` and ``T_K_m1`` with their joint covariance
    (12, 12) of the body twists ``[xi(T_c_0), xi(T_K_m1)]``; ``K`` the joint count."""

    T_c_0: np.ndarray
    T_K_m1: np.ndarray
    cov: np.ndarray
    K: int
    method: str = ""
    trusted: bool = True
    source: str = "<memory>"


@dataclass(frozen=True)
class HandEyeResult:
    """Everything ``compute_handeye`` found (see docs/handeye.md for the meaning).

    T_c_0 : the selected camera-to-base estimate (``T_c_0.method`` says which route)
    routes : {"dual-target", "direct", "combined"}: Estimate or None
    T_K_m1 : marker-1 on the last joint frame F_K (mean over the joint-K sweep)
    cov_joint : (12, 12) joint covariance of [xi(T_c_0), xi(T_K_m1)]
    checks : every consistency check (handeye.trust.Check: what it saw against what the
        noise explains, and whether it passed, inflated the sigma or refused the result)
    goals : {"T_c_0": {...}, "T_K_m1": {...}} whether the README goals hold given the
        reported sigma (handeye.trust.goals_verdict)
    sigma_factors : {estimate: factor} applied to the propagated 1-sigma by the checks
    budget : what each source puts into ``cov_joint`` and the sensitivity to the camera
        poses (handeye.chain._budget; the error budget of ``elastocal run`` reads it)
    """

    dataset: str
    K: int
    T_c_0: Estimate
    routes: dict
    T_c_0_per_config: dict
    T_K_m1: Estimate
    T_K_m1_per_config: dict
    T_K_m1_spread: dict
    cov_joint: np.ndarray
    axes: dict
    axes_cov: dict
    last_frame: object
    marker_fits: dict
    consistency: dict
    classic: list
    classic_inputs: dict
    frame_check: dict
    warnings: tuple = ()
    trusted: bool = True
    untrusted_reasons: tuple = ()
    settings: dict = field(default_factory=dict)
    checks: tuple = ()
    goals: dict = field(default_factory=dict)
    sigma_factors: dict = field(default_factory=dict)
    budget: dict = field(default_factory=dict)

    def transforms(self) -> HandEyeTransforms:
        return HandEyeTransforms(self.T_c_0.T, self.T_K_m1.T, self.cov_joint, self.K,
                                 self.T_c_0.method, self.trusted)

    # ------------------------------------------------------------------ JSON
    def to_json(self) -> dict:
        K = self.K
        return {
            "format": FORMAT, "version": VERSION,
            "dataset": self.dataset,
            "K": K,
            "trusted": self.trusted,
            "untrusted_reasons": list(self.untrusted_reasons),
            "warnings": list(self.warnings),
            "conventions": (
                "T_a_b = pose of frame b in frame a (mm). Covariances are of the body twist "
                "[v (mm), w (rad)], T_true = T exp(xi); sigma_xyz_mm / sigma_rot_mrad are "
                "1-sigma per axis of the parent frame. F_K is built from the tracker axes by "
                "the robot's MDH convention with the nominal d_K and theta_K offset and the "
                "commanded q_K: its rotation about and shift along Z_K are a convention "
                "(the identification absorbs them into z0_K and d_K)."),
            "T_c_0": self.T_c_0.to_json(),
            "T_c_0_routes": {k: (v.to_json() if v is not None else None)
                             for k, v in self.routes.items()},
            "T_c_0_dual_target_per_config": {c: pose_json(T) for c, T in
                                             self.T_c_0_per_config.items()},
            "T_K_m1": self.T_K_m1.to_json(),
            "T_K_m1_per_config": {c: pose_json(T) for c, T in self.T_K_m1_per_config.items()},
            "T_K_m1_spread": self.T_K_m1_spread,
            "covariance_T_c_0_T_K_m1": {
                "order": ["xi(T_c_0) v_mm[3] w_rad[3]", "xi(T_K_m1) v_mm[3] w_rad[3]"],
                "matrix": np.asarray(self.cov_joint).tolist()},
            "axes": {f"Z{j}": _axis_json(ax, self.axes_cov.get(j))
                     for j, ax in sorted(self.axes.items())},
            f"F{K}": _last_frame_json(self.last_frame, K),
            "frame_check": self.frame_check,
            "consistency": self.consistency,
            "checks": [c.to_json() for c in self.checks],
            "sigma_factors": self.sigma_factors,
            "goals": self.goals,
            "budget": {"order": "[xi(T_c_0) v_mm[3] w_rad[3], xi(T_K_m1) v_mm[3] w_rad[3]]",
                       "covariance_by_source": {k: np.asarray(v).tolist() for k, v in
                                                self.budget.get("covariance_by_source",
                                                                {}).items()},
                       "sensitivity_to_body_twist": {k: np.asarray(v).tolist() for k, v in
                                                     self.budget.get("sensitivity", {}).items()}},
            "classic_solvers": {
                "inputs": self.classic_inputs,
                "results": [_classic_json(c, self) for c in self.classic],
            },
            "marker_fits": [_marker_fit_json(cfg, tgt, f)
                            for (cfg, tgt), f in sorted(self.marker_fits.items())],
            "settings": self.settings,
        }

    def save(self, path):
        """Write handeye.json atomically (lists of numbers kept on one line)."""
        return atomic_write_text(path, json_text(self.to_json()))

    # ------------------------------------------------------------------ text
    def summary(self) -> str:
        K = self.K
        lines = []
        e = self.T_c_0
        xyz, rpy = se3.xyz_rpy_from_transform(e.T)
        lines.append(f"T_c_0 ({e.method}): xyz {_v(xyz, '.3f')} mm, rpy {_v(np.degrees(rpy), '.4f')}"
                     f" deg; 1-sigma {_v(e.sigma_pos_mm * 1e3, '.1f')} um, "
                     f"{_v(e.sigma_rot_rad * 1e3, '.3f')} mrad")
        for name, r in self.routes.items():
            if r is None or name == e.method:
                continue
            d = se3.pose_error(e.T, r.T)
            lines.append(f"  {name:12s}: differs by {1e3 * np.linalg.norm(d[:3]):.1f} um, "
                         f"{1e3 * np.linalg.norm(d[3:]):.3f} mrad (1-sigma "
                         f"{1e3 * np.linalg.norm(r.sigma_pos_mm):.1f} um, "
                         f"{1e3 * np.linalg.norm(r.sigma_rot_rad):.3f} mrad)")
        c = self.consistency
        if c.get("available"):
            lines.append(
                f"consistency dual-target vs direct: {c['diff_pos_mm'] * 1e3:.1f} um, "
                f"{c['diff_rot_mrad']:.3f} mrad; expected {c['expected_pos_mm'] * 1e3:.1f} um, "
                f"{c['expected_rot_mrad']:.3f} mrad; chi2(6) = {c['chi2']:.2f} (p = "
                f"{c['p_value']:.3g}) -> {'consistent' if c['consistent'] else 'INCONSISTENT'}")
        t = self.T_K_m1
        xyz, rpy = se3.xyz_rpy_from_transform(t.T)
        lines.append(f"T_K_m1 (K = {K}): xyz {_v(xyz, '.3f')} mm, rpy {_v(np.degrees(rpy), '.4f')} deg; "
                     f"1-sigma {_v(t.sigma_pos_mm * 1e3, '.1f')} um, "
                     f"{_v(t.sigma_rot_rad * 1e3, '.3f')} mrad; spread over {t.n} angles "
                     f"{_v(np.asarray(self.T_K_m1_spread['std_pos_mm']) * 1e3, '.1f')} um, "
                     f"{_v(np.asarray(self.T_K_m1_spread['std_rot_mrad']), '.3f')} mrad")
        for j, ax in sorted(self.axes.items()):
            C = self.axes_cov.get(j)
            tilt = 1e3 * np.sqrt(np.diag(C)[2:4]) if C is not None else 1e3 * ax.fit.sigma_tilt_rad
            how = (f"frozen by {len(ax.frozen_by)} nests" if ax.frozen_by
                   else "NOT frozen (no nests on the link before it)")
            lines.append(f"Z{j}: arc {ax.arc_span_deg:.1f} deg of {', '.join(ax.moving)}, "
                         f"rms {1e3 * ax.fit.rms_mm:.1f} um, tilt 1-sigma {_v(tilt, '.3f')} mrad, "
                         f"{how}")
        lf = self.last_frame
        lines.append(f"F{K}: alpha_{K} {math.degrees(lf.alpha_rad):.4f} deg (nominal "
                     f"{math.degrees(lf.alpha_nominal_rad):.4f}), a_{K} {lf.a_mm:.4f} mm "
                     f"(nominal {lf.a_nominal_mm:.4f})")
        if self.frame_check:
            fc = self.frame_check
            lines.append(f"Z{K} vs nominal kinematics at the set-up configuration: "
                         f"{fc.get(f'Z{K}_vs_nominal_deg', float('nan')):.3f} deg; "
                         f"Z{K - 1}: {fc.get(f'Z{K - 1}_vs_nominal_deg', float('nan')):.3f} deg")
        if self.classic:
            lines.append(f"classic solvers with nominal kinematics ({self.classic_inputs.get('n', 0)}"
                         " configurations), difference from the tracker-based T_c_0:")
            for c in self.classic:
                v = _vs(c, self)
                if not np.isfinite(v.get("vs_tracker_T_c_0_pos_mm", np.nan)):
                    lines.append(f"  {c.name:16s}: failed")
                    continue
                lines.append(f"  {c.name:16s}: {v['vs_tracker_T_c_0_pos_mm']:8.2f} mm "
                             f"{v['vs_tracker_T_c_0_rot_mrad']:8.2f} mrad (fit residual "
                             f"{c.residual_pos_rms_mm:.2f} mm RMS)")
        lines.extend(self._trust_lines())
        for w in self.warnings:
            lines.append(f"warning: {w}")
        if not self.trusted:
            lines.append("NOT TRUSTED: " + "; ".join(self.untrusted_reasons))
        return "\n".join(lines)


    def _trust_lines(self) -> list[str]:
        """The checks in one line, the sigma factors they applied, and the goals."""
        lines = []
        if self.checks:
            n = {lv: sum(1 for c in self.checks if c.level == lv)
                 for lv in ("ok", "inflate", "refuse")}
            worst = max(self.checks, key=lambda c: c.ratio if np.isfinite(c.ratio) else 0.0)
            lines.append(f"checks: {n['ok']} pass, {n['inflate']} inflate the sigma, "
                         f"{n['refuse']} refuse; largest ratio {worst.ratio:.2f} ({worst.name}, "
                         f"{worst.subject})")
        grown = {k: v for k, v in self.sigma_factors.items() if v > 1.0}
        if grown:
            lines.append("1-sigma inflated by the checks: "
                         + ", ".join(f"{k} x{v:.2f}" for k, v in grown.items()))
        for name, g in self.goals.items():
            verdict = "met" if g["met"] else "NOT met"
            lines.append(f"goal {name} {1e3 * g['goal_mm']:.0f} um / {g['goal_mrad']:.2f} mrad: "
                         f"{verdict} given the reported sigma (expected RMS error "
                         f"{1e3 * g['expected_rms_mm']:.1f} um, {g['expected_rms_mrad']:.3f} "
                         "mrad)" + ("" if self.trusted else " -- but the result is not trusted"))
        return lines


_NUM_LIST = re.compile(r"\[\s*(-?[\d.eE+-]+|null)(\s*,\s*(-?[\d.eE+-]+|null))*\s*\]")


def json_text(obj) -> str:
    """JSON of ``obj`` (indent 1) with every innermost list of numbers on one line."""
    text = to_json(obj, indent=1)
    return _NUM_LIST.sub(lambda m: re.sub(r"\s+", " ", m.group(0)).replace("[ ", "[")
                         .replace(" ]", "]"), text) + "\n"


def _axis_json(ax, C) -> dict:
    """One joint axis in handeye.json (1-sigma from the chain's covariance ``C`` when given,
    else from the arc fit alone)."""
    return {
        "point_L_mm": ax.point.tolist(),
        "direction_L": ax.direction.tolist(),
        "sigma_position_mm": (np.sqrt(np.diag(C)[:2]).tolist() if C is not None
                              else ax.fit.sigma_position_mm.tolist()),
        "sigma_tilt_mrad": ((1e3 * np.sqrt(np.diag(C)[2:4])).tolist() if C is not None
                            else (1e3 * ax.fit.sigma_tilt_rad).tolist()),
        "commanded_span_deg": ax.commanded_span_deg,
        "arc_span_deg": ax.arc_span_deg,
        "arc_radii_mm": ax.fit.radii_mm.tolist(),
        "arc_rms_um": 1e3 * ax.fit.rms_mm,
        "angle_per_commanded_angle": ax.angle_scale,
        "angle_residual_deg": ax.angle_residual_deg,
        "moving_targets": list(ax.moving),
        "frozen_by_nests": list(ax.frozen_by),
        "configs": list(ax.configs),
        "warnings": list(ax.warnings),
    }


def _last_frame_json(lf, K: int) -> dict:
    """F_K from the tracker axes: its pose in the tracker frame and MDH alpha_K, a_K."""
    return {
        "T_L_K": pose_json(lf.T_L_K),
        f"alpha_{K}_measured_deg": math.degrees(lf.alpha_rad),
        f"alpha_{K}_nominal_deg": math.degrees(lf.alpha_nominal_rad),
        f"a_{K}_measured_mm": lf.a_mm,
        f"a_{K}_nominal_mm": lf.a_nominal_mm,
        f"theta_{K}_used_deg": math.degrees(lf.theta_rad),
        f"d_{K}_used_mm": lf.d_mm,
    }


def _classic_json(c, res) -> dict:
    """One classic solver's result (transforms None where it failed) and how far it lands
    from the tracker route."""
    return {"name": c.name,
            "T_c_0": pose_json(c.T_c_0) if np.all(np.isfinite(c.T_c_0)) else None,
            "T_K_m1": (pose_json(c.T_K_m1) if np.all(np.isfinite(c.T_K_m1)) else None),
            "residual_pos_rms_mm": c.residual_pos_rms_mm,
            "residual_rot_rms_mrad": 1e3 * c.residual_rot_rms_rad,
            **_vs(c, res)}


def _marker_fit_json(cfg: str, tgt: str, f) -> dict:
    """One marker-plate fit: point counts, scatter, plate size check, 1-sigma."""
    return {"config": cfg, "target": tgt, "n_points": f.n,
            "rms_um": 1e3 * f.rms_mm,
            "rms_by_feature_um": {k: 1e3 * v for k, v in f.rms_by_feature_mm.items()},
            "n_by_feature": f.n_by_feature,
            "plate_size_error_mm": f.plate_size_error_mm,
            "sigma_pos_um": (1e3 * f.sigma_pos_mm).tolist(),
            "sigma_rot_mrad": (1e3 * f.sigma_rot_rad).tolist()}


def _v(x, fmt):
    return "[" + ", ".join(format(float(v), fmt) for v in np.ravel(x)) + "]"


def _vs(c, res) -> dict:
    if not np.all(np.isfinite(c.T_c_0)):
        return {"vs_tracker_T_c_0_pos_mm": float("nan"), "vs_tracker_T_c_0_rot_mrad": float("nan")}
    d = se3.pose_error(res.T_c_0.T, c.T_c_0)
    d2 = se3.pose_error(res.T_K_m1.T, c.T_K_m1)
    return {"vs_tracker_T_c_0_pos_mm": float(np.linalg.norm(d[:3])),
            "vs_tracker_T_c_0_rot_mrad": float(1e3 * np.linalg.norm(d[3:])),
            "vs_tracker_T_K_m1_pos_mm": float(np.linalg.norm(d2[:3])),
            "vs_tracker_T_K_m1_rot_mrad": float(1e3 * np.linalg.norm(d2[3:]))}


def load_handeye(path) -> HandEyeTransforms:
    """Read the transforms of a handeye.json (as written by ``elastocal handeye``)."""
    d = read_json(path, "hand-eye file")
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise InputError(f"not a hand-eye file ('format' must be \"{FORMAT}\")", path=path)
    if d.get("version") != VERSION:
        raise InputError(f"unsupported version {d.get('version')!r}", path=path)
    K = d.get("K")
    if isinstance(K, bool) or not isinstance(K, int) or K < 1:
        raise InputError("'K' must be a positive integer", path=path)
    T_c_0 = _T_from_json(d.get("T_c_0", {}), "T_c_0", path)
    T_K_m1 = _T_from_json(d.get("T_K_m1", {}), "T_K_m1", path)
    try:
        cov = np.asarray(d["covariance_T_c_0_T_K_m1"]["matrix"], float)
    except (KeyError, TypeError, ValueError):
        cov = np.full((12, 12), np.nan)
    if cov.shape != (12, 12):
        raise InputError("'covariance_T_c_0_T_K_m1.matrix' must be 12x12", path=path)
    return HandEyeTransforms(T_c_0, T_K_m1, cov, K, str(d["T_c_0"].get("method", "")),
                             bool(d.get("trusted", True)), str(path))
