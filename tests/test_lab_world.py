"""The lab world keeps from the user what a laboratory does not know, at the sizes it says
(synthetic_images/imperfections.py), and the user's files say how well they know it."""

from __future__ import annotations

import numpy as np
import pytest

from calib.tables.posetable import PoseTable
from calib.utils import se3
from synthetic_images.imperfections import PAYLOAD_CURVATURE_REL, SetupTolerances, lab_physics
from synthetic_images.planted import PlantedCompliance, PlantedGravity
from synthetic_images.world import default_world

SEEDS = range(300)


def _table(q, load):
    n = len(q)
    return PoseTable(tuple(f"q{i}" for i in range(n)), np.arange(n), q,
                     load_kg=np.broadcast_to(np.asarray(load, float), (n,)).copy())


@pytest.fixture(scope="module")
def worlds():
    return [default_world(s) for s in SEEDS]


def test_the_clean_world_is_the_lab_world_without_its_imperfections():
    lab, clean = default_world(3), default_world(3, kind="clean")
    np.testing.assert_array_equal(lab.T_K_m1, clean.T_K_m1)
    for f in ("d_alpha_rad", "d_a_mm", "d_d_mm", "z0_rad", "elastic_rad", "elastic_per_kg"):
        np.testing.assert_array_equal(getattr(lab.truth, f), getattr(clean.truth, f))
    assert clean.camera_told is clean.camera and clean.markers_told is clean.markers
    assert clean.truth.hidden == [] and clean.truth.elastic_per_kg2 is None
    np.testing.assert_allclose(clean.T_m2_0_known @ clean.T_0_m2, np.eye(4), atol=1e-9)
    assert [h.name for h in lab.truth.hidden] == ["gravity", "backlash", "backlash",
                                                  "friction", "friction"]


def test_camera_json_is_the_datasheet_and_the_true_camera_differs(worlds):
    sheet = worlds[0].camera_told
    assert (sheet.fx, sheet.fy, sheet.cx, sheet.cy) == (6384.0, 6384.0, 2559.5, 2559.5)
    assert not any(sheet.dist)
    f = np.array([w.camera.fx for w in worlds]) / 6384.0 - 1.0
    c = np.array([[w.camera.cx - 2559.5, w.camera.cy - 2559.5] for w in worlds])
    k1 = np.array([w.camera.dist[0] for w in worlds])
    # tolerances as 2 sigma: focal 0.6 % -> 0.3 %, principal point 30 px -> 15 px per axis;
    # 300 draws give the sample sigma to +/-4 %: bounds at +/-12 %
    assert np.std(f) == pytest.approx(3e-3, rel=0.12)
    assert np.std(c) == pytest.approx(15.0, rel=0.12)
    assert np.all(k1 < 0)  # always barrel, around the paper world's -0.05
    assert np.mean(k1) == pytest.approx(-0.05, rel=0.05)


def test_T_m2_0_is_known_to_the_trackers_mpe_and_setup_json_says_so(worlds):
    """The error of the known T_m2_0, a body twist in the base frame as handeye reads its
    covariance, has the 1-sigma setup.json declares: MPE(d) / 2 per axis with d the
    tracker's distance to marker-2 (here computed from the world's poses)."""
    w0 = worlds[0]
    d_m = np.linalg.norm((w0.T_L_0 @ w0.T_0_m2)[:3, 3]) / 1000.0
    sigma_mm = (15.0 + 5.0 * d_m) * 1e-3 / 2.0
    assert w0.T_m2_0_sigma[0] == pytest.approx(sigma_mm, rel=1e-12)
    assert w0.T_m2_0_sigma[1] == pytest.approx(sigma_mm / SetupTolerances().frame_lever_mm)
    setup = w0.setup_json()
    assert setup["T_m2_0_sigma_mm"] == w0.T_m2_0_sigma[0]
    xi = np.array([se3.pose_error(w.T_m2_0_known[None], se3.inv(w.T_0_m2)[None])[0]
                   for w in worlds])  # T_true = T_known exp(xi)
    np.testing.assert_allclose(xi[:, :3].std(axis=0), sigma_mm, rtol=0.12)
    np.testing.assert_allclose(xi[:, 3:].std(axis=0), w0.T_m2_0_sigma[1], rtol=0.12)
    assert np.all(np.abs(xi.mean(axis=0)) < 4 * xi.std(axis=0) / np.sqrt(len(worlds)))


