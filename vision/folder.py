"""Image folders to marker poses: one configuration (:func:`process_config`, a pure function
of picklable arguments, usable from a process pool or Dask) and a whole dataset
(:func:`process_dataset` / :func:`process_images`, parallel over configurations).

Bad input never stops a run: an unreadable or truncated image, an image of the wrong size,
a frame without a marker, an unknown marker id, a configuration without a folder, a folder
that is in no configuration table -- each is reported by name (``issues`` of the result,
row ``flags`` in poses_cam.csv, a summary on stderr from the command) and the run goes on
with what is valid. A configuration with no usable frame still gets one row per marker
with empty pose fields and a flag saying why.
"""

from __future__ import annotations

import csv
import io
import logging
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_text, read_json
from vision.average import AveragedPose, FrameCorners, average_marker, average_target
from vision.camera import Camera
from vision.detect import DetectorSettings, MarkerDetector
from vision.gate import FLAG_UNVERIFIED, ROUTE_APRILTAG, ROUTE_EDGE, unverified_summary
from vision.markers import MarkerSet
from vision.repeatability import pool_marker_spreads
from vision.unverified import pool_route_frames, with_radial_bias

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".pgm", ".bmp", ".jpg", ".jpeg")

POSES_CAM_COLUMNS = (
    "config", "marker_id", "role", "frames_found", "frames_used", "frames_rejected",
    "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz",
    "std_x_mm", "std_y_mm", "std_z_mm", "std_rot_rad", "reproj_rms_px", "flags",
    "corners", "gate_chi2_dof", "gate_level_chi2_dof", "gate_blur_ratio", "gate_coverage",
)


@dataclass(frozen=True)
class Issue:
    """Something skipped or suspicious: ``kind`` (a flag word), ``where`` (config/frame
    name or path), ``detail`` (one line)."""

    kind: str
    where: str
    detail: str = ""

    def __str__(self) -> str:
        return f"{self.where}: {self.kind}" + (f" ({self.detail})" if self.detail else "")


@dataclass(frozen=True)
class MarkerResult:
    """One row of poses_cam.csv: a marker in a configuration."""

    config: str
    marker_id: int
    role: str
    frames_found: int
    pose: AveragedPose
    flags: tuple
    corners: str = ""
    gate: tuple = (float("nan"),) * 4

    def row(self) -> dict:
        p = self.pose
        d = {"config": self.config, "marker_id": self.marker_id, "role": self.role,
             "frames_found": self.frames_found, "frames_used": len(p.frames_used),
             "frames_rejected": len(p.frames_rejected)}
        if p.T_c_m is not None:
            q = se3.quat_wxyz_from_matrix(p.T_c_m[:3, :3])
            d.update(x_mm=p.T_c_m[0, 3], y_mm=p.T_c_m[1, 3], z_mm=p.T_c_m[2, 3],
                     qw=q[0], qx=q[1], qy=q[2], qz=q[3], std_x_mm=p.std[0], std_y_mm=p.std[1],
                     std_z_mm=p.std[2], std_rot_rad=p.std_rot_rad, reproj_rms_px=p.reproj_rms_px)
        d["flags"] = ";".join(self.flags)
        d["corners"] = self.corners
        (d["gate_chi2_dof"], d["gate_level_chi2_dof"], d["gate_blur_ratio"],
         d["gate_coverage"]) = self.gate
        return d


@dataclass(frozen=True)
class ConfigResult:
    """Result of one configuration: its markers and what was skipped."""

    config: str
    folder: str
    n_frames: int
    markers: tuple[MarkerResult, ...]
    issues: tuple[Issue, ...] = ()

    @property
    def usable(self) -> bool:
        return any(m.pose.T_c_m is not None for m in self.markers)


class FrameError(InputError):
    """A frame that cannot be used; ``kind`` is its flag word (``unreadable-image``,
    ``wrong-size``) and ``detail`` the reason."""

    def __init__(self, kind: str, detail: str, path):
        self.kind, self.detail = kind, detail
        super().__init__(f"{kind}: {detail}", path=path)


