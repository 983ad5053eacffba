"""Several payloads (paper Step 5): identify once per tool mass, average the
load-independent parameters, interpolate the elastic ones linearly in the mass (eq. 26).

Which parameters change with the load is a property of the model: ``ParamInfo.load_dependent``
(for the paper's model the elastic Chebyshev coefficients ``z_ijo``; ``z0``, ``d_alpha``,
``d_a``, ``d_d`` are load-independent and are averaged over the loads, plain mean as the
paper does).

Outside the measured mass range, :meth:`MultiLoadCalibration.params_at` raises by default;
``outside="clamp"`` uses the nearest measured load and ``outside="extrapolate"`` extends
the end segment linearly (elastic deflection is close to linear in the payload), both
with a logged warning.

    >>> ml = calibrate_multiload(robot, poses)            # rows grouped by load_kg  # doctest: +SKIP
    >>> ml.params_at(0.75); ml.calibration_at(0.75).predict(configs); ml.save("ml.json")
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from calib.model import Model
from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json, read_json

log = logging.getLogger(__name__)

__all__ = ["MULTILOAD_FORMAT", "MultiLoadCalibration", "calibrate_multiload", "group_by_load"]

MULTILOAD_FORMAT = "elastocal-multiload"
MULTILOAD_VERSION = 1
OUTSIDE = ("error", "clamp", "extrapolate")


def group_by_load(poses) -> list:
    """Sub-tables of ``poses`` (PoseTable) with one ``load_kg`` each, ascending."""
    loads = np.round(poses.load_kg, 9)
    return [poses.subset(loads == m) for m in np.unique(loads)]


@dataclass(frozen=True)
class MultiLoadCalibration:
    """Identified model at several payloads, usable at any tool mass.

    model : Model (structure; the same for every load)
    loads_kg : (L,) measured payloads, ascending
    params_per_load : (L, P) estimates at each payload
    std_per_load : (L, P) their 1-sigma (nan when unknown)
    load_dependent : (P,) bool, which parameters are interpolated
    sigma_pos_mm, sigma_rot_rad : measurement 1-sigma used in the identification
    per_load : tuple of dicts, a summary of each identification (configurations, method,
        residuals, source)
    """

    model: Model
    loads_kg: np.ndarray
    params_per_load: np.ndarray
    std_per_load: np.ndarray
    load_dependent: np.ndarray
    sigma_pos_mm: float = 0.05
    sigma_rot_rad: float = 1e-4
    per_load: tuple = field(default_factory=tuple)

    def __post_init__(self):
        loads = np.asarray(self.loads_kg, dtype=float).ravel()
        P = np.atleast_2d(np.asarray(self.params_per_load, dtype=float))
        if P.shape != (loads.size, self.model.n_params):
            raise ValueError(f"params_per_load has shape {P.shape}, expected "
                             f"({loads.size}, {self.model.n_params})")
        if np.unique(loads).size != loads.size:
            raise InputError(f"the same load appears twice among {loads.tolist()} kg")
        order = np.argsort(loads)
        object.__setattr__(self, "loads_kg", loads[order])
        object.__setattr__(self, "params_per_load", P[order])
        S = np.broadcast_to(np.asarray(self.std_per_load, dtype=float), P.shape)
        object.__setattr__(self, "std_per_load", S[order].copy())
        object.__setattr__(self, "load_dependent",
                           np.asarray(self.load_dependent, dtype=bool).reshape(-1))
        object.__setattr__(self, "per_load", tuple(self.per_load[i] for i in order)
                           if len(self.per_load) == loads.size else tuple(self.per_load))

    # -- construction ----------------------------------------------------------------
    @classmethod
    def from_calibrations(cls, cals) -> MultiLoadCalibration:
        """Combine Calibrations identified at one payload each (``settings['loads_kg']``)."""
        cals = list(cals)
        if not cals:
            raise InputError("no calibrations to combine")
        names = cals[0].param_names
        loads = []
        for c in cals:
            if c.param_names != names:
                raise InputError("the calibrations have different models "
                                 f"({c.settings.get('data_source', '?')})")
            ls = c.settings.get("loads_kg") or [0.0]
            if len(ls) != 1:
                raise InputError(f"calibration from {c.settings.get('data_source', '?')} mixes "
                                 f"loads {ls} kg; identify once per load")
            loads.append(float(ls[0]))
        std = np.array([c.identifiability.std if c.identifiability is not None
                        else np.full(len(names), np.nan) for c in cals])
        per = tuple(
            {"load_kg": m, "n_configurations": c.settings.get("n_configurations"),
             "data_source": c.settings.get("data_source"), "method": c.method,
             "converged": c.converged, "residuals_after": c.residuals_after}
            for m, c in zip(loads, cals)
        )
        return cls(
            model=cals[0].model,
            loads_kg=np.array(loads),
            params_per_load=np.array([c.params for c in cals]),
            std_per_load=std,
            load_dependent=np.array([p.load_dependent for p in cals[0].model.params]),
            sigma_pos_mm=cals[0].sigma_pos_mm,
            sigma_rot_rad=cals[0].sigma_rot_rad,
            per_load=per,
        )

    # -- use -------------------------------------------------------------------------
    @property
    def param_names(self) -> list[str]:
        return self.model.param_names

    @property
    def load_range_kg(self) -> tuple[float, float]:
        return float(self.loads_kg[0]), float(self.loads_kg[-1])

    @property
    def load_independent_params(self) -> np.ndarray:
        """(P,) mean over loads (meaningful for the load-independent entries)."""
        return self.params_per_load.mean(axis=0)

    @property
    def load_independent_spread(self) -> np.ndarray:
        """(P,) standard deviation over loads (a check: should be at noise level)."""
        if self.loads_kg.size < 2:
            return np.zeros(self.model.n_params)
        return self.params_per_load.std(axis=0, ddof=1)

    def params_at(self, load_kg: float, outside: str = "error", return_note: bool = False):
        """Parameter vector (P,) at tool mass ``load_kg`` (eq. 26).

        Load-independent parameters: mean over the measured loads. Load-dependent ones:
        piecewise-linear interpolation between the neighbouring measured loads; outside
        the range ``outside`` decides (``"error"``, ``"clamp"``, ``"extrapolate"``).
        With ``return_note`` also returns a sentence about clamping/extrapolation or None.
        """
        if outside not in OUTSIDE:
            raise ValueError(f"outside must be one of {OUTSIDE}, got {outside!r}")
        m = float(load_kg)
        if not np.isfinite(m) or m < 0:
            raise InputError(f"load must be a non-negative number of kg, got {load_kg!r}")
        L = self.loads_kg
        lo, hi = self.load_range_kg
        note = None
        tol = 1e-9
        if m < lo - tol or m > hi + tol:
            where = f"{m:g} kg is outside the measured loads [{lo:g}, {hi:g}] kg"
            if outside == "error":
                raise InputError(f"{where} (clamp or extrapolate explicitly, or measure "
                                 "at that load)")
            if outside == "clamp" or L.size == 1:
                note = f"{where}: elastic parameters clamped to those at {min(max(m, lo), hi):g} kg"
                m_eval = min(max(m, lo), hi)
            else:
                note = f"{where}: elastic parameters extrapolated linearly"
                m_eval = m
            log.warning(note)
        else:
            m_eval = min(max(m, lo), hi)
        p = self.load_independent_params.copy()
        dep = self.load_dependent
        Pd = self.params_per_load[:, dep]
        if L.size == 1:
            p[dep] = Pd[0]
        elif lo <= m_eval <= hi:
            i = int(np.clip(np.searchsorted(L, m_eval, side="right") - 1, 0, L.size - 2))
            t = (m_eval - L[i]) / (L[i + 1] - L[i])
            p[dep] = Pd[i] + t * (Pd[i + 1] - Pd[i])
        else:  # linear extrapolation from the end segment
            i = 0 if m_eval < lo else L.size - 2
            t = (m_eval - L[i]) / (L[i + 1] - L[i])
            p[dep] = Pd[i] + t * (Pd[i + 1] - Pd[i])
        return (p, note) if return_note else p

    def calibration_at(self, load_kg: float, outside: str = "error"):
        """A :class:`calib.calibration.Calibration` with the parameters at ``load_kg``."""
        from calib.calibration import Calibration

        p, note = self.params_at(load_kg, outside=outside, return_note=True)
        return Calibration(
            model=self.model,
            params=p,
            method="multiload",
            history=(),
            converged=True,
            message=note or f"interpolated to {float(load_kg):g} kg",
            n_iter=0,
            elapsed_s=0.0,
            identifiability=None,
            residuals_before={},
            residuals_after={},
            sigma_pos_mm=self.sigma_pos_mm,
            sigma_rot_rad=self.sigma_rot_rad,
            settings={"loads_kg": [float(load_kg)], "interpolated_from_kg": self.loads_kg.tolist()},
        )

    def predict(self, configs, load_kg: float | None = None, outside: str = "error") -> np.ndarray:
        """Predicted poses (n, 4, 4) for a configurations table, each row at its own
        ``load_kg`` (or all at ``load_kg``)."""
        loads = configs.load_kg if load_kg is None else np.full(configs.n, float(load_kg))
        T = np.empty((configs.n, 4, 4))
        for m in np.unique(np.round(loads, 9)):
            rows = np.flatnonzero(np.isclose(loads, m, atol=1e-9))
            T[rows] = self.model.predict(self.params_at(m, outside=outside), configs.subset(rows))
        return T

    # -- persistence -------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "format": MULTILOAD_FORMAT,
            "version": MULTILOAD_VERSION,
            "model": self.model.to_dict(),
            "loads_kg": self.loads_kg.tolist(),
            "sigma_pos_mm": self.sigma_pos_mm,
            "sigma_rot_rad": self.sigma_rot_rad,
            "interpolation": "linear in the tool mass between measured loads (paper eq. 26); "
                             "load-independent parameters averaged over loads",
            "parameters": [
                {"name": p.name, "unit": p.unit, "load_dependent": bool(dep),
                 "values": vals.tolist(), "std": std.tolist(),
                 "mean": float(vals.mean())}
                for p, dep, vals, std in zip(self.model.params, self.load_dependent,
                                             self.params_per_load.T, self.std_per_load.T)
            ],
            "per_load": list(self.per_load),
        }

    def save(self, path) -> None:
        """Write the multi-load model as JSON atomically."""
        atomic_write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, d: dict, source: str = "multi-load file") -> MultiLoadCalibration:
        if d.get("format") != MULTILOAD_FORMAT:
            raise InputError(f"not an elastocal multi-load file (format={d.get('format')!r})",
                             path=source)
        try:
            model, entries = Model.from_saved(d, source)
            loads = np.array(d["loads_kg"], dtype=float)
            vals = np.array([e["values"] for e in entries], dtype=float).T
            std = np.array([[np.nan if s is None else s for s in e["std"]] for e in entries],
                           dtype=float).T
            dep = np.array([bool(e["load_dependent"]) for e in entries])
            return cls(model=model, loads_kg=loads, params_per_load=vals, std_per_load=std,
                       load_dependent=dep, sigma_pos_mm=float(d.get("sigma_pos_mm", 0.05)),
                       sigma_rot_rad=float(d.get("sigma_rot_rad", 1e-4)),
                       per_load=tuple(d.get("per_load", ())))
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, InputError):
                raise
            raise InputError(f"malformed multi-load file ({type(e).__name__}: {e})",
                             path=source) from e

    @classmethod
    def load(cls, path) -> MultiLoadCalibration:
        return cls.from_dict(read_json(path, "multi-load file"), source=str(path))

    def describe(self) -> str:
        lo, hi = self.load_range_kg
        dep = int(self.load_dependent.sum())
        nl = self.loads_kg.size
        lines = [f"multi-load model: {nl} load{'s' if nl != 1 else ''} in [{lo:g}, {hi:g}] kg, "
                 f"{self.model.n_params} parameters ({dep} interpolated in the load, "
                 f"{self.model.n_params - dep} averaged)"]
        if self.loads_kg.size >= 2:
            ind = ~self.load_dependent
            spread = self.load_independent_spread[ind]
            std = np.nanmean(self.std_per_load[:, ind], axis=0)
            ratio = spread / np.where(std > 0, std, np.nan)
            if np.any(np.isfinite(ratio)):
                lines.append(f"  load-independent parameters: spread over loads / 1-sigma "
                             f"median {np.nanmedian(ratio):.2f}, max {np.nanmax(ratio):.2f} "
                             "(about 1 expected; much more means they do depend on the load)")
        return "\n".join(lines)


def calibrate_multiload(robot, poses, effects=None, *, progress: bool = False,
                        **calibrate_options) -> MultiLoadCalibration:
    """Identify once per payload and combine (paper Step 5).

    ``poses`` is a PoseTable (rows grouped by ``load_kg``) or a list of PoseTables (one
    load each). ``calibrate_options`` go to :func:`calib.calibration.calibrate`.
    """
    from calib.calibration import calibrate

    tables = group_by_load(poses) if not isinstance(poses, list | tuple) else list(poses)
    groups = []
    for t in tables:
        groups += group_by_load(t)
    loads = [float(np.round(t.load_kg[0], 9)) for t in groups]
    if len(set(loads)) != len(loads):
        raise InputError(f"the same load appears in several tables: {sorted(loads)} kg")
    it = groups
    if progress:
        from tqdm import tqdm

        it = tqdm(groups, desc="loads", unit="load", leave=False)
    cals = [calibrate(robot, t, effects, **calibrate_options) for t in it]
    return MultiLoadCalibration.from_calibrations(cals)
