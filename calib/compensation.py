"""Compensation (paper Step 6): turn target poses into joint commands that the *real* arm,
as the identified model describes it, carries to those poses.

Two methods:

``classified`` (the paper's "classified compensation", eq. 27)
    1. the zero offsets ``z0_i`` are applied as joint zero offsets;
    2. the geometry errors ``d_alpha, d_a, d_d`` are put into the chain used for inverse
       kinematics, which gives the joint angles ``th*`` the arm must actually reach;
    3. the elastic part ``dth'_i = dth_i - z0_i`` of the joint-angle model, evaluated at the
       IK solution ``th*``, is subtracted: ``q_cmd = th* - z0 - dth'(th*)``.
    It is a one-shot approximation: the elastic term is evaluated at ``th*`` instead of at
    the command itself (a second-order error, small when ``dth'`` varies slowly), and
    effects other than the geometry and the Chebyshev term are ignored (they are listed in
    ``notes``).
``full``
    solves the inverse kinematics of the complete identified model -- every effect, the
    joint-angle errors as functions of the commands -- starting from the classified
    solution, so the model's predicted pose at the command equals the target to the IK
    tolerance.

Both return per-target status; targets that cannot be reached inside the joint limits are
flagged by row, never dropped. For several payloads pass a
:class:`calib.design.multiload.MultiLoadCalibration`; rows are compensated with the parameters
interpolated to their ``load_kg``.

    >>> res = compensate(cal, targets, method="full")      # doctest: +SKIP
    >>> res.q_cmd_rad, res.ok, res.status, res.model_pos_err_mm
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from calib.robot.ik import IKResult, chain_kinematics, model_kinematics, solve_ik
from calib.tables.posetable import PoseTable
from calib.utils import se3
from calib.utils.errors import InputError

log = logging.getLogger(__name__)

__all__ = ["METHODS", "CompensationResult", "classified_commands", "compensate",
           "full_commands", "split_parameters"]

METHODS = ("classified", "full")


@dataclass(frozen=True)
class CompensationResult:
    """Compensated joint commands for a table of targets.

    q_cmd_rad : (n, k) commands to send (inside the joint limits)
    ok : (n,) bool, the IK converged and the command is inside the limits
    status : (n,) str, ``"ok"`` or why not
    model_pos_err_mm, model_rot_err_rad : (n,) pose error at the target that the identified
        model predicts for the command (the classified method's approximation error shows
        here; ``full`` is at IK tolerance)
    correction_rad : (n, k) ``q_cmd - q_seed``
    load_kg : (n,) payload used per row
    method : ``"classified"`` or ``"full"``
    ik : IKResult of the last IK solve (rows in table order)
    notes : things the user should know (ignored effects, extrapolated loads)
    """

    q_cmd_rad: np.ndarray
    ok: np.ndarray
    status: tuple[str, ...]
    model_pos_err_mm: np.ndarray
    model_rot_err_rad: np.ndarray
    correction_rad: np.ndarray
    load_kg: np.ndarray
    method: str
    ik: IKResult | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def n(self) -> int:
        return self.q_cmd_rad.shape[0]

    def failed_rows(self) -> np.ndarray:
        return np.flatnonzero(~self.ok)

    def commands_table(self, targets: PoseTable) -> PoseTable:
        """Configurations table of the commands (ids, seq, load and time of ``targets``)."""
        return replace(targets, q_rad=self.q_cmd_rad, T_0_K=None, load_kg=self.load_kg,
                       sigma_pos_mm=None, sigma_rot_rad=None, source="<compensated commands>")

    def status_csv_text(self, targets: PoseTable) -> str:
        """Per-row status as CSV text (config, seq, ok, status, errors, largest correction)."""
        import csv
        import io

        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["config", "seq", "ok", "status", "model_pos_err_mm", "model_rot_err_rad",
                    "max_correction_deg", "ik_iterations"])
        corr = np.degrees(np.max(np.abs(self.correction_rad), axis=1))
        iters = self.ik.n_iter if self.ik is not None else np.zeros(self.n, int)
        for i in range(self.n):
            w.writerow([targets.config[i], int(targets.seq[i]), int(self.ok[i]), self.status[i],
                        f"{self.model_pos_err_mm[i]:.6g}", f"{self.model_rot_err_rad[i]:.6g}",
                        f"{corr[i]:.6f}", int(iters[i])])
        return buf.getvalue()

    def summary(self) -> str:
        good = self.ok
        lines = [f"{self.method} compensation of {self.n} targets: {int(good.sum())} ok, "
                 f"{int((~good).sum())} failed"]
        if good.any():
            e = self.model_pos_err_mm[good]
            lines.append(
                f"  model-predicted error at the targets: position median {np.median(e):.3g} mm, "
                f"max {e.max():.3g} mm; rotation max {self.model_rot_err_rad[good].max():.3g} rad; "
                f"largest joint correction {np.degrees(np.abs(self.correction_rad[good])).max():.3f} deg"
            )
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


# --------------------------------------------------------------------------- helpers
def split_parameters(model, p):
    """The paper's classes of parameters for joint ``i = 1..k``.

    Returns ``(geometry (k, 4) MDH offsets [d_alpha, d_a, 0, d_d], z0 (k,) rad,
    chebyshev (effect, params) or None, ignored effect labels)``. Joints without a
    geometry or Chebyshev term get zeros.
    """
    robot = model.robot
    p = np.asarray(p, dtype=float)
    names = set(model.param_names)
    geo = np.zeros((robot.k, 4))
    z0 = np.zeros(robot.k)
    cheb = None
    ignored = []
    for e in model.terms:
        s = model.slice_of(e.label)
        if e.name == "mdh":
            geo = e.mdh_offsets(robot, None, p[s])[0, :, :4].copy()
        elif e.name == "chebyshev":
            cheb = (e, p[s])
            for i in range(robot.k):
                name = f"{e.label}.j{i + 1}.z0_{robot.joint_unit(i + 1)}"
                if name in names:
                    z0[i] = p[model.index(name)]
        elif s.stop > s.start and np.any(p[s] != 0):
            ignored.append(e.label)
    return geo, z0, cheb, ignored


def _elastic(robot, cheb, q, template, z0):
    """``dth'(q) = dth(q) - z0`` (n, k) of the Chebyshev term at joint angles q."""
    if cheb is None:
        return np.zeros_like(q)
    e, pc = cheb
    data = replace(template, q_rad=q, T_0_K=None)
    return e.mdh_offsets(robot, data, pc)[..., 2] - z0


