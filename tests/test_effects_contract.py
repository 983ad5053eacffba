"""The contract every registered effect must keep (built-in, plugin, or a user's own class).

Parametrised over ``available_effects()`` at collection time, so an installed plugin or an
effect registered by the user's conftest is checked the same way: names unique and
namespaced, units present, spec round trip, analytic Jacobian against finite differences
through ``Model.twist_jacobian``, neutral at zero, copy-safety, idempotent ``bind``, and
the round trip through model.json.
"""

from __future__ import annotations

import copy
import importlib.metadata
import sys
from pathlib import Path

import numpy as np
import pytest

from calib import Calibration, Model, PoseTable, build_model, calibrate, paper8_robot
from calib.effects import (
    LIBRARY,
    Backlash,
    Chebyshev,
    Effect,
    Marker,
    Param,
    available_effects,
    effect_from_dict,
    effect_to_dict,
    parse_spec,
    register_effect,
)
from calib.effects import registry as registry_mod
from calib.utils import se3
from synthetic_images.truth import random_truth

sys.path.insert(0, str(Path(__file__).parent))
from fd_jacobian import fd_pose_jacobian  # noqa: E402


# -- a user's own effect, written as the README shows, registered in this module ----------
@register_effect
class SagPerKgTest(Effect):
    """Test effect: joint angle error proportional to payload times the cosine of the
    joint's own angle (a user-written effect must pass the same contract)."""

    name = "test-user-sag"
    explanation = "A payload-dependent sag of one joint that follows the cosine of its angle."
    needs = ("load_kg",)

    def __init__(self, joints=2):
        self.joints = joints

    def parameters(self, robot):
        return [Param(f"j{self.joints}.sag_rad_per_kg", "rad/kg")]

    def _basis(self, data):
        return data.load_kg * np.cos(data.q_rad[:, self.joints - 1])

    def mdh_offsets(self, robot, data, p):
        off = np.zeros((data.n, robot.k, 4))
        off[:, self.joints - 1, 2] = self._basis(data) * p[0]
        return off

    def pose_jacobian(self, robot, data, p, J_mdh):
        return J_mdh[:, :, self.joints - 1, 2:3] * self._basis(data)[:, None, None]

    @classmethod
    def candidates(cls, robot, data):
        return []  # keep the model lab's search to the library in this test session


def _look_at_T_c_0(eye, target):
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return se3.inv(se3.make_T(np.column_stack([x, y, z]), eye))


def _table(robot, n, seed):
    rng = np.random.default_rng(seed)
    q = robot.random_configurations(n, rng, margin=0.02)
    T_c_0 = _look_at_T_c_0([760.0, 0.0, 240.0], [300.0, 0.0, 0.0])
    return PoseTable(
        config=[f"c{i:03d}" for i in range(n)],
        seq=rng.permutation(n),
        q_rad=q,
        load_kg=np.arange(n) % 3 * 1.0,
        time_s=np.arange(n) * 8.0 + 3.0,
        extra={"T_c_0": np.broadcast_to(T_c_0, (n, 4, 4)).copy()},
    )


ROBOT = paper8_robot()
DATA = _table(ROBOT, 48, 1)
OTHER = _table(ROBOT, 30, 2)
TRUTH = random_truth(ROBOT, np.random.default_rng(3))
POSES = TRUTH.pose_table(DATA, 0.01, 2e-5, np.random.default_rng(4))
#: the measuring frame of the point tables and three tool points on the flange (mm)
T_MEAS_BASE = se3.make_T(se3.exp_so3([0.3, -0.2, 2.0]), [900.0, -400.0, 150.0])
TOOL_MM = {"1": [60.0, 0.0, 20.0], "2": [0.0, 55.0, 30.0], "B": [-40.0, -40.0, 45.0]}


def _points(table, poses=None):
    """A point table: every configuration of ``table`` measured at the three tool points
    (exactly at the true poses when ``poses`` is given)."""
    idx = np.repeat(np.arange(table.n), len(TOOL_MM))
    rows = table.subset(idx)
    ids = tuple(list(TOOL_MM) * table.n)
    T = None
    if poses is not None:
        t = np.array([TOOL_MM[i] + [1.0] for i in ids])
        y = np.einsum("ij,njk,nk->ni", T_MEAS_BASE, poses.T_0_K[idx], t)[:, :3]
        T = se3.make_T(None, y)
    return PoseTable(config=rows.config, seq=rows.seq, q_rad=rows.q_rad, load_kg=rows.load_kg,
                     time_s=rows.time_s, T_0_K=T, extra=rows.extra, point=ids)


POINT_POSES = _points(DATA, POSES)
POINT_DATA = POINT_POSES
POINT_OTHER = _points(OTHER, TRUTH.pose_table(OTHER, 0.0, 0.0, np.random.default_rng(5)))


