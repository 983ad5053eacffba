"""The synthetic world of the paper's experiment: arm, camera, marker-1, marker-2, tracker.

Geometry only (poses of everything, field-of-view and facing checks); rendering lives in
``render.py`` and occlusion by the arm's links in ``visibility.py``. All poses follow
``T_a_b`` = pose of frame b in frame a, in mm.

Layout of :func:`default_world` (base frame F0: x along the arm at home, z up):
the camera stands in front of the arm at about (760, 0, 240) mm looking back at the
working region around (300, 0, 0), so marker-1 is 350-650 mm away (the paper quotes its
camera accuracy at 400 mm); marker-2 stands on a post beside the base facing the camera;
the laser tracker stands off to the side.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.robot.nominal import Robot, paper8_robot
from calib.utils import se3
from synthetic_images.imperfections import (
    PAYLOAD_CURVATURE_REL,
    SetupTolerances,
    datasheet_camera,
    declared_markers,
    lab_camera,
    lab_lens_field,
    lab_physics,
    marker_bows_mm,
    printed_markers,
    tracker_measured,
)
from synthetic_images.lens import project_points, with_lens_field
from synthetic_images.truth import TrueRobot, random_truth
from vision.camera import Camera, paper_camera
from vision.markers import MarkerDef, MarkerSet, default_markers

MARKER_FAMILIES = ("aruco", "apriltag", "charuco")
#: the worlds :func:`default_world` builds: ``lab`` (what a laboratory gets wrong is kept
#: from the user, imperfections.py) and ``clean`` (the user is told the truth; the arm has
#: the model's physics only)
WORLD_KINDS = ("lab", "clean")


def marker_set(family: str = "aruco", size_mm: float = 50.0) -> MarkerSet:
    """Marker-1 and marker-2 of one family, ``size_mm`` each (printable, see render.py).

    aruco: DICT_4X4_50 ids 1 and 2 (vision/markers.py default). apriltag:
    DICT_APRILTAG_36h11 ids 1 and 2 (OpenCV's 8x8-cell tag; the white quiet zone makes it
    the printed 10x10 AprilTag). charuco: two 4 x 4-square boards of ``size_mm`` (squares
    of size/4, ArUco markers of 3/4 of a square, DICT_4X4_50); the entry ``id`` names the
    board (1, 2), ``marker_ids`` lists the ArUco ids printed on it (10-17 and 20-27).
    """
    if family == "aruco":
        return default_markers(size_mm)
    if family == "apriltag":
        return MarkerSet("apriltag", "DICT_APRILTAG_36h11",
                         (MarkerDef("marker-1", 1, size_mm), MarkerDef("marker-2", 2, size_mm)))
    if family == "charuco":
        sq = size_mm / 4.0
        defs = tuple(
            MarkerDef(role, bid, size_mm, {"squares_x": 4, "squares_y": 4, "square_mm": sq,
                                           "marker_mm": 0.75 * sq,
                                           "marker_ids": list(range(10 * bid, 10 * bid + 8))})
            for role, bid in (("marker-1", 1), ("marker-2", 2))
        )
        return MarkerSet("charuco", "DICT_4X4_50", defs)
    from calib.utils.errors import InputError

    raise InputError(f"unknown marker family '{family}' (expected one of {MARKER_FAMILIES})")


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Pose ``T_0_c`` of a camera at ``eye`` looking at ``target`` (OpenCV axes: z forward,
    x right, y down; image 'up' as close to ``up`` as possible)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return se3.make_T(np.column_stack([x, y, z]), eye)


def facing(T_0_target, eye, target_normal_axis=2) -> np.ndarray:
    """Rotate a frame in place so that its axis ``target_normal_axis`` points at ``eye``."""
    T = np.array(T_0_target, dtype=float)
    p = T[:3, 3]
    z = np.asarray(eye, float) - p
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T[:3, :3] = np.column_stack([x, y, z])
    return T


@dataclass
class World:
    """Everything the synthetic experiment knows (see docs/DATASET.md).

    ``camera`` and ``markers`` are the true camera and the markers as printed (what the
    renderer and the tracker see); ``camera_told`` and ``markers_told`` what the user is
    told (camera.json, markers.json): the same objects in a ``clean`` world, the datasheet
    and the nominal print in a ``lab`` world. ``marker_bow_mm`` {marker id: height (mm)
    of the plate's centre over its corners}; ``T_m2_0_sigma`` (mm, rad) per axis: how well
    the user knows ``T_m2_0_known`` (setup.json).
    """

    truth: TrueRobot
    camera: Camera
    markers: MarkerSet
    T_c_0: np.ndarray
    T_K_m1: np.ndarray
    T_K_m1_nominal: np.ndarray
    T_0_m2: np.ndarray
    T_m2_0_known: np.ndarray
    T_L_0: np.ndarray
    settings: dict = field(default_factory=dict)
    kind: str = "clean"
    camera_datasheet: Camera | None = None
    markers_nominal: MarkerSet | None = None
    marker_bow_mm: dict = field(default_factory=dict)
    T_m2_0_sigma: tuple = (0.0, 0.0)

    @property
    def camera_told(self) -> Camera:
        """The camera.json the user has (the datasheet in a lab world)."""
        return self.camera_datasheet or self.camera

    @property
    def markers_told(self) -> MarkerSet:
        """The markers.json the user has (the nominal sizes in a lab world)."""
        return self.markers_nominal or self.markers

    @property
    def robot(self) -> Robot:
        """Nominal robot description (what the user has)."""
        return self.truth.robot

    @property
    def T_0_c(self) -> np.ndarray:
        return se3.inv(self.T_c_0)

    def T_0_8(self, table) -> np.ndarray:
        """True flange poses (n, 4, 4) of the configurations of ``table``."""
        return self.truth.flange_poses(table)

    def T_c_m1(self, table) -> np.ndarray:
        """True marker-1 poses in the camera frame (n, 4, 4)."""
        return self.T_c_0 @ self.T_0_8(table) @ self.T_K_m1

    def T_c_m2(self) -> np.ndarray:
        """True marker-2 pose in the camera frame (4, 4)."""
        return self.T_c_0 @ self.T_0_m2

    def marker_poses(self, table) -> dict[int, np.ndarray]:
        """True camera-frame poses {marker id: (n, 4, 4)} of marker-1 and marker-2."""
        m1, m2 = self.markers.by_role("marker-1"), self.markers.by_role("marker-2")
        n = table.n
        return {m1.id: self.T_c_m1(table),
                m2.id: np.broadcast_to(self.T_c_m2(), (n, 4, 4)).copy()}

    def view_geometry(self, T_c_m: np.ndarray, size_mm: float, margin_px: float = 40.0):
        """Field-of-view and facing test of markers at poses ``T_c_m`` (n, 4, 4).

        Returns a dict of arrays (n,): ``in_view`` (all four corners inside the image with
        ``margin_px``, in front of the camera), ``depth_mm`` (marker centre along the
        optical axis), ``tilt_deg`` (angle between the marker normal and the line of sight),
        ``facing`` (the printed face is towards the camera, tilt below 70 deg), and
        ``side_px`` (mean projected side length).
        """
        T_c_m = np.asarray(T_c_m, dtype=float).reshape(-1, 4, 4)
        h = size_mm / 2.0
        corners = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=float)
        P = np.einsum("nij,cj->nci", T_c_m[:, :3, :3], corners) + T_c_m[:, None, :3, 3]
        depth = T_c_m[:, 2, 3]
        in_front = np.all(P[..., 2] > 50.0, axis=1)
        uv = project_points(self.camera, np.where(in_front[:, None, None], P, 1.0 + 0 * P)
                            ).reshape(P.shape[:-1] + (2,))
        inside = np.all(
            (uv[..., 0] >= margin_px)
            & (uv[..., 0] <= self.camera.width - 1 - margin_px)
            & (uv[..., 1] >= margin_px)
            & (uv[..., 1] <= self.camera.height - 1 - margin_px),
            axis=1,
        )
        normal = T_c_m[:, :3, 2]
        to_cam = -T_c_m[:, :3, 3]
        cos_t = np.einsum("ni,ni->n", normal, to_cam) / np.linalg.norm(to_cam, axis=1)
        tilt = np.degrees(np.arccos(np.clip(cos_t, -1, 1)))
        side = np.mean(np.linalg.norm(np.diff(np.concatenate([uv, uv[:, :1]], 1), axis=1),
                                      axis=2), axis=1)
        return {
            "in_view": in_front & inside,
            "depth_mm": depth,
            "tilt_deg": tilt,
            "facing": tilt < 70.0,
            "side_px": side,
        }

    def marker1_visible(self, table, max_tilt_deg: float = 60.0,
                        depth_range_mm=(250.0, 800.0)) -> np.ndarray:
        """Boolean (n,): marker-1 in view, facing the camera within ``max_tilt_deg`` and at
        a usable depth (link occlusion is checked separately, see visibility.py)."""
        m1 = self.markers.by_role("marker-1")
        g = self.view_geometry(self.T_c_m1(table), m1.size_mm)
        return (g["in_view"] & (g["tilt_deg"] < max_tilt_deg)
                & (g["depth_mm"] > depth_range_mm[0]) & (g["depth_mm"] < depth_range_mm[1]))

    def setup_json(self) -> dict:
        """setup.json as the user has it: the known ``T_m2_0`` (with its 1-sigma when it was
        measured with the tracker) and the design value of ``T_K_m1``."""
        d = {"T_m2_0": self.T_m2_0_known, "T_K_m1_nominal": self.T_K_m1_nominal}
        if any(self.T_m2_0_sigma):
            d["T_m2_0_sigma_mm"], d["T_m2_0_sigma_rad"] = self.T_m2_0_sigma
        d["note"] = ("T_m2_0: pose of the robot base in the marker-2 frame, measured at "
                     "installation" + (" with the laser tracker (1-sigma per axis of its body "
                                       "twist: MPE at the tracker's distance / 2)"
                                       if any(self.T_m2_0_sigma) else "")
                     + "; T_K_m1_nominal: design pose of marker-1 on the last link (its true "
                     "value is found with the tracker). Units mm, rad.")
        return d

    def to_dict(self) -> dict:
        """Ground truth of the set-up (for truth/truth.json)."""
        return {
            "T_c_0": self.T_c_0,
            "T_K_m1": self.T_K_m1,
            "T_K_m1_nominal": self.T_K_m1_nominal,
            "T_0_m2": self.T_0_m2,
            "T_m2_0_known": self.T_m2_0_known,
            "T_L_0": self.T_L_0,
            "settings": self.settings,
            "kind": self.kind,
            "T_m2_0_sigma_mm_rad": list(self.T_m2_0_sigma),
            "markers_printed": self.markers.to_dict(),
            "marker_bow_mm": {str(k): v for k, v in self.marker_bow_mm.items()},
            "camera_datasheet": None if self.camera_datasheet is None
            else self.camera_datasheet.to_dict(),
        }


def default_world(
    seed: int = 0,
    robot: Robot | None = None,
    truth: TrueRobot | None = None,
    camera: Camera | None = None,
    markers: MarkerSet | None = None,
    m2_known_error: tuple[float, float] | None = None,
    marker_family: str = "aruco",
    elastic_per_kg_rel: float = 0.5,
    hidden=(),
    kind: str = "lab",
    tolerances: SetupTolerances | None = None,
) -> World:
    """The paper's experiment: Table 4 arm with Table-3-sized random errors (seeded), the
    Table 5 camera, 50 mm ArUco markers, a tracker.

    ``kind`` "lab" (default) keeps from the user what a laboratory does not know
    (synthetic_images/imperfections.py, within ``tolerances``): the camera.json it gets is
    the datasheet and the true camera differs; ``T_m2_0`` is known to the tracker's MPE; the
    markers are printed with a scale error and a bow; the elasticity stiffens
    non-linearly with the payload; the arm has gravity compliance, backlash and friction.
    "clean" tells the user the truth (the world before these, for checks of the chain).
    The two share the seed's arm, its errors and the set-up geometry.

    ``m2_known_error`` (mm, rad) perturbs the ``T_m2_0`` the user is told by a draw of
    that size instead (clean default: exact). ``marker_family`` picks the markers when
    ``markers`` is not given (:func:`marker_set`). When the truth is drawn here, its elastic
    coefficients grow with the payload by ``elastic_per_kg_rel`` of their zero-load value
    per kg (a payload adds gravity torque, so the joints bend more; 0.5 = +50 % per kg),
    and ``hidden`` effects are planted (after the lab world's own).
    """
    from calib.utils.errors import InputError

    if kind not in WORLD_KINDS:
        raise InputError(f"unknown world '{kind}' (expected one of {WORLD_KINDS})")
    lab = kind == "lab"
    tol = tolerances or SetupTolerances()
    rng = np.random.default_rng(seed)
    rng_lab = np.random.default_rng([seed, 13])  # the lab's draws leave the arm's alone
    robot = robot or paper8_robot()
    if truth is None:
        planted = (lab_physics(robot.k) if lab else []) + list(hidden)
        truth = random_truth(robot, rng, hidden=planted)
        if elastic_per_kg_rel:
            truth.elastic_per_kg = elastic_per_kg_rel * truth.elastic_rad
            if lab:
                truth.elastic_per_kg2 = PAYLOAD_CURVATURE_REL * truth.elastic_rad
    elif hidden:
        truth.hidden = list(truth.hidden) + list(hidden)
    sheet = None
    if lab:
        sheet = _datasheet_of(camera) if camera is not None else datasheet_camera()
        if camera is None:  # the drawn lens also has its beyond-model field (own stream)
            camera = with_lens_field(lab_camera(rng_lab, tol, sheet),
                                     lab_lens_field([seed, 13, 3], tol))
    camera = camera or paper_camera()
    nominal = markers or marker_set(marker_family)
    markers, bows = nominal, {}
    if lab:
        markers = printed_markers(nominal, {m.id: rng_lab.normal() * tol.print_scale_tol / 2.0
                                            for m in nominal.markers})
        bows = marker_bows_mm(nominal, tol, rng_lab)
    eye = np.array([760.0, 0.0, 240.0])
    T_0_c = look_at(eye, [300.0, 0.0, 0.0])
    T_c_0 = se3.inv(T_0_c)
    # marker-1 on the side of the last link: 30 mm along x8, 25 mm along y8, its face
    # looking along +y8 (the mounting that sees the camera most often, ~20 % of the space)
    R_8_m1 = se3.rot_x(-np.pi / 2)
    T_K_m1_nominal = se3.make_T(R_8_m1, [30.0, 25.0, 0.0])
    dT = se3.make_T(se3.exp_so3(rng.normal(scale=np.radians(1.0) / np.sqrt(3), size=3)),
                    rng.normal(scale=1.0 / np.sqrt(3), size=3))
    T_K_m1 = T_K_m1_nominal @ dT
    # marker-2 on a post beside the base, turned towards the camera
    T_0_m2 = facing(se3.make_T(p=[230.0, -150.0, -60.0]), eye)
    # tracker 1.5 m away to the side, turned arbitrarily
    T_L_0 = se3.make_T(se3.exp_so3([0.05, -0.03, 2.1]), [900.0, -1200.0, -300.0])
    err_mm, err_rad = m2_known_error if m2_known_error is not None else (0.0, 0.0)
    dK = se3.make_T(se3.exp_so3(rng.normal(scale=err_rad / np.sqrt(3), size=3)),
                    rng.normal(scale=err_mm / np.sqrt(3), size=3))
    T_m2_0_known = se3.inv(T_0_m2 @ dK)
    m2_sigma = (0.0, 0.0)
    if lab and m2_known_error is None:  # measured with the tracker at the installation
        m2_sigma = tol.sigma_T_m2_0(float(np.linalg.norm((T_L_0 @ T_0_m2)[:3, 3])))
        T_m2_0_known = tracker_measured(se3.inv(T_0_m2), *m2_sigma, rng_lab)
    return World(
        truth=truth,
        camera=camera,
        markers=markers,
        T_c_0=T_c_0,
        T_K_m1=T_K_m1,
        T_K_m1_nominal=T_K_m1_nominal,
        T_0_m2=T_0_m2,
        T_m2_0_known=T_m2_0_known,
        T_L_0=T_L_0,
        settings={"seed": seed, "camera_eye_mm": eye.tolist(),
                  "camera_target_mm": [300.0, 0.0, 0.0], "elastic_per_kg_rel": elastic_per_kg_rel,
                  "kind": kind},
        kind=kind,
        camera_datasheet=sheet,
        markers_nominal=declared_markers(nominal, tol) if lab else None,
        marker_bow_mm=bows,
        T_m2_0_sigma=tuple(float(x) for x in m2_sigma),
    )


def _datasheet_of(camera: Camera) -> Camera:
    """What the datasheet of a given true camera says: its nominal lens on its sensor
    (principal point centred, no distortion)."""
    if camera.pixel_size_um and camera.focal_length_mm:
        return Camera.from_sensor(camera.width, camera.height, camera.pixel_size_um,
                                  camera.focal_length_mm)
    f = 0.5 * (camera.fx + camera.fy)
    return Camera(camera.width, camera.height, f, f, (camera.width - 1) / 2.0,
                  (camera.height - 1) / 2.0)
