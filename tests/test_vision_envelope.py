"""Vision at the edges of its envelope (issue 13 item 6), on frames of the independent
renderer (synthetic_images/board_render.py: its own lens inversion and coverage, no
vision projection): a tilt scan 0-70 deg at 300-720 mm, a border scan (the quiet zone cut
by the image border), a 59 px marker, the gate and its fallback, poses_cam.csv columns.

Rule checked everywhere: an ``ok`` pose is within 3 of its own sigma of the truth, and a
frame where OpenCV finds the marker gets a pose or an explicit reason."""

import numpy as np
import pytest

from calib.utils import se3
from handeye.poses_cam import read_poses_cam
from synthetic_images.board_render import (
    BoardRenderSettings,
    marker_corners_true,
    marker_view_pose,
    render_marker_frame,
)
from vision.camera import paper_camera
from vision.detect import DetectorSettings, MarkerDetector
from vision.folder import process_config
from vision.gate import ROUTE_APRILTAG, ROUTE_EDGE
from vision.markers import MarkerDef, MarkerSet
from vision.pose import solve_square

CAM = paper_camera()
DICT = "DICT_4X4_50"
ST = BoardRenderSettings()

# (view angle deg, distance mm, u, v, tilt axis deg, roll deg): ordinary views, then the
# envelope (62-64 deg at 716 mm with acute image corners, up to 70 deg)
TILT_SCAN = [
    (0.0, 300.0, 2560, 2560, 0.0, 20.0),
    (30.0, 400.0, 3000, 2200, 20.0, 15.0),
    (50.0, 600.0, 2200, 3000, 45.0, 10.0),
    (50.0, 716.0, 3400, 3300, 0.0, 25.0),
    (62.0, 716.0, 2600, 2500, 45.0, 0.0),
    (64.0, 716.0, 1300, 3900, 45.0, 0.0),
    (66.0, 720.0, 4000, 1200, 20.0, 10.0),
    (70.0, 720.0, 2560, 2560, 0.0, 10.0),
]


def _markers(size_mm=50.0):
    return MarkerSet("aruco", DICT, (MarkerDef("marker-1", 1, size_mm),))


def _render(T, seed, size_mm=50.0, blur=1.0):
    img, _ = render_marker_frame(CAM, DICT, 1, size_mm, T, np.random.default_rng(seed), ST,
                                 blur, supersampling=1)
    return img


def _opencv_finds(img, T, size_mm=50.0) -> bool:
    """Plain cv2.aruco (default parameters) on a crop about the marker."""
    import cv2

    uv = marker_corners_true(CAM, T, size_mm)
    x0, y0 = np.maximum(np.floor(uv.min(axis=0)).astype(int) - 200, 0)
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 200
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
                                  cv2.aruco.DetectorParameters())
    _, ids, _ = det.detectMarkers(np.ascontiguousarray(img[y0:y1, x0:x1]))
    return ids is not None and 1 in np.asarray(ids).ravel()


def _sigma_error(ob, T, size_mm=50.0):
    """Pose error [dt (mm), dw (rad)] of a marker observation and its own 1-sigma."""
    sq = solve_square(CAM, ob.corners_ideal, size_mm, ob.cov_ideal)
    Tm = sq.T_c_m
    d = np.concatenate([Tm[:3, 3] - T[:3, 3], se3.log_so3(Tm[:3, :3] @ T[:3, :3].T)])
    return d, sq.best.std


def _check_frame(img, T, det, size_mm=50.0):
    """The rule for one frame; returns the observation (None: dropped with a reason)."""
    fd = det.detect(img)
    if _opencv_finds(img, T, size_mm):
        assert 1 in fd.observations or 1 in fd.failed, "OpenCV finds it, we say nothing"
    ob = fd.observations.get(1)
    if ob is not None:
        d, std = _sigma_error(ob, T, size_mm)
        assert np.all(np.abs(d) <= 3.0 * std), (ob.route, d / std)
    else:
        assert fd.failed.get(1), "dropped without a reason"
    return ob


@pytest.mark.parametrize("case", TILT_SCAN, ids=lambda c: f"{c[0]:.0f}deg-{c[1]:.0f}mm")
def test_tilt_scan(case):
    view, dist, u, v, axis, roll = case
    T = marker_view_pose(CAM, view, dist, u, v, axis, roll)
    ob = _check_frame(_render(T, int(view + dist)), T, MarkerDetector(CAM, _markers()))
    # every view of the scan is within the edge method's envelope now (before: 0.7-11.6 mm
    # off in depth at 62-64 deg, nothing at 65-70 deg)
    assert ob is not None and ob.route == ROUTE_EDGE, ob and ob.fallback_reason
    if view <= 50:
        # as good as before: the one-frame depth sigma that main's vision/corners.py gave
        # on these very frames (0.50, 1.60, 8.14, 11.22 um; measured before this change),
        # margin 10 %; and the error within it (checked above)
        _, std = _sigma_error(ob, T)
        before_um = {300.0: 0.50, 400.0: 1.60, 600.0: 8.14, 716.0: 11.22}[dist]
        assert std[2] * 1e3 < 1.1 * before_um, std[2]