def _data(cls):
    """(training data, other data, measured data) the effect class is tested on."""
    if "point" in cls.needs:
        return POINT_DATA, POINT_OTHER, POINT_POSES
    return DATA, OTHER, POSES


def instances(cls) -> list[Effect]:
    """Up to two examples of an effect class: from its lab candidates, else its defaults."""
    data = _data(cls)[0]
    try:
        cands = cls.candidates(ROBOT, data)
    except Exception as e:  # a broken hook is a contract failure, shown by the test
        pytest.fail(f"{cls.__name__}.candidates raised {e!r}")
    if not cands:
        # tool points need their ids before the model's parameter layout is built
        cands = ([cls(points=tuple(TOOL_MM))] if cls.name in ("tool-points", "tool-body")
                 else [cls()])
    return [cands[0]] if len(cands) == 1 else [cands[0], cands[-1]]


CASES = [
    pytest.param(cls, i, id=f"{name}-{i}")
    for name, cls in available_effects().items()
    for i in range(len(instances(cls)))
]


def _base(effect):
    """The terms the effect is tested with (a first-order Chebyshev term unless it is one)."""
    return [] if effect.name == "chebyshev" else [Chebyshev(order=1)]


def _model_with(effect, robot=ROBOT):
    if effect.name == "mdh":
        return Model(robot, _base(effect), geometry=effect)
    return Model(robot, _base(effect) + [effect])


def _bound(cls, i):
    e = instances(cls)[i]
    return e, e.bind(ROBOT, _data(cls)[0])


#: what one parameter at the edge of its physical range does to the measured pose: a
#: joint deflection or angle error of 0.02 rad, or 1 mm for parameters that only translate
#: it (mm-level lengths; a 0.1-0.2 % camera scale; ...)
PHYSICAL_ROT_RAD, PHYSICAL_POS_MM = 0.02, 1.0
#: finite-difference step as a fraction of each parameter's physical scale
FD_STEP = 1e-3
#: Central differences with step h err by h^2/6 |f'''| + ~eps |x| / h. With h = 1e-3 of
#: the physical scale (2e-5 rad for an angle, 1e-3 mm for a length) and a pose that bends
#: over ~1 rad, truncation is ~(2e-5)^2 / 6 ~ 1e-10 relative; rounding of poses up to
#: ~1.5e3 mm is 2.2e-16 * 1.5e3 / 2e-5 ~ 2e-8 mm/rad absolute, ~2e-9 relative to the
#: smallest column maxima (~10 mm/rad, joints next to the flange). Measured: <= 4e-9 over
#: every case and draw. The bound is 25x above that; a Jacobian evaluated at the wrong
#: parameters (e.g. at nominal) is off by the order of the parameters (1e-2) and fails it.
FD_REL_TOL = 1e-7


def _step_sizes(model):
    """Small steps for the physical-scale search at nominal (1e-4 mm, 1e-7 otherwise)."""
    return np.array([1e-4 if u.startswith("mm") else 1e-7 for u in model.param_units]) + 0.0


def _physical_scales(model, data):
    """(P,) the value of each parameter at which its own effect on the measured pose is
    PHYSICAL_ROT_RAD (parameters that rotate it) or PHYSICAL_POS_MM (parameters that only
    move it), at the worst of ``data``'s configurations; from finite differences at
    nominal."""
    J0 = fd_pose_jacobian(model, model.zeros(), data, _step_sizes(model))
    rot = np.abs(J0[:, 3:]).max(axis=(0, 1))
    pos = np.abs(J0[:, :3]).max(axis=(0, 1))
    assert np.all(np.maximum(rot, pos) > 0), "a parameter without effect on the pose"
    rotates = rot > 1e-6 * pos  # rad per mm: a rotation's lever arm is far below 1e6 mm
    return np.where(rotates, PHYSICAL_ROT_RAD / np.maximum(rot, 1e-300),
                    PHYSICAL_POS_MM / np.maximum(pos, 1e-300))


def _jacobian_error_at_physical_parameters(model, data, seed):
    """(worst relative error, parameter name) of the analytic twist Jacobian against
    central differences, at parameters drawn uniformly within +/- their physical scale
    (every term of the model at once, so each effect sees the others far from nominal),
    over all configurations of ``data``; errors relative to each column's largest entry."""
    scales = _physical_scales(model, data)
    p = scales * np.random.default_rng(seed).uniform(-1.0, 1.0, model.n_params)
    J = model.twist_jacobian(p, data)
    Jfd = fd_pose_jacobian(model, p, data, FD_STEP * scales)
    err = np.abs(J - Jfd).max(axis=(0, 1)) / np.abs(Jfd).max(axis=(0, 1))
    worst = int(np.argmax(err))
    return float(err[worst]), model.param_names[worst]


