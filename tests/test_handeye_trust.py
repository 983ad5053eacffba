"""Hand-eye trust on an independent tracker simulation (elastocal/worlds/tracker_world.py, written apart
from synthetic_images/tracker.py): the reported sigma covers the error on good data, the
checks inflate it where the data scatter more than the noise explains and refuse what no
sigma can carry, and the summary says whether the goals hold. The full coverage table (20
seeds per case) is benchmarks/bench_handeye_trust.py."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from scipy.stats import chi2

from calib.utils.errors import InputError
from elastocal.worlds.tracker_world import Case, outcome_of, run_case, write_dataset
from handeye import HandEyeOptions, compute_handeye
from handeye.trust import TrustPolicy, judge, quadratic_form

OPTS = HandEyeOptions(classic=False, force=True)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """Four seeds of the default job: nests, the data sheet's noise, a new elastic arm each."""
    return [run_case(Case(), seed, tmp_path_factory.mktemp(f"good{seed}"))
            for seed in (11, 12, 13, 14)]


def test_good_data_is_trusted_and_covered(good):
    # 4 seeds x 4 parts: each error within 3 sigma (the benchmark's 20 seeds per case give
    # >= 95 %; here every one, z <= 3 has probability 0.997 each under the model)
    for o in good:
        assert o.trusted, o.reasons
        for name in ("T_c_0", "T_K_m1"):
            assert max(o.z[name]) <= 3.0, (o.seed, name, o.err[name], o.sigma[name])
        # the README goals, with a factor 2 to spare at the data sheet's noise (T_K_m1
        # rotation: 0.06-0.09 mrad of 0.2)
        assert o.err["T_c_0"][0] < 0.05 and o.err["T_c_0"][1] < 0.1
        assert o.err["T_K_m1"][0] < 0.025 and o.err["T_K_m1"][1] < 0.2
        assert o.goals_met == {"T_c_0": True, "T_K_m1": True}


def test_check_statistics_follow_their_distribution(tmp_path):
    """On good data the checks' chi-squares are what their dof predict: the mean Birge
    ratio of the chain checks within 20 % of 1 (a missing or doubled noise term would move
    it by 40 % or more), none refuses."""
    truth = write_dataset(Case(), 21, tmp_path)
    res = compute_handeye(tmp_path, tmp_path / "poses_cam.csv", OPTS)
    assert res.trusted, res.untrusted_reasons
    by = {c.name: c for c in res.checks}
    assert {"tracker noise", "marker fit", "plate size", "arc", "angles",
            "dual-target configurations", "routes"} <= set(by)
    chain = [c for c in res.checks if c.name in ("arc", "angles", "dual-target configurations",
                                                 "routes")]
    assert 0.8 < np.mean([c.chi2 / c.dof for c in chain]) < 1.2
    assert min(c.p_value for c in res.checks) > 1e-6
    assert truth.link_motion_mm > 0.001  # the arm did move while joint 8 turned


def test_no_nests_is_refused_even_when_the_arcs_look_fine(tmp_path):
    """Without nests on link 7 the part of link 7's motion that turns with joint 8 looks like
    a tilted axis. This seed's arm is nearly rigid (compliance 0.05x): every statistical
    check passes, yet T_K_m1 is off by several sigma -- the reason for the rule."""
    case = Case(nests=False, compliance_scale=0.05)
    with pytest.raises(InputError, match="without nests on link 7.*no check on the arcs"):
        write_dataset(case, 3, tmp_path)
        compute_handeye(tmp_path, tmp_path / "poses_cam.csv", HandEyeOptions(classic=False))
    truth = write_dataset(case, 3, tmp_path)
    o = outcome_of(case, 3, truth, compute_handeye(tmp_path, tmp_path / "poses_cam.csv", OPTS))
    assert not o.trusted and o.refused == ()  # refused by the rule, not by a statistic
    assert max(o.z["T_K_m1"]) > 3.0  # what the rule protects against


def test_no_nests_on_an_elastic_arm_is_seen_by_the_checks(tmp_path):
    """The issue's case: an elastic arm without nests; the angle and arc checks see
    ~10x the expected scatter and refuse, and the forced result's sigma carries it."""
    case = Case(nests=False, compliance_scale=1.0)
    o = run_case(case, 0, tmp_path)
    assert not o.trusted and {"angles", "arc"} <= set(o.refused)
    assert o.err["T_K_m1"][1] > 0.5  # mrad off, where the plain sigma was 0.07
    assert o.factor_K > 5.0 and o.sigma["T_K_m1"][1] > 0.4


def test_noisier_tracker_than_declared_is_carried(tmp_path):
    """A tracker 1.5x noisier than its data sheet: the tracker-noise check sees it in the
    plate fits (ratio 1.5 +- 0.1), scales every tracker input by it, and the result stays
    trusted and covered."""
    o = run_case(Case(noise_scale=1.5, declared_scale=1.0), 11, tmp_path)
    res = compute_handeye(tmp_path, tmp_path / "poses_cam.csv", OPTS)
    trk = next(c for c in res.checks if c.name == "tracker noise")
    assert trk.level == "inflate" and trk.ratio == pytest.approx(1.5, abs=0.1)
    assert o.trusted and max(o.z["T_K_m1"]) <= 3.0 and max(o.z["T_c_0"]) <= 3.0


