"""Which markers the camera sees in which configuration: field of view, facing, depth, and
occlusion by the arm's own links and by the other marker's plate.

The arm is modelled as capsules (cylinders with round ends) along its links, placed by the
*true* kinematics of the world (the simulator must not render a marker the real arm would
hide): one capsule per non-zero link offset between consecutive joint-frame origins, an
end body carrying marker-1 (along x of the last frame) and a pedestal under the base.
A marker counts as occluded when any of the lines of sight from the camera centre to a
3 x 3 grid of points on its black square (corners included) passes through a capsule.

Two ray tests give the same answer: the default, exact for capsules and vectorised over
configurations (minimum distance between the sight segment and the capsule axis below
the radius), and ``method="trimesh"`` that casts the same rays against triangle meshes of
the capsules (``trimesh.creation.capsule``, ``ray.intersects_any``), for cross-checking or
for other link meshes; it is ~100x slower.

Visibility is judged on the true arm at every payload in ``loads_kg`` (the elastic sag
moves the marker); :func:`visible_mask` is a ``mask`` for ``calib.design.detmax``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from calib.tables.posetable import PoseTable
from calib.utils.errors import InputError

log = logging.getLogger(__name__)

__all__ = [
    "ArmGeometry",
    "VisibilityReport",
    "arm_capsules",
    "design_configurations",
    "segment_capsule_hit",
    "visibility",
    "visible_mask",
    "visible_pool",
]


@dataclass(frozen=True)
class ArmGeometry:
    """Sizes (mm) of the capsule model of the arm."""

    link_radius_mm: float = 22.0
    end_body_length_mm: float = 60.0
    end_body_radius_mm: float = 18.0
    pedestal_radius_mm: float = 60.0
    pedestal_height_mm: float = 300.0
    min_link_mm: float = 1e-6


def arm_capsules(world, table: PoseTable, geometry: ArmGeometry | None = None):
    """Capsules of the true arm per configuration.

    Returns ``(A, B, radius, names)``: A, B (n, L, 3) axis end points in the base frame (mm),
    radius (L,), names (L,) such as ``"link 3-5"``, ``"end body"``, ``"pedestal"``.
    """
    g = geometry or ArmGeometry()
    frames = world.truth.frame_poses(table)  # (n, k+1, 4, 4)
    n, kp1 = frames.shape[:2]
    origins = frames[:, :, :3, 3]
    # link segments between consecutive *distinct* frame origins (pairs of joints with
    # a = d = 0 share an origin); decide on the nominal offsets so that L is fixed
    r = world.robot
    lengths = np.abs(r.a_mm) + np.abs(r.d_mm)
    A, B, names = [], [], []
    start = 0
    for i in range(r.k):
        if lengths[i] > g.min_link_mm:
            A.append(origins[:, start])
            B.append(origins[:, i + 1])
            names.append(f"link {start}-{i + 1}")
            start = i + 1
    radius = [g.link_radius_mm] * len(A)
    T_0_K = frames[:, -1] @ r.T_K_tool
    A.append(T_0_K[:, :3, 3])
    B.append(T_0_K[:, :3, 3] + g.end_body_length_mm * T_0_K[:, :3, 0])
    names.append("end body")
    radius.append(g.end_body_radius_mm)
    base = np.zeros((n, 3))
    A.append(base - [0.0, 0.0, g.pedestal_radius_mm])
    B.append(base - [0.0, 0.0, g.pedestal_height_mm])
    names.append("pedestal")
    radius.append(g.pedestal_radius_mm)
    return np.stack(A, axis=1), np.stack(B, axis=1), np.asarray(radius), tuple(names)


def _segment_distance(P0, P1, Q0, Q1):
    """Minimum distance between segments [P0, P1] and [Q0, Q1] (arrays (..., 3) broadcast)."""
    d1 = P1 - P0
    d2 = Q1 - Q0
    r = P0 - Q0
    a = np.einsum("...i,...i", d1, d1)
    e = np.einsum("...i,...i", d2, d2)
    f = np.einsum("...i,...i", d2, r)
    c = np.einsum("...i,...i", d1, r)
    b = np.einsum("...i,...i", d1, d2)
    denom = a * e - b * b
    tiny = 1e-12
    a_s = np.maximum(a, tiny)
    e_s = np.maximum(e, tiny)
    s = np.where(denom > tiny * np.maximum(a * e, tiny),
                 np.clip((b * f - c * e) / np.maximum(denom, tiny), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_s
    # clamp t and recompute s (Ericson, Real-Time Collision Detection, 5.1.9)
    s = np.where(t < 0.0, np.clip(-c / a_s, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a_s, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    diff = P0 + s[..., None] * d1 - (Q0 + t[..., None] * d2)
    return np.linalg.norm(diff, axis=-1)


def segment_capsule_hit(P0, P1, A, B, radius):
    """Whether segments [P0, P1] pass through capsules (axis [A, B], ``radius``);
    all arguments broadcast, returns bool."""
    return _segment_distance(P0, P1, A, B) < radius


def _marker_points(size_mm: float, grid: int = 3) -> np.ndarray:
    h = size_mm / 2.0
    t = np.linspace(-h, h, grid)
    X, Y = np.meshgrid(t, t)
    return np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])


@dataclass(frozen=True)
class VisibilityReport:
    """Per configuration (rows) and marker (columns, in ``marker_ids`` order).

    in_view : all four corners inside the image (with the margin) and in front of the camera
    facing : printed face towards the camera with tilt below ``max_tilt_deg``
    depth_ok : marker centre depth inside ``depth_range_mm``
    occluded : a line of sight to the marker is blocked by a link; ``occluder`` names it
    visible : in_view & facing & depth_ok & ~occluded
    depth_mm, tilt_deg, side_px : geometry (mean projected side length in px)
    """

    config: tuple[str, ...]
    marker_ids: tuple[int, ...]
    roles: tuple[str, ...]
    in_view: np.ndarray
    facing: np.ndarray
    depth_ok: np.ndarray
    occluded: np.ndarray
    occluder: np.ndarray
    depth_mm: np.ndarray
    tilt_deg: np.ndarray
    side_px: np.ndarray

    @property
    def visible(self) -> np.ndarray:
        return self.in_view & self.facing & self.depth_ok & ~self.occluded

    def column(self, role_or_id) -> int:
        if role_or_id in self.roles:
            return self.roles.index(role_or_id)
        if role_or_id in self.marker_ids:
            return self.marker_ids.index(role_or_id)
        raise InputError(f"no marker '{role_or_id}' in the visibility report")

    def reason(self, i: int, j: int) -> str:
        """Why marker column j is not visible in row i ("visible" when it is)."""
        why = []
        if not self.in_view[i, j]:
            why.append("outside the field of view")
        if not self.facing[i, j]:
            why.append(f"tilted {self.tilt_deg[i, j]:.0f} deg")
        if not self.depth_ok[i, j]:
            why.append(f"at {self.depth_mm[i, j]:.0f} mm")
        if self.occluded[i, j]:
            why.append(f"hidden by the {self.occluder[i, j]}")
        return "; ".join(why) or "visible"

    def rows(self) -> list[dict]:
        """One dict per configuration and marker (for CSV/JSON reports)."""
        out = []
        for i, c in enumerate(self.config):
            for j, mid in enumerate(self.marker_ids):
                out.append({
                    "config": c, "marker_id": mid, "role": self.roles[j],
                    "visible": bool(self.visible[i, j]), "in_view": bool(self.in_view[i, j]),
                    "facing": bool(self.facing[i, j]), "occluded": bool(self.occluded[i, j]),
                    "occluder": self.occluder[i, j], "depth_mm": float(self.depth_mm[i, j]),
                    "tilt_deg": float(self.tilt_deg[i, j]), "side_px": float(self.side_px[i, j]),
                    "reason": self.reason(i, j),
                })
        return out


def visibility(world, table: PoseTable, margin_px: float = 40.0, max_tilt_deg: float = 60.0,
               depth_range_mm=(250.0, 800.0), geometry: ArmGeometry | None = None,
               method: str = "capsule", grid: int = 3) -> VisibilityReport:
    """Visibility of marker-1 and marker-2 in every configuration of ``table`` (its loads
    are used for the true arm). ``margin_px`` is in pixels of the world's camera."""
    if method not in ("capsule", "trimesh"):
        raise InputError(f"unknown occlusion method '{method}' (capsule or trimesh)")
    markers = [world.markers.by_role("marker-1"), world.markers.by_role("marker-2")]
    n = table.n
    T_0_c = world.T_0_c
    cam_centre = T_0_c[:3, 3]
    T_0_8 = world.T_0_8(table)
    poses_0 = [T_0_8 @ world.T_K_m1, np.broadcast_to(world.T_0_m2, (n, 4, 4))]
    A, B, rad, names = arm_capsules(world, table, geometry)
    cols = {k: [] for k in ("in_view", "facing", "depth_ok", "occ", "who", "depth", "tilt", "side")}
    for m, T_0_m in zip(markers, poses_0):
        g = world.view_geometry(world.T_c_0 @ T_0_m, m.size_mm, margin_px=margin_px)
        cols["in_view"].append(g["in_view"])
        cols["facing"].append(g["facing"] & (g["tilt_deg"] < max_tilt_deg))
        cols["depth_ok"].append((g["depth_mm"] > depth_range_mm[0]) & (g["depth_mm"] < depth_range_mm[1]))
        cols["depth"].append(g["depth_mm"])
        cols["tilt"].append(g["tilt_deg"])
        cols["side"].append(g["side_px"])
        pts = np.einsum("nij,pj->npi", T_0_m[:, :3, :3], _marker_points(m.size_mm, grid)) \
            + T_0_m[:, None, :3, 3]  # (n, p, 3)
        # sight segment from the camera to 1 mm short of the marker point
        d = pts - cam_centre
        ends = pts - d / np.linalg.norm(d, axis=-1, keepdims=True) * 1.0
        if method == "capsule":
            hit = segment_capsule_hit(cam_centre, ends[:, :, None, :], A[:, None], B[:, None],
                                      rad[None, None, :])  # (n, p, L)
        else:
            hit = _trimesh_hits(cam_centre, ends, A, B, rad)
        occ = hit.any(axis=(1, 2))
        first = np.argmax(hit.any(axis=1), axis=1)
        who = np.where(occ, np.asarray(names, dtype=object)[first], "")
        # the other marker's plate (printed square plus its white margin) can hide it too;
        # vision needs the marker's own white margin clear, so test a wider, finer grid
        wide = np.einsum("nij,pj->npi", T_0_m[:, :3, :3],
                         _marker_points(PLATE_FACTOR * m.size_mm, 7)) + T_0_m[:, None, :3, 3]
        dw = wide - cam_centre
        wide_ends = wide - dw / np.linalg.norm(dw, axis=-1, keepdims=True) * 1.0
        for other, T_0_o in zip(markers, poses_0):
            if other is m:
                continue
            plate = _plate_hits(cam_centre, wide_ends, T_0_o, PLATE_FACTOR * other.size_mm / 2.0)
            who = np.where(~occ & plate, f"{other.role} plate", who)
            occ = occ | plate
        cols["occ"].append(occ)
        cols["who"].append(who)
    st = {k: np.column_stack(v) for k, v in cols.items()}
    return VisibilityReport(
        config=table.config, marker_ids=tuple(m.id for m in markers),
        roles=tuple(m.role for m in markers), in_view=st["in_view"], facing=st["facing"],
        depth_ok=st["depth_ok"], occluded=st["occ"], occluder=st["who"], depth_mm=st["depth"],
        tilt_deg=st["tilt"], side_px=st["side"],
    )