def test_library_names_are_registered():
    reg = available_effects()
    for name in LIBRARY + ("chebyshev",):
        assert name in reg, name


@pytest.mark.parametrize("cls,i", CASES)
def test_names_units_explanation(cls, i):
    e, b = _bound(cls, i)
    assert cls.name and available_effects()[cls.name] is cls
    assert cls.explanation.strip().endswith(".") and len(cls.explanation) > 30
    assert set(cls.needs) <= {"seq", "time_s", "load_kg", "point"}
    m = _model_with(b)
    names = m.param_names
    assert len(names) == len(set(names))
    own = m.slice_of(b.label)
    assert own.stop > own.start, "an effect needs at least one parameter"
    for info in m.params[own]:
        assert info.name.startswith(b.label + "."), info.name
        local = info.name[len(b.label) + 1:]
        assert local and " " not in info.name
        assert isinstance(info.unit, str) and info.unit.strip(), f"{info.name} has no unit"
    for j in b.joints_of(ROBOT):
        assert 1 <= j <= ROBOT.k


@pytest.mark.parametrize("cls,i", CASES)
def test_spec_round_trip(cls, i):
    e, b = _bound(cls, i)
    for eff in (e, b):
        s = eff.spec()
        assert parse_spec(s) == eff, s
        assert parse_spec(s).spec() == s
        assert effect_from_dict(effect_to_dict(eff)) == eff


@pytest.mark.parametrize("cls,i", CASES)
def test_bind_idempotent_and_fixed(cls, i):
    e, b = _bound(cls, i)
    data, other, _ = _data(cls)
    assert b.bind(ROBOT, data) == b
    assert b.bind(ROBOT, other) == b, "a bound effect must keep its training settings"
    assert e.bind(ROBOT, data) == b, "bind must not depend on earlier calls"
    m = _model_with(b)
    assert m.bind(data).param_names == m.param_names


@pytest.mark.parametrize("cls,i", CASES)
def test_neutral_at_zero(cls, i):
    _, b = _bound(cls, i)
    if b.name in ("mdh", "chebyshev"):
        pytest.skip("always part of the model")
    if b.name in ("registration", "tool-points", "tool-body"):
        pytest.skip("measurement frames: not neutral at zero (they start at their bound value)")
    base = Model(ROBOT, [Chebyshev(order=1)])
    rng = np.random.default_rng(5)
    p0 = rng.normal(scale=1e-3, size=base.n_params)
    ext = _model_with(b)
    np.testing.assert_allclose(ext.predict(ext.expand(p0, base), DATA), base.predict(p0, DATA),
                               atol=1e-9)


@pytest.mark.parametrize("cls,i", CASES)
def test_jacobian_matches_finite_differences(cls, i):
    _, b = _bound(cls, i)
    # put a marker error behind the effect so that its twists pass through another map,
    # and a marker error before it so that its own map transforms upstream twists
    terms = _base(b) + ([b] if b.name == "marker" else [b, Marker()])
    data = _data(cls)[0]
    if b.name == "mdh":
        m = Model(ROBOT, [Chebyshev(order=1), Marker()], geometry=b)
    else:
        m = Model(ROBOT, terms).bind(data)
    for seed in (6, 7):  # two parameter draws, each at the data's configurations
        err, name = _jacobian_error_at_physical_parameters(m, data, seed)
        assert err < FD_REL_TOL, f"{name}: relative error {err:.2e} (draw {seed})"


def _snapshot(obj):
    return copy.deepcopy(obj.__dict__) if hasattr(obj, "__dict__") else copy.deepcopy(obj)


