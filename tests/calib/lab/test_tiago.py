"""The real TIAGo arm on FIGAROH's protocol: fit on 2021-11-30, check 2021-11-26.

Held out (another day, no re-registration), so these can fail. FIGAROH's published figures
(norm RMSE of point BL, mm, training / 11-26): registration only 3.37 / 4.87, joint offsets
2.88 / 4.23; an independent implementation agrees with them to 0.01 mm, so the 0.05 mm of
the acceptance is a bug detector, not a tolerance for a different model.
"""


import pytest

from calib.measurement import fit_points, only_points  # noqa: E402
from elastocal.worlds.tiago import PLAIN, load, score  # noqa: E402

FIGAROH_MM = {"registration": (3.37, 4.87), "offsets": (2.88, 4.23)}


@pytest.fixture(scope="module")
def sessions():
    return load()


@pytest.mark.parametrize("level", ["registration", "offsets"])
def test_figaroh_levels_reproduced(sessions, level):
    robot, train, validation = sessions
    cal = fit_points(robot, only_points(train, ["1"]), level, loss=PLAIN)
    assert cal.model.n_params == {"registration": 9, "offsets": 14}[level]
    fit, held_out = score(cal, train, validation)
    assert fit == pytest.approx(FIGAROH_MM[level][0], abs=0.05)
    assert held_out == pytest.approx(FIGAROH_MM[level][1], abs=0.05)


def test_full_geometry(sessions):
    robot, train, validation = sessions
    cal = fit_points(robot, only_points(train, ["1"]), "full", loss=PLAIN)
    fit, held_out = score(cal, train, validation)
    # the 33 identifiable geometric parameters (FIGAROH keeps 31: 1.64 / 3.07): 1.59 mm on
    # training, 4.17 mm held out -- more parameters than 37 postures support; thresholds 2%
    # above what we measured
    assert cal.model.n_params == 33 and cal.identifiability.full_rank
    assert fit < 1.62
    assert held_out < 4.26
    # all four points of the marker body, least squares: 1.84 / 3.61 mm (BL scored)
    cal4 = fit_points(robot, train, "full", loss=PLAIN)
    fit4, held_out4 = score(cal4, train, validation)
    assert fit4 < 1.88 and held_out4 < 3.69
    # the default robust fit: with no stated noise its scale is the residual's (the 2 mm
    # misfit); posture 007 is 13-20 mm off the fit to the other rows (z 10-15 sigma against
    # the model alone), but 5.8 times the smooth misfit's scale at most, where a gross row
    # is 14 (docs/identification.md, "Outliers"): no row left out, and the fit is the least
    # squares one within the acceptance's 0.05 mm (measured 1.831 / 3.571 mm, 0.04 below)
    robust4 = fit_points(robot, train, "full")
    assert robust4.outliers.rows == ()
    assert abs(score(robust4, train, validation)[1] - held_out4) < 0.05
    gauge = dict(cal4.identifiability.gauge)
    assert "chebyshev.j1.z0_mm" in gauge  # the torso's zero: the registration's z


def test_lab_chosen_model(sessions):
    """The model `elastocal lab --validate` chose on 11-26 (bench_tiago prints the choice):
    full geometry + load-dependent friction of arm_6 + gravity compliance from the URDF's
    link inertials, fitted on 2021-11-30 with the default (Huber) loss. Measured 0.993 /
    2.077 mm (BL); thresholds 3% above (the acceptance's 2.5 mm, FIGAROH's 3.07). 11-26
    chose the model, so this is a regression check of the fit, not an unbiased figure."""
    robot, train, validation = sessions
    cal = fit_points(robot, train, "full", effects="load-friction:joints=7,gravity")
    fit, held_out = score(cal, train, validation)
    assert fit < 1.03
    assert held_out < 2.14
    # arm_6 (joint 7) loses about 35 mrad against the approach direction (FIGAROH: ~40 mrad
    # of arm_6 play): the size is physical, not a fit artefact
    assert 0.025 < abs(cal.value("load-friction.j7.coulomb_rad")) < 0.045


def test_lab_selects_on_validation(sessions):
    """The selection itself, on a short candidate list (the bench runs the whole library):
    it must choose the full geometry, then arm_6's load friction first (its 11-26 gain is
    the largest), then gravity, and stop; with plain least squares the chosen model scores
    0.923 / 2.119 mm (BL); thresholds 3% above."""
    from calib.lab.select import select_on_validation

    robot, train, validation = sessions
    sel = select_on_validation(robot, train, validation, loss="linear",
                               candidates=["backlash:joints=7", "load-friction:joints=7",
                                           "gravity", "backlash:joints=6"])
    assert [s.change for s in sel.steps][:3] == ["geometry=full", "load-friction:joints=7",
                                                 "gravity"]
    assert all(s.gain_p < 0.01 for s in sel.steps[1:])
    words = "\n".join(sel.steps[1].words)
    assert "joint 7 (arm_6_joint)" in words and "coulomb_rad" in words
    fit, held_out = score(sel.final, train, validation)
    assert fit < 0.96 and held_out < 2.19


def test_lab_training_only(sessions):
    """`elastocal lab --selection diagnose --loss linear` on the training session alone
    (within-session cross-validation chooses; 11-26 is not seen): it adds load-dependent
    friction and gravity compliance, both on arm_6 (joint 7) among others. Measured on the
    merged main of issue 18 (misfit-aware screen): load-friction:joints=3+4+6+7 and
    gravity:joints=3+4+5+6+7+8, 0.753 / 1.985 mm (BL, 11-26 held out, FIGAROH 3.07; 2.113
    before); thresholds 2% above."""
    from calib.lab.loop import run_lab

    robot, train, validation = sessions
    lab = run_lab(robot, train, geometry="full", chebyshev=False, max_steps=4,
                  diagnose_options={"loss": PLAIN})
    joints = {spec.split(":")[0]: _joints(spec) for spec in lab.added}
    assert 7 in joints.get("load-friction", ()), lab.added
    assert 7 in joints.get("gravity", ()) or 7 in joints.get("compliance", ()), lab.added
    fit, held_out = score(lab.final, train, validation)
    assert fit < 0.77
    assert held_out < 2.03


def _joints(spec: str) -> set[int]:
    """The joints of an effect spec (``name:joints=3+4:...``), empty when it names none."""
    for part in spec.split(":")[1:]:
        key, _, val = part.partition("=")
        if key == "joints":
            return {int(j) for j in val.split("+")}
    return set()
