"""Write a synthetic dataset folder exactly as docs/DATASET.md describes.

:func:`write_dataset` renders every configuration's frames (in parallel over
configurations, deterministic for a seed whatever the number of workers), writes the
files a real user would have (robot.toml, camera.json, markers.json, setup.json,
configs.csv, validation_configs.csv, images/, tracker/) and the ground truth (truth/).
The folder is written into a temporary folder and moved into place at the end
(:func:`calib.utils.outputs.output_directory`): an interrupted run leaves nothing half-written, a
previous synthetic dataset is only replaced with ``force=True``, and any other non-empty
folder is refused (files a user added to a previous dataset stay).

What is rendered per configuration: marker-1 and marker-2 at their true camera-frame
poses (marker-1 through the true arm, after any measurement-side hidden effect), unless
the arm's links hide them (visibility.py: an occluded marker is left out of the picture,
since the arm itself is not drawn); markers outside the image or seen from the back do
not appear either. Per-frame vibration (``settings.jitter_*``) moves marker-1 only.
"""

from __future__ import annotations

import logging
import re
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.robot.nominal import robot_toml_text
from calib.tables.posetable import PoseTable, write_pose_table
from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json, atomic_write_text
from calib.utils.outputs import output_directory, prepare_output_dir
from calib.utils.workers import WorkerPool
from synthetic_images.lens import lens_field, model_fit_residual_px
from synthetic_images.render import (
    RenderSettings,
    charuco_corners_px,
    combine_scenes,
    expose,
    exposure_motion,
    is_jittering,
    jitter_pose,
    marker_corners_px,
    render_scene,
    write_png,
)

log = logging.getLogger(__name__)

__all__ = ["DatasetSummary", "config_ids", "estimate_bytes", "lens_beyond_model",
           "load_true_camera", "synthesize", "world_render_defaults", "write_dataset"]

FORMAT = "elastocal-dataset"
#: board pictures of a lab-world dataset (its camera.json is only the datasheet)
DEFAULT_CALIBRATION_FRAMES = 20
VERSION = 1
_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


@dataclass(frozen=True)
class DatasetSummary:
    """What :func:`write_dataset` wrote."""

    path: Path
    n_configs: int
    n_validation: int
    n_setup: int
    frames_per_config: int
    n_images: int
    bytes_written: int
    elapsed_s: float
    tracker_written: bool
    not_visible: dict = field(default_factory=dict)

    def describe(self) -> str:
        rate = self.n_images / self.elapsed_s if self.elapsed_s > 0 else float("nan")
        return (f"{self.path}: {self.n_configs} configurations + {self.n_validation} validation"
                f" + {self.n_setup} set-up, {self.frames_per_config} frames each, "
                f"{self.n_images} images, {self.bytes_written / 1e6:.1f} MB in "
                f"{self.elapsed_s:.1f} s ({rate:.2f} frames/s); tracker files "
                f"{'written' if self.tracker_written else 'not written'}")


def config_ids(n: int, loads_kg, prefix: str = "c") -> list[str]:
    """Configuration ids: ``c001..`` for one payload; ``c001-0p5kg`` style for several."""
    width = max(3, len(str(n)))
    loads = list(loads_kg)
    if len(loads) == 1:
        return [f"{prefix}{i + 1:0{width}d}" for i in range(n)]
    return [f"{prefix}{i + 1:0{width}d}-{_load_tag(m)}" for m in loads for i in range(n)]


def _load_tag(m: float) -> str:
    return f"{m:g}kg".replace(".", "p").replace("-", "m")


def estimate_bytes(camera, n_images: int, settings: RenderSettings) -> int:
    """Rough size (bytes) of ``n_images`` PNG frames (measured: ~0.45 byte/px at 8 bits with
    the default Huffman coding, 1 byte/px stored; twice that at 16 bits)."""
    per_px = 1.0 if settings.png_compression == 0 else 0.5
    per_px *= settings.bit_depth / 8
    return int(n_images * camera.width * camera.height * per_px) + 10_000_000


def _check_ids(tables: dict[str, PoseTable]):
    seen = {}
    for what, t in tables.items():
        if t is None:
            continue
        for c in t.config:
            if not _ID_RE.match(c):
                raise InputError(f"configuration id '{c}' ({what}) cannot be a folder name "
                                 "(letters, digits, '_', '.', '+', '-')")
            if c in seen:
                raise InputError(f"configuration id '{c}' is used twice ({seen[c]} and {what})")
            seen[c] = what