def _check_targets(robot, targets):
    if not isinstance(targets, PoseTable) or not targets.has_poses:
        raise InputError("targets must be a pose table with target poses",
                         path=getattr(targets, "source", None))
    if targets.k != robot.k:
        raise InputError(f"targets have {targets.k} joint columns but the robot has {robot.k}",
                         path=targets.source)


def _model_error(model, p, targets, q_cmd):
    data = replace(targets, q_rad=q_cmd, T_0_K=None)
    T = model.predict(p, data)
    e = se3.pose_error(T, targets.T_0_K)
    return np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)


def classified_commands(model, p, targets: PoseTable, q_seed=None, **ik_options):
    """Paper's classified compensation for one parameter vector ``p`` (all rows).

    ``targets`` is a pose table of target poses; its q columns (or ``q_seed``) seed the
    IK. Returns ``(q_cmd (n, k), IKResult, ignored effect labels, inside_limits (n,))``.
    """
    robot = model.robot
    geo, z0, cheb, ignored = split_parameters(model, p)
    seed = targets.q_rad if q_seed is None else np.asarray(q_seed, float)
    # the IK variable is the joint angle the arm must reach: th* = q_cmd + z0 + dth'
    lower = robot.min_rad + z0 - 1e-3 * (robot.max_rad - robot.min_rad)
    upper = robot.max_rad + z0 + 1e-3 * (robot.max_rad - robot.min_rad)
    opts = {"max_iter": 100, "restarts": 0, **ik_options}
    ik = solve_ik(robot, targets.T_0_K, seed, kinematics=chain_kinematics(robot, geo),
                  lower=lower, upper=upper, **opts)
    th = ik.q_rad
    q_cmd = th - z0 - _elastic(robot, cheb, th, targets, z0)
    inside = robot.within_limits(q_cmd)
    return np.clip(q_cmd, robot.min_rad, robot.max_rad), ik, ignored, inside


def full_commands(model, p, targets: PoseTable, q_seed=None, **ik_options):
    """Commands from the inverse kinematics of the complete model (every effect).

    Seeded with the classified solution (or ``q_seed``); returns ``(q_cmd, IKResult)``.
    """
    robot = model.robot
    if q_seed is None:
        q_seed, _, _, _ = classified_commands(model, p, targets)
    opts = {"max_iter": 100, "restarts": 0, **ik_options}
    kin = model_kinematics(model, p, replace(targets, T_0_K=None))
    ik = solve_ik(robot, targets.T_0_K, q_seed, kinematics=kin, rest=targets.q_rad, **opts)
    return ik.q_rad, ik


def _params_for_loads(source, loads, outside):
    """[(rows, model, p, note)] grouping rows of equal load."""
    from calib.calibration import Calibration
    from calib.design.multiload import MultiLoadCalibration

    groups = []
    uniq = np.unique(np.round(loads, 9))
    if isinstance(source, MultiLoadCalibration):
        for m in uniq:
            rows = np.flatnonzero(np.isclose(loads, m, atol=1e-9))
            p, note = source.params_at(float(m), outside=outside, return_note=True)
            groups.append((rows, source.model, p, note))
        return groups
    if isinstance(source, Calibration):
        model, p = source.model, source.params
        trained = source.settings.get("loads_kg")
        load_aware = any("load_kg" in e.needs for e in model.terms)
        if trained and not load_aware and len(trained) == 1:
            bad = [m for m in uniq if abs(m - trained[0]) > 1e-6]
            if bad:
                raise InputError(
                    f"the model was identified at {trained[0]:g} kg but targets ask for "
                    f"{bad[0]:g} kg; pass --load-kg {trained[0]:g}, or a multi-load model "
                    f"(--multiload) to interpolate"
                )
        note = None
        if trained and not load_aware and len(trained) > 1:
            note = (f"the model was identified from several loads at once ({trained} kg) "
                    "without a payload effect: its elastic parameters are a compromise; a "
                    "multi-load model interpolates them")
        return [(np.arange(loads.size), model, p, note)]
    if isinstance(source, tuple) and len(source) == 2:
        model, p = source
        return [(np.arange(loads.size), model, np.asarray(p, float), None)]
    raise TypeError("source must be a Calibration, a MultiLoadCalibration or (model, p)")


