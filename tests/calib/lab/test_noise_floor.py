"""The honest noise floor: where the noise comes from, what the verdict may claim, the
lens-distortion candidate, and the specs diagnose prints.

Data come from elastocal/worlds/floor_world.py (its own MDH forward kinematics, effects in closed
form, a real pose solve for the lens), not from calib's formulas; the all-specs test also
uses synthetic_images/planted.py for every library effect.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from calib import PoseTable, calibrate, paper8_robot, paper12_robot, read_pose_table, write_pose_table
from calib.effects import Lookup
from calib.lab.diagnose import diagnose
from calib.lab.diagnose.noise import pooled_dof, repeat_scatter
from calib.lab.diagnose.text import full_dict
from calib.utils.errors import IdentifiabilityError, InputError
from elastocal.worlds.floor_world import make_case
from synthetic_images.planted import LIBRARY_PLANTS, planted_dataset

ROBOT8 = paper8_robot()


def _diag(case, **kw):
    return diagnose(calibrate(case.robot, case.poses), case.poses, camera_T_c_0=case.T_c_0, **kw)


def _given(case):
    return {"sigma_pos_mm": case.sigma_pos_mm, "sigma_rot_rad": case.sigma_rot_rad}


@pytest.fixture(scope="module")
def gross():
    """A strong three-joint coupling (0.22 mm RMS) outside the library, noise 0.02 mm:
    the issue's case of a residual-based floor far above the real noise."""
    return make_case(ROBOT8, "triple", seed=1, triple_rad=2e-3, repeats=20)


def test_gross_misfit_without_independent_noise_is_never_at_the_floor(gross):
    case = make_case(ROBOT8, "triple", seed=1, triple_rad=2e-3)  # no repeats, no sigmas
    d = _diag(case)
    assert d.noise.source == "residual" and not d.noise.independent
    # the residual-based floor is many times the real noise (measured 0.205 vs 0.036 mm)
    assert d.noise_floor_mm > 3 * 0.036
    assert not d.at_noise_floor and "At the noise floor" not in d.table()
    assert d.to_json_dict()["floor_verdict"] == "no independent floor"


def test_gross_misfit_with_given_sigma_is_above_the_floor(gross):
    case = make_case(ROBOT8, "triple", seed=1, triple_rad=2e-3)
    d = _diag(case, **_given(case))
    fc = d.floor_check
    # measured 7.98x (interval 7.55-8.46); 3x leaves room for the seed
    assert fc.kind == "above floor" and fc.ratio > 3 and fc.measurably_above
    text = d.table()
    assert "At the noise floor" not in text and "held-out / floor" in text
    js = d.to_json_dict()
    assert js["noise_source"] == "given" and js["heldout_over_floor"] == pytest.approx(fc.ratio)


def test_repeated_configurations_give_the_floor(gross):
    d = _diag(gross)
    assert d.noise.source == "repeats" and d.noise.dof_pos == 3 * 2 * 20
    # 120 dof: the sigma is within ~13 % (2 sd); 25 % is a clear failure of the estimate
    assert abs(d.noise.sigma_pos_mm / gross.sigma_pos_mm - 1) < 0.25
    assert d.floor_check.kind == "above floor" and d.floor_check.ratio > 3


def test_repeat_scatter_of_clean_repeats():
    case = make_case(ROBOT8, "none", seed=4, repeats=30)
    sp, sr, dof = repeat_scatter(case.poses)
    assert dof == 60
    assert abs(sp / case.sigma_pos_mm - 1) < 0.2 and abs(sr / case.sigma_rot_rad - 1) < 0.2


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_clean_data_with_frame_spread_columns_is_at_the_floor(seed):
    """Per-row sigmas from 3 simulated frames (dof 6 per row, pooled): no suggestion, at
    the floor, and the claimed floor within 10 % of the floor with the true sigmas."""
    case = make_case(ROBOT8, "none", seed=seed, frames=3)
    d = _diag(case)
    # at most 200 x 6; unequal row levels (0.6-1.6x) pool to fewer (measured 559-728)
    assert d.noise.source == "table" and 300 < d.noise.dof_pos <= 1200
    assert not d.suggestions and not d.unexplained
    assert d.at_noise_floor and d.table().splitlines()[-1].startswith("At the noise floor")
    lo, hi = d.floor_check.interval
    assert lo < 1.0 < hi or abs(d.floor_check.ratio - 1) < 0.15


def test_lens_distortion_is_not_called_camera_scale():
    case = make_case(ROBOT8, "lens", seed=1, k1=0.002)
    d = _diag(case, **_given(case))
    assert d.suggestions and d.suggestions[0].name == "lens-distortion", [s.spec for s in d.suggestions]
    top = d.suggestions[0]
    # measured 0.0763 -> 0.0575 mm: the first-order term leaves the orientation-dependent part
    assert top.heldout_after_mm < 0.85 * top.heldout_before_mm
    assert 0.0005 < top.values["lens-distortion.k1"] + 0 * top.values.get("lens-distortion.k2", 0) < 0.004