def test_envelope_corners_unbiased():
    """Noise-free 16-bit frame at 716 mm, 64 deg, acute image corners (before: corners up
    to 5.9 px off): the edge corners within 0.02 px (the issue-3 figure for ordinary views;
    measured 0.01)."""
    T = marker_view_pose(CAM, 64.0, 716.0, 1300, 3900, 45.0, 0.0)
    st = BoardRenderSettings(noise=False, bit_depth=16)
    img, _ = render_marker_frame(CAM, DICT, 1, 50.0, T, None, st, 1.0, supersampling=2)
    fd = MarkerDetector(CAM, _markers()).detect(img)
    ob = fd.observations[1]
    assert ob.route == ROUTE_EDGE
    assert np.abs(ob.corners_px - marker_corners_true(CAM, T, 50.0)).max() < 0.02
    assert ob.gate.chi2_dof < 3.0 and ob.gate.blur_ratio < 1.2


def _border_pose(gap_px, view, dist):
    """Marker whose left-most corner is ``gap_px`` from the image's left border (the white
    quiet zone, one cell, is cut there)."""
    u = 600.0
    for _ in range(5):
        T = marker_view_pose(CAM, view, dist, u, 2560, 0.0, 0.0)
        u += gap_px - marker_corners_true(CAM, T, 50.0)[:, 0].min()
    return T


@pytest.mark.parametrize("gap_px, view, dist", [(24, 0.0, 400.0), (12, 0.0, 400.0),
                                                (6, 0.0, 700.0), (12, 40.0, 700.0),
                                                (3, 0.0, 400.0)])
def test_border_scan(gap_px, view, dist):
    T = _border_pose(gap_px, view, dist)
    ob = _check_frame(_render(T, gap_px), T, MarkerDetector(CAM, _markers()))
    if gap_px >= 6:  # before: no pose at 12 px
        assert ob is not None and ob.route == ROUTE_EDGE


def test_small_marker_falls_back():
    """A 10 mm marker at 1082 mm is 59 px wide; seen at 60 deg its border is 5 px across an
    edge, too narrow for an edge window with 1 px blur: the APRILTAG fallback, named."""
    T = marker_view_pose(CAM, 60.0, 1082.0, 3000, 2000, 30.0, 10.0)
    ob = _check_frame(_render(T, 5, 10.0), T, MarkerDetector(CAM, _markers(10.0)), 10.0)
    assert ob is not None and ob.route == ROUTE_APRILTAG
    assert "too narrow" in ob.fallback_reason or "clean pixel lines" in ob.fallback_reason


@pytest.fixture(scope="module")
def ordinary_frame():
    T = marker_view_pose(CAM, 30.0, 400.0, 3000, 2200, 20.0, 15.0)
    return T, _render(T, 11)


def test_gate_blur_against_the_lens(ordinary_frame):
    """Told the lens blurs 2.2 px, a frame whose edges show 1.1 px fails the gate (blur
    ratio 2): the fallback when allowed, else dropped with the reason."""
    T, img = ordinary_frame
    det = MarkerDetector(CAM, _markers(), DetectorSettings(expected_blur_px=2.2))
    ob = det.detect(img).observations[1]
    assert ob.route == ROUTE_APRILTAG and "blur" in ob.fallback_reason
    assert ob.gate is not None and ob.gate.blur_ratio > 1.8 and not ob.gate.ok
    d, std = _sigma_error(ob, T)
    assert np.all(np.abs(d) <= 3.0 * std)
    det = MarkerDetector(CAM, _markers(), DetectorSettings(expected_blur_px=2.2, fallback="none"))
    fd = det.detect(img)
    assert 1 not in fd.observations and "blur" in fd.failed[1] and "dropped" in fd.failed[1]