def compensate(source, targets: PoseTable, method: str = "classified", load_kg=None,
               outside: str = "error", nominal_ik: bool = False,
               **ik_options) -> CompensationResult:
    """Compensated commands for the target poses of ``targets``.

    Parameters
    ----------
    source : Calibration, MultiLoadCalibration, or ``(model, p)``
    targets : PoseTable with target poses of the measured frame; its q columns are the
        seeds (nominal commands, e.g. from the robot's own IK) and the rest posture
    method : ``"classified"`` (paper Step 6) or ``"full"``
    load_kg : payload for all rows (default: the table's ``load_kg`` column)
    outside : for a MultiLoadCalibration, what to do with loads outside the measured
        range: ``"error"``, ``"clamp"`` or ``"extrapolate"``
    nominal_ik : the q columns are only rough guesses: first solve the nominal robot's IK
        from them (with restarts) and use that as seed and rest posture
    ik_options : passed to :func:`calib.robot.ik.solve_ik`
    """
    if method not in METHODS:
        raise InputError(f"unknown compensation method '{method}' (choose from {', '.join(METHODS)})")
    robot = source.model.robot if hasattr(source, "model") else source[0].robot
    _check_targets(robot, targets)
    n = targets.n
    loads = targets.load_kg.copy() if load_kg is None else np.full(n, float(load_kg))
    if np.any(loads < 0) or not np.all(np.isfinite(loads)):
        raise InputError("load must be a non-negative number of kg")
    notes: list[str] = []
    if nominal_ik:
        nom = solve_ik(robot, targets.T_0_K, targets.q_rad, restarts=5, rng=0)
        if not nom.all_converged:
            notes.append(f"the nominal robot reaches only {int(nom.converged.sum())} of "
                         f"{n} targets; the others start from its best attempt")
        targets = replace(targets, q_rad=nom.q_rad)
    tg = replace(targets, load_kg=loads)
    q_cmd = np.zeros((n, robot.k))
    ok = np.zeros(n, dtype=bool)
    status = [""] * n
    pos_err, rot_err = np.zeros(n), np.zeros(n)
    iters = np.zeros(n, dtype=int)
    at_lim = np.zeros((n, robot.k), dtype=bool)
    ik_conv = np.zeros(n, dtype=bool)
    ik_pos, ik_rot = np.zeros(n), np.zeros(n)
    for rows, model, p, note in _params_for_loads(source, loads, outside):
        if note:
            notes.append(note)
        sub = tg.subset(rows)
        qc, ik, ignored, inside = classified_commands(model, p, sub, **ik_options)
        if ignored and method == "classified":
            notes.append("classified compensation ignores the effect(s) "
                         f"{', '.join(ignored)}; use method 'full' to include them")
        if method == "full":
            qc, ik = full_commands(model, p, sub, q_seed=qc, **ik_options)
            inside = np.ones(rows.size, dtype=bool)
        pe, re = _model_error(model, p, sub, qc)
        q_cmd[rows], pos_err[rows], rot_err[rows] = qc, pe, re
        iters[rows], at_lim[rows], ik_conv[rows] = ik.n_iter, ik.at_limit, ik.converged
        ik_pos[rows], ik_rot[rows] = ik.pos_err_mm, ik.rot_err_rad
        for j, r in enumerate(rows):
            good = bool(ik.converged[j] and inside[j])
            ok[r] = good
            status[r] = ("ok" if good else
                         "command outside joint limits" if ik.converged[j] else ik.status[j])
    ik_all = IKResult(q_rad=q_cmd, converged=ik_conv, pos_err_mm=ik_pos, rot_err_rad=ik_rot,
                      n_iter=iters, at_limit=at_lim,
                      status=tuple("converged" if c else "failed" for c in ik_conv),
                      elapsed_s=0.0)
    return CompensationResult(
        q_cmd_rad=q_cmd,
        ok=ok,
        status=tuple(status),
        model_pos_err_mm=pos_err,
        model_rot_err_rad=rot_err,
        correction_rad=q_cmd - targets.q_rad,
        load_kg=loads,
        method=method,
        ik=ik_all,
        notes=tuple(dict.fromkeys(notes)),
    )