def test_three_times_the_noise_misses_the_rotation_goal(tmp_path):
    """At 3x the data sheet's noise the T_K_m1 rotation sigma is above the 0.2 mrad goal
    (about 0.22 mrad): trusted, covered, and the summary says the goal is not met."""
    write_dataset(Case(noise_scale=3.0), 12, tmp_path)
    res = compute_handeye(tmp_path, tmp_path / "poses_cam.csv", OPTS)
    g = res.goals["T_K_m1"]
    assert res.trusted and not g["met"] and 0.2 < g["expected_rms_mrad"] < 0.3
    assert res.goals["T_c_0"]["met"]
    assert "goal T_K_m1 50 um / 0.20 mrad: NOT met given the reported sigma" in res.summary()


def _shift_marker2_camera_poses(path, dx_mm):
    rows = list(csv.reader(open(path)))
    head = rows[0]
    for r in rows[1:]:
        if r[head.index("role")] == "marker-2":
            for i, c in enumerate(("x_mm", "y_mm", "z_mm")):
                r[head.index(c)] = f"{float(r[head.index(c)]) + dx_mm[i]:.9f}"
    with open(path, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)


def test_route_disagreement_inflates_then_refuses(tmp_path):
    """Shift the camera's view of marker-2 so that the routes disagree at chi2(6) = 30
    (p = 4e-5, between warn and refuse): trusted with every route's sigma x sqrt(30 / 6);
    at chi2 = 120 (p ~ 1e-23): refused."""
    write_dataset(Case(), 13, tmp_path)
    ref = compute_handeye(tmp_path, tmp_path / "poses_cam.csv", OPTS)
    d0 = np.asarray(ref.consistency["diff_body_twist_mm_rad"])
    Sd_inv = np.linalg.inv(np.asarray(ref.consistency["covariance_mm_rad"]))
    u = np.zeros(6)
    u[2] = 1.0  # along the base z axis
    R_c0 = ref.T_c_0.T[:3, :3]
    src = (tmp_path / "poses_cam.csv").read_text()
    for target, level in ((30.0, "inflate"), (120.0, "refuse")):
        # chi2(d0 + s u) = target (the shift moves the direct route, whose covariance is
        # part of Sd, by s u in the base frame)
        a, b, c = u @ Sd_inv @ u, u @ Sd_inv @ d0, d0 @ Sd_inv @ d0 - target
        s = (-b + math.sqrt(b * b - a * c)) / a
        (tmp_path / "poses_cam.csv").write_text(src)
        _shift_marker2_camera_poses(tmp_path / "poses_cam.csv", R_c0 @ (s * u[:3]))
        res = compute_handeye(tmp_path, tmp_path / "poses_cam.csv", OPTS)
        route = next(c for c in res.checks if c.name == "routes")
        assert route.level == level, (route.chi2, route.p_value)
        if level == "inflate":
            assert res.trusted and res.sigma_factors["direct"] == pytest.approx(route.ratio)
            assert np.allclose(res.routes["direct"].cov,
                               ref.routes["direct"].cov * route.ratio ** 2, rtol=1e-6)
        else:
            assert not res.trusted and "disagree" in res.untrusted_reasons[0]


def test_judge_levels():
    pol = TrustPolicy()
    assert judge(6.0, 6, pol)[0] == "ok"
    assert judge(chi2.isf(1e-4, 6), 6, pol)[0] == "inflate"
    assert judge(chi2.isf(1e-7, 6), 6, pol)[0] == "refuse"
    # 10x the expected scatter refuses even where the p-value would not (one dof is enough)
    assert judge(100.0, 1, TrustPolicy(p_refuse=0.0))[0] == "refuse"
    # a noise-level check refuses by its ratio only: 1.3x on 200 touches passes with inflation
    lv, p, r = judge(1.3 ** 2 * 194, 194, pol, scatter=True)
    assert lv == "inflate" and p < 1e-6 and r == pytest.approx(1.3)
    assert judge(3.1 ** 2 * 194, 194, pol, scatter=True)[0] == "refuse"


def test_quadratic_form_of_singular_covariance():
    """Per-angle deviations from their mean (9 angles x [mm, rad, rad], different noise per
    angle): rank 3 x 8, found from the whitened spectrum; the quadratic form follows
    chi2(24) (mean within 5 % over 2000 draws: 3 sigma is 3 %)."""
    rng = np.random.default_rng(0)
    n = 9
    sig = np.outer(rng.uniform(0.5, 2.0, n), [5e-3, 6e-5, 8e-5]).ravel()  # mm, rad, rad
    M = np.kron(np.eye(n) - np.ones((n, n)) / n, np.eye(3))  # minus the mean per component
    A = M @ np.diag(sig)
    S = A @ A.T
    vals = []
    for _ in range(2000):
        q, dof = quadratic_form(A @ rng.normal(size=3 * n), S)
        vals.append(q)
    assert dof == 3 * (n - 1)
    assert abs(np.mean(vals) / dof - 1.0) < 0.05
    assert quadratic_form(A @ rng.normal(size=3 * n), S, max_dof=10)[1] == 10
    assert np.isnan(quadratic_form(np.ones(3), np.full((3, 3), np.nan))[0])