def test_gate_catches_a_smeared_edge(ordinary_frame):
    """One edge smeared (a strip blurred 3 px more, e.g. a smudge on the print): its fitted
    blur departs from the other edges' and the gate sends the marker to the fallback."""
    import cv2

    T, img = ordinary_frame
    uv = marker_corners_true(CAM, T, 50.0)
    a, b = uv[1], uv[2]  # edge 1 (TR -> BR)
    x0, y0 = np.floor(np.minimum(a, b)).astype(int) - 40
    x1, y1 = np.ceil(np.maximum(a, b)).astype(int) + 40
    smeared = img.copy()
    smeared[y0:y1, x0:x1] = cv2.GaussianBlur(img[y0:y1, x0:x1], (0, 0), 3.0)
    fd = MarkerDetector(CAM, _markers()).detect(smeared)
    ob = fd.observations[1]
    assert ob.route == ROUTE_APRILTAG and not ob.gate.ok, ob.gate


def test_poses_cam_route_columns(tmp_path):
    """Two configurations through process_config: an envelope view (edge route) and the
    59 px marker (fallback); poses_cam.csv keeps the route and gate values, the handeye
    reader returns the route and still reads a file without those columns."""
    import cv2

    from vision.folder import VisionResult

    results = []
    for name, T, size in (("c1", marker_view_pose(CAM, 64.0, 716.0, 1300, 3900, 45.0, 0.0), 50.0),
                          ("c2", marker_view_pose(CAM, 60.0, 1082.0, 3000, 2000, 30.0, 10.0),
                           10.0)):
        d = tmp_path / name
        d.mkdir()
        for f in range(2):
            cv2.imwrite(str(d / f"{f}.png"), _render(T, 100 + f, size),
                        [cv2.IMWRITE_PNG_COMPRESSION, 1])
        results.append(process_config(name, d, CAM, _markers(size)))
    rows = [r.markers[0] for r in results]
    assert rows[0].corners == ROUTE_EDGE and rows[0].flags[0] == "ok"
    chi2, level, blur, coverage = rows[0].gate
    assert chi2 < 3.0 and level < 2.0 and blur < 1.5 and coverage > 0.5
    assert rows[1].corners == ROUTE_APRILTAG and "corners-fallback" in rows[1].flags
    out = tmp_path / "poses_cam.csv"
    VisionResult(results).write(out)
    back = read_poses_cam(out)
    assert [r.corners for r in back.rows] == [ROUTE_EDGE, ROUTE_APRILTAG]
    lines = out.read_text().splitlines()
    n_old = lines[0].split(",").index("flags") + 1  # the columns before this issue
    old = tmp_path / "old.csv"
    old.write_text("\n".join(",".join(ln.split(",")[:n_old]) for ln in lines) + "\n")
    assert [r.corners for r in read_poses_cam(old).rows] == ["", ""]


def _with_line(T, img, offset_px):
    """``img`` with a dark 2 px line along edge 1 of the marker, ``offset_px`` outside it."""
    import cv2

    uv = marker_corners_true(CAM, T, 50.0)
    a, b = uv[1], uv[2]
    t = (b - a) / np.linalg.norm(b - a)
    n = np.array([-t[1], t[0]])
    n = n if n @ (a - uv.mean(axis=0)) > 0 else -n
    lined = img.copy()
    p0, p1 = a + n * offset_px - 20 * t, b + n * offset_px + 20 * t
    cv2.line(lined, tuple(int(v) for v in p0), tuple(int(v) for v in p1), 30, 2, cv2.LINE_AA)
    return lined


@pytest.mark.parametrize("offset_px", [6, 14, 30])
def test_gate_catches_a_line_beside_an_edge(ordinary_frame, offset_px):
    """A dark line (a cable, a shadow) along one edge in the quiet zone: within the
    windows (6 px: the fitted blur doubles, the issue's symptom; 14 px: the level tails)
    the gate sends the marker to the fallback; beyond them (30 px) the edge corners stay.
    Every pose within 3 of its sigma."""
    T, img = ordinary_frame
    ob = _check_frame(_with_line(T, img, offset_px), T, MarkerDetector(CAM, _markers()))
    assert ob.route == (ROUTE_EDGE if offset_px == 30 else ROUTE_APRILTAG), ob.gate


def test_config_never_mixes_routes(tmp_path, ordinary_frame):
    """A configuration with one clean frame and one whose edge fit fails the gate: the row
    uses the edge frame only, says so (flag gate-failed, an issue naming the frame) and
    keeps the route edge."""
    import cv2

    T, img = ordinary_frame
    cv2.imwrite(str(tmp_path / "0.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    cv2.imwrite(str(tmp_path / "1.png"), _with_line(T, img, 6), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    res = process_config("c", tmp_path, CAM, _markers())
    row = res.markers[0]
    assert row.corners == ROUTE_EDGE and row.pose.frames_used == ("0.png",)
    assert row.flags[0] == "ok" and "gate-failed" in row.flags and row.frames_found == 2
    assert [i.where for i in res.issues if i.kind == "gate-failed"] == ["c/1.png"]
