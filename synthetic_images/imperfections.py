"""What a real laboratory gets wrong and its user is not told: the imperfections of the
``lab`` world (:func:`synthetic_images.world.default_world`).

The ``clean`` world hands the measuring side exact knowledge: ``camera.json`` is the
rendering camera, ``T_m2_0`` is exact, the markers are printed at exactly their nominal
size, the elasticity is linear in the payload and the arm has the model's physics only.
The ``lab`` world keeps these from the user the way a laboratory does:

- **Camera**: the user has the datasheet (15.96 mm lens, 2.5 um pixels, principal point at
  the centre, no distortion, :func:`datasheet_camera`); the true camera
  (:func:`lab_camera`) differs by what lenses and their mounting differ by, and must be
  calibrated from board images. Its lens also has a distortion outside every model vision
  fits (:func:`lab_lens_field`, synthetic_images/lens.py), and the pictures have
  depth-varying defocus (:data:`LAB_OPTICS`) and marker-1 vibrates between and during the
  exposures at the size of the paper's repeatability (:data:`PAPER_VIBRATION`).
- **T_m2_0** (base in marker-2's frame) is measured with the laser tracker, so it is known
  to the tracker's accuracy (:func:`tracker_measured`), and setup.json says how well.
- **Markers** are printed with a print shop's scale tolerance and are not perfectly flat
  (:func:`printed_markers`, :func:`marker_bows_mm`); markers.json keeps the nominal size
  and says how well it is known (:func:`declared_markers`). The plates the tracker touches
  are machined to the nominal size: the scale error is in the pattern the camera sees.
- **Physics**: the elasticity stiffens non-linearly with the payload
  (:data:`PAYLOAD_CURVATURE_REL`), and the arm has gravity compliance, approach backlash and
  cable friction (:func:`lab_physics`, written in synthetic_images/planted.py).

One convention for every bound (a tracker's MPE, a print shop's tolerance, a lens
tolerance): it is a 2-sigma (95 %) bound, and the error is Gaussian with 1-sigma = bound / 2
per coordinate -- the convention of synthetic_images/tracker.py (tracker noise) and of
handeye/trust.py (which expects an RMS per coordinate of MPE / 2).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calib.utils import se3
from vision.camera import Camera
from vision.markers import MarkerDef, MarkerSet

__all__ = [
    "PAYLOAD_CURVATURE_REL",
    "SetupTolerances",
    "datasheet_camera",
    "declared_markers",
    "LAB_OPTICS",
    "PAPER_VIBRATION",
    "lab_camera",
    "lab_lens_field",
    "lab_physics",
    "marker_bows_mm",
    "printed_markers",
    "tracker_measured",
]

#: the payload curvature of the lab world's elasticity, relative to the zero-load
#: coefficients per kg^2: with the +50 %/kg slope the coefficients are 1, 1.2 and 1.3 times
#: their zero-load value at 0, 0.5 and 1 kg (a joint that stiffens as it is loaded), so a
#: straight line through 0 and 1 kg misses 0.5 kg by 0.075 of them
PAYLOAD_CURVATURE_REL = -0.2

#: render settings of the lab world's marker pictures (synthetic_images/render.py,
#: optics.py; the clean world keeps the renderer's defaults): defocus -- the 15.96 mm lens
#: focused at 450 mm at f/11: the blur sigma is 1.0 px (the floor: diffraction at f/11 with
#: 2.5 um pixels) at 450 mm and 2.0 / 1.7 / 2.1 px at 300 / 600 / 700 mm
LAB_OPTICS = {"focus_mm": 450.0, "f_number": 11.0}

#: vibration of marker-1 (on the elastic arm) at the size of the paper's repeatability:
#: between frames 0.06 / 0.06 / 0.13 mm per camera axis (x, y, depth; 1-sigma) and 0.1 mrad
#: per axis, and during the exposure 0.02 mm per camera axis between its start and end (an
#: arm vibrating at ~10 Hz with 0.1 mm amplitude during a ~3 ms exposure: ~0.3 px of motion
#: blur at 450 mm). With it vision measures the paper's repeatability (0.046 / 0.063 /
#: 0.134 mm median over 8 configurations x 10 frames, benchmarks/bench_repeatability.py;
#: pooled over a quarter-scale lab dataset's 192 configurations: 0.060 / 0.061 / 0.153 mm).
#: A default of the lab world (dataset.world_render_defaults). A single frame per
#: configuration cannot tell the vibration from the pose: vision pools the frame-to-frame
#: scatter over all configurations (vision/repeatability.py), so a lab dataset needs at least
#: 2 frames per configuration for the hand-eye to trust its set-up poses.
PAPER_VIBRATION = {"jitter_pos_mm": (0.06, 0.06, 0.13), "jitter_rot_rad": 1e-4,
                   "motion_mm": 0.02}


@dataclass(frozen=True)
class SetupTolerances:
    """The bounds of the lab world's set-up (2-sigma each, see the module docstring).

    mpe_um, mpe_um_per_m : the laser tracker's maximum permissible error
        ``MPE(d) = mpe_um + mpe_um_per_m * d`` (the paper's tracker: 15 um + 5 um/m)
    frame_lever_mm : the extent over which the tracker finds a frame's orientation (the
        plate of marker-2, the arcs of the base axes): a rotation error of
        ``sigma_pos / frame_lever_mm`` per axis
    print_scale_tol : relative tolerance of a printed marker's size (a print shop's 0.1 %)
    print_bow_mm : flatness of a marker plate: the height of its centre over its corners
    focal_tol, principal_point_tol_px, distortion_tol_rel : how far a lens is from its
        datasheet: principal distance (relative; focusing alone moves it by ~3 % at
        500 mm, so this is what is left after the datasheet's value is for the focus
        used), principal point (px per axis), radial distortion (relative)
    trefoil : size |c| of the lens's distortion beyond OpenCV's model (lens.py's trefoil
        ``c conj(z)^2``; not a 2-sigma bound but the size itself, at a random
        orientation): 2.5e-5 is 0.053 px at the paper camera's image corners, of which
        the best fit of vision's full model leaves 0.030 px (Brown: 0.044 px)
    """

    mpe_um: float = 15.0
    mpe_um_per_m: float = 5.0
    frame_lever_mm: float = 100.0
    print_scale_tol: float = 1e-3
    print_bow_mm: float = 0.05
    focal_tol: float = 6e-3
    principal_point_tol_px: float = 30.0
    distortion_tol_rel: float = 0.4
    trefoil: float = 2.5e-5

    def sigma_T_m2_0(self, distance_mm: float) -> tuple[float, float]:
        """1-sigma (mm per axis, rad per axis) of a pose the tracker measured at
        ``distance_mm``."""
        sigma_mm = (self.mpe_um + self.mpe_um_per_m * distance_mm / 1000.0) * 1e-3 / 2.0
        return sigma_mm, sigma_mm / self.frame_lever_mm


# --------------------------------------------------------------------------- camera
def datasheet_camera(width: int = 5120, height: int = 5120, pixel_um: float = 2.5,
                     focal_mm: float = 15.96) -> Camera:
    """The camera as its datasheet gives it (Table 5): fx = fy = 15.96 mm / 2.5 um =
    6384 px, principal point at the image centre, no distortion."""
    return Camera.from_sensor(width, height, pixel_um, focal_mm)


def lab_camera(rng, tol: SetupTolerances = SetupTolerances(),
               sheet: Camera | None = None) -> Camera:
    """The true camera behind a datasheet ``sheet``: principal distance, pixel aspect,
    principal point and Brown-Conrady distortion drawn about the datasheet and the paper
    world's mild barrel distortion (k1 = -0.05, k2 = 0.02), tolerances as 2 sigma."""
    sheet = sheet or datasheet_camera()
    g = np.random.default_rng(rng)
    f = sheet.fx * (1.0 + g.normal() * tol.focal_tol / 2.0)
    fy = f * (1.0 + g.normal() * 1e-4)
    cx, cy = (np.array([sheet.cx, sheet.cy])
              + g.normal(size=2) * tol.principal_point_tol_px / 2.0)
    k1, k2 = np.array([-0.05, 0.02]) * (1.0 + g.normal(size=2) * tol.distortion_tol_rel / 2.0)
    p1, p2 = g.normal(size=2) * 1e-4
    return Camera(sheet.width, sheet.height, float(f), float(fy), float(cx), float(cy),
                  (float(k1), float(k2), float(p1), float(p2), 0.0), sheet.pixel_size_um,
                  float(f * sheet.pixel_size_um / 1000.0) if sheet.pixel_size_um else None)