# --------------------------------------------------------------------------- workers

_WORKER = {}


def _worker_init(camera_d, markers_d, settings_d, field_d=None):
    import cv2

    from synthetic_images.lens import LensField, with_lens_field
    from vision.camera import Camera
    from vision.markers import MarkerSet

    cv2.setNumThreads(1)
    _WORKER["camera"] = with_lens_field(Camera.from_dict(camera_d), LensField.from_dict(field_d))
    _WORKER["markers"] = MarkerSet.from_dict(markers_d)
    _WORKER["settings"] = RenderSettings.from_dict(settings_d)


def _corners(camera, markers, mid, T):
    m = markers.by_id(mid)
    if markers.family == "charuco":
        return charuco_corners_px(camera, markers, m, T)
    return marker_corners_px(camera, T, m.size_mm)


def _render_config(task):
    """Render and write the frames of one configuration (runs in a worker)."""
    camera, markers, settings = _WORKER["camera"], _WORKER["markers"], _WORKER["settings"]
    folder = Path(task["folder"])
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(np.random.SeedSequence(task["seed"]))
    poses = {int(k): np.asarray(v, float) for k, v in task["poses"].items()}
    jitter_ids = set(task["jitter_ids"])
    moving = bool(jitter_ids) and is_jittering(settings)
    # the markers that do not vibrate are rendered once per configuration
    still = {mid: T for mid, T in poses.items() if not (moving and mid in jitter_ids)}
    scene = render_scene(camera, markers, still, settings)
    width = task["name_width"]
    frames_T, frames_uv, nbytes = [], [], 0
    for f in range(task["frames"]):
        T_f, motion = {}, {}
        for mid, T in poses.items():
            T_f[mid] = T
            if mid in jitter_ids and moving:
                T_f[mid] = jitter_pose(T, rng, settings)
                d = exposure_motion(rng, settings)
                if d is not None:
                    motion[mid] = d
        sc = scene
        if moving:
            sc = combine_scenes(scene, render_scene(
                camera, markers, {m: T for m, T in T_f.items() if m not in still}, settings,
                motion)) or render_scene(camera, markers, T_f, settings, motion)
        img = expose(camera, sc, rng, settings)
        path = folder / f"{f:0{width}d}.png"
        write_png(path, img, settings)
        nbytes += path.stat().st_size
        frames_T.append({mid: T for mid, T in T_f.items()})
        frames_uv.append({mid: _corners(camera, markers, mid, T) for mid, T in T_f.items()})
    return {"config": task["config"], "T": frames_T, "uv": frames_uv, "bytes": nbytes,
            "rendered": sorted(poses)}


# --------------------------------------------------------------------------- writer


def _pose_row(T):
    q = se3.quat_wxyz_from_matrix(T[:3, :3])
    return [f"{v:.9f}" for v in T[:3, 3]] + [f"{v:.12f}" for v in q]


def _check_arguments(world, configs, validation, setup, frames: int, workers: int) -> None:
    if frames < 1:
        raise InputError(f"frames must be at least 1, got {frames}")
    if configs is None or configs.n == 0:
        raise InputError("no configurations to render")
    if workers < 1:
        raise InputError(f"workers must be at least 1, got {workers}")
    k = world.robot.k
    for what, t in (("configs", configs), ("validation", validation), ("setup", setup)):
        if t is not None and t.k != k:
            raise InputError(f"{what} table has {t.k} joints, the robot has {k}")


def _tracker_job(world, tracker: bool, setup: PoseTable | None):
    """The tracker module (None when not requested or not importable), the tracker's set-up
    plan (when it supplies the set-up configurations), the set-up table, where its
    configurations file goes, and a note on the tracker files."""
    tracker_mod, plan, tracker_note = None, None, "tracker files not requested"
    if tracker:
        try:
            from synthetic_images import tracker as tracker_mod
        except ImportError as e:
            tracker_note = f"synthetic_images.tracker not available ({e})"
    setup_file = "setup_configs.csv" if setup is not None and setup.n else None
    if tracker_mod is not None and setup is None and hasattr(tracker_mod, "setup_configurations"):
        # the tracker job's configurations that the camera sees get images like the others
        plan = tracker_mod.setup_configurations(world)
        setup = plan.camera
        setup_file = "tracker/setup_configs.csv"
    return tracker_mod, plan, setup, setup_file, tracker_note


