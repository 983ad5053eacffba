"""The diagnosis on point tables (the real TIAGo): candidate columns of point rows.

A point row measures a position in the measuring frame and no rotation. The diagnosis
scores a candidate by its error columns; they must be the model's own (the exact Jacobian
of ``Model.residuals_and_jacobian``, which test_effects_contract checks by finite
differences), not frame-K pose-error columns with rotation rows: those buried arm_6's
backlash on this data (absorption 1e-5 instead of 0.46).
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_tiago import load  # noqa: E402

from calib.effects.registry import parse_effects  # noqa: E402
from calib.lab.diagnose import diagnose  # noqa: E402
from calib.lab.diagnose.columns import ColumnFactory  # noqa: E402
from calib.lab.diagnose.linalg import whitened  # noqa: E402
from calib.measurement import fit_points  # noqa: E402


@pytest.fixture(scope="module")
def offsets_fit():
    robot, train, _ = load()
    return robot, train, fit_points(robot, train, "offsets", loss="linear")


@pytest.mark.parametrize("spec", ["backlash:joints=7", "gravity", "load-friction:joints=7"])
def test_point_row_columns_are_the_models(offsets_fit, spec):
    robot, train, cal = offsets_fit
    model = cal.model.bind(train)
    sigma = np.tile([0.5, 0.5, 0.5, 1e-4, 1e-4, 1e-4], (train.n, 1))
    err, _, _ = whitened(model, cal.params, train, sigma)
    effect = parse_effects(spec)[0].bind(robot, train)
    A, _ = ColumnFactory(model, cal.params, train, err, sigma).whitened([effect])
    extended = cal.model.with_effects(parse_effects(spec)[0]).bind(train)
    p = np.concatenate([cal.params, np.zeros(extended.n_params - model.n_params)])
    _, _, J = whitened(extended, p, train, sigma)
    expected = J[:, model.n_params:]
    assert np.abs(expected).max() > 0
    np.testing.assert_allclose(A, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    # point rows: no rotation rows
    assert not np.any(A.reshape(train.n, 6, -1)[:, 3:])


def test_joint_side_effect_found_on_points(offsets_fit):
    """On the offsets fit, arm_6's direction-dependent lost motion (backlash or load
    friction of joint 7, FIGAROH's suspect) is significant at the diagnosis' FDR."""
    _, train, cal = offsets_fit
    d = diagnose(cal, train, loss="linear")
    joint7 = [r for r in d.results if r.cand.effect.spec().split(":")[0] in ("backlash", "load-friction")
              and tuple(r.joints) == (7,)]
    assert joint7 and min(r.q_value for r in joint7) < 0.01
