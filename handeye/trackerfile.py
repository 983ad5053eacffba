"""Reader of the laser-tracker files of a dataset (``DATASET/tracker/``; docs/TRACKER.md).

``tracker.json`` (the set-up), ``tracker_configs.csv`` (every arm configuration the tracker
measured at, configurations-table format), ``setup_configs.csv`` (the subset also
photographed by the camera, same format) and ``touches.csv`` (one SMR-centre point per row:
``config, target, feature, x_mm, y_mm, z_mm`` and optional ``n_readings``, ``label``).

Everything is validated here so that later stages can trust it: unknown keys, columns,
targets, features or configurations, sweeps whose configurations differ in more than the
swept joint, and missing set-up entries each raise one :class:`InputError` naming the file,
row and column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.tables.cells import check_width, parse_number, require_columns
from calib.tables.posetable import PoseTable, read_pose_table
from calib.utils.errors import InputError
from calib.utils.fileio import read_csv_rows, read_json
from handeye.markerframe import FEATURES

__all__ = [
    "NEST_FEATURE",
    "Sweep",
    "Target",
    "TrackerData",
    "TrackerNoise",
    "read_tracker",
]

FORMAT = "elastocal-tracker"
VERSION = 1
NEST_FEATURE = "centre"
TOUCH_COLUMNS = ("config", "target", "feature", "x_mm", "y_mm", "z_mm")
TOUCH_OPTIONAL = ("n_readings", "label")
_TOP_KEYS = {"format", "version", "smr_radius_mm", "instrument", "configs", "camera_configs",
             "points", "setup_config", "sweeps", "targets", "tracker_position_mm", "notes",
             "created_by"}
_INSTRUMENT_KEYS = {"model", "mpe_um", "mpe_um_per_m", "sigma_um", "sigma_rule", "note"}
_TARGET_KEYS = {"kind", "link", "plate_size_mm", "role", "note"}


@dataclass(frozen=True)
class TrackerNoise:
    """Point noise model: 1-sigma per coordinate ``sigma_um`` if given, else
    ``(mpe_um + mpe_um_per_m * distance_m) / 2`` -- the MPE read as a 2-sigma (95 %) bound,
    as tracker makers quote "typical" errors at half the MPE. Averaging ``n`` readings of a
    static SMR divides it by sqrt(n)."""

    mpe_um: float = 15.0
    mpe_um_per_m: float = 5.0
    sigma_um: float | None = None
    position_mm: tuple = (0.0, 0.0, 0.0)

    def sigma_mm(self, P, n_readings=1) -> np.ndarray:
        """1-sigma (mm) per coordinate of points P (n, 3) in the tracker frame."""
        P = np.atleast_2d(np.asarray(P, float))
        nr = np.broadcast_to(np.asarray(n_readings, float), (P.shape[0],))
        if self.sigma_um is not None:
            s = np.full(P.shape[0], self.sigma_um * 1e-3)
        else:
            d_m = np.linalg.norm(P - np.asarray(self.position_mm), axis=1) / 1000.0
            s = (self.mpe_um + self.mpe_um_per_m * d_m) * 1e-3 / 2.0
        return s / np.sqrt(nr)


@dataclass(frozen=True)
class Target:
    """Something the SMR touched: a marker plate (``kind`` "marker", with ``plate_size_mm``)
    or a nest (``kind`` "nest"); ``link`` is the link it is fixed to (0 = the ground)."""

    name: str
    kind: str
    link: int
    plate_size_mm: float | None = None


@dataclass(frozen=True)
class Sweep:
    """Configurations (ids, in file order) at which joint ``joint`` (1-based) alone turned."""

    joint: int
    configs: tuple[str, ...]


@dataclass(frozen=True)
class TrackerData:
    """Validated tracker measurements of one dataset.

    configs : PoseTable of every tracker configuration (no poses)
    camera_configs : ids of the configurations that were also photographed
    points : {(config, target): {feature: (n, 3) mm}} SMR centres in the tracker frame
    n_readings : same keys, (n,) readings averaged per point
    """

    path: Path
    smr_radius_mm: float
    noise: TrackerNoise
    configs: PoseTable
    camera_configs: tuple[str, ...]
    setup_config: str
    sweeps: tuple[Sweep, ...]
    targets: dict
    points: dict
    n_readings: dict
    instrument: dict = field(default_factory=dict)

    def q_rad(self, config: str) -> np.ndarray:
        """Commanded joint angles (k,) rad of a tracker configuration."""
        return self.configs.q_rad[self.configs.config.index(config)]

    def sweep(self, joint: int) -> Sweep | None:
        for s in self.sweeps:
            if s.joint == joint:
                return s
        return None

    def targets_on(self, link: int, kind: str | None = None) -> list[str]:
        return [t.name for t in self.targets.values()
                if t.link == link and (kind is None or t.kind == kind)]

    def has(self, config: str, target: str) -> bool:
        return (config, target) in self.points

    def sigma_mm(self, config: str, target: str, feature: str | None = None) -> float:
        """RMS 1-sigma (mm) of the points of a (config, target[, feature]) group."""
        grp = self.points[(config, target)]
        nr = self.n_readings[(config, target)]
        feats = [feature] if feature else list(grp)
        s = np.concatenate([self.noise.sigma_mm(grp[f], nr[f]) for f in feats])
        return float(np.sqrt(np.mean(s**2)))


def _num(v, what, path, positive=False, allow_zero=True):
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise InputError(f"'{what}' must be a finite number, got {v!r}", path=path)
    if positive and (v < 0 or (v == 0 and not allow_zero)):
        raise InputError(f"'{what}' must be {'>= 0' if allow_zero else '> 0'}, got {v}",
                         path=path)
    return float(v)


def _touch_columns(header, path) -> dict:
    """Column name -> index of touches.csv, checked for missing and unknown columns."""
    require_columns(header, TOUCH_COLUMNS, path)
    extra = [h for h in header if h not in TOUCH_COLUMNS + TOUCH_OPTIONAL]
    if extra:
        raise InputError(f"unknown column (known: {', '.join(TOUCH_COLUMNS + TOUCH_OPTIONAL)})",
                         path=path, row=0, column=extra[0])
    return {h: i for i, h in enumerate(header)}


def _touch_labels(line, col, r, path, config_ids, targets) -> tuple[str, str, str]:
    """(config, target, feature) of one touches.csv row, each checked against the set-up."""
    cfg = line[col["config"]].strip()
    tgt = line[col["target"]].strip()
    feat = line[col["feature"]].strip()
    if cfg not in config_ids:
        raise InputError(f"configuration '{cfg}' is not in the tracker configurations "
                         "table", path=path, row=r, column="config")
    if tgt not in targets:
        raise InputError(f"target '{tgt}' is not declared in tracker.json 'targets' "
                         f"(declared: {', '.join(sorted(targets))})",
                         path=path, row=r, column="target")
    kind = targets[tgt].kind
    allowed = FEATURES if kind == "marker" else (NEST_FEATURE,)
    if feat not in allowed:
        raise InputError(f"feature '{feat}' does not fit {kind} target '{tgt}' "
                         f"(expected {', '.join(allowed)})", path=path, row=r,
                         column="feature")
    return cfg, tgt, feat


def _n_readings(line, col, r, path) -> float:
    """Readings averaged in one touch (1 when the column is absent or empty)."""
    if "n_readings" not in col or not line[col["n_readings"]].strip():
        return 1.0
    nr = parse_number(line[col["n_readings"]].strip(), path, r, "n_readings", finite=False)
    if not (nr >= 1 and math.isfinite(nr)):
        raise InputError("n_readings must be >= 1", path=path, row=r, column="n_readings")
    return nr


def _read_touches(path: Path, config_ids: set, targets: dict):
    header, rows = read_csv_rows(path, "tracker points file")
    col = _touch_columns(header, path)
    groups: dict = {}
    reads: dict = {}
    for r, line in enumerate(rows, start=1):
        check_width(line, header, path, r)
        cfg, tgt, feat = _touch_labels(line, col, r, path, config_ids, targets)
        xyz = [parse_number(line[col[c]].strip(), path, r, c) for c in ("x_mm", "y_mm", "z_mm")]
        nr = _n_readings(line, col, r, path)
        groups.setdefault((cfg, tgt), {}).setdefault(feat, []).append(xyz)
        reads.setdefault((cfg, tgt), {}).setdefault(feat, []).append(nr)
    if not groups:
        raise InputError("no data rows", path=path)
    points = {k: {f: np.asarray(v, float) for f, v in g.items()} for k, g in groups.items()}
    nread = {k: {f: np.asarray(v, float) for f, v in g.items()} for k, g in reads.items()}
    for (cfg, tgt), g in points.items():
        if targets[tgt].kind == "nest" and len(g[NEST_FEATURE]) != 1:
            raise InputError(f"nest '{tgt}' has {len(g[NEST_FEATURE])} points at configuration "
                             f"'{cfg}' (one averaged reading per nest and configuration)",
                             path=path)
    return points, nread


def _read_meta(jpath: Path) -> dict:
    """tracker.json as a dict: format, version, known keys, the required keys present."""
    meta = read_json(jpath, "tracker description")
    if not isinstance(meta, dict):
        raise InputError("expected a JSON object", path=jpath)
    if meta.get("format") != FORMAT:
        raise InputError(f"'format' must be \"{FORMAT}\"", path=jpath)
    if meta.get("version") != VERSION:
        raise InputError(f"unsupported version {meta.get('version')!r} (this reader: {VERSION})",
                         path=jpath)
    extra = sorted(set(meta) - _TOP_KEYS)
    if extra:
        raise InputError(f"unknown key(s) {extra}", path=jpath)
    for key in ("smr_radius_mm", "configs", "points", "setup_config", "sweeps", "targets"):
        if key not in meta:
            raise InputError(f"missing key '{key}'", path=jpath)
    return meta


def _instrument(meta: dict, jpath: Path) -> tuple[dict, TrackerNoise]:
    """The 'instrument' object and the noise model it and 'tracker_position_mm' give."""
    inst = meta.get("instrument", {}) or {}
    if not isinstance(inst, dict) or set(inst) - _INSTRUMENT_KEYS:
        raise InputError(f"'instrument' must be an object with keys among "
                         f"{sorted(_INSTRUMENT_KEYS)}", path=jpath)
    sig = inst.get("sigma_um")
    pos = meta.get("tracker_position_mm", [0.0, 0.0, 0.0])
    if not (isinstance(pos, list) and len(pos) == 3):
        raise InputError("'tracker_position_mm' must be a list of 3 numbers", path=jpath)
    noise = TrackerNoise(
        mpe_um=_num(inst.get("mpe_um", 15.0), "instrument.mpe_um", jpath, positive=True),
        mpe_um_per_m=_num(inst.get("mpe_um_per_m", 5.0), "instrument.mpe_um_per_m", jpath,
                          positive=True),
        sigma_um=None if sig is None else _num(sig, "instrument.sigma_um", jpath, True, False),
        position_mm=tuple(_num(v, "tracker_position_mm", jpath) for v in pos),
    )
    return inst, noise


def _camera_configs(folder: Path, meta: dict, configs: PoseTable, k) -> tuple[str, ...]:
    """Ids of the photographed configurations: a subset of the tracker configurations, with
    the same joint angles."""
    if not meta.get("camera_configs"):
        return ()
    cpath = folder / str(meta["camera_configs"])
    cam = read_pose_table(cpath, k=k, require_poses=False, allow_pose_columns=False)
    ids = set(configs.config)
    for i, c in enumerate(cam.config):
        if c not in ids:
            raise InputError(f"configuration '{c}' is not in {meta['configs']}",
                             path=cpath, row=i + 1, column="config")
        j = configs.config.index(c)
        if not np.allclose(cam.q_rad[i], configs.q_rad[j], atol=1e-9):
            raise InputError(f"configuration '{c}' has other joint angles than in "
                             f"{meta['configs']}", path=cpath, row=i + 1)
    return cam.config


def _plate_size(name: str, t: dict, markers, jpath: Path) -> float:
    """Plate side (mm) of a marker target: its ``plate_size_mm``, else the marker's size."""
    plate = None
    if markers is not None:
        try:
            mdef = markers.by_role(name)
        except InputError:
            raise InputError(f"marker target '{name}' is not a marker role in the "
                             "marker definitions (expected e.g. marker-1, marker-2)",
                             path=jpath) from None
        plate = mdef.size_mm
    if "plate_size_mm" in t:
        plate = _num(t["plate_size_mm"], f"targets.{name}.plate_size_mm", jpath, True, False)
    if plate is None:
        raise InputError(f"marker target '{name}': 'plate_size_mm' missing", path=jpath)
    return plate