@dataclass(frozen=True)
class _Frames:
    """Which tables get pictures, and how many per configuration."""

    tables: tuple  # ((what, PoseTable), ...) the non-empty tables
    rendered: frozenset  # the names of the tables that get images
    frames: int
    setup_frames: int

    def per_config(self, what: str) -> int:
        return self.setup_frames if what == "setup" else self.frames

    @property
    def n_images(self) -> int:
        return sum(t.n * self.per_config(w) for w, t in self.tables if w in self.rendered)


def _check_space(out_dir: Path, camera, n_images: int, settings: RenderSettings) -> None:
    need = estimate_bytes(camera, n_images, settings)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(out_dir.parent).free
    if need > free:
        raise InputError(f"the dataset needs about {need / 1e9:.1f} GB, only "
                         f"{free / 1e9:.1f} GB free", path=out_dir.parent)


def _write_user_files(tmp: Path, world, camera, configs, validation, setup, setup_file):
    """What a real user has: robot.toml, camera.json, markers.json, setup.json and the
    configurations tables."""
    atomic_write_text(tmp / "robot.toml", robot_toml_text(world.robot))
    camera.save(tmp / "camera.json")
    world.markers_told.save(tmp / "markers.json")
    atomic_write_json(tmp / "setup.json", world.setup_json())
    write_pose_table(tmp / "configs.csv", configs, with_poses=False)
    if validation is not None and validation.n:
        write_pose_table(tmp / "validation_configs.csv", validation, with_poses=False)
    if setup_file == "setup_configs.csv":
        write_pose_table(tmp / "setup_configs.csv", setup, with_poses=False)


@dataclass
class _Scene:
    """The true poses and visibility of every table, and the render tasks."""

    tasks: list = field(default_factory=list)
    truth_rows: list = field(default_factory=list)  # (what, table, T_0_8, T_0_8 as seen)
    vis_rows: list = field(default_factory=list)
    not_visible: dict = field(default_factory=dict)


def _render_tasks(world, fr: _Frames, images: Path, seed_render, jitter_ids) -> _Scene:
    """True poses (after any measurement-side hidden effect), visibility and one render
    task per configuration of the rendered tables (seeds fixed per row of every table)."""
    from synthetic_images.visibility import visibility

    m1 = world.markers.by_role("marker-1")
    m2 = world.markers.by_role("marker-2")
    out = _Scene()
    child_seeds = iter(seed_render.spawn(sum(t.n for _, t in fr.tables)))  # fixed per row
    width = max(3, len(str(fr.frames - 1)))
    for what, t in fr.tables:
        T_0_8 = world.T_0_8(t)
        T_0_8_seen = T_0_8
        ctx = world.truth.context(t)
        for h in world.truth.hidden:
            T_0_8_seen = h.map_measured(ctx, T_0_8_seen)
        T_c_m1 = world.T_c_0 @ T_0_8_seen @ world.T_K_m1
        rep = visibility(world, t)
        for r in rep.rows():
            r["table"] = what
            out.vis_rows.append(r)
        j1, j2 = rep.column("marker-1"), rep.column("marker-2")
        out.truth_rows.append((what, t, T_0_8, T_0_8_seen))
        for i, c in enumerate(t.config):
            task_seed = [int(x) for x in next(child_seeds).generate_state(4)]
            if what not in fr.rendered:
                continue
            poses = {}
            if not rep.occluded[i, j1]:
                poses[m1.id] = T_c_m1[i]
            if not rep.occluded[i, j2]:
                poses[m2.id] = world.T_c_m2()
            missing = [rep.roles[j] + ": " + rep.reason(i, j) for j in (j1, j2)
                       if not rep.visible[i, j]]
            if missing:
                out.not_visible[c] = missing
            out.tasks.append({
                "config": c, "folder": str(images / c), "frames": fr.per_config(what),
                "poses": {mid: T.tolist() for mid, T in poses.items()},
                "jitter_ids": jitter_ids, "name_width": width, "seed": task_seed,
            })
    return out