def lab_lens_field(rng, tol: SetupTolerances = SetupTolerances()):
    """The true lens's distortion beyond OpenCV's model: a trefoil of size ``tol.trefoil``
    at an orientation drawn from ``rng`` (synthetic_images/lens.py)."""
    from synthetic_images.lens import LensField

    phase = float(np.random.default_rng(rng).uniform(0.0, 2.0 * np.pi))
    return LensField((tol.trefoil * np.cos(phase), tol.trefoil * np.sin(phase)))


# --------------------------------------------------------------------------- set-up
def tracker_measured(T_a_b: np.ndarray, sigma_mm: float, sigma_rad: float, rng) -> np.ndarray:
    """A transform as the tracker measures it: ``T_a_b exp(-xi)`` with the body twist
    ``xi`` (child frame b; v mm, w rad) Gaussian of ``sigma_mm`` / ``sigma_rad`` per axis, so
    that ``T_true = T_measured exp(xi)`` as handeye's covariances read."""
    g = np.random.default_rng(rng)
    v = g.normal(size=3) * sigma_mm
    w = g.normal(size=3) * sigma_rad
    return np.asarray(T_a_b, float) @ se3.inv(se3.make_T(se3.exp_so3(w), v))


def printed_markers(markers: MarkerSet, scale_by_id: dict) -> MarkerSet:
    """The markers as printed: every length of marker ``id`` times ``1 + scale_by_id[id]``."""
    out = []
    for m in markers.markers:
        s = 1.0 + float(scale_by_id.get(m.id, 0.0))
        extra = dict(m.extra)
        for key in ("square_mm", "marker_mm"):
            if key in extra:
                extra[key] = float(extra[key]) * s
        out.append(MarkerDef(m.role, m.id, m.size_mm * s, extra))
    return replace(markers, markers=tuple(out))