def _targets(tj, k: int, markers, jpath: Path) -> dict:
    """{name: Target} from tracker.json 'targets' (links 0..k)."""
    if not isinstance(tj, dict) or not tj:
        raise InputError("'targets' must be a non-empty object {name: {...}}", path=jpath)
    targets = {}
    for name, t in tj.items():
        if not isinstance(t, dict) or set(t) - _TARGET_KEYS:
            raise InputError(f"target '{name}': expected keys among {sorted(_TARGET_KEYS)}",
                             path=jpath)
        kind = t.get("kind")
        if kind not in ("marker", "nest"):
            raise InputError(f"target '{name}': 'kind' must be \"marker\" or \"nest\"", path=jpath)
        link = t.get("link")
        if isinstance(link, bool) or not isinstance(link, int) or not 0 <= link <= k:
            raise InputError(f"target '{name}': 'link' must be an integer 0..{k} "
                             "(0 = fixed to the ground)", path=jpath)
        plate = _plate_size(name, t, markers, jpath) if kind == "marker" else None
        targets[name] = Target(name, kind, link, plate)
    return targets


def _sweep(s, configs: PoseTable, setup: str, seen: set, table_name, jpath: Path) -> Sweep:
    """One entry of tracker.json 'sweeps': a joint not swept before, known configurations
    that include the set-up and differ from it in that joint only."""
    kk = configs.k
    if not isinstance(s, dict) or set(s) - {"joint", "configs", "note"}:
        raise InputError("each sweep must be an object {joint, configs}", path=jpath)
    j = s.get("joint")
    if isinstance(j, bool) or not isinstance(j, int) or not 1 <= j <= kk:
        raise InputError(f"sweep joint must be an integer 1..{kk}, got {j!r}", path=jpath)
    if j in seen:
        raise InputError(f"two sweeps of joint {j}", path=jpath)
    seen.add(j)
    cl = s.get("configs")
    if not isinstance(cl, list) or not cl:
        raise InputError(f"sweep of joint {j}: 'configs' must be a non-empty list", path=jpath)
    cl = [str(c) for c in cl]
    for c in cl:
        if c not in configs.config:
            raise InputError(f"sweep of joint {j}: configuration '{c}' is not in "
                             f"{table_name}", path=jpath)
    if len(set(cl)) != len(cl):
        raise InputError(f"sweep of joint {j} lists a configuration twice", path=jpath)
    if setup not in cl:
        raise InputError(f"sweep of joint {j} must include the set-up configuration "
                         f"'{setup}' (its reference)", path=jpath)
    q0 = configs.q_rad[configs.config.index(setup)]
    for c in cl:
        q = configs.q_rad[configs.config.index(c)]
        diff = np.abs(q - q0) > math.radians(1e-6)
        diff[j - 1] = False
        if np.any(diff):
            jj = int(np.argmax(diff)) + 1
            raise InputError(f"sweep of joint {j}: configuration '{c}' differs from the "
                             f"set-up configuration in joint {jj} (only joint {j} may move)",
                             path=jpath)
    return Sweep(j, tuple(cl))


