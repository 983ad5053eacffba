"""What a stage of ``elastocal run`` sees: the :class:`StageContext`, and the contract of a
stage (:class:`StagePlan`).

A stage is a module of :mod:`pipeline.stages` with ``plan(ctx) -> StagePlan | None``. The
plan holds the parts of the stage's fingerprint (digests of what it reads, its settings)
and ``run(work_dir) -> (summary, outputs)``, the work: it writes its files into
``work_dir`` and returns a JSON-able ``summary`` (with a one-line ``headline``) and its
``outputs`` (name -> path relative to ``work_dir``). ``None`` means the stage is off.
``published`` names outputs that also get a copy in the run folder (``report.html``).

The context owns three kinds of state, all only ever added to:

- what the dataset holds (manifest, robot, configuration tables): read on first use, then
  fixed (the objects are frozen dataclasses), and the content digests of its files
  (:attr:`StageContext.digests`, remembered in the run folder);
- the records of the stages done so far. Only the driver (:func:`pipeline.run.run_pipeline`)
  adds one, through :meth:`StageContext.commit` (a stage that ran: the one place where its
  outputs become the committed ones) or :meth:`StageContext.reuse` (a cached stage).
  Readers of a stage's outputs (:meth:`~StageContext.pose_table`,
  :meth:`~StageContext.transforms`, :meth:`~StageContext.fits`, ...) load the committed
  files once per record and hand out the same (frozen) objects afterwards;
- which records the current stage read (:meth:`StageContext.begin` starts a stage): every
  access to an earlier stage's record notes its digest, and the commit writes them into
  ``stage.json`` as the stage's "upstream", which :func:`pipeline.cache.cached` checks --
  so a stage that reads an earlier one is invalidated by its re-run even if its
  fingerprint forgot it.

The commit protocol (:mod:`pipeline.rundir`): :meth:`StageContext.work_dir` gives a new
temporary folder next to the stage's final one; :meth:`StageContext.commit` hashes what the
stage wrote there, writes ``stage.json`` last and swaps the folder into place.
"""

from __future__ import annotations

import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from calib.utils.fileio import read_json
from pipeline import cache, rundir
from pipeline.handeye_file import read_transforms
from pipeline.options import RunOptions
from pipeline.parallel import Executor


@dataclass(frozen=True)
class StagePlan:
    """A stage, ready to run: ``fingerprint`` (JSON-able parts: input digests and settings),
    ``run(work_dir) -> (summary, outputs)`` and ``published`` (output key -> file name in
    the run folder that gets a copy of it) (see the module docstring)."""

    fingerprint: dict
    run: Callable[[Path], tuple[dict, dict]]
    published: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class DatasetFiles:
    """The files of a dataset folder as its manifest (``dataset.json``, optional) names
    them (docs/DATASET.md)."""

    folder: Path
    manifest: Mapping

    @classmethod
    def open(cls, folder) -> DatasetFiles:
        folder = Path(folder)
        p = folder / "dataset.json"
        manifest = read_json(p, "dataset manifest") if p.is_file() else {}
        return cls(folder, types.MappingProxyType(manifest))

    def path(self, key: str, default: str) -> Path:
        """``folder / manifest[key]``, or ``folder / default`` when the manifest is silent."""
        return self.folder / self.manifest.get(key, default)

    @property
    def robot(self) -> Path:
        return self.path("robot", "robot.toml")

    @property
    def camera(self) -> Path:
        return self.path("camera", "camera.json")

    @property
    def calibration(self) -> tuple[Path | None, Path | None]:
        """The camera-calibration board file and images folder (manifest ``calibration``:
        ``{"board": ..., "images": ...}``, default ``calibration/board.json`` and
        ``calibration/images``), or (None, None) when the dataset has none."""
        spec = self.manifest.get("calibration") or {}
        board = self.folder / spec.get("board", "calibration/board.json")
        images = self.folder / spec.get("images", "calibration/images")
        if board.is_file() and images.is_dir():
            return board, images
        return None, None

    @property
    def configs(self) -> Path:
        return self.path("configs", "configs.csv")

    @property
    def validation_configs(self) -> Path:
        return self.path("validation_configs", "validation_configs.csv")

    @property
    def setup(self) -> Path:
        return self.path("setup", "setup.json")

    @property
    def tracker(self) -> Path:
        return self.path("tracker", "tracker")

    @property
    def validation_images(self) -> bool:
        """False when the held-out configurations were deliberately not photographed
        (synthetic datasets validated on the true arm only)."""
        return self.manifest.get("validation_images") is not False


