"""The embedded default scenario: the paper's experiment in the synthetic world.

The 8-joint arm of Table 4 (Table-3-sized random errors, elasticity that grows and
stiffens with the payload, gravity compliance, backlash and cable friction), the 5120 x
5120 camera of Table 5 (the user has its datasheet and 20 pictures of a calibration
board), marker-1 on the last link and marker-2 beside the base (printed to a print shop's
tolerance), a laser-tracker set-up, 60 DETMAX configurations among those where marker-1 is
visible, measured at several payloads, and 100 held-out validation configurations.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

DEFAULT_LOADS_KG = (0.0, 0.5, 1.0)


@dataclass(frozen=True)
class Scenario:
    """Settings of the synthetic experiment (see the module docstring).

    configs : calibration configurations (measured at every payload)
    validation : held-out configurations (their true poses are the validation targets)
    validation_images : render the validation configurations too (measured held-out check)
    frames : pictures per configuration; setup_frames : per tracker set-up configuration
        (they serve only the dual-target hand-eye route; at most 10 by default)
    scale : camera pixels per side relative to 5120
    hidden : hidden-effect specs planted in the true arm (``name:key=value``), after the lab
        world's own
    world : "lab" (what a laboratory does not know is kept from the user; its own gravity,
        backlash and friction in the arm) or "clean" (the user is told the truth)
    calibration_frames : board pictures for the camera calibration (None: 20 in the lab
        world, none in the clean one)
    """

    configs: int = 60
    validation: int = 100
    loads_kg: tuple[float, ...] = DEFAULT_LOADS_KG
    frames: int = 3
    setup_frames: int | None = 10
    seed: int = 0
    scale: float = 1.0
    validation_images: bool = False
    hidden: tuple[str, ...] = ()
    design: str = "detmax"
    workers: int = 2
    world: str = "lab"
    calibration_frames: int | None = None


def write_scenario(out_dir, sc: Scenario = Scenario(), force: bool = False,
                   progress: bool = True):
    """Render the scenario's dataset into ``out_dir``; returns the DatasetSummary."""
    from elastocal.commands.synth import parse_hidden
    from synthetic_images.dataset import synthesize

    hidden = [parse_hidden(h) for h in sc.hidden]
    return synthesize(
        out_dir, configs=sc.configs, frames=sc.frames, loads_kg=list(sc.loads_kg),
        validation=sc.validation, seed=sc.seed, scale=sc.scale, design=sc.design,
        hidden=hidden, render_validation=sc.validation_images, workers=sc.workers,
        force=force, progress=progress, world_kind=sc.world,
        calibration_frames=sc.calibration_frames,
        setup_frames=None if sc.setup_frames is None else min(sc.frames, sc.setup_frames),
        extra={"demo_scenario": json.loads(json.dumps(sc.__dict__))},
    )
