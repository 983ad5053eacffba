"""The model lab never reports or keeps a negative compliance (issue 18, item 2).

Worlds from elastocal/worlds/gravity_world.py (own chain and statics): a joint that gives
way *against* its gravity torque (``reversed_joints``, a planted misfit that only a negative
compliance would fit) and joints that do not give way at all.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from calib import calibrate
from calib.calibration import build_model
from calib.effects import Compliance, Gravity
from calib.lab.diagnose import diagnose
from calib.lab.diagnose.candidates import make_candidate
from calib.lab.diagnose.linalg import fit
from calib.lab.diagnose.noise import sigma_table
from calib.lab.diagnose.scoring import Scorer, score_block
from calib.lab.diagnose.text import _compliance_words, describe_fit, suggestion_dict
from calib.robot.nominal import paper8_robot
from elastocal.worlds.gravity_world import point_mass_case

#: a number printed with a minus sign (not "+/- 0.1", not an exponent "1e-05")
NEGATIVE = re.compile(r"(?<![\w+/])-\s*\d")


def test_describe_never_prints_a_negative_compliance():
    """A compliance at its bound (0, where the fit holds one the data would make negative)
    is said so with a one-sided limit; an older, negative value is never printed as one."""
    robot = paper8_robot()
    g = Gravity(joints=(2, 3))
    for v3 in (0.0, -2e-4):
        text = g.describe(robot, {"gravity.j2.rad_per_Nm": 3e-4, "gravity.j3.rad_per_Nm": v3},
                          {"gravity.j2.rad_per_Nm": 1e-5, "gravity.j3.rad_per_Nm": 2e-5})
        assert "joint 2 yields 0.3 mrad +/- 0.01 mrad per N*m" in text
        assert "joint 3: compliance at 0 (bound)" in text and "0.0329 mrad per N*m at 95 %" in text
        assert not NEGATIVE.search(text), text
        words = _compliance_words({"compliance.j3.rad_per_Nm": v3}, {"compliance.j3.rad_per_Nm": 2e-5})
        assert "compliance at 0 (bound)" in words and not NEGATIVE.search(words), words


def _fit_without_compliance(case):
    model = build_model(case.robot, None, chebyshev=False, geometry="full", data=case.poses).bind(case.poses)
    sigma = sigma_table(case.poses, case.sigma_pos_mm, case.sigma_rot_rad)
    return model, fit(model, case.poses, model.zeros(), sigma)


def test_the_score_test_gives_no_credit_to_a_negative_compliance():
    """Joint 3 gives way against its torque, every other joint is rigid: a free score test
    finds compliance of joint 3 (and gravity) overwhelming (p ~ 1e-100), with a negative
    value; the bounded one finds nothing it may use."""
    case = point_mass_case(8, seed=2, n=80, sag_mm=0.5, rigid_joints=(2, 4, 5, 6, 7, 8), reversed_joints=(3,))
    model, f = _fit_without_compliance(case)
    scorer = Scorer(f)
    for effect in (Compliance(joints=3), Compliance(joints=3, link_kg=0.0), Gravity()):
        c = make_candidate(model, case.poses, effect)
        (s, C), = scorer.score([c])
        free = score_block(C, scorer.proj.perp(C), scorer.r_perp, scorer.rss, scorer.dof, c.extra_dof)
        assert free.log10_p < -50 and free.coef.min() < 0  # the premise: what the old code credited
        assert np.all(s.coef >= 0)
        # gravity keeps what its positive compliances of the rigid joints explain (noise:
        # measured 4.4 of a sum of squares of 852 the free test credits)
        assert s.ss < 0.02 * free.ss and s.log10_p > -2


@pytest.mark.slow
def test_the_lab_holds_a_reversed_joint_at_zero():
    """The whole diagnosis (about 10 s) on an arm whose joint 3 gives way against its torque:
    the gravity it suggests holds joint 3 at 0 and says so; no suggestion has a negative
    compliance, and none is printed."""
    case = point_mass_case(8, seed=2, n=120, sag_mm=0.5, reversed_joints=(3,))
    model = build_model(case.robot, None, chebyshev=False, geometry="full", data=case.poses)
    cal = calibrate(case.robot, case.poses, model=model, reduce=True, sigma_pos_mm=case.sigma_pos_mm,
                    sigma_rot_rad=case.sigma_rot_rad)
    d = diagnose(cal, case.poses, sigma_pos_mm=case.sigma_pos_mm, sigma_rot_rad=case.sigma_rot_rad)
    grav = [s for s in d.suggestions if s.name == "gravity"]
    assert grav and grav[0].values["gravity.j3.rad_per_Nm"] == 0.0
    assert "joint 3: compliance at 0 (bound)" in describe_fit(grav[0])
    entry = suggestion_dict(d, grav[0])["parameters"]
    assert entry["gravity.j3.rad_per_Nm"].get("at_bound")
    assert not entry["gravity.j2.rad_per_Nm"].get("at_bound")
    for s in d.suggestions + [r for r in d.results if r.values]:
        if s.name in ("gravity", "compliance"):
            assert min(s.values.values()) >= 0.0, s.spec
            assert not NEGATIVE.search(describe_fit(s).split("; masses")[0]), describe_fit(s)
