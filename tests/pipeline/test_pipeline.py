"""End-to-end runs of ``elastocal run`` on small synthetic datasets (reduced-scale images).

The dataset is rendered once per session at a quarter of the paper camera's resolution;
the checks are against the synthetic world's truth (validation on the true arm), not
against the code itself.
"""

from __future__ import annotations

import csv
import html
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from elastocal.cli import main
from pipeline import RunOptions, run_pipeline
from pipeline.parallel import DaskExecutor, Executor

LOADS = (0.0, 0.5, 1.0)


@pytest.fixture(scope="session")
def dataset(tmp_path_factory) -> Path:
    from synthetic_images.dataset import synthesize

    # the clean world (the user is told the truth, the arm has the model's physics only):
    # these tests check the chain and its figures, test_run_in_the_lab_world the harder one
    d = tmp_path_factory.mktemp("pipe") / "ds"
    synthesize(d, configs=34, frames=2, loads_kg=LOADS, validation=6, scale=0.25, seed=2,
               progress=False, workers=2, world_kind="clean")
    return d


@pytest.fixture(scope="session")
def first_run(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("pipe") / "run"
    res = run_pipeline(dataset, out, RunOptions(scheduler="serial", quiet=True, lab=False,
                                                compare_methods=("adaptive",)))
    return out, res


def _json(p):
    import json

    return json.loads(Path(p).read_text())


def test_run_calibrates_and_validates_on_the_true_arm(first_run):
    """The figures this scenario reaches (quarter-scale images, 2 frames, 34 configurations
    x 3 payloads, 6 validation targets per payload), measured over dataset seeds 2-8 (the
    test uses seed 2); docs/results.md's 0.0152 mm is the full-resolution, 5-frame, 60-configuration
    run. Bounds are 1.5-2x outside the measured range."""
    out, res = first_run
    assert res.report.is_file()
    v = _json(out / "validate" / "validation.json")
    comp = v["compensated_true_arm"]["default"]
    before, after = comp["nominal"]["pos_mm"]["median"], comp["converged"]["pos_mm"]["median"]
    one_step = comp["one step"]["pos_mm"]["median"]
    full_ik = comp["converged (full-model IK)"]["pos_mm"]["median"]
    # uncalibrated: 3.3-7.1 mm (seed 2: 6.6 mm)
    assert before > 2.0
    # classified compensation on the true arm: 0.047-0.077 mm (seed 2: 0.050 mm), 48-131x
    # below uncalibrated; full-model IK 0.039-0.071 mm
    assert after < 0.12 and full_ik < 0.12
    assert after < before / 25
    # iterating beats one linear step (one step 0.089-0.146 mm: 1.15-2.9x the converged)
    assert after < one_step
    assert comp["converged"]["ik_failed"] == 0
    # the paper's M1 is reported too and converges to the same model: its true-arm median
    # equals the default's to 2.3e-8 relative (seeds 2-8)
    m1 = v["compensated_true_arm"]["adaptive"]["converged"]["pos_mm"]["median"]
    assert m1 == pytest.approx(after, rel=1e-6)
    # held-out payload: interpolation (eq. 26) and the joint payload fit both predict it,
    # 0.027-0.071 mm on the true arm, the two routes within 2.8 % of each other
    hl = [r["median"] for r in v["heldout_loads"]["0.5"]["compensated_true_arm"].values()]
    assert len(hl) == 2 and max(hl) < 0.12
    assert abs(hl[0] - hl[1]) < 0.1 * max(hl)
    ident = _json(out / "identify" / "identify.json")
    assert ident["loads_kg"] == list(LOADS)
    assert any(f["load_kg"] is None for f in ident["fits"])  # the joint fit across loads


@pytest.fixture(scope="module")
def lab_run(tmp_path_factory):
    """The default (lab) world at quarter scale: datasheet camera.json and 12 board
    pictures, T_m2_0 to the tracker's MPE, printed markers, gravity/backlash/friction and a
    payload curvature in the arm, marker-1 vibrating at the paper's repeatability; 60
    configurations x 3 payloads, 2 frames (one frame cannot tell the vibration from the
    pose: vision pools the frame-to-frame scatter), the lab on."""
    from synthetic_images.dataset import synthesize

    d = tmp_path_factory.mktemp("lab") / "ds"
    synthesize(d, configs=60, frames=2, loads_kg=LOADS, validation=6, scale=0.25, seed=5,
               progress=False, workers=2, calibration_frames=12)
    out = d.parent / "run"
    run_pipeline(d, out, RunOptions(scheduler="serial", quiet=True, compare_methods=()))
    return out


def test_run_in_the_lab_world(lab_run):
    """The figures of one seed (5; measured once, so the bounds are wide): the camera is
    calibrated from the board pictures (the datasheet was 0.24 % / 6.8 px off), the paper's
    model leaves a paper-sized residual, the budget predicts it to within 2x, and the lab
    names the planted physics and brings the held-out error down."""
    out = lab_run
    intr = _json(out / "intrinsics" / "intrinsics.json")
    # 11 or 12 of the 12 frames: with the true lens's beyond-model trefoil (0.030 px left
    # at the image corners by the best fit) frame 010's RMS is 0.017 px against the median
    # 0.008 px; the old 1.5x-median rule dropped it, the 3x rule (vision/bundle.py) keeps it
    assert intr["calibrated"] and intr["frames_used"] >= 11
    v = _json(out / "validate" / "validation.json")
    # every intrinsic parameter within 3 of its own sigma of the true camera (measured 1.74;
    # 1.6 before the trefoil)
    assert v["chain"]["intrinsics"]["worst_error_over_sigma"] < 3.0
    comp = v["compensated_true_arm"]["default"]
    # the paper's model on the true arm: 7.75 -> 0.668 mm median (0.638 before the trefoil
    # and the defocus; the clean world's 0.047-0.077 mm, see above): above 0.3 mm, and
    # still far below uncalibrated
    assert comp["converged"]["pos_mm"]["median"] > 0.3
    assert comp["converged"]["pos_mm"]["median"] < comp["nominal"]["pos_mm"]["median"] / 5
    # error budget: predicted 0.610 mm RMS against 0.778 mm measured (ratio 0.78)
    b = _json(out / "budget" / "budget.json")
    assert 0.5 < b["total"]["rms_mm"] / b["measured"]["rms_mm"] < 2.0
    assert {r["source"] for r in b["rows"]} >= {"intrinsics", "corner noise", "marker print",
                                                "T_m2_0", "tracker fits"}
    # the lab: 1.52 -> 0.153 mm held-out RMS (10x) naming backlash and gravity
    lab = _json(out / "lab" / "lab.json")
    assert lab["final_heldout_rms_mm"] < 0.3 * lab["steps"][0]["heldout_rms_mm"]
    added = " ".join(lab["final_effects"])
    assert "backlash" in added and "gravity" in added


def test_lab_model_is_validated_like_the_others(lab_run):
    """Issue 18, item 8: the lab's final model goes through the validate stage's checks on
    the same held-out targets (same nominal error, the same true arm) and its true-arm
    error stands next to the paper's model in lab/validation.json, the lab's headline and
    the report. The lab's model, with the gravity and backlash it names, must beat the
    paper's model on the true arm (full-model IK for both): the demo at quarter scale
    measured 0.481 mm against 1.07 mm (0.45x); the bound 0.8x leaves room for the seed."""
    out = lab_run
    lv = _json(out / "lab" / "validation.json")
    lab = lv["compensated_true_arm"]["lab"]
    paper = _json(out / "validate" / "validation.json")["compensated_true_arm"]["default"]
    assert lab["nominal"]["pos_mm"]["n"] == paper["nominal"]["pos_mm"]["n"] == lv["n_targets"]
    assert lab["nominal"]["pos_mm"]["median"] == pytest.approx(paper["nominal"]["pos_mm"]["median"],
                                                               rel=1e-9)
    lab_mm = lab["converged (full-model IK)"]["pos_mm"]["median"]
    paper_mm = paper["converged (full-model IK)"]["pos_mm"]["median"]
    assert lab_mm < 0.8 * paper_mm, (lab_mm, paper_mm)
    assert lv["true_arm"]["full-model IK"] == pytest.approx({"lab": lab_mm, "default": paper_mm})
    assert "measured" in lv and lv["measured"]["lab"]["converged"]["pos_mm"]["n"] > 0
    headline = _json(out / "lab" / "stage.json")["summary"]["headline"]
    words = f"true arm {lab_mm:.3g} mm with the lab's model (default model {paper_mm:.3g} mm"
    assert words in headline
    assert words in html.unescape((out / "report.html").read_text())


def test_stages_are_cached_and_from_stage_reruns(first_run, dataset, capsys):
    out, _ = first_run
    events = []
    res = run_pipeline(dataset, out, RunOptions(scheduler="serial", quiet=True, lab=False,
                                                compare_methods=("adaptive",)),
                       progress=events.append)
    assert not any(r.ran for r in res.stages)
    # progress goes to the callback, nothing is printed (the lab is off: 8 of 9 stages)
    assert [(e.name, e.status) for e in events] == [(r.name, "reused") for r in res.stages]
    assert events[-1].message() == f"[9/9] report: unchanged, reusing {out / 'report'}"
    assert capsys.readouterr().out == ""
    res = run_pipeline(dataset, out, RunOptions(scheduler="serial", quiet=True, lab=False,
                                                compare_methods=("adaptive",),
                                                from_stage="validate"))
    ran = {r.name: r.ran for r in res.stages}
    assert ran == {"intrinsics": False, "vision": False, "handeye": False, "poses": False,
                   "identify": False, "validate": True, "budget": True, "report": True}
    # a changed setting re-runs identification and what follows it, not vision
    res = run_pipeline(dataset, out, RunOptions(scheduler="serial", quiet=True, lab=False,
                                                compare_methods=()))
    ran = {r.name: r.ran for r in res.stages}
    assert not ran["vision"] and not ran["handeye"] and ran["identify"] and ran["report"]


def test_problem_dataset_runs_to_the_end_and_lists_what_it_left_out(dataset, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(dataset, bad)
    configs = [r["config"] for r in csv.DictReader((bad / "configs.csv").open())]
    shutil.rmtree(bad / "images" / configs[3])  # a missing image folder
    for png in (bad / "images" / configs[5]).glob("*.png"):  # a configuration without marker
        import cv2

        img = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(png), np.full_like(img, 90))
    shutil.rmtree(bad / "tracker")  # no tracker files at all
    out = tmp_path / "out"
    rc = main(["-q", "run", "--dataset", str(bad), "--out", str(out), "--no-lab",
               "--compare", "", "--scheduler", "serial"])
    assert rc == 0
    excluded = _json(out / "poses" / "summary.json")["excluded"]
    assert configs[3] in excluded and configs[5] in excluded
    he = _json(out / "handeye" / "summary.json")
    assert he["fallback"]
    assert "marker" in _json(out / "identify" / "identify.json")["effects"]
    html = (out / "report.html").read_text()
    assert configs[3] in html and configs[5] in html and "NO TRACKER DATA" in html
    # the input folder is untouched by the run
    assert not (bad / "poses_cam.csv").exists()


def test_too_little_left_stops_with_one_clear_message(dataset, tmp_path, capsys):
    bad = tmp_path / "few"
    shutil.copytree(dataset, bad, ignore=shutil.ignore_patterns("images"))
    (bad / "images").mkdir()
    configs = [r["config"] for r in csv.DictReader((bad / "configs.csv").open())]
    for c in configs[:10] + [p.name for p in (dataset / "images").iterdir()
                             if not p.name.startswith(("c", "v"))]:
        shutil.copytree(dataset / "images" / c, bad / "images" / c)
    rc = main(["-q", "run", "--dataset", str(bad), "--out", str(tmp_path / "o"), "--no-lab",
               "--compare", "", "--scheduler", "serial"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "configurations" in err[0] and "Traceback" not in err[0]


def test_dask_cluster_gives_the_same_marker_poses(dataset, first_run, tmp_path):
    from distributed import Client, LocalCluster

    out_local, _ = first_run
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        ex = DaskExecutor(client, quiet=True)
        assert ex.address.startswith("tcp://")
        run_pipeline(dataset, tmp_path / "dask", RunOptions(quiet=True, lab=False,
                                                            compare_methods=()), executor=ex)
    a = (out_local / "vision" / "poses_cam.csv").read_text()
    b = (tmp_path / "dask" / "vision" / "poses_cam.csv").read_text()
    assert a == b


def test_serial_executor_keeps_order():
    assert Executor(quiet=True).map(lambda x: x * x, [3, 1, 2]) == [9, 1, 4]


def test_report_renders_in_headless_chromium(first_run, tmp_path):
    out, _ = first_run
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("ELASTOCAL_REQUIRE_CHROMIUM"):
            pytest.fail("chromium is required here (apt-get install chromium)")
        pytest.skip("chromium not installed (apt-get install chromium)")
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
           "--virtual-time-budget=5000", "--dump-dom", (out / "report.html").as_uri()]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=120).stdout
    assert 'data-broken-images="0"' in dom
    n_images = int(dom.split('data-images="')[1].split('"')[0])
    assert n_images >= 6
    assert "Validation on held-out configurations" in dom
