"""Corner accuracy against rendered ground truth (synthetic_images/render.py) and the
acceptance figures of issue 3: 50-frame pose bias and spread at full resolution (ROI
renders), compared with plain cv2.aruco SUBPIX on the same images; one full frame through
the coarse-to-fine detector."""

import numpy as np
import pytest

from calib.utils import se3
from synthetic_images.render import (
    RenderSettings,
    marker_corners_px,
    render_frame,
    render_roi,
)
from vision.average import FrameCorners, average_marker
from vision.camera import paper_camera
from vision.corners import refine_corners
from vision.detect import DetectorSettings, MarkerDetector
from vision.markers import MarkerDef, MarkerSet, default_markers
from vision.pose import solve_square

CAM = paper_camera()
MK = default_markers()


def _pose(tilt_deg, dist, x=25.0, y=-20.0, spin=0.35):
    return se3.make_T(se3.rot_z(spin) @ se3.rot_x(np.pi + np.radians(tilt_deg)), [x, y, dist])


def _frame(T, rng, settings, cam=CAM, marker_id=1):
    """A full-size frame holding only the rendered ROI (the rest stays zero: never read)."""
    roi, (u0, v0) = render_roi(cam, MK, {marker_id: T}, rng, settings)
    img = np.zeros((cam.height, cam.width), roi.dtype)
    img[v0:v0 + roi.shape[0], u0:u0 + roi.shape[1]] = roi
    return img


def _radial(err, gt):
    c = gt.mean(axis=0)
    d = (gt - c) / np.linalg.norm(gt - c, axis=1)[:, None]
    return (err * d).sum(axis=1)  # > 0 outward


@pytest.mark.parametrize("blur", [0.7, 2.0])
@pytest.mark.parametrize("dist, tilt", [(300.0, 0.0), (300.0, 50.0), (600.0, 0.0), (600.0, 50.0)])
def test_edge_corners_unbiased(dist, tilt, blur):
    """Noise-free 16-bit renders: what is left is the method's bias (< 0.02 px asked)."""
    st = RenderSettings(blur_sigma_px=blur, noise=False, bit_depth=16)
    T = _pose(tilt, dist, spin=0.0 if tilt == 0 else 0.35)  # tilt 0: axis-aligned edges
    gt = marker_corners_px(CAM, T, 50.0)
    img = _frame(T, None, st)
    coarse = gt + np.random.default_rng(1).normal(scale=3.0, size=gt.shape)
    r = refine_corners(img, CAM, coarse)
    assert np.abs(r.corners_px - gt).max() < 0.005
    assert abs(np.mean(r.sigma_px) - np.hypot(blur, 0.3)) < 0.35  # blur seen (pixel included)


def test_fifty_frame_pose_acceptance_and_subpix_comparison():
    """Issue 3 'done': 50 noisy 8-bit frames at 400 mm, 30 deg tilt, full resolution."""
    st = RenderSettings()
    T = _pose(30.0, 400.0)
    gt = marker_corners_px(CAM, T, 50.0)
    rng = np.random.default_rng(7)
    det = MarkerDetector(CAM, MK, DetectorSettings(refine="subpix"))
    ours, subpix, errs = [], [], []
    for i in range(50):
        img = _frame(T, rng, st)
        coarse = gt + rng.normal(scale=2.0, size=gt.shape)
        r = refine_corners(img, CAM, coarse)
        errs.append(r.corners_px - gt)
        ours.append(FrameCorners(f"{i:03d}", r.corners_ideal, r.cov_ideal))
        if i < 20:  # plain cv2.aruco SUBPIX on the same images (a crop around the marker)
            subpix.append(det._opencv_refine(img, coarse, 1, "subpix"))
    errs = np.array(errs)
    assert np.abs(errs.mean(axis=0)).max() < 0.02
    av = average_marker(CAM, 50.0, ours)
    assert av.T_c_m is not None and len(av.frames_used) == 50
    dt = av.T_c_m[:3, 3] - T[:3, 3]
    assert abs(dt[2]) < 0.005, f"depth bias {dt[2] * 1e3:.2f} um"
    assert np.abs(dt[:2]).max() < 0.002, f"lateral bias {dt[:2] * 1e3} um"
    # spread: per-frame scatter against the corner-noise prediction (chi-square per dof)
    preds = [solve_square(CAM, f.corners_ideal, 50.0, f.cov_ideal).best for f in ours]
    chi = []
    for p in preds:
        d = np.concatenate([p.T_c_m[:3, 3] - av.T_c_m[:3, 3],
                            se3.log_so3(p.T_c_m[:3, :3] @ av.T_c_m[:3, :3].T)])
        chi.append(d @ np.linalg.solve(p.cov, d))
    ratio = np.sqrt(np.mean(chi) / 6.0)
    assert 1 / 1.2 < ratio < 1.2, ratio
    assert np.all(np.abs(av.std / av.predicted_std - 1) < 0.5)
    # SUBPIX: corners pulled inwards, the marker looks smaller, so farther away
    sub = np.array(subpix)
    assert np.mean([_radial(s - gt, gt).mean() for s in sub]) < -0.1
    sq = solve_square(CAM, CAM.undistort_pixels(sub.mean(axis=0)), 50.0)
    assert sq.T_c_m[2, 3] - T[2, 3] > 0.05  # > 50 um of depth (measured: ~ +0.2 mm)


def test_full_frame_coarse_to_fine_and_wrong_id():
    """One full 5120 x 5120 frame: markers 1 and 2 and a stranger (id 7)."""
    world_markers = MarkerSet("aruco", "DICT_4X4_50", MK.markers + (MarkerDef("other", 7, 50.0),))
    T1, T2, T7 = _pose(35.0, 420.0), _pose(-20.0, 560.0, -150.0, 90.0, 0.1), _pose(10, 500, 160, 150)
    img = render_frame(CAM, world_markers, {1: T1, 2: T2, 7: T7}, np.random.default_rng(0))
    det = MarkerDetector(CAM, MK)
    assert det.downscale == 8
    fd = det.detect(img)
    assert fd.unknown_ids == (7,)
    assert set(fd.observations) == {1, 2}
    for mid, T in ((1, T1), (2, T2)):
        gt = marker_corners_px(CAM, T, 50.0)
        ob = fd.observations[mid]
        assert np.abs(ob.corners_px - gt).max() < 0.05
        assert np.abs(ob.coarse_px - gt).max() > 0.3  # the coarse pass alone is not enough
        assert np.all(np.sqrt(np.diag(ob.cov_ideal)) < 0.05)
