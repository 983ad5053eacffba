"""Planted-effect tests of the model lab (a CI-sized subset of benchmarks/bench_lab_planted.py).

The simulator (synthetic_images/planted.py, written independently of calib/effects) plants
one effect on the paper's 8- or 12-joint arm, 200 configurations, noise 0.02 mm and 5e-5 rad.
Library effects: the top suggestion must name it and its joint, and with it added the
held-out RMS must be at most 1.3x the noise floor. Effects outside the library: no library
effect may be named, and the structure must be localised to the right joint and variable.
Clean data: no suggestion.
"""

from __future__ import annotations

import pytest

from calib import calibrate
from calib.lab.diagnose import diagnose
from synthetic_images.planted import MEASUREMENT_SIDE, planted_dataset

LIBRARY_CASES = [
    (8, "harmonic", 3), (8, "backlash", 4), (8, "friction", 5), (8, "coupling", 2),
    (8, "compliance", 3), (8, "payload", 4), (8, "drift", 6), (8, "camera-scale", None),
    (8, "handeye", None), (8, "marker", None),
    (12, "backlash", 9), (12, "compliance", 4), (12, "coupling", 8), (12, "marker", None),
]


def _diagnose(ds):
    return diagnose(calibrate(ds.robot, ds.poses), ds.poses)


@pytest.mark.parametrize("k,effect,joint", LIBRARY_CASES)
def test_planted_library_effect_is_named_and_explains_the_error(k, effect, joint):
    ds = planted_dataset(effect, k=k, joints=joint, seed=0, signature_mm=0.12)
    d = _diagnose(ds)
    assert d.suggestions, f"nothing suggested; unexplained: {[u.spec for u in d.unexplained]}"
    top = d.suggestions[0]
    assert top.name == effect, top.spec
    if effect in MEASUREMENT_SIDE:
        assert top.joints == []
    else:
        assert set(top.joints) & set(ds.joints), (top.joints, ds.joints)
    assert top.heldout_after_mm < top.heldout_before_mm
    assert top.heldout_after_mm <= 1.3 * d.noise_floor_mm
    js = d.to_json_dict()
    # the fixed keys stay; keys are only ever added
    assert js["suggestions"][0]["spec"] == top.spec and {
        "noise_floor_mm", "heldout_rms_mm", "suggestions", "noise_source"} <= set(js)


@pytest.mark.parametrize("k,effect,joint,variable,signature", [
    (8, "hysteresis", 5, "dq5", 0.12), (12, "kink", 9, "q9", 0.3)])
def test_effect_outside_the_library_is_localised_not_misnamed(k, effect, joint, variable, signature):
    ds = planted_dataset(effect, k=k, joints=joint, seed=0, signature_mm=signature)
    d = _diagnose(ds)
    assert not d.suggestions, f"named a library effect: {d.suggestions[0].spec}"
    assert d.unexplained, "the structure was not found"
    u = d.unexplained[0]
    assert u.joints == [joint] and u.cand.variable == variable
    assert "no library effect explains" in d.table()


@pytest.mark.parametrize("k,seed", [(8, 100), (8, 101), (8, 102), (12, 100)])
def test_clean_data_gives_no_suggestion(k, seed):
    ds = planted_dataset("none", k=k, seed=seed)
    d = _diagnose(ds)
    assert not d.suggestions and not d.unexplained, [s.spec for s in d.suggestions]
    # without an independent noise estimate the floor is the residual's: never "at the floor"
    assert not d.at_noise_floor and "No independent noise estimate" in d.table()
    assert 0.85 < d.heldout_rms_mm / d.noise_floor_mm < 1.15
    given = diagnose(calibrate(ds.robot, ds.poses), ds.poses, sigma_pos_mm=ds.sigma_pos_mm,
                     sigma_rot_rad=ds.sigma_rot_rad)
    assert given.at_noise_floor and "At the noise floor, nothing to add" in given.table()
