"""Planted cases of the physics world run through the model lab (shared by
benchmarks/bench_lab_physics.py and tests/calib/lab/test_lab_physics.py).

A case passes when every planted effect is named (by its library name, on the planted joint
for one-joint effects) and the final held-out RMS is at most ``RATIO_MAX`` times the noise
floor of the true sigmas.
"""

from __future__ import annotations

import time

from calib import calibrate
from calib.lab.diagnose import diagnose
from calib.lab.loop import run_lab
from elastocal.worlds.physics_world import planted_case

#: signature of the gravity sag per seed (mm RMS at the measured frame)
GRAVITY_MM = (0.3, 1.0, 3.0, 0.12)
#: signature of the one-joint effects (alone, or next to gravity: at seed 3 the second
#: effect is the larger, so that the lab meets the two in the other order)
SECOND_MM = (0.08, 0.15, 0.3, 0.3)
PLANTED_KINDS = ("gravity", "load-friction", "thermal", "gravity+drift", "gravity+load-friction")
RATIO_MAX = 1.3


def expected(case) -> dict:
    """Library name -> joints that must be among the added term's (empty: any)."""
    return {name: ([] if name == "gravity" else js) for name, js in case.joints.items()}


def named_right(case, added_specs: list[str], final_effects) -> tuple[bool, str]:
    """Whether every planted effect is in the final model (on its joint), and what is missing."""
    missing = []
    for name, js in expected(case).items():
        terms = [e for e in final_effects if e.name == name]
        ok = bool(terms) and (not js or any(set(js) <= set(t.joints_of(case.robot)) for t in terms))
        if not ok:
            missing.append(name + (f" j{js[0]}" if js else ""))
    return not missing, ", ".join(missing)


def run_case(kind, arm, seed, max_steps):
    """One planted case through the lab: the final ratio to the floor, what was named."""
    size = GRAVITY_MM[seed % len(GRAVITY_MM)]
    second = SECOND_MM[seed % len(SECOND_MM)]
    case = planted_case(kind, arm, seed, signature_mm=size, second_mm=second)
    t0 = time.perf_counter()
    lab = run_lab(case.robot, case.poses, sigma_pos_mm=case.sigma_pos_mm, sigma_rot_rad=case.sigma_rot_rad,
                  max_steps=max_steps)
    last = lab.steps[-1]
    ratio = last.heldout_rms_mm / last.noise_floor_mm
    ok_name, missing = named_right(case, lab.added, lab.final.model.effects)
    return {"kind": kind, "arm": arm, "seed": seed, "ratio": ratio, "named": ok_name, "missing": missing,
            "pass": ok_name and ratio <= RATIO_MAX, "added": lab.added, "start_ratio":
            lab.steps[0].heldout_rms_mm / lab.steps[0].noise_floor_mm, "time_s": time.perf_counter() - t0,
            "planted": case.joints, "stop": lab.stop_reason}


def clean_case(arm, seed):
    """A clean data set (no planted effect): does the first diagnosis raise an alarm?"""
    case = planted_case("none", arm, seed)
    cal = calibrate(case.robot, case.poses, sigma_pos_mm=case.sigma_pos_mm, sigma_rot_rad=case.sigma_rot_rad)
    d = diagnose(cal, case.poses, sigma_pos_mm=case.sigma_pos_mm, sigma_rot_rad=case.sigma_rot_rad)
    return {"arm": arm, "seed": seed, "alarm": bool(d.suggestions),
            "top": d.suggestions[0].spec if d.suggestions else "-",
            "ratio": d.heldout_rms_mm / d.noise_floor_mm}