#: side of a marker's plate relative to its black square (white margin included)
PLATE_FACTOR = 1.4


def _plate_hits(origin, ends, T_0_plate, half_mm: float) -> np.ndarray:
    """(n,) whether any sight segment origin -> ends[i, p] crosses the square plate of
    half-size ``half_mm`` in the z=0 plane of ``T_0_plate[i]``."""
    R = T_0_plate[:, :3, :3]
    c = T_0_plate[:, :3, 3]
    nrm = R[:, :, 2]
    d = ends - origin  # (n, p, 3)
    denom = np.einsum("npk,nk->np", d, nrm)
    num = np.einsum("nk,nk->n", c - origin, nrm)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / denom
    X = origin + t[..., None] * d - c[:, None, :]
    u = np.einsum("npk,nk->np", X, R[:, :, 0])
    v = np.einsum("npk,nk->np", X, R[:, :, 1])
    hit = (np.abs(denom) > 1e-12) & (t > 0) & (t < 1) & (np.abs(u) <= half_mm) \
        & (np.abs(v) <= half_mm)
    return hit.any(axis=1)


def _trimesh_hits(origin, ends, A, B, rad):
    """Same test as the capsule one, by ray casting against capsule meshes (n, p, L)."""
    import trimesh

    from calib.utils import se3

    n, p = ends.shape[:2]
    L = A.shape[1]
    out = np.zeros((n, p, L), dtype=bool)
    d = ends - origin
    length = np.linalg.norm(d, axis=-1)
    dirs = (d / length[..., None]).reshape(-1, 3)
    for j in range(L):
        for i in range(n):
            axis = B[i, j] - A[i, j]
            h = float(np.linalg.norm(axis))
            z = axis / h if h > 0 else np.array([0.0, 0.0, 1.0])
            x = np.cross(z, [1.0, 0.0, 0.0])
            if np.linalg.norm(x) < 1e-6:
                x = np.cross(z, [0.0, 1.0, 0.0])
            x /= np.linalg.norm(x)
            # trimesh's capsule is centred on the origin (whatever its docstring says)
            T = se3.make_T(np.column_stack([x, np.cross(z, x), z]), (A[i, j] + B[i, j]) / 2)
            mesh = trimesh.creation.capsule(height=max(h, 1e-6), radius=float(rad[j]),
                                            count=[32, 32], transform=T)
            o = np.broadcast_to(origin, (p, 3))
            locs, ray_idx, _ = mesh.ray.intersects_location(o, dirs[i * p:(i + 1) * p],
                                                            multiple_hits=False)
            if len(ray_idx):
                dist = np.linalg.norm(locs - origin, axis=1)
                ok = dist < length[i, ray_idx]
                out[i, ray_idx[ok], j] = True
            inside = mesh.contains(o[:1]) if mesh.is_watertight else np.zeros(1, bool)
            if inside[0]:
                out[i, :, j] = True
    return out


