"""The hand-eye chain on synthetic data: axes and F_8 against the true kinematics, T_c_0 and
T_K_m1 against the truth within their uncertainty, the fallbacks, the classic solvers, the
pose table, and a small Monte Carlo of the reported uncertainty."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from calib.tables.posetable import PoseTable
from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import read_json
from handeye import (
    HandEyeOptions,
    compute_handeye,
    load_handeye,
    pose_table,
    read_poses_cam,
    read_tracker,
    solve_handeye,
)
from handeye.axes import ShortArcError
from handeye.chain import load_setup
from handeye.poses_cam import write_poses_cam
from synthetic_images.tracker import (
    TrackerSettings,
    setup_configurations,
    simulate_poses_cam,
    write_handeye_dataset,
    write_tracker_files,
)
from synthetic_images.world import default_world


def _configs(world, n, seed):
    from synthetic_images.visibility import visible_pool

    q = visible_pool(world, n, np.random.default_rng(seed), margin=0.05)
    return PoseTable([f"c{i:03d}" for i in range(n)], np.arange(n), q)


@pytest.fixture(scope="module")
def world():
    return default_world(0, kind="clean")


@pytest.fixture(scope="module")
def plan(world):
    return setup_configurations(world)


@pytest.fixture(scope="module")
def ds(world, plan, tmp_path_factory):
    d = tmp_path_factory.mktemp("he")
    cfg = _configs(world, 30, 1)
    write_handeye_dataset(world, d, cfg, np.random.default_rng(11), plan=plan)
    return d, cfg


@pytest.fixture(scope="module")
def result(world, ds):
    return compute_handeye(ds[0], markers=world.markers)


def _mahal(e, cov):
    return float(e @ np.linalg.solve(cov, e))


def test_axes_against_true_kinematics(ds, result):
    d, _ = ds
    tt = read_json(d / "truth" / "tracker_truth.json")
    for j, key in ((8, "T_L_K_setup"), (7, "T_L_K1_setup")):
        T = np.asarray(tt[key])
        ax = result.axes[j]
        C = result.axes_cov[j]
        u, v = ax.fit.axes
        z, o = T[:3, 2], T[:3, 3]
        # the true axis in the fitted axis' coordinates: [position u, v; tilt u, v]
        t = np.dot(ax.point - o, z)
        p = o + t * z
        e = np.array([np.dot(p - ax.point, u), np.dot(p - ax.point, v),
                      np.dot(z - ax.direction, u), np.dot(z - ax.direction, v)])
        assert np.dot(z, ax.direction) > 0.99  # sign: right-hand rule with increasing q
        assert _mahal(e, C) < 25.0, (j, e, np.sqrt(np.diag(C)))
        assert math.degrees(math.acos(min(1.0, np.dot(z, ax.direction)))) < 0.01


def test_F8_and_T8m1_against_truth(ds, result):
    d, _ = ds
    tt = read_json(d / "truth" / "tracker_truth.json")
    conv = np.asarray(tt["T_K_m1_convention"])
    e = se3.pose_error(conv, result.T_K_m1.T)
    assert _mahal(e, result.T_K_m1.cov) < 30.0
    assert np.linalg.norm(e[:3]) < 0.05 and np.linalg.norm(e[3:]) < 2e-4  # issue 4 targets
    # F8 at the set-up = the true F8 turned about / moved along Z8 by the convention
    phi = tt["theta_K_minus_command_rad"]["trk-setup"]
    delta = tt["d_K_minus_nominal_mm"]
    F_true = np.asarray(tt["T_L_K_setup"]) @ se3.make_T(se3.rot_z(-phi), [0, 0, -delta])
    ef = se3.pose_error(F_true, result.last_frame.T_L_K)
    assert np.linalg.norm(ef[:3]) < 0.05 and np.linalg.norm(ef[3:]) < 2e-4
    lf = result.last_frame
    assert abs(math.degrees(lf.alpha_rad) - 90.0) < 1.0  # true alpha_8 = 90 deg + error


def test_T_c_0_routes_against_truth(world, result):
    for name in ("dual-target", "direct", "combined"):
        r = result.routes[name]
        e = se3.pose_error(world.T_c_0, r.T)
        assert _mahal(e, r.cov) < 30.0, name
        assert np.linalg.norm(e[:3]) < 0.1 and np.linalg.norm(e[3:]) < 2e-4, name
    assert result.T_c_0.method == "combined"
    c = result.consistency
    assert c["consistent"] and c["p_value"] > 1e-3
    assert not result.warnings and result.trusted


def test_classic_solvers_fail_on_the_elastic_arm(world, result):
    assert len(result.classic) == 7
    errs = [np.linalg.norm(se3.pose_error(world.T_c_0, c.T_c_0)[:3]) for c in result.classic
            if np.all(np.isfinite(c.T_c_0))]
    ours = np.linalg.norm(se3.pose_error(world.T_c_0, result.T_c_0.T)[:3])
    assert len(errs) >= 5
    assert min(errs) > 0.3 > 30 * ours  # millimetres off, against micrometres
    assert all(c.residual_pos_rms_mm > 0.5 for c in result.classic if np.isfinite(
        c.residual_pos_rms_mm))


def test_json_round_trip(result, tmp_path):
    p = result.save(tmp_path / "he.json")
    he = load_handeye(p)
    assert np.allclose(he.T_c_0, result.T_c_0.T) and np.allclose(he.T_K_m1, result.T_K_m1.T)
    assert np.allclose(he.cov, result.cov_joint) and he.K == 8 and he.trusted
    d = read_json(p)
    assert d["T_c_0"]["xyz_mm"] and d["T_K_m1"]["rpy_deg"] and d["axes"]["Z8"]["arc_span_deg"] > 90


def test_pose_table_against_truth(world, ds, result):
    d, cfg = ds
    pc = read_poses_cam(d / "poses_cam.csv", world.markers)
    out = pose_table(cfg, pc, result.transforms(), world.robot)
    t = out.table
    assert t.n + len(out.excluded) == cfg.n and t.sigma_pos_mm is not None
    tt = read_json(d / "truth" / "tracker_truth.json")
    conv = np.asarray(tt["T_K_m1_convention"])
    T_exp = world.T_0_8(t) @ world.T_K_m1 @ se3.inv(conv)
    e = se3.pose_error(T_exp, t.T_0_K)
    z = np.sqrt(np.mean(e[:, :3] ** 2, axis=1)) / t.sigma_pos_mm
    assert 0.4 < np.sqrt(np.mean(z**2)) < 1.6
    zr = np.sqrt(np.mean(e[:, 3:] ** 2, axis=1)) / t.sigma_rot_rad
    assert 0.4 < np.sqrt(np.mean(zr**2)) < 1.6
    # a configuration without a marker-1 pose is left out and named
    rows = [r for r in pc.rows]
    import dataclasses

    rows[0] = dataclasses.replace(rows[0], T_c_m=None, flags=("no-marker",))
    pc2 = dataclasses.replace(pc, rows=tuple(rows))
    out2 = pose_table(cfg, pc2, result.transforms(), world.robot)
    assert rows[0].config in out2.excluded and "no-marker" in out2.excluded[rows[0].config]


class _OnlyMarker1:
    """Marker definitions without marker-2, duck-typed (handeye does not import vision)."""

    def __init__(self, markers):
        self._m1 = markers.by_role("marker-1")

    def by_role(self, role):
        if role != "marker-1":
            raise InputError(f"no marker with role '{role}'")
        return self._m1

    def by_id(self, marker_id):
        return self._m1 if marker_id == self._m1.id else None


def test_markers_are_passed_in_and_checked(world, ds):
    # the tracker's marker-2 target is not in these definitions: refused by name
    with pytest.raises(InputError, match="marker target 'marker-2' is not a marker role"):
        compute_handeye(ds[0], options=HandEyeOptions(uncertainty=False, classic=False),
                        markers=_OnlyMarker1(world.markers))


def test_missing_setup_images_fall_back_to_direct(world, ds, tmp_path):
    d, cfg = ds
    pc = read_poses_cam(d / "poses_cam.csv", world.markers)
    keep = [r for r in pc.rows if r.config in cfg.config]
    from dataclasses import replace

    res = compute_handeye(d, replace(pc, rows=tuple(keep)),
                          HandEyeOptions(uncertainty=False, classic=False))
    assert res.routes["dual-target"] is None and res.T_c_0.method == "direct"
    assert any("dual-target route is skipped" in w for w in res.warnings)
    assert np.linalg.norm(se3.pose_error(world.T_c_0, res.T_c_0.T)[:3]) < 0.1


def test_no_nests_warns_and_is_biased(world, plan, tmp_path):
    cfg = _configs(world, 6, 2)
    write_handeye_dataset(world, tmp_path, cfg, 5, TrackerSettings(nests=False), plan)
    # the per-angle T_K_m1 scatter (mrad where the noise explains 0.06) gives it away
    with pytest.raises(InputError, match="varies over the angles of joint 8.*nests on link 7"):
        compute_handeye(tmp_path, options=HandEyeOptions(classic=False))
    res = compute_handeye(tmp_path, options=HandEyeOptions(classic=False, force=True))
    assert any("without nests" in w for w in res.warnings) and not res.trusted
    angles = next(c for c in res.checks if c.name == "angles")
    assert angles.level == "refuse" and angles.ratio > 10  # mrad where 0.06 is explained
    conv = np.asarray(read_json(tmp_path / "truth" / "tracker_truth.json")["T_K_m1_convention"])
    # the arm's deflection while joint 8 turns tilts the arc: far beyond the tracker noise
    assert np.linalg.norm(se3.pose_error(conv, res.T_K_m1.T)[3:]) > 1e-3
    # the forced result carries the excess in its sigma (Birge ratio)
    assert res.sigma_factors["T_K_m1"] == pytest.approx(max(
        c.ratio for c in res.checks if "T_K_m1" in c.inflates and c.level != "ok"))


def test_short_sweep_is_refused(world, tmp_path):
    st = TrackerSettings(sweep_k_deg=(-12, -6, 0, 6, 12))
    plan = setup_configurations(world, st)
    cfg = _configs(world, 6, 3)
    write_handeye_dataset(world, tmp_path, cfg, 6, st, plan)
    with pytest.raises(ShortArcError, match="joint 8.*< 30 deg"):
        compute_handeye(tmp_path, options=HandEyeOptions(uncertainty=False, classic=False))
    res = compute_handeye(tmp_path, options=HandEyeOptions(uncertainty=False, classic=False,
                                                           force=True))
    assert any("< 30 deg" in w for w in res.warnings)


def test_missing_groups(world, ds, tmp_path):
    d, _ = ds
    shutil.copytree(d, tmp_path / "x")
    p = tmp_path / "x" / "tracker" / "touches.csv"
    lines = p.read_text().splitlines()
    p.write_text("\n".join(l for l in lines if not l.startswith("trk-j8-p24,marker-1")) + "\n")
    with pytest.raises(InputError, match="'trk-j8-p24' of the sweep of joint 8 has no marker-1"):
        compute_handeye(tmp_path / "x", options=HandEyeOptions(uncertainty=False))
    face = [i for i, l in enumerate(lines) if l.startswith("trk-j8-p24,marker-1,face")]
    drop = set(face[2:])  # two face touches left
    p.write_text("\n".join(l for i, l in enumerate(lines) if i not in drop) + "\n")
    with pytest.raises(InputError, match="trk-j8-p24.*face touch"):
        compute_handeye(tmp_path / "x", options=HandEyeOptions(uncertainty=False))


def test_inconsistent_routes_are_not_trusted(world, ds, tmp_path):
    d, _ = ds
    shutil.copytree(d, tmp_path / "x")
    p = tmp_path / "x" / "tracker" / "touches.csv"
    out = []
    for l in p.read_text().splitlines():
        f = l.split(",")
        if f[1] == "marker-2":  # marker-2 touched 0.3 mm off where it is
            f[3] = f"{float(f[3]) + 0.3:.6f}"
        out.append(",".join(f))
    p.write_text("\n".join(out) + "\n")
    # (without --force this raises: tests/app/test_handeye_cli.py checks that nothing is written)
    res = compute_handeye(tmp_path / "x", options=HandEyeOptions(classic=False, force=True))
    assert not res.trusted and res.T_c_0.method == "dual-target"
    assert "disagree" in res.untrusted_reasons[0] and not res.consistency["consistent"]


def test_monte_carlo_of_the_chain(world, plan, ds, result, tmp_path):
    """The reported 1-sigma of T_c_0 (dual-target) and T_K_m1 matches the spread of the
    chain over new tracker and camera noise (25 runs: within a factor 0.6..1.6)."""
    d, cfg = ds
    ref = result
    T_m2_0 = load_setup(d / "setup.json")["T_m2_0"]
    rng = np.random.default_rng(99)
    opts = HandEyeOptions(uncertainty=False, classic=False)
    dual, tk = [], []
    for _ in range(25):
        w = tmp_path / "mc"
        shutil.rmtree(w, ignore_errors=True)
        w.mkdir()
        write_tracker_files(world, w, rng, plan=plan, render_missing=False)
        write_poses_cam(w / "poses_cam.csv", simulate_poses_cam(world, [plan.camera], rng))
        r = solve_handeye(world.robot, read_tracker(w / "tracker", k=8),
                          read_poses_cam(w / "poses_cam.csv"), T_m2_0, opts)
        dual.append(r.routes["dual-target"].T)
        tk.append(r.T_K_m1.T)
    for Ts, est in ((dual, ref.routes["dual-target"]), (tk, ref.T_K_m1)):
        E = se3.pose_error(est.T, np.array(Ts))
        mc = np.sqrt(np.sum(E.var(axis=0)[:3])), np.sqrt(np.sum(E.var(axis=0)[3:]))
        pr = np.sqrt(np.trace(est.cov[:3, :3])), np.sqrt(np.trace(est.cov[3:, 3:]))
        for a, b in zip(mc, pr):
            assert 0.6 < a / b < 1.6, (a, b)
