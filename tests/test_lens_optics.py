"""The synthetic world's own lens and optics (synthetic_images/lens.py, optics.py):
projection against OpenCV's as two independent implementations, the beyond-model field
against a fit in vision's model, thin-lens defocus and motion blur measured on renders,
and that the renderers do not project with vision's code."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from calib.utils import se3
from synthetic_images import render as R
from synthetic_images.imperfections import PAPER_VIBRATION, lab_camera, lab_lens_field
from synthetic_images.lens import (
    LensField,
    distort,
    lens_field,
    model_fit_residual_px,
    project_points,
    undistort,
    with_lens_field,
)
from synthetic_images.optics import defocus_sigma_px, psf_kernel
from vision.camera import Camera
from vision.markers import default_markers

ROOT = Path(__file__).resolve().parents[1]
MS = default_markers()
FLAT = dict(background_texture=0.0, vignetting=0.0, noise=False)


def _lab_lens(scale=1.0):
    cam = with_lens_field(lab_camera(np.random.default_rng(0)), lab_lens_field(5))
    return R.scaled_camera(cam, scale) if scale != 1 else cam


def test_projection_agrees_with_opencv_for_the_plain_model():
    """Two implementations of one model (ours and OpenCV's projectPoints via vision's
    Camera): < 1e-6 px over the image, with every coefficient of the 12-term model."""
    dist = (-0.05, 0.02, 1e-4, -2e-4, 0.003, 0.01, -0.004, 0.002, 3e-4, -1e-4, 2e-4, 1e-4)
    cam = Camera(5120, 5120, 6384.0, 6390.0, 2570.0, 2550.0, dist)
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-220, 220, (500, 2)), rng.uniform(300, 700, 500)])
    d = np.abs(project_points(cam, P) - cam.project(P))
    assert d.max() < 1e-6


def test_undistort_inverts_the_whole_lens():
    cam = _lab_lens()
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-0.4, 0.4, (2, 1000))
    xd, yd = distort(x, y, cam.dist, lens_field(cam))
    xu, yu = undistort(xd, yd, cam.dist, field=lens_field(cam))
    assert max(np.abs(xu - x).max(), np.abs(yu - y).max()) < 1e-12


def test_the_field_survives_scaling_and_is_not_in_camera_json():
    cam = _lab_lens()
    assert lens_field(R.scaled_camera(cam, 0.25)) == lens_field(cam)
    assert "lens_field" not in cam.to_dict()
    f = lens_field(cam)
    assert LensField.from_dict(f.to_dict()) == f


def test_the_beyond_model_field_leaves_a_residual_after_the_best_fit():
    """The lab lens's trefoil (2.5e-5: 0.053 px at the image corners) is outside vision's
    models: the best fit of the full 12-coefficient model leaves 0.030 px at the corners
    (Brown: 0.043 px; measured on this quarter-scale copy, in full-scale px; 0.030 / 0.044
    at full scale); the test allows 0.025-0.035 and 0.038-0.050.
    Without the field the fit is exact (the fitted model is OpenCV's own code)."""
    cam = _lab_lens(0.25)  # 1280 px: residuals are in quarter-scale pixels
    full = model_fit_residual_px(cam, 12, grid=25)
    brown = model_fit_residual_px(cam, 5, grid=25)
    assert 0.025 < 4 * full["corner_px"] < 0.035
    assert 0.038 < 4 * brown["corner_px"] < 0.050
    plain = model_fit_residual_px(with_lens_field(cam, None), 12, grid=25)
    assert plain["max_px"] < 1e-6


def _edge_sigma(row: np.ndarray, u_edge: float) -> float:
    """Blur sigma (px) of one blurred step in ``row`` at image column ``u_edge``: the second
    moment of the row's differences, less what area sampling puts there -- the differences
    of a pixel-sampled step are two taps f, 1 - f (f the edge's offset from a pixel
    boundary), variance f (1 - f)."""
    g = np.abs(np.diff(row.astype(float)))
    x = np.arange(len(g))
    m = (g * x).sum() / g.sum()
    var = (g * (x - m) ** 2).sum() / g.sum()
    f = (u_edge + 0.5) % 1.0
    return float(np.sqrt(var - f * (1.0 - f)))


def _left_edge_profile(cam, T, settings, v_off=0.0, motion=None, half=14):
    """The irradiance row across the left outer edge of marker 1 (black border against its
    white quiet zone), through the marker's centre row plus ``v_off`` px."""
    scene = R.render_scene(cam, MS, {1: T}, settings, motion)
    u0, v0, E = scene.patches[0]
    P = np.array([[-25.0, v_off, 0.0]]) @ T[:3, :3].T + T[:3, 3]
    uv = project_points(cam, P)[0]
    r, c = int(round(uv[1])) - v0, int(round(uv[0])) - u0
    return E[r, c - half:c + half + 1], uv[0], scene


@pytest.mark.parametrize("z_mm", [300.0, 700.0])
def test_defocus_follows_the_thin_lens_formula(z_mm):
    """Fronto-parallel marker at 300 and 700 mm, lens focused at 450 mm at f/11 (half-scale
    paper camera, 5 um pixels, floor 0.5 px): the measured edge blur is the thin-lens sigma
    sqrt(0.5^2 + (c/4)^2) with c = f^2 |z - s| / (N (s - f) z) -- 1.424 and 1.076 px -- to
    0.5 % (measured: 4e-5 and 2e-6 relative)."""
    cam = Camera.from_sensor(2560, 2560, 5.0, 15.96)
    s = R.RenderSettings(blur_sigma_px=0.5, focus_mm=450.0, f_number=11.0, **FLAT)
    T = se3.make_T(se3.rot_x(np.pi), [0.0, 0.0, z_mm])
    row, u_edge, _ = _left_edge_profile(cam, T, s)
    f, N, focus = 15.96, 11.0, 450.0
    c_px = f * f * abs(z_mm - focus) / (N * (focus - f) * z_mm) * 1000.0 / 5.0
    want = np.hypot(0.5, c_px / 4)
    assert want == pytest.approx(float(defocus_sigma_px(z_mm, cam, focus, N, 0.5)), rel=1e-12)
    assert _edge_sigma(row, u_edge) == pytest.approx(want, rel=0.005)


def test_a_tilted_marker_is_blurred_by_its_local_depth():
    """A marker turned 60 deg about its vertical axis spans ~43 mm of depth around 320 mm:
    its left and right edges (342 and 298 mm) get the sigma of their own depth, 0.98 and
    1.45 px, to 3 % (measured 1.0 % and 0.6 %: the blend of three blur levels), not one blur."""
    cam = Camera.from_sensor(2560, 2560, 5.0, 15.96)
    s = R.RenderSettings(blur_sigma_px=0.5, focus_mm=450.0, f_number=11.0, **FLAT)
    T = se3.make_T(se3.rot_y(np.radians(60.0)) @ se3.rot_x(np.pi), [0.0, 0.0, 320.0])
    scene = R.render_scene(cam, MS, {1: T}, s)
    u0, v0, E = scene.patches[0]
    got, want = [], []
    for x_mm in (-25.0, 25.0):
        P = np.array([[x_mm, 0.0, 0.0]]) @ T[:3, :3].T + T[:3, 3]
        uv = project_points(cam, P)[0]
        r, c = int(round(uv[1])) - v0, int(round(uv[0])) - u0
        half = 9  # the edges are vertical in the image (the turn is about the marker's y)
        row = E[r, c - half:c + half + 1]
        got.append(_edge_sigma(row, uv[0]))
        want.append(float(defocus_sigma_px(P[0, 2], cam, 450.0, 11.0, 0.5)))
    assert abs(want[0] - want[1]) > 0.2  # the depth difference matters here
    assert got == pytest.approx(want, rel=0.03)


def test_motion_blur_keeps_the_flux_and_adds_the_segment_variance():
    """A 3 px motion along u during the exposure: the plate's total irradiance is kept (to
    1e-5 relative; measured 3e-6) and the edge's variance grows by L^2 / 12 = 0.75 px^2 (to
    3 %; measured 0.756)."""
    cam = Camera.from_sensor(1280, 1280, 10.0, 15.96)
    s = R.RenderSettings(blur_sigma_px=0.6, **FLAT)
    T = se3.make_T(se3.rot_x(np.pi), [0.0, 0.0, 300.0])
    L_px = 3.0
    d = np.array([L_px * 300.0 / cam.fx, 0.0, 0.0])
    still, u_edge, sc0 = _left_edge_profile(cam, T, s)
    moving, _, sc1 = _left_edge_profile(cam, T, s, motion={1: d})
    E0, E1 = sc0.patches[0][2], sc1.patches[0][2]
    bg = s.background_level  # flat background: the plate's flux is the sum over E - bg
    flux0 = float((E0.astype(float) - bg).sum())
    flux1 = float((E1.astype(float) - bg).sum())
    assert flux1 == pytest.approx(flux0, rel=1e-5)
    var_add = _edge_sigma(moving, u_edge) ** 2 - _edge_sigma(still, u_edge) ** 2
    assert var_add == pytest.approx(L_px ** 2 / 12.0, rel=0.03)
    K = psf_kernel(0.8, 2.3, -1.1).astype(float)
    assert K.sum() == pytest.approx(1.0, abs=1e-6)
    g = np.arange(K.shape[0]) - K.shape[0] // 2  # its covariance: sigma^2 I + segment's
    assert (K.sum(axis=0) * g ** 2).sum() == pytest.approx(0.64 + 2.3 ** 2 / 12, rel=0.01)


def test_per_camera_axis_jitter_has_its_sigma():
    """The paper-sized vibration (0.06 / 0.06 / 0.13 mm per camera axis): 4000 draws give
    each axis's sigma to 4 % (the chance spread of a sigma of 4000 draws is 1.1 %)."""
    s = R.RenderSettings(jitter_pos_mm=PAPER_VIBRATION["jitter_pos_mm"], jitter_rot_rad=1e-4)
    T = se3.make_T(se3.exp_so3([0.3, -0.5, 0.2]), [10.0, -20.0, 450.0])
    rng = np.random.default_rng(3)
    P = np.array([R.jitter_pose(T, rng, s)[:3, 3] for _ in range(4000)])
    assert P.std(axis=0) == pytest.approx(PAPER_VIBRATION["jitter_pos_mm"], rel=0.04)
    assert R.RenderSettings.from_dict(s.to_dict()) == s


# --------------------------------------------------------------------------- layering


_BANNED = {"project", "undistort_pixels", "distort_pixels", "distort_normalized",
           "projectPoints", "undistortPoints", "undistortPointsIter", "initUndistortRectifyMap"}


def _banned_calls(path: Path, allowed_functions=()):
    """(line, name) of calls of vision's / OpenCV's projection in a module (attribute calls
    such as ``camera.project(...)`` or ``cv2.undistortPoints(...)``), outside
    ``allowed_functions``."""
    tree = ast.parse(path.read_text())
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name in allowed_functions:
            skip.update(id(n) for n in ast.walk(node))
    return [(n.lineno, n.func.attr) for n in ast.walk(tree)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
            and n.func.attr in _BANNED and id(n) not in skip]


@pytest.mark.parametrize("module", ["render.py", "board_render.py", "optics.py", "lens.py",
                                    "world.py", "calibration_set.py"])
def test_the_renderers_do_not_project_with_vision(module):
    """The world's geometry goes through lens.py only; lens.py's fit check (which fits
    OpenCV's model with OpenCV's projectPoints on purpose) is the one exception."""
    found = _banned_calls(ROOT / "synthetic_images" / module,
                          allowed_functions=("model_fit_residual_px",))
    assert found == []


def test_only_the_lab_world_has_the_field_and_truth_records_it(tmp_path):
    """The lab world's true lens has the trefoil (size 2.5e-5), the clean world's does not;
    truth.json's ``lens_beyond_model`` carries it with the fit residuals, and
    load_true_camera puts it back on truth/camera.json (which stays the plain format)."""
    from calib.utils.fileio import atomic_write_json
    from synthetic_images.dataset import lens_beyond_model, load_true_camera
    from synthetic_images.world import default_world

    lab, clean = default_world(0).camera, default_world(0, kind="clean").camera
    assert np.hypot(*lens_field(lab).trefoil) == pytest.approx(2.5e-5)
    assert lens_field(clean) is None and lens_beyond_model(clean) is None
    cam = R.scaled_camera(lab, 0.25)
    rec = lens_beyond_model(cam)
    assert 0.025 < 4 * rec["fit_residual_px"]["rational+thin-prism"]["corner_px"] < 0.035
    (tmp_path / "truth").mkdir()
    cam.save(tmp_path / "truth" / "camera.json")
    atomic_write_json(tmp_path / "truth" / "truth.json", {"lens_beyond_model": rec})
    back = load_true_camera(tmp_path)
    assert lens_field(back) == lens_field(cam) and back == cam