def _table(q_rad, load_kg) -> PoseTable:
    q = np.atleast_2d(q_rad)
    n = q.shape[0]
    return PoseTable(tuple(f"q{i}" for i in range(n)), np.arange(n), q, load_kg=load_kg)


def visible_mask(world, q_rad, loads_kg=(0.0,), roles=("marker-1",), **kw) -> np.ndarray:
    """Boolean (n,): the markers of ``roles`` are visible in configuration q (n, k) rad at
    every payload of ``loads_kg``. Keyword arguments go to :func:`visibility`."""
    q = np.atleast_2d(np.asarray(q_rad, dtype=float))
    ok = np.ones(q.shape[0], dtype=bool)
    for load in loads_kg:
        rep = visibility(world, _table(q, float(load)), **kw)
        for role in roles:
            ok &= rep.visible[:, rep.column(role)]
    return ok


def visible_pool(world, n: int, rng=None, loads_kg=(0.0,), roles=("marker-1",),
                 margin: float = 0.0, max_tries: int = 200, **kw) -> np.ndarray:
    """``n`` random configurations (n, k) rad inside the joint limits with the markers of
    ``roles`` visible at every load (InputError if they are too rare)."""
    rng = np.random.default_rng(rng)
    robot = world.robot
    got, total, drawn = [], 0, 0
    batch = max(4 * n, 512)
    for _ in range(max_tries):
        q = robot.random_configurations(batch, rng, margin=margin)
        drawn += batch
        ok = visible_mask(world, q, loads_kg, roles, **kw)
        got.append(q[ok])
        total += int(ok.sum())
        if total >= n:
            return np.vstack(got)[:n]
    raise InputError(f"only {total} of {drawn} random configurations show {', '.join(roles)}; "
                     f"cannot find {n} (is the camera looking at the workspace?)")