def read_frame(path, camera: Camera, allow_colour: bool = False) -> np.ndarray:
    """Grey frame (H, W) uint8/uint16 of an image file; raises :class:`FrameError`.

    A frame stored with colour channels that are all equal is grey and taken as it is. A
    real colour frame is an error (``colour-image``: the camera of docs/DATASET.md is
    monochrome, and a colour frame is usually a wrong file) unless ``allow_colour``, which
    converts it to grey with OpenCV's luminance weights."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FrameError("unreadable-image", "cannot decode (truncated or not an image)", path)
    if img.ndim == 3:
        img = _grey(img, path, allow_colour)
    if img.dtype not in (np.uint8, np.uint16):
        raise FrameError("unreadable-image", f"pixel type {img.dtype} (expected 8 or 16 bit)",
                         path)
    if img.shape != (camera.height, camera.width):
        raise FrameError("wrong-size", f"{img.shape[1]}x{img.shape[0]} px, camera.json says "
                         f"{camera.width}x{camera.height}", path)
    return img


def _grey(img: np.ndarray, path, allow_colour: bool) -> np.ndarray:
    """The grey image of a (H, W, C) frame (C = 3 BGR or 4 BGRA); see :func:`read_frame`."""
    import cv2

    bgr = img[..., :3]
    if np.array_equal(bgr[..., 0], bgr[..., 1]) and np.array_equal(bgr[..., 0], bgr[..., 2]):
        return np.ascontiguousarray(bgr[..., 0])
    if not allow_colour:
        raise FrameError("colour-image", "colour frame (the camera is monochrome; "
                         "--allow-colour converts it to grey)", path)
    return cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)


def list_frames(folder) -> list[Path]:
    """Image files of a configuration folder in capture (name) order."""
    folder = Path(folder)
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def process_config(config: str, folder, camera: Camera, markers: MarkerSet,
                   settings: DetectorSettings | None = None, in_table: bool = True) -> ConfigResult:
    """Poses of every marker of ``markers`` in the frames of ``folder`` (one configuration).

    Never raises for bad frames: they become :class:`Issue` s and row flags.
    """
    folder = Path(folder)
    issues: list[Issue] = []
    cfg_flags: list[str] = [] if in_table else ["not-in-table"]
    frames = _config_frames(config, folder, issues, cfg_flags)
    seen = _detect_frames(config, frames, camera, markers, settings, issues, cfg_flags)
    rows = [_marker_row(config, m, camera, markers, seen, len(frames), issues, cfg_flags)
            for m in markers.markers]
    for m, r in zip(markers.markers, rows):
        for fr, why in r.pose.rejected_reasons.items():
            issues.append(Issue("rejected-frame", f"{config}/{fr}", f"marker {m.id}: {why}"))
    return ConfigResult(config, str(folder), len(frames), tuple(rows), tuple(issues))


def _config_frames(config: str, folder: Path, issues: list, cfg_flags: list) -> list[Path]:
    """The image files of one configuration's folder (a missing or empty folder is an issue
    and a flag)."""
    if not folder.is_dir():
        issues.append(Issue("missing-folder", config, f"no image folder {folder}"))
        cfg_flags.append("missing-folder")
        return []
    frames = list_frames(folder)
    if not frames:
        issues.append(Issue("empty-folder", config, f"no image files in {folder}"))
        cfg_flags.append("empty-folder")
    return frames


@dataclass
class _Seen:
    """What the frames of one configuration showed, per marker id."""

    corners: dict  # id -> [FrameCorners]
    observations: dict  # id -> [observation]
    failed_refine: dict  # id -> frames where refinement failed
    n_read: int = 0


def _detect_frames(config, frames, camera, markers, settings, issues, cfg_flags) -> _Seen:
    """Read and detect every frame; unreadable frames and detection problems become issues."""
    det = MarkerDetector(camera, markers, settings) if frames else None
    seen = _Seen({m.id: [] for m in markers.markers}, {m.id: [] for m in markers.markers},
                 {m.id: 0 for m in markers.markers})
    for path in frames:
        name = f"{config}/{path.name}"
        try:
            img = read_frame(path, camera, (settings or DetectorSettings()).allow_colour)
        except FrameError as e:
            issues.append(Issue(e.kind, name, e.detail))
            cfg_flags.append(e.kind)
            continue
        except OSError as e:  # unreadable file (permissions, I/O error)
            issues.append(Issue("unreadable-image", name, str(e)))
            cfg_flags.append("unreadable-image")
            continue
        seen.n_read += 1
        fd = det.detect(img)
        if fd.unknown_ids:
            issues.append(Issue("wrong-id", name, "marker id(s) not in markers.json: "
                                + ", ".join(map(str, fd.unknown_ids))))
            cfg_flags.append("wrong-id")
        if fd.duplicate_ids:
            issues.append(Issue("duplicate-id", name, "marker id(s) seen twice (not used): "
                                + ", ".join(map(str, fd.duplicate_ids))))
            cfg_flags.append("duplicate-id")
        for mid, why in fd.failed.items():
            issues.append(Issue("refine-failed", name, f"marker {mid}: {why}"))
            seen.failed_refine[mid] += 1
        if not fd.observations and not fd.failed:
            issues.append(Issue("no-marker", name, "no known marker in the frame"))
        for mid, ob in fd.observations.items():
            seen.corners[mid].append(FrameCorners(path.name, ob.corners_ideal, ob.cov_ideal,
                                                  ob.point_ids))
            seen.observations[mid].append(ob)
    return seen


def _marker_row(config, m, camera, markers, seen: _Seen, n_frames: int, issues,
                cfg_flags) -> MarkerResult:
    """One marker's averaged pose over the configuration's frames, with its flags."""
    obs, route, gate, gate_failed = select_route(seen.corners[m.id], seen.observations[m.id])
    obs, pooled = pool_route_frames(obs, seen.observations[m.id], route, gate_failed)
    for fr, why in gate_failed.items():
        issues.append(Issue("gate-failed", f"{config}/{fr}", f"marker {m.id}: {why}"))
    if markers.family == "charuco":
        X = dict(enumerate(markers.points_mm(m)))
        pose = average_target(camera, X, obs)
    else:
        pose = average_marker(camera, m.size_mm, obs)
        if pooled is not None and not pooled.nonlinear:  # the response bias, common to all
            pose = with_radial_bias(pose, camera, m.size_mm, pooled.widen_px)
    flags = list(pose.flags)
    if not obs:
        if "no-marker" not in flags:
            flags.insert(0, "no-marker")
        if seen.n_read == 0 and n_frames:
            flags.append("no-readable-frame")
    elif len(seen.corners[m.id]) < seen.n_read:
        flags.append("partial")
    if seen.failed_refine[m.id]:
        flags.append("refine-failed")
    if gate_failed:
        flags.append("gate-failed")
    if route == ROUTE_APRILTAG:
        flags.append("corners-fallback")
    note = unverified_summary(seen.observations[m.id], route)
    if note and pooled is not None and not pooled.nonlinear:
        n_route = sum(ob.route == route for ob in seen.observations[m.id])
        why = re.sub(r"kept with the corner sigma widened by [0-9.]+ px; ", "", note.split("; ", 1)[1])
        note = f"{pooled.note(n_route)}; {why}"
        issues.append(Issue(FLAG_UNVERIFIED, config, f"marker {m.id}: {note}"))
        flags.append(FLAG_UNVERIFIED)
    flags += [f for f in dict.fromkeys(cfg_flags) if f not in flags]
    if pose.T_c_m is not None and not flags:
        flags = ["ok"]
    elif pose.T_c_m is not None:
        flags.insert(0, "ok")
    return MarkerResult(config, m.id, m.role, len(seen.corners[m.id]), pose, tuple(flags),
                        route, gate)


def select_route(frames: list[FrameCorners], observations: list) -> tuple:
    """The frames of one marker to average, by corner route (never mixed): the frames whose
    edge corners passed the gate when there are any (the others are dropped with their
    reason), else the fallback frames. Returns (frames, route, gate summary (max edge-point
    chi2/dof, max level-tail chi2/dof, max blur ratio, min coverage over the frames kept;
    NaN without an edge fit), {dropped frame: reason})."""
    routes = [ob.route for ob in observations]
    route = ROUTE_EDGE if ROUTE_EDGE in routes else (routes[0] if routes else "")
    keep = [k for k, r in enumerate(routes) if r == route]
    dropped = {frames[k].frame: observations[k].fallback_reason or observations[k].route
               for k in range(len(frames)) if k not in keep}
    gates = [observations[k].gate for k in keep if observations[k].gate is not None]
    gate = ((max(g.chi2_dof for g in gates), max(g.level_chi2_dof for g in gates),
             max(g.blur_ratio for g in gates), min(g.coverage for g in gates))
            if gates else (float("nan"),) * 4)
    return [frames[k] for k in keep], route, gate, dropped


def _process_task(args) -> ConfigResult:
    return process_config(*args)


@dataclass
class VisionResult:
    """All configurations of a run, in table order (extra folders last), plus
    folder-level issues."""

    configs: list[ConfigResult]
    issues: list[Issue] = field(default_factory=list)
    #: {marker id: PooledScatter} the pooled frame-to-frame repeatability per marker
    #: (vision/repeatability.py); empty when no marker has enough repeated frames
    repeatability: dict = field(default_factory=dict)

    @classmethod
    def from_configs(cls, configs: list[ConfigResult], issues: list[Issue]) -> VisionResult:
        """The result of processed configurations, each marker's spread taken from its
        pooled repeatability (:func:`pool_spreads`)."""
        pooled, pools = pool_spreads(configs)
        return cls(pooled, list(issues), pools)

    def rows(self) -> list[dict]:
        return [m.row() for c in self.configs for m in c.markers]

    def all_issues(self) -> list[Issue]:
        return list(self.issues) + [i for c in self.configs for i in c.issues]

    def unusable(self) -> list[str]:
        """Configurations without any usable marker pose."""
        return [c.config for c in self.configs if not c.usable]

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=POSES_CAM_COLUMNS, lineterminator="\n")
        w.writeheader()
        for r in self.rows():
            w.writerow({k: (_fmt(r[k]) if k in r else "") for k in POSES_CAM_COLUMNS})
        return buf.getvalue()

    def write(self, path) -> Path:
        """Write poses_cam.csv atomically."""
        return atomic_write_text(path, self.to_csv())

    def summary(self) -> str:
        """A few lines for people: counts, then every issue by name."""
        n = len(self.configs)
        frames = sum(c.n_frames for c in self.configs)
        bad = self.unusable()
        lines = [f"{n} configurations, {frames} frames; {n - len(bad)} with a marker pose"]
        if bad:
            lines.append(f"no usable frame in {len(bad)}: " + ", ".join(bad))
        for mid, pool in sorted(self.repeatability.items()):
            s = pool.std_per_frame
            lines.append(f"marker {mid} repeatability of one frame (pooled over "
                         f"{pool.n_configs} configurations, {pool.dof} dof): x {s[0]:.4f}, "
                         f"y {s[1]:.4f}, z {s[2]:.4f} mm; rotation "
                         f"{1e3 * float(np.sqrt(np.mean(s[3:] ** 2))):.4f} mrad")
        issues = self.all_issues()
        if issues:
            kinds: dict[str, int] = {}
            for i in issues:
                kinds[i.kind] = kinds.get(i.kind, 0) + 1
            lines.append("skipped/flagged: " + ", ".join(f"{k} x{v}" for k, v in kinds.items()))
            lines += [f"  {i}" for i in issues]
        return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, float | np.floating):
        return "" if not np.isfinite(v) else repr(float(v))
    return str(v)


def process_images(images_dir, camera: Camera, markers: MarkerSet, configs=None,
                   settings: DetectorSettings | None = None, workers: int = 2,
                   progress: bool = True, extra_folders: bool = True) -> VisionResult:
    """Process ``images_dir/<config>/`` for each configuration id of ``configs`` (all
    sub-folders when None). Folders not in ``configs`` are processed too when
    ``extra_folders`` (flag ``not-in-table``; set-up configurations may live there) and
    reported either way. ``workers`` > 1 uses a process pool (one configuration per task).
    """
    images_dir = Path(images_dir)
    if not images_dir.is_dir():
        raise InputError("image folder not found", path=images_dir)
    folders = sorted(p.name for p in images_dir.iterdir() if p.is_dir())
    issues: list[Issue] = []
    if configs is None:
        tasks = [(c, images_dir / c, camera, markers, settings, True) for c in folders]
    else:
        configs = [str(c) for c in configs]
        known = set(configs)
        tasks = [(c, images_dir / c, camera, markers, settings, True) for c in configs]
        extra = [f for f in folders if f not in known]
        for f in extra:
            issues.append(Issue("not-in-table", f, "image folder is in no configuration table"
                                + ("" if extra_folders else "; skipped")))
        if extra_folders:
            tasks += [(f, images_dir / f, camera, markers, settings, False) for f in extra]
    if not tasks:
        raise InputError("no configuration folders to process", path=images_dir)
    results: dict[int, ConfigResult] = {}
    bar = _progress(len(tasks), progress)
    if workers <= 1 or len(tasks) == 1:
        for i, t in enumerate(tasks):
            results[i] = _process_task(t)
            bar.update(1)
    else:
        from calib.utils.workers import WorkerPool

        def done(i, result):
            results[i] = result
            bar.update(1)

        with WorkerPool(int(workers)) as pool:
            pool.map(_process_task, tasks, done=done)
    bar.close()
    return VisionResult.from_configs([results[i] for i in range(len(tasks))], issues)


def pool_spreads(configs: list[ConfigResult]) -> tuple[list[ConfigResult], dict]:
    """The configurations with every marker's spread from its pooled frame-to-frame
    scatter (vision/repeatability.py), and {marker id: PooledScatter}."""
    by_marker: dict[int, list[tuple[int, int]]] = {}
    for ci, c in enumerate(configs):
        for mi, m in enumerate(c.markers):
            by_marker.setdefault(m.marker_id, []).append((ci, mi))
    new_markers = [list(c.markers) for c in configs]
    pools = {}
    for mid, where in by_marker.items():
        poses, pool = pool_marker_spreads([configs[ci].markers[mi].pose for ci, mi in where])
        if pool is None:
            continue
        pools[mid] = pool
        for (ci, mi), pose in zip(where, poses):
            old = configs[ci].markers[mi]
            added = tuple(f for f in pose.flags if f not in old.pose.flags and f not in old.flags)
            new_markers[ci][mi] = replace(old, pose=pose, flags=old.flags + added)
    return [replace(c, markers=tuple(m)) for c, m in zip(configs, new_markers)], pools


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="config", desc="vision", disable=not enabled, leave=False)


@dataclass(frozen=True)
class DatasetInputs:
    """Paths and objects of a dataset folder needed by vision."""

    camera: Camera
    markers: MarkerSet
    images_dir: Path
    configs: list[str] | None


def dataset_inputs(dataset_dir) -> DatasetInputs:
    """Camera, markers, images folder and configuration ids (configs.csv, then
    validation_configs.csv, then the tracker set-up configurations
    ``tracker/setup_configs.csv``) of a dataset folder (docs/DATASET.md)."""
    from calib.tables.posetable import read_pose_table

    d = Path(dataset_dir)
    if not d.is_dir():
        raise InputError("dataset folder not found", path=d)
    manifest = read_json(d / "dataset.json", "dataset manifest") if (d / "dataset.json").is_file() else {}
    camera = Camera.load(d / manifest.get("camera", "camera.json"))
    markers = MarkerSet.load(d / manifest.get("markers", "markers.json"))
    images = d / manifest.get("images", "images")
    configs: list[str] = []
    tracker = manifest.get("tracker", "tracker")
    for key, default in (("configs", "configs.csv"), ("validation_configs", "validation_configs.csv"),
                         ("setup_configs", f"{tracker}/setup_configs.csv")):
        p = d / manifest.get(key, default)
        if p.is_file():
            t = read_pose_table(p, require_poses=False)
            configs += [c for c in t.config if c not in configs]
        elif key == "configs" and key in manifest:
            raise InputError("configurations table listed in dataset.json not found", path=p)
    return DatasetInputs(camera, markers, images, configs or None)


def process_dataset(dataset_dir, settings: DetectorSettings | None = None, workers: int = 2,
                    progress: bool = True) -> VisionResult:
    """Marker poses of every configuration of a dataset folder (see :func:`process_images`)."""
    inp = dataset_inputs(dataset_dir)
    return process_images(inp.images_dir, inp.camera, inp.markers, inp.configs, settings,
                          workers, progress)
