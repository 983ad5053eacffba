"""Tracker geometry: fits against hand-computed cases, uncertainties against Monte Carlo,
degenerate point sets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.utils import se3
from calib.utils.errors import InputError
from handeye.axes import ShortArcError, joint_axis, mdh_last_frame
from handeye.geometry import (
    DegenerateFitError,
    arc_span_rad,
    common_normal,
    fit_circle,
    fit_coaxial_circles,
    fit_line,
    fit_plane,
    fit_rigid,
    taubin_circle_2d,
)
from handeye.markerframe import fit_marker_frame

RNG = np.random.default_rng(7)
R0 = se3.exp_so3([0.4, -0.3, 0.8])


def _within(mc, pred, tol=0.2):
    """Monte Carlo spread within ``tol`` (relative) of the predicted 1-sigma."""
    mc, pred = np.atleast_1d(mc), np.atleast_1d(pred)
    assert np.all(np.abs(mc / pred - 1) < tol), (mc, pred)


# ---------------------------------------------------------------------------- plane, line


def test_plane_exact_and_sign():
    # z = 2 + 0.1 x - 0.2 y, sampled on a grid
    x, y = np.meshgrid(np.linspace(-10, 10, 5), np.linspace(-5, 5, 4))
    P = np.column_stack([x.ravel(), y.ravel(), 2 + 0.1 * x.ravel() - 0.2 * y.ravel()])
    f = fit_plane(P, normal_hint=[0, 0, 1])
    n = np.array([-0.1, 0.2, 1.0]) / math.sqrt(1.05)
    assert np.allclose(f.normal, n, atol=1e-12)
    assert abs(np.dot(f.point - [0, 0, 2], n)) < 1e-12
    assert f.rms_mm < 1e-12
    assert np.allclose(fit_plane(P, normal_hint=[0, 0, -1]).normal, -n)


def test_plane_uncertainty_monte_carlo():
    u = RNG.uniform(-20, 20, (30, 2))
    P0 = np.column_stack([u, np.zeros(30)]) @ R0.T + [5, 6, 7]
    sig = 0.01
    f0 = fit_plane(P0 + RNG.normal(scale=sig, size=P0.shape), sig, normal_hint=R0[:, 2])
    tilts, offs = [], []
    for _ in range(400):
        f = fit_plane(P0 + RNG.normal(scale=sig, size=P0.shape), sig, normal_hint=R0[:, 2])
        tilts.append([np.dot(f.normal, f0.axes[0]), np.dot(f.normal, f0.axes[1])])
        offs.append(np.dot(f.point - P0.mean(axis=0), R0[:, 2]))
    _within(np.std(tilts, axis=0), f0.sigma_tilt_rad)
    _within(np.std(offs), f0.sigma_offset_mm)


def test_plane_collinear_is_reported():
    P = np.outer(np.linspace(0, 10, 6), [1.0, 2.0, 3.0])
    with pytest.raises(DegenerateFitError, match="collinear.*mrad"):
        fit_plane(P, 0.01)


def test_line_exact_and_monte_carlo():
    d = np.array([1.0, 2.0, 2.0]) / 3.0
    t = np.linspace(-30, 30, 12)
    P0 = np.array([1.0, -1.0, 4.0]) + np.outer(t, d)
    f = fit_line(P0, direction_hint=d)
    assert np.allclose(f.direction, d, atol=1e-13) and f.rms_mm < 1e-12
    assert f.length_mm == pytest.approx(60.0)
    sig = 0.02
    ref = fit_line(P0 + RNG.normal(scale=sig, size=P0.shape), sig, direction_hint=d)
    tilt = []
    for _ in range(400):
        g = fit_line(P0 + RNG.normal(scale=sig, size=P0.shape), sig, direction_hint=d)
        tilt.append([np.dot(g.direction, ref.axes[0]), np.dot(g.direction, ref.axes[1])])
    _within(np.std(tilt, axis=0), ref.sigma_tilt_rad)
    with pytest.raises(DegenerateFitError, match="coincident"):
        fit_line(np.tile([1.0, 2.0, 3.0], (5, 1)))


# ---------------------------------------------------------------------------- circles


def test_taubin_hand_case():
    c, r = taubin_circle_2d([[3.0, 2.0], [1.0, 4.0], [-1.0, 2.0]])  # centre (1, 2), r 2
    assert np.allclose(c, [1.0, 2.0]) and r == pytest.approx(2.0)
    with pytest.raises(DegenerateFitError, match="collinear"):
        taubin_circle_2d([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])


def test_arc_span_hand_case():
    assert math.degrees(arc_span_rad(np.radians([0, 10, 20]))) == pytest.approx(20.0)
    assert math.degrees(arc_span_rad(np.radians([350, 0, 15]))) == pytest.approx(25.0)


def _arc(centre, R, r, deg):
    a = np.radians(deg)
    return centre + np.outer(r * np.cos(a), R[:, 0]) + np.outer(r * np.sin(a), R[:, 1])


def test_circle_exact():
    c = np.array([10.0, -20.0, 300.0])
    P = _arc(c, R0, 40.0, np.linspace(-40, 50, 7))
    f = fit_circle(P, normal_hint=R0[:, 2])
    assert np.allclose(f.centre, c, atol=1e-9)
    assert np.allclose(f.normal, R0[:, 2], atol=1e-12)
    assert f.radius_mm == pytest.approx(40.0, abs=1e-9)
    assert f.arc_span_deg == pytest.approx(90.0, abs=1e-9)


def test_circle_uncertainty_monte_carlo():
    c = np.array([10.0, -20.0, 300.0])
    P0 = _arc(c, R0, 40.0, np.linspace(-50, 50, 9))
    sig = 0.005
    f0 = fit_circle(P0 + RNG.normal(scale=sig, size=P0.shape), sig, R0[:, 2])
    cs, ns, rs = [], [], []
    for _ in range(300):
        g = fit_circle(P0 + RNG.normal(scale=sig, size=P0.shape), sig, R0[:, 2])
        cs.append(g.centre)
        ns.append([np.dot(g.normal, f0.axis.axes[0]), np.dot(g.normal, f0.axis.axes[1])])
        rs.append(g.radius_mm)
    _within(np.std(cs, axis=0), f0.sigma_centre_mm)
    _within(np.std(ns, axis=0), f0.sigma_tilt_rad)
    _within(np.std(rs), f0.sigma_radius_mm)
    # with sigma estimated from the residuals the prediction is close too
    f1 = fit_circle(P0 + RNG.normal(scale=sig, size=P0.shape), None, R0[:, 2])
    assert f1.axis.sigma_source == "residuals"
    _within(f1.sigma_tilt_rad, f0.sigma_tilt_rad, 0.6)


def test_short_arc_is_uncertain_and_refused():
    c = np.array([0.0, 0.0, 0.0])
    q = np.radians(np.linspace(-10, 10, 5))
    short = _arc(c, R0, 40.0, np.degrees(q))
    long_ = _arc(c, R0, 40.0, np.linspace(-45, 45, 5))
    noise = RNG.normal(scale=0.005, size=short.shape)
    fs = fit_circle(short + noise, 0.005)
    fl = fit_circle(long_ + noise, 0.005)
    assert np.max(fs.sigma_tilt_rad) > 5 * np.max(fl.sigma_tilt_rad)
    with pytest.raises(ShortArcError, match=r"spans (19|20)\.\d deg.*mrad"):
        joint_axis(8, [short + noise], q, sigma_mm=0.005)
    ax = joint_axis(8, [short + noise], q, sigma_mm=0.005, force=True)
    assert ax.warnings and "spans" in ax.warnings[0]


def test_circle_collinear_and_point_on_axis():
    P = np.outer(np.linspace(0, 10, 5), [1.0, 0.0, 0.0])
    with pytest.raises(DegenerateFitError, match="collinear"):
        fit_circle(P)
    # a second set sitting on the axis does not move: reported
    ring = _arc(np.zeros(3), np.eye(3), 30.0, np.linspace(0, 120, 5))
    with pytest.raises(DegenerateFitError):
        fit_coaxial_circles([ring, np.tile([0.0, 0.0, 5.0], (5, 1))])


def test_axis_sign_right_hand_rule_and_labels():
    q = np.radians([-40, -20, 0, 20, 40])
    P = _arc(np.zeros(3), R0, 35.0, np.degrees(q) + 30)
    ax = joint_axis(8, [P], q)
    assert np.allclose(ax.direction, R0[:, 2], atol=1e-9)  # counter-clockwise about +z
    ax2 = joint_axis(8, [P], -q)
    assert np.allclose(ax2.direction, -R0[:, 2], atol=1e-9)
    assert ax.angle_scale == pytest.approx(1.0, abs=1e-9)
    swapped = P[[0, 1, 3, 2, 4]]  # two configurations' touches swapped
    with pytest.raises(InputError, match="labelled"):
        joint_axis(8, [swapped], q)
    with pytest.raises(InputError, match="degrees"):
        joint_axis(8, [P], q / 2)  # angles that do not match the arc


def test_coaxial_exact_and_monte_carlo():
    c = np.array([1.0, 2.0, 3.0])
    a = np.linspace(-50, 50, 9)
    sets0 = [_arc(c, R0, 40.0, a), _arc(c + 20 * R0[:, 2], R0, 15.0, a + 60)]
    f = fit_coaxial_circles(sets0, direction_hint=R0[:, 2])
    assert np.allclose(f.direction, R0[:, 2], atol=1e-12)
    assert np.allclose(np.sort(f.radii_mm), [15.0, 40.0], atol=1e-9)
    assert abs(f.heights_mm[1] - f.heights_mm[0]) == pytest.approx(20.0, abs=1e-9)
    sig = [0.005, 0.002]
    ref = fit_coaxial_circles([S + RNG.normal(scale=s, size=S.shape) for S, s in zip(sets0, sig)],
                              sig, R0[:, 2])
    tilt = []
    for _ in range(200):
        g = fit_coaxial_circles([S + RNG.normal(scale=s, size=S.shape)
                                 for S, s in zip(sets0, sig)], sig, R0[:, 2])
        tilt.append([np.dot(g.direction, ref.axes[0]), np.dot(g.direction, ref.axes[1])])
    _within(np.std(tilt, axis=0), ref.sigma_tilt_rad, 0.25)


def test_rigid_fit_exact_and_monte_carlo():
    T = se3.make_T(R0, [10.0, -5.0, 2.0])
    A = RNG.uniform(-50, 50, (5, 3))
    B = A @ R0.T + T[:3, 3]
    f = fit_rigid(A, B)
    assert np.allclose(f.T, T, atol=1e-12)
    sig = 0.01
    ref = fit_rigid(A, B + RNG.normal(scale=sig, size=B.shape), sig)
    tw = []
    for _ in range(300):
        g = fit_rigid(A, B + RNG.normal(scale=sig, size=B.shape), sig)
        tw.append(se3.pose_error(T, g.T))
    _within(np.std(tw, axis=0), np.sqrt(np.diag(ref.cov)), 0.2)


def test_common_normal_hand_case():
    f1, f2, ang = common_normal([0, 0, 0], [0, 0, 1], [3, 7, 5], [0, 1, 0])
    assert np.allclose(f1, [0, 0, 5]) and np.allclose(f2, [3, 0, 5])
    assert ang == pytest.approx(math.pi / 2)
    with pytest.raises(DegenerateFitError, match="parallel"):
        common_normal([0, 0, 0], [0, 0, 1], [1, 0, 0], [0, 0, 1])


def test_mdh_last_frame_matches_the_chain():
    """F_K built from two axis lines equals the MDH chain frame (hand-made link)."""
    from calib.robot.nominal import paper8_robot

    robot = paper8_robot()
    T_L_7 = se3.make_T(se3.exp_so3([0.2, -0.5, 1.0]), [100.0, 200.0, -50.0])
    alpha, a, d = math.radians(88.0), 1.5, 0.0  # true link differs from nominal (90, 0)
    q8 = math.radians(25.0)
    T_L_8 = T_L_7 @ se3.mdh_transform(alpha, a, q8, d)
    lf = mdh_last_frame(T_L_7[:3, 3] + 3.0 * T_L_7[:3, 2], T_L_7[:3, 2],
                        T_L_8[:3, 3] - 7.0 * T_L_8[:3, 2], T_L_8[:3, 2], robot, q8)
    assert np.allclose(lf.T_L_K, T_L_8, atol=1e-9)
    assert lf.alpha_rad == pytest.approx(alpha) and lf.a_mm == pytest.approx(a)


# ---------------------------------------------------------------------------- marker frame


def _plate_touches(T, plate, r, rng, n_face=40, n_edge=10, sig=0.0):
    """SMR centres of face and rim touches (written here, independently of the fit)."""
    h = plate / 2
    out = {"face": np.column_stack([rng.uniform(-h + 2, h - 2, (n_face, 2)), np.full(n_face, r)])}
    for f, ax, s in (("edge+x", 0, 1), ("edge-x", 0, -1), ("edge+y", 1, 1), ("edge-y", 1, -1)):
        P = np.zeros((n_edge, 3))
        P[:, ax] = s * (h + r)
        P[:, 1 - ax] = rng.uniform(-h + 2, h - 2, n_edge)
        P[:, 2] = rng.uniform(-6, -1, n_edge)
        out[f] = P
    return {f: P @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=sig, size=P.shape) if sig else
            P @ T[:3, :3].T + T[:3, 3] for f, P in out.items()}


def test_marker_frame_exact():
    T = se3.make_T(R0, [400.0, -300.0, 120.0])
    pts = _plate_touches(T, 66.0, 6.35, np.random.default_rng(1))
    f = fit_marker_frame(pts, 66.0, 6.35)
    assert np.allclose(f.T_L_m, T, atol=1e-9)
    assert f.rms_mm < 1e-9
    assert all(abs(e) < 1e-9 for e in f.plate_size_error_mm.values())


def test_marker_frame_monte_carlo_and_two_edges():
    T = se3.make_T(R0, [400.0, -300.0, 120.0])
    sig = 0.01
    rng = np.random.default_rng(2)
    layout = _plate_touches(se3.make_T(), 66.0, 6.35, rng)  # fixed touch positions
    def noisy():
        return {f: P @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=sig, size=P.shape)
                for f, P in layout.items()}
    ref = fit_marker_frame(noisy(), 66.0, 6.35, sig)
    tw = np.array([se3.pose_error(T, fit_marker_frame(noisy(), 66.0, 6.35, sig).T_L_m)
                   for _ in range(300)])
    _within(tw.std(axis=0), np.sqrt(np.diag(ref.cov)), 0.2)
    assert np.all(np.abs(tw.mean(axis=0)) < 4 * np.sqrt(np.diag(ref.cov)) / math.sqrt(300))
    # one x edge and one y edge are enough (plate size known)
    two = {f: P for f, P in noisy().items() if f in ("face", "edge+x", "edge-y")}
    g = fit_marker_frame(two, 66.0, 6.35, sig)
    assert np.linalg.norm(se3.pose_error(T, g.T_L_m)[:3]) < 0.02
    assert g.plate_size_error_mm == {}


def test_marker_frame_bad_inputs():
    T = se3.make_T(R0, [400.0, -300.0, 120.0])
    pts = _plate_touches(T, 66.0, 6.35, np.random.default_rng(3))
    with pytest.raises(InputError, match="face touch"):
        fit_marker_frame({**pts, "face": pts["face"][:2]}, 66.0, 6.35, label="cfg X")
    with pytest.raises(InputError, match="edge\\+y / edge-y"):
        fit_marker_frame({f: P for f, P in pts.items() if f not in ("edge+y", "edge-y")},
                         66.0, 6.35)
    with pytest.raises(InputError, match="unknown touch feature"):
        fit_marker_frame({**pts, "corner": pts["face"][:3]}, 66.0, 6.35)
    # a wrong plate size shows in the rims' residuals
    f = fit_marker_frame(pts, 65.0, 6.35)
    assert f.plate_size_error_mm["x"] == pytest.approx(1.0, abs=0.05)
