"""Identifiability report: rank, named inseparable combinations, standard deviations."""

from __future__ import annotations

import numpy as np
import pytest

from calib import calibrate
from calib.calibration import build_model
from calib.effects import Chebyshev, Effect, Param
from calib.identify import Problem, analyse, get_method
from calib.identify.identifiability import analyse_linearisation, parameter_covariance
from calib.model import Model
from calib.robot.nominal import paper8_robot
from calib.tables.posetable import PoseTable
from calib.utils.errors import IdentifiabilityError
from synthetic_images.truth import random_truth


class ExtraZeroOffset(Effect):
    """A second zero offset of one joint: deliberately redundant with chebyshev.jN.z0_rad."""

    name = "dupoffset"
    explanation = "test effect duplicating a joint zero offset"

    def __init__(self, joint=3):
        self.joint = joint

    def parameters(self, robot):
        return [Param(f"j{self.joint}.offset_rad", "rad", group="theta")]

    def mdh_offsets(self, robot, data, p):
        off = np.zeros((1, robot.k, 4))
        off[0, self.joint - 1, 2] = p[0]
        return off

    def mdh_jacobian(self, robot, data, p):
        D = np.zeros((1, robot.k, 4, 1))
        D[0, self.joint - 1, 2, 0] = 1.0
        return D


def _table(q):
    return PoseTable(config=[f"c{i}" for i in range(q.shape[0])], seq=np.arange(q.shape[0]),
                     q_rad=q)


@pytest.fixture(scope="module")
def arm():
    robot = paper8_robot()
    truth = random_truth(robot, rng=1, order=1)
    rng = np.random.default_rng(2)
    data = truth.pose_table(_table(robot.random_configurations(40, rng)))
    return robot, truth, data


def test_redundant_pair_is_named(arm):
    robot, truth, data = arm
    model = Model(robot, [Chebyshev(order=1), ExtraZeroOffset(3)]).bind(data)
    r, J = Problem(model, data).residual_and_jacobian(model.zeros())
    rep = analyse(J, r, model.param_names)
    assert rep.rank == model.n_params - 1 and not rep.full_rank
    assert len(rep.combinations) == 1
    rel, terms = rep.combinations[0]
    assert rel < 1e-9
    named = {n: c for c, n in terms}
    assert set(named) == {"chebyshev.j3.z0_rad", "dupoffset.j3.offset_rad"}
    # only the sum is determined: the null direction is (+1, -1)
    assert named["chebyshev.j3.z0_rad"] == pytest.approx(-named["dupoffset.j3.offset_rad"])
    assert abs(named["chebyshev.j3.z0_rad"]) == pytest.approx(1.0)
    inf = {model.param_names[i] for i in np.flatnonzero(np.isinf(rep.std))}
    assert inf == set(named)
    assert "chebyshev.j3.z0_rad" in rep.describe()
    # calibrate refuses it with the combination named
    with pytest.raises(IdentifiabilityError, match="dupoffset.j3.offset_rad"):
        calibrate(robot, data, model=model)
    # the default method still fits it (no step along the null direction): the sum is right
    res = get_method("default")(Problem(model, data), model.zeros())
    s = res.params[model.index("chebyshev.j3.z0_rad")] + res.params[
        model.index("dupoffset.j3.offset_rad")]
    assert s == pytest.approx(truth.named_parameters()["chebyshev.j3.z0_rad"], rel=1e-8)
    assert res.extra["decomposition"] == "svd"


def test_full_rank_report(arm):
    robot, _, data = arm
    model = build_model(robot, order=1).bind(data)
    pb = Problem(model, data)
    lin = pb.linearise(model.zeros(), chunk_mb=0.01)
    rep = analyse_linearisation(lin, model.param_names, problem=pb, p=model.zeros())
    r, J = pb.residual_and_jacobian(model.zeros())
    ref = analyse(J, r, model.param_names)
    assert rep.full_rank and ref.full_rank and not rep.combinations
    assert rep.condition_number == pytest.approx(ref.condition_number, rel=1e-6)
    # exact SVD of the column-scaled Jacobian
    Js = J / np.linalg.norm(J, axis=0)
    s = np.linalg.svd(Js, compute_uv=False)
    assert rep.condition_number == pytest.approx(s[0] / s[-1], rel=1e-6)
    assert np.allclose(rep.std, ref.std, rtol=1e-6)


def test_std_agrees_with_monte_carlo(arm):
    """Predicted 1-sigma (given noise, and from the residual) vs the spread of estimates
    over 200 noisy data sets simulated by the independent truth."""
    robot, truth, data0 = arm
    sp, sr = 0.05, 1e-4
    model = build_model(robot, order=1).bind(data0)
    cfg = data0.with_poses(None)
    rng = np.random.default_rng(3)
    tv = np.array([truth.named_parameters()[n] for n in model.param_names])
    est = []
    solve = get_method("default")
    for _ in range(200):  # the optimum does not depend on the start: start at the truth
        data = truth.pose_table(cfg, sp, sr, rng=rng)
        est.append(solve(Problem(model, data, sp, sr), tv).params)
    est = np.array(est)
    mc_std = est.std(axis=0, ddof=1)
    data = truth.pose_table(cfg, sp, sr, rng=rng)
    pb = Problem(model, data, sp, sr)
    x = solve(pb, model.zeros()).params
    r, J = pb.residual_and_jacobian(x)
    given = analyse(J, r, model.param_names, noise_known=True)
    ratio = given.std / mc_std
    assert np.all(np.abs(ratio - 1) < 0.2), (ratio.min(), ratio.max())
    from_res = analyse(J, r, model.param_names, noise_known=False)
    assert from_res.noise_scale == pytest.approx(1.0, abs=0.15)
    assert np.all(np.abs(from_res.std / mc_std - 1) < 0.3)
    C = parameter_covariance(given)
    assert np.allclose(np.sqrt(np.diag(C)), given.std, rtol=1e-9)
    # the Monte Carlo mean is the truth (no bias beyond the spread)
    assert np.all(np.abs(est.mean(axis=0) - tv) < 4 * mc_std / np.sqrt(len(est)) + 1e-12)