def _sweeps(sw, configs: PoseTable, setup: str, table_name, jpath: Path) -> tuple[Sweep, ...]:
    if not isinstance(sw, list):
        raise InputError("'sweeps' must be a list of {joint, configs}", path=jpath)
    seen: set = set()
    return tuple(_sweep(s, configs, setup, seen, table_name, jpath) for s in sw)


def read_tracker(folder, k: int | None = None, markers=None) -> TrackerData:
    """Read and validate ``folder/tracker.json`` and the files it names.

    k : the robot's joint count (the configuration tables must match it)
    markers : optional marker definitions (e.g. a ``vision.MarkerSet``: anything whose
        ``by_role(role)`` returns a definition with ``.size_mm`` or raises InputError);
        marker targets must be roles in it, and a plate without ``plate_size_mm`` takes the
        marker's ``size_mm``
    """
    folder = Path(folder)
    jpath = folder / "tracker.json"
    if not folder.is_dir():
        raise InputError("tracker folder not found (docs/TRACKER.md describes its files)",
                         path=folder)
    meta = _read_meta(jpath)
    r_smr = _num(meta["smr_radius_mm"], "smr_radius_mm", jpath, positive=True)
    inst, noise = _instrument(meta, jpath)
    configs = read_pose_table(folder / str(meta["configs"]), k=k, require_poses=False,
                              allow_pose_columns=False)
    cam_ids = _camera_configs(folder, meta, configs, k)
    setup = str(meta["setup_config"])
    if setup not in configs.config:
        raise InputError(f"setup_config '{setup}' is not in {meta['configs']}", path=jpath)
    targets = _targets(meta["targets"], configs.k, markers, jpath)
    sweeps = _sweeps(meta["sweeps"], configs, setup, meta["configs"], jpath)
    points, nread = _read_touches(folder / str(meta["points"]), set(configs.config), targets)
    return TrackerData(
        path=folder,
        smr_radius_mm=r_smr,
        noise=noise,
        configs=configs,
        camera_configs=cam_ids,
        setup_config=setup,
        sweeps=sweeps,
        targets=targets,
        points=points,
        n_readings=nread,
        instrument=dict(inst),
    )