def declared_markers(markers: MarkerSet, tol: SetupTolerances) -> MarkerSet:
    """markers.json as the lab writes it: the nominal sizes with the print shop's tolerance
    as a 1-sigma (``size_sigma_mm``, read by handeye)."""
    out = [MarkerDef(m.role, m.id, m.size_mm,
                     {**m.extra, "size_sigma_mm": m.size_mm * tol.print_scale_tol / 2.0})
           for m in markers.markers]
    return replace(markers, markers=tuple(out))


def marker_bows_mm(markers: MarkerSet, tol: SetupTolerances, rng) -> dict:
    """The bow of every marker plate (mm, centre above its corners, + towards the camera)."""
    g = np.random.default_rng(rng)
    return {m.id: float(g.normal() * tol.print_bow_mm / 2.0) for m in markers.markers}


# --------------------------------------------------------------------------- physics
def lab_physics(k: int) -> list:
    """The hidden effects of the lab world on a ``k``-joint arm, at sizes a cable-driven arm
    with slender hinges has (the paper blames pose-dependent cable friction and hinge
    flexibility for its 3 mm): gravity compliance of every joint (link masses 2.4 kg at the
    base to 0.6 kg at the end, stiffness 3e3 to 1e3 N m/rad), approach backlash on two
    joints (dead bands of 0.34 and 0.29 deg; joints 2 and 4 of 8) and capstan cable friction
    on two more (lags of about 1 mrad; joints 5 and 7 of 8)."""
    from synthetic_images.planted import PlantedBacklash, PlantedFriction, PlantedGravity

    def joint(fraction: float) -> int:
        return int(min(max(round(fraction * k), 2), k))

    return [
        PlantedGravity(stiffness_Nm_per_rad=tuple(np.linspace(3e3, 1e3, k)),
                       link_kg=tuple(np.linspace(2.4, 0.6, k))),
        PlantedBacklash(joints=joint(2 / 8), deadband_rad=6e-3),
        PlantedBacklash(joints=joint(4 / 8), deadband_rad=5e-3),
        PlantedFriction(joints=joint(5 / 8), mu=0.25, lag_per_unit_rad=1e-3),
        PlantedFriction(joints=joint(7 / 8), mu=0.25, lag_per_unit_rad=1e-3),
    ]