def told_camera(world, camera, settings: RenderSettings | None = None, seed: int = 0):
    """The camera.json of a dataset rendered with ``camera`` (the world's true camera, or a
    reduced-scale copy) through ``settings``' sensor: the camera the user is told (the
    datasheet in a lab world), at the same scale. A lab world's non-linear sensor comes
    with the response the lab measured by a flat-field sweep
    (:func:`synthetic_images.sensor.measured_response`, exposures 0.05 % off, seeded by
    ``seed``), which vision linearises with."""
    from synthetic_images.render import scaled_camera
    from synthetic_images.sensor import measured_response

    told = world.camera_told
    if told is world.camera:
        told = camera
    elif camera.width != world.camera.width:
        told = scaled_camera(told, camera.width / world.camera.width)
    if settings is not None and world.kind == "lab" and not settings.sensor.linear:
        sweep = measured_response(settings.sensor, np.random.default_rng([seed, 1288]))
        told = type(told).from_dict({**told.to_dict(), "response": sweep})  # camera.json format
    return told


def lens_beyond_model(camera) -> dict | None:
    """truth.json's ``lens_beyond_model``: the true lens's field beyond OpenCV's model
    (synthetic_images/lens.py) and what the best fit of vision's Brown and full models
    leaves of it (px), or None for a plain lens."""
    field = lens_field(camera)
    if field is None:
        return None
    return {**field.to_dict(), "fit_residual_px": {
        name: model_fit_residual_px(camera, n) for name, n in (("brown", 5),
                                                              ("rational+thin-prism", 12))}}


def load_true_camera(dataset_dir):
    """The true camera of a synthetic dataset: ``truth/camera.json`` with the lens field of
    ``truth/truth.json``'s ``lens_beyond_model`` attached (synthetic_images/lens.py)."""
    from calib.utils.fileio import read_json
    from synthetic_images.lens import LensField, with_lens_field
    from vision.camera import Camera

    tdir = Path(dataset_dir) / "truth"
    cam = Camera.load(tdir / "camera.json")
    tj = tdir / "truth.json"
    field = LensField.from_dict(read_json(tj, "truth.json").get("lens_beyond_model")
                                ) if tj.is_file() else None
    return with_lens_field(cam, field)


def _write_truth(tdir: Path, world, scene: _Scene, results, settings, camera, seed) -> None:
    """truth/: true (and apparent) poses, per-frame marker poses and corners, visibility,
    the true camera and truth.json."""
    tdir.mkdir(exist_ok=True)
    camera.save(tdir / "camera.json")
    for what, t, T_0_8, T_seen in scene.truth_rows:
        name = {"configs": "poses_true.csv", "validation": "validation_poses_true.csv",
                "setup": "setup_poses_true.csv"}[what]
        write_pose_table(tdir / name, t.with_poses(T_0_8))
        if world.truth.hidden and not np.allclose(T_seen, T_0_8):
            write_pose_table(tdir / name.replace("_true", "_apparent"), t.with_poses(T_seen))
    _write_frame_truth(tdir, scene.tasks, results, world.markers)
    _write_visibility(tdir / "visibility.csv", scene.vis_rows)
    atomic_write_json(tdir / "truth.json", {
        "note": "ground truth of the synthetic world; never read by vision, handeye or "
                "the identifier",
        "world": world.to_dict(),
        "truth": world.truth.to_dict(),
        "render_settings": settings.to_dict(),
        "render_camera": camera.to_dict(),
        "lens_beyond_model": lens_beyond_model(camera),
        "seed": seed,
        "T_c_m2": world.T_c_m2(),
        "not_visible": scene.not_visible,
    })


def _write_tracker(tracker_mod, world, tmp: Path, seed_tracker, plan, tracker_note: str):
    """The tracker files (when the tracker module is there); (written, note)."""
    if tracker_mod is None:
        return False, tracker_note
    kw = {"plan": plan} if plan is not None else {}
    tracker_mod.write_tracker_files(world, tmp, np.random.default_rng(seed_tracker), **kw)
    written = (tmp / "tracker").is_dir() and any((tmp / "tracker").iterdir())
    return written, "written" if written else "write_tracker_files wrote nothing"


