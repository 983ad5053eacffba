"""The identifiable reduction: leave out what the data cannot separate, in a stated order.

Point measurements always have a gauge: the registration of the measuring frame moves the
whole arm rigidly, so a first joint along the base's vertical has a zero offset nobody can
see, and the tool points absorb the last joint's. Full geometry adds more such directions.
FIGAROH picks its identifiable "base parameters" by QR with column pivoting, whose choice
depends on rounding (its issue #113: 31 parameters on one platform, 30 on another). Here the
columns of the column-scaled Jacobian at the start are taken in a fixed priority, and a
column is kept only if it adds a direction to the ones kept before it (Gram-Schmidt with
re-orthogonalisation; relative residual above ``REDUCE_RTOL``):

1. the measurement frames (``registration``, ``tool-points`` or ``tool-body``): always complete;
2. the joint-variable zero offsets (``chebyshev.j<i>.z0_*``), base to tip;
3. the rigid geometry term (``mdh``), base to tip;
4. every other term, in model order.

Each dropped parameter is reported with the kept ones that absorb it (its least-squares
expression in them), which is the gauge the identifiability report states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.identify.problem import Problem
from calib.utils.errors import IdentifiabilityError

#: a column whose component outside the span of the kept ones is below this fraction of
#: its norm (column-scaled) is not identifiable
REDUCE_RTOL = 1e-6
MEASUREMENT_FRAMES = ("registration", "tool-points", "tool-body")


@dataclass(frozen=True)
class Gauge:
    """Parameters left out and what absorbs each: ``dropped`` is a tuple of
    ``(name, ((coefficient, kept name), ...))`` (coefficients in the parameters' units; an
    empty tuple: the parameter does not act on these measurements at all)."""

    dropped: tuple = ()

    @property
    def names(self) -> list[str]:
        return [name for name, _ in self.dropped]

    def describe(self, max_terms: int = 3) -> list[str]:
        """One sentence per dropped parameter."""
        out = []
        for name, terms in self.dropped:
            if not terms:
                out.append(f"{name} does not act on these measurements")
                continue
            combo = " ".join(f"{c:+.3g}*{n}" for c, n in terms[:max_terms])
            out.append(f"{name} is absorbed by {combo}")
        return out

    def to_dict(self) -> list[dict]:
        return [{"parameter": name, "absorbed_by": [[c, n] for c, n in terms]}
                for name, terms in self.dropped]

    @classmethod
    def from_dict(cls, items) -> Gauge:
        return cls(tuple((d["parameter"], tuple((float(c), str(n)) for c, n in d["absorbed_by"]))
                         for d in items or ()))


def priority_order(model) -> list[int]:
    """Parameter indices of ``model`` in the order of the module docstring."""
    frames, offsets, geometry, rest = [], [], [], []
    for i, p in enumerate(model.params):
        local = p.name[len(p.effect) + 1:]
        if p.effect in MEASUREMENT_FRAMES:
            frames.append(i)
        elif p.effect == "chebyshev" and ".z0_" in f".{local}":
            offsets.append(i)
        elif p.effect == model.terms[0].label:
            geometry.append(i)
        else:
            rest.append(i)
    return frames + offsets + geometry + rest


def identifiable_columns(J: np.ndarray, order, rtol: float = REDUCE_RTOL) -> list[int]:
    """Columns of ``J`` (m, P) kept in the given ``order`` (see the module docstring)."""
    norms = np.linalg.norm(J, axis=0)
    Q = np.zeros((J.shape[0], 0))
    kept = []
    for c in order:
        if norms[c] == 0:
            continue
        v = J[:, c] / norms[c]
        for _ in range(2):  # twice is enough (Kahan-Parlett)
            v = v - Q @ (Q.T @ v)
        if np.linalg.norm(v) > rtol:
            Q = np.column_stack([Q, v / np.linalg.norm(v)])
            kept.append(c)
    return kept


def _absorbers(J, kept, c, names, max_terms=4) -> tuple:
    """The kept parameters whose combination reproduces column ``c`` (largest effect first)."""
    if np.linalg.norm(J[:, c]) == 0:
        return ()
    coef = np.linalg.lstsq(J[:, kept], J[:, c], rcond=None)[0]
    size = np.abs(coef) * np.linalg.norm(J[:, kept], axis=0)
    order = np.argsort(-size)
    big = [i for i in order if size[i] >= 0.05 * size[order[0]]][:max_terms]
    # the dropped parameter p_c moves the prediction like -coef . p_kept moves it back
    return tuple((float(coef[i]), names[kept[i]]) for i in big)


def reduce_model(model, data, sigma_pos_mm=None, sigma_rot_rad=None, rtol: float = REDUCE_RTOL):
    """``(reduced model, Gauge)``: ``model`` without the parameters ``data`` cannot
    determine (judged at the bound start), each effect restricted to what it keeps."""
    from calib.model import Model

    bound = model.bind(data)
    problem = Problem(bound, data, sigma_pos_mm, sigma_rot_rad)
    _, J = problem.residual_and_jacobian(bound.zeros())
    names = bound.param_names
    kept = identifiable_columns(J, priority_order(bound), rtol)
    if len(kept) == len(names):
        return model, Gauge()
    keep = set(names[i] for i in kept)
    dropped = tuple((names[c], _absorbers(J, kept, c, names))
                    for c in range(len(names)) if names[c] not in keep)
    terms = []
    for e in bound.terms:
        local = [n[len(e.label) + 1:] for n in names if n.startswith(e.label + ".")]
        wanted = [n for n in local if f"{e.label}.{n}" in keep]
        if len(wanted) == len(local):
            terms.append(e)
            continue
        r = e.restrict(bound.robot, wanted) if wanted else None
        if r is None and wanted:
            raise IdentifiabilityError(
                f"{data.source}: effect '{e.spec()}' has parameters these measurements cannot "
                f"determine ({', '.join(sorted(set(local) - set(wanted))[:4])}) and cannot "
                "leave them out")
        terms.append(r)
    geometry = terms[0]
    if geometry is None:
        geometry = type(bound.terms[0])(**{**bound.terms[0].get_params(), "fixed": True})
    return Model(bound.robot, [t for t in terms[1:] if t is not None], geometry=geometry), \
        Gauge(dropped)