def _equal(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


@pytest.mark.parametrize("cls,i", CASES)
def test_fitting_does_not_mutate_and_saves(cls, i, tmp_path):
    e = instances(cls)[i]
    if e.name == "mdh":
        pytest.skip("the geometry term is always present")
    _, other, poses = _data(cls)
    before_e = _snapshot(e)
    before_poses = copy.deepcopy(poses)
    model = _model_with(e)
    terms_before = [_snapshot(t) for t in model.terms]
    cal = calibrate(ROBOT, poses, model=model, require_full_rank=False, max_iter=8)
    assert _equal(_snapshot(e), before_e), "fitting changed the caller's effect"
    assert all(_equal(_snapshot(t), s) for t, s in zip(model.terms, terms_before))
    for f in ("q_rad", "seq", "load_kg", "time_s", "T_0_K"):
        np.testing.assert_array_equal(getattr(poses, f), getattr(before_poses, f))
    # model.json round trip: same effects, same parameters, same predictions
    path = tmp_path / "model.json"
    cal.save(path)
    back = Calibration.load(path)
    assert [t for t in back.model.terms] == [t for t in cal.model.terms]
    assert back.model.param_names == cal.model.param_names
    np.testing.assert_allclose(back.predict(other), cal.predict(other), atol=1e-9)


# -- plugins --------------------------------------------------------------------------------
class _FakeEntryPoint:
    def __init__(self, name, obj):
        self.name, self.obj = name, obj

    def __repr__(self):
        return f"EntryPoint(name={self.name!r}, group='elastocal.effects')"

    def load(self):
        if isinstance(self.obj, Exception):
            raise self.obj
        return self.obj


def test_entry_point_plugins_are_loaded(monkeypatch, caplog):
    class PluginDroop(Backlash):
        name = "test-plugin-droop"
        explanation = "A plugin effect loaded through the elastocal.effects entry points."

        @classmethod
        def candidates(cls, robot, data):
            return []

    seen = {}

    def fake_entry_points(group=None, **kw):
        seen["group"] = group
        return [_FakeEntryPoint("droop", PluginDroop),
                _FakeEntryPoint("broken", ImportError("no module named droopy"))]

    monkeypatch.setattr(registry_mod, "entry_points", fake_entry_points)
    monkeypatch.setattr(registry_mod, "_ENTRY_POINTS_LOADED", False)
    with caplog.at_level("WARNING"):
        effects = available_effects()
    assert seen["group"] == "elastocal.effects"
    assert effects["test-plugin-droop"] is PluginDroop
    assert "broken" in caplog.text  # a broken plugin is reported, not fatal
    e = parse_spec("test-plugin-droop:joints=3")
    assert isinstance(e, PluginDroop) and e.spec() == "test-plugin-droop:joints=3"
    monkeypatch.delitem(registry_mod._REGISTRY, "test-plugin-droop")


def test_real_entry_point_group_is_queried():
    # the installed distribution declares the group (empty): querying it must work
    eps = importlib.metadata.entry_points(group="elastocal.effects")
    assert all(hasattr(ep, "load") for ep in eps)


def test_user_effect_registered_and_usable():
    assert available_effects()["test-user-sag"] is SagPerKgTest
    cal = calibrate(ROBOT, POSES, effects="test-user-sag:joints=3", order=1)
    assert "test-user-sag.j3.sag_rad_per_kg" in cal.param_names


def test_duplicate_and_bad_options_are_clear():
    from calib.utils.errors import InputError

    with pytest.raises(InputError, match="unknown option 'joint'"):
        parse_spec("backlash:joint=3")
    with pytest.raises(InputError, match="outside 1..8"):
        build_model(ROBOT, "backlash:joints=9")
    with pytest.raises(InputError, match="axis"):
        calibrate(ROBOT, POSES.subset(np.arange(40)).__class__(
            config=POSES.config, seq=POSES.seq, q_rad=POSES.q_rad, T_0_K=POSES.T_0_K),
            effects="camera-scale", order=1)


def test_readme_example_effect_works():
    """The complete user-effect example of docs/model_lab.md registers, round-trips,
    has a correct Jacobian and calibrates."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "model_lab.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```python")[1:]]
    code = next(b for b in blocks if "class StopSpring" in b)
    ns: dict = {}
    try:
        exec(compile(code, "model_lab.md", "exec"), ns)
        cls = available_effects()["stop-spring"]
        e = parse_spec("stop-spring:joint=3:start_deg=10.0")
        assert isinstance(e, cls) and parse_spec(e.spec()) == e
        m = Model(ROBOT, [Chebyshev(order=1), e])
        err, name = _jacobian_error_at_physical_parameters(m, DATA, 8)
        assert err < FD_REL_TOL, f"{name}: relative error {err:.2e}"
        cal = calibrate(ROBOT, POSES, effects="stop-spring:joint=3", order=1)
        assert "stop-spring.j3.rad_per_rad" in cal.param_names
        assert len(cls.candidates(ROBOT, DATA)) == 3 * ROBOT.k
    finally:
        registry_mod._REGISTRY.pop("stop-spring", None)


def test_fitted_shape_hooks_come_in_pairs():
    """An effect with fitted shape options overrides shape_columns and shape_step together,
    and an inertial term (InertialModel) defines its torque weights: the base methods only
    raise. Fails for a new effect that defines one hook of a pair."""
    from calib.effects import Effect
    from calib.effects.gravity import InertialModel

    shaped = []
    for name, cls in available_effects().items():
        has_columns = cls.shape_columns is not Effect.shape_columns
        assert has_columns == (cls.shape_step is not Effect.shape_step) or (
            has_columns and issubclass(cls, InertialModel)), name
        if issubclass(cls, InertialModel):
            assert cls.torque_weights is not InertialModel.torque_weights, name
            shaped.append(name)
    assert {"gravity", "load-friction"} <= set(shaped)
