"""The paper's simulation study (quick settings): acceptance figures, outputs, command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from elastocal.cli import main
from elastocal.papersim import PaperSimConfig, format_table, run_paper_sim, write_outputs


@pytest.fixture(scope="module")
def quick():
    cfg = PaperSimConfig(n_test=200, n_candidates=600, noisy_configs=(60,), seed=1)
    return run_paper_sim(cfg)


def test_noise_free_acceptance(quick):
    res = quick
    assert res["design"]["design"] == "detmax"
    assert res["n_params"] == 336
    unc = res["test_uncalibrated_mm"]["median"]
    assert 15.0 < unc < 30.0  # Table 3's errors move the flange by 20.4-20.8 mm (median)
    for m in ("adaptive", "iterative", "lm", "default"):
        r = res["methods"][m]
        assert r["converged"], (m, r["message"])
        # converged to rounding: worst parameter error (eq. 30) 4e-11 to 3.7e-10 % and test
        # median 2e-13 to 1.3e-12 mm over seeds 1-3 (docs/results.md: 5e-11 to 3e-10 %); bounds 5x
        # and 8x above the worst, for rounding. One iteration short leaves >= 4e-6 mm.
        assert r["accuracy_converged_max_pct"] < 2e-9, m
        assert r["test_converged_mm"]["median"] < 1e-11, m
        # one linear step leaves large errors (paper: 1e3-9e3 % for some parameters; ours
        # 131-343 % over seeds 1-3, 261-285 % in docs/results.md): bound 1.3x below the smallest
        assert r["accuracy_first_step_max_pct"] > 100.0, m
        # one-step median 1.17-2.00 mm over seeds 1-3 (docs/results.md: 1.275-1.644 mm); bounds 2x
        # outside that range
        assert 0.6 < r["test_first_step_mm"]["median"] < 4.0, m
        h = r["history"]
        assert len(h["step_norm"]) == len(h["test_median_mm"]) >= 2
        assert h["test_median_mm"][0] == pytest.approx(unc)
        assert h["test_median_mm"][-1] < 1e-11
    # M1's weights are the paper's simulation settings
    assert res["methods"]["adaptive"]["history"]["weights"][1] == [1.0, 0.5, 0.5]


def test_noisy_variant(quick):
    nz = quick["noisy"]
    row = nz["by_n"][0]
    assert row["n_configs"] == 60
    for key in ("detmax", "random"):
        d = row[key]
        assert abs(d["default"]["median_mm"] - d["gn"]["median_mm"]) <= 0.05 * d["gn"]["median_mm"]
        # measured error is of the size the design predicts (same noise, linearised)
        assert 0.5 < d["default"]["median_mm"] / d["predicted_median_mm"] < 2.0
    at = nz["methods_at_n_configs"]
    assert set(at) >= {"adaptive", "iterative", "lm", "default", "gn"}


def test_outputs_and_table(quick, tmp_path):
    paths = write_outputs(quick, tmp_path / "ps", command="elastocal paper-sim --test 200")
    names = {p.name for p in paths}
    assert {"paper_sim.json", "summary.md", "fig4_accuracy_per_parameter.png",
            "fig6_residual_boxplots.png", "fig7_step_norm.png",
            "fig8_test_residual_per_iteration.png", "noisy_error_vs_configs.png"} <= names
    for p in paths:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
    d = json.loads((tmp_path / "ps" / "paper_sim.json").read_text())
    assert d["methods"]["default"]["converged"]
    assert np.isclose(d["test_uncalibrated_mm"]["median"], quick["test_uncalibrated_mm"]["median"])
    table = format_table(quick)
    assert "28.629" in table and "M1 adaptive" in table and "M3 LM" in table
    md = (tmp_path / "ps" / "summary.md").read_text()
    assert "elastocal paper-sim --test 200" in md


def test_paper_sim_command(tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(["-q", "paper-sim", "--out", str(out), "--test", "100", "--candidates", "300",
               "--methods", "default,iterative", "--noisy-configs", "60", "--seed", "2"])
    assert rc == 0
    d = json.loads((out / "paper_sim.json").read_text())
    assert set(d["methods"]) == {"default", "iterative"}
    assert d["settings"]["n_test"] == 100
    assert (out / "fig7_step_norm.png").is_file()


def test_demo_is_registered(capsys):
    with pytest.raises(SystemExit) as e:
        main(["demo", "--help"])
    assert e.value.code == 0
    assert "--out" in capsys.readouterr().out
