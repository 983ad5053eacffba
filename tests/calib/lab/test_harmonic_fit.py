"""The harmonic number as a fitted option (issue 18, item 4): its analytic Jacobian, the
step that moves it, and the fitted number with its standard error on a world written apart
(elastocal/worlds/floor_world.py)."""

from __future__ import annotations

import numpy as np
import pytest

from calib import Model, PoseTable, paper8_robot
from calib.effects import Chebyshev, Harmonic
from calib.effects.harmonic import HarmonicRate
from calib.utils import se3

ROBOT = paper8_robot()


def _table(n=40, seed=0):
    rng = np.random.default_rng(seed)
    return PoseTable(config=[f"c{i}" for i in range(n)], seq=np.arange(n),
                     q_rad=ROBOT.random_configurations(n, rng))


def _predict(term, p_term, data):
    m = Model(ROBOT, [Chebyshev(order=1), term])
    p = m.zeros()
    p[m.slice_of(term.label)] = p_term
    return m.predict(p, data)


@pytest.mark.parametrize("joints,harmonics", [(3, 2.0), ((2, 5), (1.5, 7.25))])
def test_rate_columns_match_finite_differences_of_the_harmonic_number(joints, harmonics):
    """HarmonicRate's pose Jacobian is the derivative of the term's poses with respect to
    each harmonic number (central differences of step 1e-5 cycles/rev: truncation ~1e-10
    relative, rounding ~1e-8; a column at the wrong amplitudes or without the factor q
    is off by order 1)."""
    data = _table()
    term = Harmonic(joints=joints, harmonics=harmonics)
    n_par = len(term.parameters(ROBOT))
    amp = np.random.default_rng(1).uniform(-3e-3, 3e-3, n_par)
    rate = term.shape_columns(ROBOT, amp)
    assert isinstance(rate, HarmonicRate)
    m = Model(ROBOT, [Chebyshev(order=1), term, rate])  # the columns at the term's amplitudes
    p = m.zeros()
    p[m.slice_of(term.label)] = amp
    J = m.twist_jacobian(p, data)[:, :, m.slice_of(rate.label)]
    hs = np.atleast_1d(np.asarray(harmonics, dtype=float))
    assert J.shape[2] == hs.size
    eps = 1e-5
    T0 = _predict(term, amp, data)
    for i in range(hs.size):
        moved = []
        for s in (+1, -1):
            h2 = hs.copy()
            h2[i] += s * eps
            t2 = Harmonic(joints=joints, harmonics=tuple(h2) if h2.size > 1 else float(h2[0]))
            moved.append(se3.pose_error(T0, _predict(t2, amp, data)))
        fd = (moved[0] - moved[1]) / (2 * eps)
        err = np.abs(J[:, :, i] - fd).max() / np.abs(fd).max()
        assert err < 1e-6, f"harmonic {hs[i]}: relative error {err:.2e}"


def test_shape_step_moves_rounds_and_stays_positive():
    t = Harmonic(joints=3, harmonics=2.75)
    assert t.shape_step(ROBOT, [-0.7512345]).harmonics == pytest.approx(1.999)
    assert Harmonic(joints=3, harmonics=(2.0, 5.0)).shape_step(ROBOT, [0.25, -0.5]).harmonics == (2.25, 4.5)
    with pytest.raises(ValueError, match="positive"):
        t.shape_step(ROBOT, [-3.0])


@pytest.mark.slow
def test_fitted_harmonic_number_on_a_world_written_apart():
    """3 cycles per revolution on joint 1 of the 12-joint +/-90 deg arm (elastocal.worlds.floor_world,
    amplitude 2e-3 rad, 200 configurations, sigmas given): the grid has 3 and 3.125 nearby;
    the fitted number is within 0.05 cycles/rev of the truth and within 3 of its standard
    errors, and the held-out error with it is within 1.05x the floor. Measured (seed 1):
    3.008 +/- 0.009 (profile of the fit over the number; 3.037 +/- 0.024 with the old grid
    hill-climb), 0.984x the floor; margins 0.042 cycles/rev and 0.066 on the ratio."""
    from calib import calibrate, paper12_robot
    from calib.lab.diagnose import diagnose
    from elastocal.worlds.floor_world import make_case

    c = make_case(paper12_robot(), case="harmonic", seed=1, joint=1, cycles=3.0, harmonic_rad=2e-3)
    sig = {"sigma_pos_mm": c.sigma_pos_mm, "sigma_rot_rad": c.sigma_rot_rad}
    cal = calibrate(c.robot, c.poses, **sig)
    d = diagnose(cal, c.poses, camera_T_c_0=c.T_c_0, **sig)
    top = d.suggestions[0]
    assert top.name == "harmonic" and top.joints == [1]
    h = float(top.cand.term.harmonics)
    se = top.shape_stderr[0]
    assert 0 < se < 0.05
    assert abs(h - 3.0) < 0.05 and abs(h - 3.0) < 3 * se, (h, se)
    assert top.heldout_after_mm / d.noise_floor_mm < 1.05