def _manifest(configs, validation, fr: _Frames, settings, seed, setup_file, tracker_written,
              tracker_note, render_validation, elapsed_s, extra, calibration) -> dict:
    """dataset.json."""
    manifest = {
        "format": FORMAT, "version": VERSION,
        "robot": "robot.toml", "camera": "camera.json", "markers": "markers.json",
        "setup": "setup.json", "configs": "configs.csv",
        "images": "images", "frames_per_config": fr.frames,
        "frames_per_setup_config": fr.setup_frames,
        "image_bit_depth": settings.bit_depth,
        "synthetic": True, "truth": "truth",
        "created_by": f"elastocal synth {_version()}",
        "seed": seed,
        "tracker_files_written": tracker_written, "tracker_note": tracker_note,
        "n_configs": configs.n,
        "render_elapsed_s": round(elapsed_s, 3),
    }
    if validation is not None and validation.n:
        manifest["validation_configs"] = "validation_configs.csv"
        manifest["n_validation"] = validation.n
        manifest["validation_images"] = bool(render_validation)
    if setup_file is not None:
        manifest["setup_configs"] = setup_file
    if tracker_written:
        manifest["tracker"] = "tracker"
    if calibration is not None:
        manifest["calibration"] = {"board": "calibration/board.json",
                                   "images": "calibration/images",
                                   "n_frames": calibration.n_frames}
    if extra:
        manifest.update(extra)
    return manifest


def write_dataset(world, configs: PoseTable, out_dir, frames: int = 5,
                  validation: PoseTable | None = None, setup: PoseTable | None = None,
                  settings: RenderSettings | None = None, camera=None, seed: int = 0,
                  workers: int = 2, force: bool = False, progress: bool = True,
                  tracker: bool = True, jitter_roles=("marker-1",), extra: dict | None = None,
                  check_space: bool = True, render_validation: bool = True,
                  setup_frames: int | None = None,
                  calibration_frames: int = 0) -> DatasetSummary:
    """Render and write a dataset folder.

    world : :class:`synthetic_images.world.World`
    configs, validation, setup : configurations tables (PoseTable without poses) of the
        calibration, held-out and set-up configurations (set-up ones get images but no row
        in configs.csv; they are listed in dataset.json)
    frames : pictures per configuration (>= 1)
    settings : render settings (default the world's, :func:`world_render_defaults`: the
        lab optics and sensor in a lab world, none in a clean one); camera : the camera that
        takes the pictures (default ``world.camera``; a reduced-scale copy for fast runs)
    seed : all noise and jitter come from it (same seed, same dataset, any ``workers``)
    workers : processes rendering configurations in parallel (1 = in this process)
    force : replace a previous dataset in ``out_dir`` (never another non-empty folder); tracker : call
        ``synthetic_images.tracker.write_tracker_files(world, dataset_dir, rng)`` if present
    extra : more entries for dataset.json (e.g. the design summary)
    setup_frames : pictures of each set-up (tracker) configuration (default ``frames``;
        they only serve the dual-target route of the hand-eye, so fewer are usually enough)
    render_validation : False writes validation_configs.csv and its truth but no images
        (for evaluation on the true arm only; dataset.json says ``"validation_images":
        false``)
    calibration_frames : board pictures for the camera calibration (``calibration/``,
        synthetic_images/calibration_set.py), through the true camera; camera.json is
        the camera the user is told (:func:`told_camera`), the true one goes to
        ``truth/camera.json``
    """
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    frames = int(frames)
    _check_arguments(world, configs, validation, setup, frames, workers)
    settings = settings or RenderSettings(**world_render_defaults(world.kind))
    camera = camera or world.camera
    prepare_output_dir(out_dir, "synth", replace=force)
    tracker_mod, plan, setup, setup_file, tracker_note = _tracker_job(world, tracker, setup)
    _check_ids({"configs": configs, "validation": validation, "setup": setup})
    tables = [("configs", configs), ("validation", validation), ("setup", setup)]
    tables = tuple((w, t) for w, t in tables if t is not None and t.n > 0)
    n_setup_frames = frames if setup_frames is None else int(setup_frames)
    if n_setup_frames < 1:
        raise InputError(f"setup_frames must be at least 1, got {setup_frames}")
    fr = _Frames(tables, frozenset(w for w, _ in tables if w != "validation" or render_validation),
                 frames, n_setup_frames)
    if check_space:
        _check_space(out_dir, camera, fr.n_images, settings)
    seed_render, seed_tracker = np.random.SeedSequence(seed).spawn(2)
    jitter_ids = [world.markers.by_role(r).id for r in jitter_roles]
    with output_directory(out_dir, "synth", replace=force) as tmp:
        _write_user_files(tmp, world, told_camera(world, camera, settings, seed), configs,
                          validation, setup,
                          setup_file)
        calibration = None
        if calibration_frames:
            from synthetic_images.calibration_set import write_calibration_set

            calibration = write_calibration_set(tmp, camera, int(calibration_frames), seed,
                                                workers, progress, sensor=settings.sensor)
        scene = _render_tasks(world, fr, tmp / "images", seed_render, jitter_ids)
        results = _run(scene.tasks, camera, world.markers, settings, workers, progress)
        _write_truth(tmp / "truth", world, scene, results, settings, camera, seed)
        tracker_written, tracker_note = _write_tracker(tracker_mod, world, tmp, seed_tracker,
                                                       plan, tracker_note)
        atomic_write_json(tmp / "dataset.json", _manifest(
            configs, validation, fr, settings, seed, setup_file, tracker_written, tracker_note,
            render_validation, time.perf_counter() - t_start, extra, calibration))
    return DatasetSummary(
        path=out_dir, n_configs=configs.n, n_validation=0 if validation is None else validation.n,
        n_setup=0 if setup is None else setup.n, frames_per_config=frames,
        n_images=fr.n_images + (calibration.n_frames if calibration else 0),
        bytes_written=sum(r["bytes"] for r in results.values())
        + (calibration.bytes_written if calibration else 0),
        elapsed_s=time.perf_counter() - t_start,
        tracker_written=tracker_written, not_visible=scene.not_visible,
    )


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("elastocal")
    except Exception:
        return "0.1.0"