def test_markers_are_printed_to_a_tolerance_that_markers_json_declares(worlds):
    told = worlds[0].markers_told.by_role("marker-1")
    assert told.size_mm == 50.0 and told.extra["size_sigma_mm"] == pytest.approx(0.025)
    scale = np.array([[w.markers.by_role(r).size_mm / 50.0 - 1.0 for r in ("marker-1", "marker-2")]
                      for w in worlds])
    bows = np.array([list(w.marker_bow_mm.values()) for w in worlds])
    # print tolerance 0.1 % and flatness 0.05 mm as 2 sigma (bounds as above)
    assert np.std(scale) == pytest.approx(5e-4, rel=0.12)
    assert np.std(bows) == pytest.approx(0.025, rel=0.12)
    assert abs(np.corrcoef(scale[:, 0], scale[:, 1])[0, 1]) < 0.15  # two separate prints


def test_elasticity_stiffens_with_the_payload():
    """A straight line through 0 and 1 kg misses the joint errors at 0.5 kg by
    -0.25 * curvature of the zero-load elasticity (the lab world's only load effect that is
    not linear: gravity compliance is linear in the payload, backlash and friction do not
    see it)."""
    w, c = default_world(4), default_world(4, kind="clean")
    q = w.robot.random_configurations(50, np.random.default_rng(1))
    d = {m: w.truth.joint_angle_errors(w.truth.context(_table(q, m))) for m in (0.0, 0.5, 1.0)}
    miss = d[0.5] - 0.5 * (d[0.0] + d[1.0])
    dc = {m: c.truth.joint_angle_errors(c.truth.context(_table(q, m))) for m in (0.0, 0.5, 1.0)}
    elastic0 = dc[0.0] - c.truth.z0_rad  # the zero-load Chebyshev part
    np.testing.assert_allclose(miss, -0.25 * PAYLOAD_CURVATURE_REL * elastic0, atol=1e-12)
    np.testing.assert_allclose(dc[0.5] - 0.5 * (dc[0.0] + dc[1.0]), 0.0, atol=1e-15)
    assert np.sqrt(np.mean(miss**2)) > 1e-4  # a tenth of a mrad per joint: visible at 500 mm


def test_gravity_compliance_of_every_joint_is_the_single_joint_law_summed():
    """The vectorised all-joint gravity effect against the single-joint loop of
    PlantedCompliance (written apart), joint by joint; the vertical joint 1 sees none."""
    g = PlantedGravity(stiffness_Nm_per_rad=tuple(np.linspace(3e3, 1e3, 8)),
                       link_kg=tuple(np.linspace(2.4, 0.6, 8)), centre=0.45)
    w = default_world(0, kind="clean")
    q = w.robot.random_configurations(12, np.random.default_rng(2))
    ctx = w.truth.context(_table(q, np.linspace(0, 1.5, 12)))
    out = g.joint_offsets(ctx)
    for j in range(2, 9):  # PlantedCompliance's masses fall off 2.4 -> 0.6 kg too
        one = PlantedCompliance(joints=j, stiffness_Nm_per_rad=g.stiffness_Nm_per_rad[j - 1],
                                centre=0.45).joint_offsets(ctx)[:, j - 1]
        np.testing.assert_allclose(out[:, j - 1], one, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(out[:, 0], 0.0, atol=1e-15)
    assert np.abs(out).max() > 5e-3  # mrad-sized: a cable-driven arm's sag


def test_lab_physics_on_other_arms():
    for k in (6, 12):
        hidden = lab_physics(k)
        joints = [h.joints for h in hidden if hasattr(h, "joints")]
        assert all(2 <= j <= k for j in joints) and len(set(joints)) == 4
