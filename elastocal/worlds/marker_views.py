"""Views of one ArUco marker from the independent renderer, for the vision envelope tests
and benchmarks/bench_gate_seeds.py: the paper's camera, a tilt scan, the truth error.

Frames come from synthetic_images/board_render.py (its own lens inversion and coverage,
no vision projection).
"""

import numpy as np

from calib.utils import se3
from synthetic_images.board_render import BoardRenderSettings, render_marker_frame
from vision.camera import paper_camera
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


def markers(size_mm=50.0):
    """The one marker (id 1) of the scans, ``size_mm`` wide."""
    return MarkerSet("aruco", DICT, (MarkerDef("marker-1", 1, size_mm),))


def render(T, seed, size_mm=50.0, blur=1.0):
    """A frame of the marker at camera-frame pose ``T`` (mm), blur sigma in px."""
    img, _ = render_marker_frame(CAM, DICT, 1, size_mm, T, np.random.default_rng(seed), ST,
                                 blur, supersampling=1)
    return img


def sigma_error(ob, T, size_mm=50.0):
    """Pose error [dt (mm), dw (rad)] of a marker observation and its own 1-sigma."""
    sq = solve_square(CAM, ob.corners_ideal, size_mm, ob.cov_ideal)
    Tm = sq.T_c_m
    d = np.concatenate([Tm[:3, 3] - T[:3, 3], se3.log_so3(Tm[:3, :3] @ T[:3, :3].T)])
    return d, sq.best.std
