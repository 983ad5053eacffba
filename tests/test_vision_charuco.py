"""ChArUco boards (the optional marker family): detection, corners and pose end to end."""

import numpy as np

from calib.utils import se3
from synthetic_images.render import charuco_corners_px, render_frame
from synthetic_images.world import marker_set
from vision.average import FrameCorners, average_target
from vision.camera import paper_camera
from vision.detect import MarkerDetector

CAM = paper_camera().scaled(0.5)
MK = marker_set("charuco")


def test_charuco_board_pose():
    T1 = se3.make_T(se3.rot_z(0.2) @ se3.rot_x(np.pi + np.radians(30)), [20.0, -10.0, 400.0])
    T2 = se3.make_T(se3.rot_x(np.pi - np.radians(20)), [-90.0, 60.0, 480.0])
    rng = np.random.default_rng(2)
    det = MarkerDetector(CAM, MK)
    frames = {1: [], 2: []}
    for i in range(4):
        fd = det.detect(render_frame(CAM, MK, {1: T1, 2: T2}, rng))
        assert set(fd.observations) == {1, 2} and not fd.unknown_ids
        for bid, T in ((1, T1), (2, T2)):
            ob = fd.observations[bid]
            gt = charuco_corners_px(CAM, MK, MK.by_role(f"marker-{bid}"), T)[list(ob.point_ids)]
            assert len(ob.point_ids) >= 6 and np.abs(ob.corners_px - gt).max() < 0.1
            frames[bid].append(FrameCorners(f"{i}", ob.corners_ideal, ob.cov_ideal, ob.point_ids))
    for bid, T in ((1, T1), (2, T2)):
        X = dict(enumerate(MK.points_mm(MK.by_role(f"marker-{bid}"))))
        av = average_target(CAM, X, frames[bid])
        assert np.abs(av.T_c_m[:3, 3] - T[:3, 3]).max() < 0.3
        assert np.linalg.norm(se3.log_so3(av.T_c_m[:3, :3] @ T[:3, :3].T)) < 2e-3
