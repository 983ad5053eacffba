"""Visibility: field of view, occlusion by the arm's links, visible configuration pools."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.tables.posetable import PoseTable
from calib.utils import se3
from calib.utils.errors import InputError
from synthetic_images import visibility as V
from synthetic_images.world import default_world, facing, look_at


def _table(q, load=0.0):
    q = np.atleast_2d(q)
    return PoseTable(tuple(f"q{i}" for i in range(len(q))), np.arange(len(q)), q, load_kg=load)


@pytest.fixture(scope="module")
def world():
    return default_world(0)


def _point_segment_distance(X, A, B):
    d = B - A
    t = np.clip(((X - A) @ d) / (d @ d), 0.0, 1.0)
    return np.linalg.norm(X - (A + t[:, None] * d), axis=1)


def test_segment_distance_against_dense_sampling():
    rng = np.random.default_rng(0)
    for _ in range(30):
        P0, P1, Q0, Q1 = rng.normal(scale=50.0, size=(4, 3))
        s = np.linspace(0.0, 1.0, 4001)[:, None]
        brute = _point_segment_distance(P0 + s * (P1 - P0), Q0, Q1).min()
        assert V._segment_distance(P0, P1, Q0, Q1) == pytest.approx(brute, abs=1e-3)
    # parallel and degenerate segments
    assert V._segment_distance(np.zeros(3), np.array([10.0, 0, 0]), np.array([2.0, 3, 0]),
                               np.array([20.0, 3, 0])) == pytest.approx(3.0)
    assert V._segment_distance(np.zeros(3), np.zeros(3), np.array([0.0, 4, 0]),
                               np.array([0.0, 4, 0])) == pytest.approx(4.0)


def test_a_link_in_the_line_of_sight_occludes(world):
    """Put the camera so that the middle of link 3-5 lies on the line from the camera to
    marker-2 (at home pose): marker-2 must be reported hidden by that link, marker in view."""
    home = _table(np.zeros(world.robot.k))
    A, B, rad, names = V.arm_capsules(world, home)
    j = names.index("link 3-5")
    mid = (A[0, j] + B[0, j]) / 2
    m2 = world.T_0_m2[:3, 3]
    eye = m2 + 2.5 * (mid - m2)  # beyond the link, seen from marker-2
    T_0_c = look_at(eye, m2)
    w = dataclasses.replace(world, T_c_0=se3.inv(T_0_c), T_0_m2=facing(world.T_0_m2, eye))
    rep = V.visibility(w, home)
    c = rep.column("marker-2")
    assert rep.in_view[0, c] and rep.facing[0, c]
    assert rep.occluded[0, c] and rep.occluder[0, c] == "link 3-5"
    assert not rep.visible[0, c]
    assert "hidden by the link 3-5" in rep.reason(0, c)
    # the same camera moved 150 mm sideways (perpendicular to link and sight line) is clear
    side = np.cross(B[0, j] - A[0, j], eye - m2)
    eye2 = eye + 150.0 * side / np.linalg.norm(side)
    w2 = dataclasses.replace(world, T_c_0=se3.inv(look_at(eye2, m2)),
                             T_0_m2=facing(world.T_0_m2, eye2))
    rep2 = V.visibility(w2, home)
    assert rep2.in_view[0, c] and not rep2.occluded[0, c]


def test_camera_looking_away_sees_nothing(world):
    T_0_c = look_at(world.T_0_c[:3, 3], world.T_0_c[:3, 3] + [1.0, 0.0, 0.0])  # away from the arm
    w = dataclasses.replace(world, T_c_0=se3.inv(T_0_c))
    q = world.robot.random_configurations(200, np.random.default_rng(1))
    rep = V.visibility(w, _table(q))
    assert not rep.in_view.any() and not rep.visible.any()
    assert rep.reason(0, 0).startswith("outside the field of view")
    with pytest.raises(InputError, match="cannot find"):
        V.visible_pool(w, 5, rng=0, max_tries=2)


def test_occlusion_agrees_with_dense_sampling_and_trimesh(world):
    rng = np.random.default_rng(7)
    q = world.robot.random_configurations(400, rng)
    t = _table(q)
    rep = V.visibility(world, t)
    j = rep.column("marker-1")
    geo = rep.in_view[:, j] & rep.facing[:, j]
    by_link = rep.occluded[:, j] & ~np.char.endswith(rep.occluder[:, j].astype(str), "plate")
    geo &= by_link | ~rep.occluded[:, j]  # compare the link (capsule) occlusion only
    occ = np.flatnonzero(geo & rep.occluded[:, j])
    free = np.flatnonzero(geo & ~rep.occluded[:, j])
    assert occ.size >= 2 and free.size >= 2
    pick = np.concatenate([occ[:3], free[:3]])
    # independent check: sample the sight lines densely against every capsule
    A, B, rad, _ = V.arm_capsules(world, t.subset(pick))
    cam = world.T_0_c[:3, 3]
    m = world.markers.by_role("marker-1")
    T_0_m = world.T_0_8(t.subset(pick)) @ world.T_K_m1
    for r, i in enumerate(pick):
        pts = V._marker_points(m.size_mm) @ T_0_m[r, :3, :3].T + T_0_m[r, :3, 3]
        hit = False
        for P in pts:
            d = P - cam
            X = cam + np.linspace(0, 1, 3000)[:, None] * (d - d / np.linalg.norm(d))
            hit |= any((_point_segment_distance(X, A[r, L], B[r, L]) < rad[L]).any()
                       for L in range(len(rad)))
        assert hit == rep.occluded[i, j]
    tm = V.visibility(world, t.subset(pick), method="trimesh")
    np.testing.assert_array_equal(tm.occluded, rep.occluded[pick])


def test_marker_plate_hides_what_is_behind_it():
    from calib.utils import se3

    # a 40 mm (half-size) plate 100 mm in front of the camera, facing it
    T = se3.make_T(se3.rot_x(np.pi), [0.0, 0.0, 100.0])[None]
    behind = np.array([[[5.0, -5.0, 300.0]]])  # on the sight line through the plate
    beside = np.array([[[200.0, 0.0, 300.0]]])  # its sight line passes 67 mm off-centre
    before = np.array([[[0.0, 0.0, 50.0]]])  # between camera and plate
    cam = np.zeros(3)
    assert V._plate_hits(cam, behind, T, 40.0)[0]
    assert not V._plate_hits(cam, beside, T, 40.0)[0]
    assert not V._plate_hits(cam, before, T, 40.0)[0]


def test_visible_mask_and_pool(world):
    rng = np.random.default_rng(3)
    q = V.visible_pool(world, 25, rng, loads_kg=(0.0, 1.0))
    assert q.shape == (25, world.robot.k)
    assert world.robot.within_limits(q).all()
    for load in (0.0, 1.0):
        rep = V.visibility(world, _table(q, load))
        assert rep.visible[:, rep.column("marker-1")].all()
    mask = V.visible_mask(world, q, loads_kg=(0.0,))
    assert mask.all()
    rows = V.visibility(world, _table(q[:2])).rows()
    assert len(rows) == 4 and {r["role"] for r in rows} == {"marker-1", "marker-2"}


def test_design_keeps_visible_configurations(world):
    q, info = V.design_configurations(world, 30, rng=1, method="detmax", pool_size=300)
    assert q.shape == (30, world.robot.k)
    assert info["method"] == "detmax" and np.isfinite(info["logdet"])
    assert V.visible_mask(world, q).all()
    qr, info_r = V.design_configurations(world, 10, rng=1, method="random")
    assert info_r["method"] == "random" and V.visible_mask(world, qr).all()
    q3, info3 = V.design_configurations(world, 3, rng=1)  # too few for DETMAX: random
    assert info3["method"] == "random" and "DETMAX not possible" in info3["note"]
    with pytest.raises(InputError):
        V.design_configurations(world, 3, method="best")