def test_first_harmonic_is_reported_with_the_cycles_the_data_support():
    """A first harmonic (1 cycle per revolution) on joint 4 of the +/-90 deg arm: the
    reported number of cycles, or the range the data support, contains 1."""
    case = make_case(paper12_robot(), "harmonic", seed=2, joint=4, cycles=1.0, harmonic_rad=2e-3)
    d = _diag(case, **_given(case))
    top = d.suggestions[0]
    assert top.name == "harmonic" and top.joints == [4]
    option, lo, hi = top.shape_range
    assert option == "harmonics" and lo <= 1.0 <= hi and hi - lo < 2.0
    assert "per revolution" in d.table()


def test_lookup_drop_makes_the_printed_table_identifiable():
    case = make_case(ROBOT8, "none", seed=5)
    table = Lookup(joints=3, variable="q4").bind(case.robot, case.poses)
    with pytest.raises(IdentifiabilityError):
        calibrate(case.robot, case.poses, f"chebyshev,{table.spec()}")
    line = table.with_drop("line")
    assert len(line.parameters(case.robot)) == len(table.parameters(case.robot)) - 2
    calibrate(case.robot, case.poses, f"chebyshev,{line.spec()}")  # no error


def _printed_specs(d) -> list[str]:
    """Every --effects list the diagnosis prints or writes as something to run (the console
    names effects short; the machine lists are in the JSON: suggestions, unexplained)."""
    specs = re.findall(r"--effects (\S+)", d.table())
    js = d.to_json_dict()
    specs += [s["effects"] for s in js["suggestions"]]
    specs += [u["effects"] for u in full_dict(d)["unexplained"]]
    return sorted(set(s.rstrip(";)") for s in specs))


ALL_SPECS_CASES = [(name, 8) for name in LIBRARY_PLANTS] + [("kink", 12), ("hysteresis", 8)]


@pytest.fixture(scope="module")
def specs_diagnoses():
    out = []
    for name, k in ALL_SPECS_CASES:
        ds = planted_dataset(name, k=k, seed=0, signature_mm=0.12)
        d = diagnose(calibrate(ds.robot, ds.poses), ds.poses, camera_T_c_0=ds.T_c_0)
        out.append((name, ds.robot, ds.poses, d))
    for case in (make_case(ROBOT8, "triple", seed=1, triple_rad=2e-3),
                 make_case(ROBOT8, "lens", seed=1, k1=0.002)):
        out.append((case.case, case.robot, case.poses, _diag(case, **_given(case))))
    return out


def test_every_printed_spec_runs_in_calibrate(specs_diagnoses):
    ran = 0
    for name, robot, poses, d in specs_diagnoses:
        for spec in _printed_specs(d):
            try:
                calibrate(robot, poses, spec)
            except IdentifiabilityError as e:  # the bug of issue 11
                pytest.fail(f"{name}: printed '--effects {spec}' does not calibrate: {e}")
            ran += 1
    # every case prints at least one spec (a suggestion or an unexplained table) except
    # none; measured 15 specs over 14 cases
    assert ran >= len(specs_diagnoses) - 1


def test_every_suggestion_has_an_explanation_and_description(specs_diagnoses):
    n = 0
    for name, _, _, d in specs_diagnoses:
        for s in d.to_json_dict()["suggestions"]:
            assert s["explanation"].strip(), f"{name}: {s['spec']} has no explanation"
            assert s["description"].strip(), f"{name}: {s['spec']} has no description"
            n += 1
        assert not re.search(r"\)\. \.", d.table()), f"{name}: blank sentence in the verdict"
    assert n >= 10


def test_length_drift_is_described():
    """The thermal (link-length) drift has no joint: its sentence was blank."""
    from types import SimpleNamespace

    from calib.effects import Drift
    from calib.lab.diagnose.text import describe_fit

    res = SimpleNamespace(name="drift", values={"drift.length_T1": 1.5e-5}, units={},
                          cand=SimpleNamespace(term=Drift(channel="length")), spec="drift:channel=length",
                          shape_range=None)
    text = describe_fit(res)
    assert "link lengths grow by 30.0 um per metre" in text


def test_sigma_dof_column_round_trip_and_bad_input(tmp_path):
    case = make_case(ROBOT8, "none", seed=6, n=120, frames=3)
    p = write_pose_table(tmp_path / "poses.csv", case.poses)
    back = read_pose_table(p, k=8)
    assert np.allclose(back.sigma_dof, 6.0)
    assert np.allclose(back.sigma_pos_mm, case.poses.sigma_pos_mm, rtol=1e-5)
    text = p.read_text().replace(",6,", ",0,", 1) if ",6," in p.read_text() else None
    if text is not None:
        (tmp_path / "bad.csv").write_text(text)
        with pytest.raises(InputError, match="sigma_dof"):
            read_pose_table(tmp_path / "bad.csv", k=8)
    t = PoseTable(config=["a", "b"], seq=[0, 1], q_rad=np.zeros((2, 8)), T_0_K=np.stack([np.eye(4)] * 2),
                  sigma_pos_mm=[0.01, 0.02], sigma_dof=[2, 4])
    assert t.subset([1]).sigma_dof.tolist() == [4.0]


def test_pooled_dof_welch_satterthwaite():
    # equal variances: the dofs add up; one dominant row: its own dof
    assert pooled_dof(np.ones(10), np.full(10, 6.0)) == pytest.approx(60.0)
    assert pooled_dof(np.array([1.0, 1e-6]), np.array([2.0, 100.0])) == pytest.approx(2.0, rel=1e-3)