def _run(tasks, camera, markers, settings, workers, progress):
    """Render every task, in ``workers`` processes (1: in this one); config -> result."""
    from tqdm import tqdm

    field = lens_field(camera)
    init = (camera.to_dict(), markers.to_dict(), settings.to_dict(),
            None if field is None else field.to_dict())
    results = {}
    bar = tqdm(total=sum(t["frames"] for t in tasks), unit="frame", desc="rendering",
               disable=not progress,
               smoothing=0.1)

    def done(i, r):
        results[r["config"]] = r
        bar.update(tasks[i]["frames"])

    try:
        if workers == 1 or len(tasks) == 1:
            _worker_init(*init)
            for i, t in enumerate(tasks):
                done(i, _render_config(t))
        else:
            # spawned (not forked), as before this pool
            with WorkerPool(min(workers, len(tasks)), initializer=_worker_init, initargs=init,
                            start_method="spawn") as pool:
                pool.map(_render_config, tasks, done=done)
    finally:
        bar.close()
    return results


def _write_frame_truth(tdir: Path, tasks, results, markers):
    import io

    roles = {m.id: m.role for m in markers.markers}
    pose_buf = io.StringIO()
    pose_buf.write("config,frame,marker_id,role,x_mm,y_mm,z_mm,qw,qx,qy,qz\n")
    uv_buf = io.StringIO()
    uv_buf.write("config,frame,marker_id,corner,u_px,v_px\n")
    for t in tasks:
        r = results[t["config"]]
        for f, (Tf, uvf) in enumerate(zip(r["T"], r["uv"])):
            for mid in sorted(Tf):
                pose_buf.write(",".join([t["config"], str(f), str(mid), roles[mid],
                                         *_pose_row(Tf[mid])]) + "\n")
                for ci, (u, v) in enumerate(uvf[mid]):
                    uv_buf.write(f"{t['config']},{f},{mid},{ci},{u:.6f},{v:.6f}\n")
    atomic_write_text(tdir / "marker_poses_true.csv", pose_buf.getvalue())
    atomic_write_text(tdir / "corners_true.csv", uv_buf.getvalue())


def _write_visibility(path: Path, rows):
    import csv
    import io

    buf = io.StringIO()
    cols = ["table", "config", "marker_id", "role", "visible", "in_view", "facing", "occluded",
            "occluder", "depth_mm", "tilt_deg", "side_px", "reason"]
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([r[c] if not isinstance(r[c], float) else f"{r[c]:.3f}" for c in cols])
    atomic_write_text(path, buf.getvalue())


def world_render_defaults(world_kind: str) -> dict:
    """RenderSettings fields a world changes from the renderer's defaults: the lab world's
    optics (:data:`synthetic_images.imperfections.LAB_OPTICS`: defocus by depth), the
    vibration of marker-1 (:data:`~synthetic_images.imperfections.PAPER_VIBRATION`) and the
    sensor (:data:`synthetic_images.sensor.LAB_SENSOR`: INL, saturation knee, PRNU, DSNU,
    pedestal); none for the clean world (still, linear sensor)."""
    from synthetic_images.imperfections import LAB_OPTICS, PAPER_VIBRATION
    from synthetic_images.sensor import LAB_SENSOR

    return {**LAB_OPTICS, **PAPER_VIBRATION, **LAB_SENSOR} if world_kind == "lab" else {}