@dataclass(frozen=True)
class ConfigurationTables:
    """The dataset's configuration tables: ``calibration`` (configs.csv) and ``validation``
    (validation_configs.csv, or None); poses optional (:class:`calib.tables.posetable.PoseTable`)."""

    calibration: object
    validation: object | None


@dataclass(frozen=True)
class Fits:
    """The models of the identify stage.

    per_method : method -> payload (kg) -> :class:`calib.calibration.Calibration`, in the
        order of the identify summary
    joint : the joint fit across payloads (``payload`` effect), or None
    """

    per_method: Mapping
    joint: object | None


class StageContext:
    """Shared state of one run: paths, options, executor, the dataset, and the records and
    outputs of the stages done so far (see the module docstring for who may change what)."""

    def __init__(self, dataset: Path, out: Path, options: RunOptions, executor: Executor):
        self.dataset = Path(dataset)
        self.out = Path(out)
        self.options = options
        self.executor = executor
        self.digests = cache.FileDigests(self.out / cache.DIGESTS_NAME)
        self._records: dict[str, cache.StageRecord] = {}
        self._loaded: dict[tuple, object] = {}
        self._current: str | None = None
        self._reads: dict[str, dict[str, str]] = {}
        self._work: dict[str, Path] = {}

    # ------------------------------------------------------------------ the dataset
    @cached_property
    def files(self) -> DatasetFiles:
        return DatasetFiles.open(self.dataset)

    @property
    def manifest(self) -> Mapping:
        return self.files.manifest

    @cached_property
    def robot(self):
        """The nominal :class:`calib.robot.nominal.Robot` of the dataset."""
        from calib.robot.nominal import load_robot

        return load_robot(self.files.robot)

    @cached_property
    def configurations(self) -> ConfigurationTables:
        from calib.tables.posetable import read_pose_table

        k = self.robot.k
        cfg = read_pose_table(self.files.configs, k=k, require_poses=False)
        vpath = self.files.validation_configs
        val = read_pose_table(vpath, k=k, require_poses=False) if vpath.is_file() else None
        return ConfigurationTables(cfg, val)

    # ------------------------------------------------------------------ stage records
    @property
    def records(self) -> tuple[cache.StageRecord, ...]:
        """Records of the stages done so far, in run order."""
        return tuple(self._records.values())

    def begin(self, name: str) -> None:
        """Stage ``name`` is being planned (and run): note what it reads from now on."""
        self._current = name
        self._reads[name] = {}

    def _note_read(self, rec: cache.StageRecord) -> None:
        if self._current is not None and rec.name != self._current:
            self._reads[self._current][rec.name] = rec.digest

    def record(self, name: str) -> cache.StageRecord:
        rec = self._records.get(name)
        if rec is None:
            raise RuntimeError(f"stage '{name}' has not run yet in this run")
        self._note_read(rec)
        return rec

    def record_digests(self) -> dict[str, str]:
        """Stage name -> digest of its record, for every stage done so far."""
        return {name: rec.digest for name, rec in self._records.items()}

    def has_run(self, name: str) -> bool:
        if name in self._records:
            self._note_read(self._records[name])
            return True
        return False

    def digest_of_stage(self, name: str) -> str:
        """Digest of a done stage's record ('' when it did not run, e.g. the lab switched
        off): what a later stage's fingerprint holds of it."""
        return self.record(name).digest if self.has_run(name) else ""

    def summary(self, name: str) -> dict:
        return self.record(name).summary

    def stage_dir(self, name: str) -> Path:
        """Folder of a stage's committed outputs."""
        return self.out / name

    def output_path(self, name: str, key: str) -> Path:
        """Committed output ``key`` of stage ``name`` (a key of its ``outputs``)."""
        return self.stage_dir(name) / self.record(name).outputs[key]

    def has_output(self, name: str, key: str) -> bool:
        return self.has_run(name) and key in self.record(name).outputs

    def work_dir(self, name: str) -> Path:
        """A new, empty temporary folder the running stage writes into."""
        d = rundir.new_stage_dir(self.out, name)
        self._work[name] = d
        return d

    def commit(self, name: str, fingerprint: str, settings: dict, t0: float, summary: dict,
               outputs: dict) -> cache.StageRecord:
        """Make the outputs a stage wrote into :meth:`work_dir` the committed ones: hash
        them, write ``stage.json`` last, swap the folder into place, and record them."""
        work = self._work.pop(name)
        rec = cache.record(work, name, fingerprint, settings, t0, summary, outputs,
                           self._reads.get(name, {}))
        rundir.swap_into_place(work, self.stage_dir(name))
        self._records[name] = rec
        self._current = None
        return rec

    def discard(self, name: str) -> None:
        """Delete the temporary folder of a stage that did not finish."""
        work = self._work.pop(name, None)
        if work is not None:
            rundir.discard(work)
        self._current = None

    def reuse(self, rec: cache.StageRecord) -> None:
        """Take a cached stage's committed outputs as they are."""
        self._records[rec.name] = rec
        self._current = None

    # ------------------------------------------------------------------ loaded outputs
    def _load(self, name: str, what: str, load: Callable[[], object]):
        key = (name, what, self.record(name).digest)
        if key not in self._loaded:
            self._loaded[key] = load()
        return self._loaded[key]

    def camera(self):
        """The camera of the intrinsics stage (calibrated, or the dataset's camera.json):
        the one every later stage uses (:class:`vision.camera.Camera`)."""
        from vision.camera import Camera

        return self._load("intrinsics", "camera", lambda: Camera.load(
            self.output_path("intrinsics", "camera")))

    def transforms(self):
        """``^cT_0`` and ``^KT_m1`` of the hand-eye stage (:class:`handeye.result.HandEyeTransforms`)."""
        return self._load("handeye", "transforms", lambda: read_transforms(
            self.output_path("handeye", "handeye"), self.robot.k))

    def pose_table(self):
        """The measured calibration pose table of the poses stage."""
        from calib.tables.posetable import read_pose_table

        return self._load("poses", "poses", lambda: read_pose_table(
            self.output_path("poses", "poses"), k=self.robot.k))

    def validation_table(self):
        """The measured held-out pose table of the poses stage, or None."""
        from calib.tables.posetable import read_pose_table

        if not self.has_output("poses", "validation"):
            return None
        return self._load("poses", "validation", lambda: read_pose_table(
            self.output_path("poses", "validation"), k=self.robot.k))

    def fits(self) -> Fits:
        """The models the identify stage saved."""
        return self._load("identify", "fits", self._read_fits)

    def _read_fits(self) -> Fits:
        from calib.calibration import Calibration

        per_method: dict[str, dict[float, Calibration]] = {}
        joint = None
        for f in self.summary("identify")["fits"]:
            if "path" not in f:
                continue
            cal = Calibration.load(self.stage_dir("identify") / f["path"])
            if f["load_kg"] is None:
                joint = cal
            else:
                per_method.setdefault(f["method"], {})[float(f["load_kg"])] = cal
        return Fits(per_method, joint)