def design_configurations(world, n: int, rng=None, loads_kg=(0.0,), method: str = "detmax",
                          pool_size: int | None = None, roles=("marker-1",), progress=False):
    """``n`` configurations (n, k) rad with the markers visible at every load, in measuring
    order. ``method="detmax"`` picks them D-optimally (``calib.design.detmax`` on the
    nominal paper model) from a visible random pool of ``pool_size`` (default
    ``max(20 n, 1000)``); ``"random"`` takes random visible ones (also the fallback when
    calib.design.detmax is not installed). Returns ``(q_rad, info)`` with info a dict for reports.
    """
    rng = np.random.default_rng(rng)
    if method not in ("detmax", "random"):
        raise InputError(f"unknown design method '{method}' (detmax or random)")
    info = {"method": method, "n": int(n), "visibility_roles": list(roles),
            "loads_kg": [float(x) for x in loads_kg]}
    if method == "detmax":
        try:
            from calib.design import detmax as design
        except ImportError:
            design = None
            info["method"] = "random"
            info["note"] = "calib.design.detmax not available: random visible configurations"
        if design is not None:
            pool_size = int(pool_size or max(20 * n, 1000))
            pool = visible_pool(world, pool_size, rng, loads_kg, roles)
            try:
                res = design.detmax(world.robot, pool, n, rng=rng, progress=progress)
            except InputError as e:  # e.g. fewer equations than parameters: no D-optimum
                res = None
                info["method"] = "random"
                info["note"] = f"DETMAX not possible ({e}); random visible configurations"
                log.warning("design: %s", info["note"])
            if res is not None:
                info.update({"pool_size": pool_size, "logdet": float(res.logdet),
                             "converged": bool(res.converged), "message": res.message,
                             "elapsed_s": float(res.elapsed_s)})
                return res.q_rad, info
    q = visible_pool(world, n, rng, loads_kg, roles)
    try:
        from calib.design.detmax import measuring_order

        q = q[measuring_order(q)]
    except ImportError:
        pass
    return q, info