def synthesize(out_dir, configs: int = 60, frames: int = 5, loads_kg=(0.0,), validation: int = 20,
               seed: int = 0, robot=None, marker_family: str = "aruco", hidden=(),
               design: str = "detmax", scale: float = 1.0, settings: RenderSettings | None = None,
               seconds_per_config: float = 8.0, render_validation: bool = True,
               workers: int = 2, force: bool = False, progress: bool = True,
               extra: dict | None = None, setup_frames: int | None = None,
               world_kind: str = "lab", calibration_frames: int | None = None) -> DatasetSummary:
    """The paper's experiment in the synthetic world, written as a dataset folder.

    ``configs`` configurations (DETMAX among those where marker-1 is visible at every
    payload, or random visible ones) are measured at every payload of ``loads_kg``, in
    measuring order (``time_s`` every ``seconds_per_config``); ``validation`` held-out
    visible configurations per payload follow (rendered when ``render_validation``).
    ``hidden`` are HiddenEffect objects planted in the true arm; ``scale`` renders with
    that fraction of the 5120 pixels per side (fast runs); ``extra`` entries go into
    dataset.json (a reduced scale also shrinks the sensor's fixed pattern:
    :func:`synthetic_images.sensor.at_scale`); ``setup_frames`` pictures per tracker set-up
    configuration. ``world_kind`` is
    the kind of world (:func:`synthetic_images.world.default_world`: "lab" keeps from the
    user what a laboratory does not know, "clean" tells the truth); ``calibration_frames``
    board pictures for the camera calibration (default 20 in a lab world, where camera.json
    is the datasheet, 0 in a clean one). The rest goes to :func:`write_dataset`. This is
    what ``elastocal synth`` and ``elastocal demo`` run. ``settings`` default: the
    renderer's, with the world's optics (:func:`world_render_defaults`).
    """
    from synthetic_images.render import scaled_camera
    from synthetic_images.sensor import at_scale
    from synthetic_images.visibility import design_configurations, visible_pool
    from synthetic_images.world import default_world

    loads = [float(m) for m in loads_kg]
    world = default_world(seed, robot=robot, marker_family=marker_family, hidden=list(hidden),
                          kind=world_kind)
    if calibration_frames is None:
        calibration_frames = DEFAULT_CALIBRATION_FRAMES if world.camera_datasheet else 0
    camera = world.camera if scale == 1 else scaled_camera(world.camera, scale)
    if settings is None:
        settings = RenderSettings(**world_render_defaults(world.kind))
    settings = settings.with_sensor(at_scale(settings.sensor, scale))  # binned fixed pattern
    rng = np.random.default_rng(seed)
    q, info = design_configurations(world, configs, rng, loads_kg=loads, method=design,
                                    progress=progress)
    n = q.shape[0]
    table = PoseTable(config_ids(n, loads), np.arange(1, n * len(loads) + 1),
                      np.tile(q, (len(loads), 1)), load_kg=np.repeat(loads, n),
                      time_s=np.arange(n * len(loads)) * seconds_per_config)
    val = None
    if validation:
        qv = visible_pool(world, validation, rng, loads_kg=loads)
        try:
            from calib.design.detmax import measuring_order

            qv = qv[measuring_order(qv)]
        except ImportError:
            pass
        nv = qv.shape[0]
        t0 = table.n * seconds_per_config
        val = PoseTable(config_ids(nv, loads, prefix="v"), np.arange(1, nv * len(loads) + 1),
                        np.tile(qv, (len(loads), 1)), load_kg=np.repeat(loads, nv),
                        time_s=t0 + np.arange(nv * len(loads)) * seconds_per_config)
    return write_dataset(
        world, table, out_dir, frames=frames, validation=val, settings=settings, camera=camera,
        seed=seed, workers=workers, force=force, progress=progress,
        render_validation=render_validation, setup_frames=setup_frames,
        calibration_frames=calibration_frames,
        extra={"design": info, "loads_kg": loads, "scale": scale, "world": world.kind,
               "hidden_effects": [h.name for h in world.truth.hidden],
               "marker_family": marker_family, **(extra or {})},
    )
