"""The real TIAGo arm on FIGAROH's protocol: fit on 2021-11-30, check 2021-11-26.

Held out (another day, no re-registration), so these can fail. FIGAROH's published figures
(norm RMSE of point BL, mm, training / 11-26): registration only 3.37 / 4.87, joint offsets
2.88 / 4.23; an independent implementation agrees with them to 0.01 mm, so the 0.05 mm of
the acceptance is a bug detector, not a tolerance for a different model.
"""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_tiago import load, score  # noqa: E402

from calib.measurement import fit_points, only_points  # noqa: E402

FIGAROH_MM = {"registration": (3.37, 4.87), "offsets": (2.88, 4.23)}


@pytest.fixture(scope="module")
def sessions():
    return load()


@pytest.mark.parametrize("level", ["registration", "offsets"])
def test_figaroh_levels_reproduced(sessions, level):
    robot, train, validation = sessions
    cal = fit_points(robot, only_points(train, ["1"]), level)
    assert cal.model.n_params == {"registration": 9, "offsets": 14}[level]
    fit, held_out = score(cal, train, validation)
    assert fit == pytest.approx(FIGAROH_MM[level][0], abs=0.05)
    assert held_out == pytest.approx(FIGAROH_MM[level][1], abs=0.05)


def test_full_geometry(sessions):
    robot, train, validation = sessions
    cal = fit_points(robot, only_points(train, ["1"]), "full")
    fit, held_out = score(cal, train, validation)
    # the 33 identifiable geometric parameters (FIGAROH keeps 31: 1.64 / 3.07): 1.59 mm on
    # training, 4.17 mm held out -- more parameters than 37 postures support; thresholds 2%
    # above what we measured
    assert cal.model.n_params == 33 and cal.identifiability.full_rank
    assert fit < 1.62
    assert held_out < 4.26
    # all four points of the marker body: 1.84 / 3.61 mm (BL scored)
    cal4 = fit_points(robot, train, "full")
    fit4, held_out4 = score(cal4, train, validation)
    assert fit4 < 1.88 and held_out4 < 3.69
    gauge = dict(cal4.identifiability.gauge)
    assert "chebyshev.j1.z0_mm" in gauge  # the torso's zero: the registration's z
