"""The model lab on independently written physics (a CI-sized subset of
benchmarks/bench_lab_physics.py; the world is elastocal/worlds/physics_world.py: its own chain,
static gravity recursion, friction and time laws).

Each case runs the whole lab with the true sigmas; it must name every planted effect (on
its joint for one-joint effects) and end within 1.2x the noise floor of the true sigmas
(the issue's goal is 1.3x; these cases measured 0.98-1.08x, see the comments). Clean data
sets must get no suggestion.
"""

from __future__ import annotations

import pytest

from benchmarks.bench_lab_physics import clean_case, run_case

#: measured final held-out / floor: gravity+drift 0.98, gravity+load-friction 1.00 (both
#: need the inertials re-estimated once the second effect is in), load-friction 1.01,
#: thermal 1.00; the bound leaves 10-20 % for load from other jobs changing nothing but
#: time, and for numerical noise in the fits
RATIO_MAX = 1.2


@pytest.mark.slow
@pytest.mark.parametrize("kind,arm,seed", [
    ("gravity+drift", "paper8", 1),     # gravity 1.0 mm, drift 0.15 mm on joint 3
    ("load-friction", "seven", 1),      # 0.15 mm on joint 2 of the 7-axis arm
    ("thermal", "paper8", 2),           # 0.3 mm, link of joint 3, warm-up law
])
def test_lab_names_the_physics_and_reaches_the_floor(kind, arm, seed):
    r = run_case(kind, arm, seed, max_steps=5)
    assert r["named"], f"missing {r['missing']}; added {r['added']}"
    assert r["ratio"] <= RATIO_MAX, (r["ratio"], r["added"])
    assert r["start_ratio"] > 1.5  # the planted effect was visible to begin with


@pytest.mark.parametrize("arm,seed", [("paper8", 100), ("seven", 101)])
def test_clean_physics_world_gives_no_suggestion(arm, seed):
    c = clean_case(arm, seed)
    assert not c["alarm"], c["top"]
