"""The flagged rows of a robust identification, in words and in model.json.

Every flagged row is named by its configuration id, with its score (``z``, a normal
deviate as unlikely as its deletion statistic; :mod:`.rowstats`), its error against the
model fitted to the other rows (mm, deg), why it was flagged (screened before the main fit,
rejected by it, or kept at full weight with ``loss="linear"``), and its *influence*: how
far the predictions of the used rows move (RMS, mm) between the fit with the row at full
weight and without it -- one Gauss-Newton step from the result, by a rank-6 update of the
normal equations (``dp = N^+ J_i^T (I + H_i)^-1 r_i`` for a row left out,
``-N^+ J_i^T (I - H_i)^-1 r_i`` for a row kept). ``shift_all_rms_mm`` is the same for all
flagged rows at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.identify.robust import RobustOutcome, z_words
from calib.identify.rowstats import parameter_cov
from calib.utils.threads import blas_threads_for_size


@dataclass(frozen=True)
class FlaggedRow:
    """One flagged measurement row.

    row : 0-based index in the table; config : its configuration id (``config/point`` for a
        point row)
    reason : "screened", "rejected" or "kept"; why : in words
    z_sigma : score (normal deviate); chi2, dof : the deletion statistic
    pos_mm, rot_deg : its error against the model fitted to the other rows
    shift_rms_mm : influence (RMS move of the used rows' predicted positions at full weight)
    """

    row: int
    config: str
    reason: str
    why: str
    z_sigma: float
    chi2: float
    dof: int
    pos_mm: float
    rot_deg: float
    shift_rms_mm: float

    def to_dict(self) -> dict:
        return {"config": self.config, "row": self.row + 1, "reason": self.reason, "why": self.why,
                "z_sigma": _finite(self.z_sigma), "chi2": _finite(self.chi2), "dof": self.dof,
                "pos_mm": self.pos_mm, "rot_deg": self.rot_deg, "shift_rms_mm": self.shift_rms_mm}

    @classmethod
    def from_dict(cls, d: dict) -> FlaggedRow:
        return cls(row=int(d["row"]) - 1, config=str(d["config"]), reason=str(d["reason"]),
                   why=str(d.get("why", "")), z_sigma=_num(d.get("z_sigma")), chi2=_num(d.get("chi2")),
                   dof=int(d.get("dof", 6)), pos_mm=float(d["pos_mm"]), rot_deg=float(d["rot_deg"]),
                   shift_rms_mm=float(d.get("shift_rms_mm", np.nan)))

    def line(self) -> str:
        verb = {"kept": "kept at full weight"}.get(self.reason, self.reason)
        return (f"{self.config} (row {self.row + 1}): {verb}, {z_words(self.z_sigma)}, "
                f"{self.pos_mm:.3g} mm / {self.rot_deg:.3g} deg off the fit to the other rows; "
                f"at full weight it moves the predictions by {self.shift_rms_mm:.3g} mm RMS ({self.why})")


def _finite(v: float):
    return float(v) if np.isfinite(v) else None


def _num(v) -> float:
    return float("inf") if v is None else float(v)


@dataclass(frozen=True)
class OutlierReport:
    """The robust identification's settings and what it flagged.

    loss, threshold_sigma : the settings; scale_pos, scale_rot : the noise scale in units
    of the sigmas used for weighting; scale_source : "independent" (sigma columns or given
    sigmas, never below the rows' robust scale) or "robust" (from the rows alone)
    rows : the flagged rows, highest score first; n_rows : rows in the table
    n_down_weighted : rows used below full weight (not flagged)
    shift_all_rms_mm : influence of all flagged rows together
    """

    loss: str
    threshold_sigma: float
    scale_pos: float
    scale_rot: float
    scale_source: str
    rows: tuple
    n_rows: int
    n_down_weighted: int = 0
    shift_all_rms_mm: float = 0.0
    rounds: int = 1
    preliminary_rounds: int = 0

    @property
    def configs(self) -> list[str]:
        return [r.config for r in self.rows]

    @property
    def excluded(self) -> list[int]:
        """Row indices left out of the fit."""
        return [r.row for r in self.rows if r.reason != "kept"]

    def settings_dict(self) -> dict:
        return {"loss": self.loss, "threshold_sigma": self.threshold_sigma,
                "scale_pos": self.scale_pos, "scale_rot": self.scale_rot,
                "scale_source": self.scale_source, "n_rows": self.n_rows,
                "n_flagged": len(self.rows), "n_down_weighted": self.n_down_weighted,
                "shift_all_rms_mm": self.shift_all_rms_mm, "rounds": self.rounds,
                "preliminary_rounds": self.preliminary_rounds}

    @classmethod
    def from_dicts(cls, settings: dict, rows: list) -> OutlierReport:
        return cls(loss=settings["loss"], threshold_sigma=float(settings["threshold_sigma"]),
                   scale_pos=float(settings["scale_pos"]), scale_rot=float(settings["scale_rot"]),
                   scale_source=settings["scale_source"], rows=tuple(FlaggedRow.from_dict(r) for r in rows),
                   n_rows=int(settings["n_rows"]), n_down_weighted=int(settings.get("n_down_weighted", 0)),
                   shift_all_rms_mm=float(settings.get("shift_all_rms_mm", 0.0)),
                   rounds=int(settings.get("rounds", 1)),
                   preliminary_rounds=int(settings.get("preliminary_rounds", 0)))

    def headline(self) -> str:
        how = (f"{self.loss} loss, threshold {self.threshold_sigma:g} sigma, noise scale "
               f"{self.scale_pos:.3g} x sigma_pos ({self.scale_source})")
        if not self.rows:
            return f"outliers: none of {self.n_rows} rows flagged ({how})"
        kept = all(r.reason == "kept" for r in self.rows)
        verb = "flagged, all kept in the fit" if kept else "flagged and left out of the fit"
        return (f"outliers: {len(self.rows)} of {self.n_rows} rows {verb} ({how}); together they "
                f"would move the predictions by {self.shift_all_rms_mm:.3g} mm RMS")

    def lines(self, max_rows: int = 10) -> list[str]:
        """The headline and one line per flagged row (at most ``max_rows``)."""
        out = [self.headline()]
        out += ["  " + r.line() for r in self.rows[:max_rows]]
        if len(self.rows) > max_rows:
            out.append(f"  ... {len(self.rows) - max_rows} more in model.json")
        return out


def _flagged_jacobians(problem, p, rows) -> np.ndarray:
    """(f, 6, P) whitened Jacobian blocks of ``rows``, in their order."""
    rows = np.asarray(rows)
    out = np.zeros((rows.size, 6, problem.n_params))
    for idx, _, _, J in problem.blocks(p):
        hit = np.flatnonzero(np.isin(rows, idx))
        out[hit] = J[rows[hit] - idx[0]]
    return out


def _shifts(problem, p, weights, cov, rows, r) -> tuple[np.ndarray, float]:
    """Influence (mm RMS) of each row in ``rows`` and of all of them (module docstring)."""
    J_f = _flagged_jacobians(problem, p, rows)
    H = np.einsum("kap,pq,kbq->kab", J_f, cov, J_f)
    sign = np.where(weights[rows] > 0, -1.0, 1.0)  # kept rows are taken out, others put in
    steps = []
    for j, i in enumerate(rows):
        S = sign[j] * np.eye(6) + H[j]
        steps.append(cov @ (J_f[j].T @ np.linalg.lstsq(S, r[i], rcond=1e-12)[0]))
    Jf = J_f.reshape(-1, J_f.shape[-1])
    S_all = np.diag(np.repeat(sign, 6)) + Jf @ cov @ Jf.T
    steps.append(cov @ (Jf.T @ np.linalg.lstsq(S_all, r[rows].ravel(), rcond=1e-12)[0]))
    steps = np.column_stack(steps)  # (P, f + 1)
    used = weights > 0
    ss = np.zeros(steps.shape[1])
    for idx, _, _, J in problem.blocks(p):
        move = np.einsum("kap,pf->kaf", J[:, :3], steps) * problem.sigma[idx][:, :3, None]
        ss += np.sum(np.sum(move**2, axis=1) * used[idx][:, None], axis=0)
    rms = np.sqrt(ss / max(int(used.sum()), 1))
    return rms[:-1], float(rms[-1])


def row_label(data, i: int) -> str:
    """A row's name: its configuration id, with the point id for a point row."""
    point = data.point[i] if data.point is not None else ""
    return f"{data.config[i]}/{point}" if point else data.config[i]


def outlier_report(outcome: RobustOutcome, problem) -> OutlierReport:
    """The :class:`OutlierReport` of a :func:`~calib.identify.robust.robust_solve` outcome."""
    st, s = outcome.stats, outcome.settings
    rows = outcome.flagged
    shift, shift_all = np.zeros(0), 0.0
    p = outcome.result.params
    if rows:
        with blas_threads_for_size(problem.n_obs, problem.n_params):
            cov, r, _ = parameter_cov(problem, p, outcome.weights, lambda: problem.blocks(p))
            shift, shift_all = _shifts(problem, p, outcome.weights, cov, rows, r)
    flagged = []
    for j, i in enumerate(rows):
        reason, why = outcome.reasons[i]
        e = st.deletion_err[i]
        flagged.append(FlaggedRow(
            row=i, config=row_label(problem.data, i), reason=reason, why=why,
            z_sigma=float(st.z[i]), chi2=float(st.chi2[i]), dof=int(st.dof[i]),
            pos_mm=float(np.linalg.norm(e[:3])), rot_deg=float(np.degrees(np.linalg.norm(e[3:]))),
            shift_rms_mm=float(shift[j])))
    return OutlierReport(
        loss=s.loss, threshold_sigma=float(s.threshold_sigma), scale_pos=float(st.scale[0]),
        scale_rot=float(st.scale[1]), scale_source="independent" if s.known[0] else "robust",
        rows=tuple(flagged), n_rows=problem.data.n, n_down_weighted=outcome.n_down_weighted,
        shift_all_rms_mm=shift_all, rounds=outcome.rounds,
        preliminary_rounds=outcome.preliminary_rounds)
