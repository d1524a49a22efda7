"""The study stages, one module each, and their registry in run order (``STAGES``).

Each stage module defines ``STAGE``: its name, config schema, the stages it reads and a
plain ``run_<stage>(config, ctx) -> StageResult`` that the CLI can call too.
"""

from __future__ import annotations

from dataclasses import replace

from tools import headlines
from tools.stages import (
    controller,
    detector,
    explain,
    mitigation,
    policy,
    preview,
    render,
    retrain,
    rollouts,
    tube,
)
from tools.stages.base import Bench, Context, RecordedTube, Stage, StudyError

# The facts of the stages whose modules other work holds today (2026-12-18), to move onto their
# STAGE lines: then these four entries read ``policy.STAGE``, ``tube.STAGE`` and so on again.
_POLICY = replace(policy.STAGE, expected_s=27)
_TUBE = replace(
    tube.STAGE,
    expected_s=103,
    headline=headlines.TUBE,
    tubes=(RecordedTube("tube", "tube", (214, 39, 40)),),
    benches=(
        Bench("reach", "the true-state P-controller's NRT against the grid reference, KMWH, two conditions"),
        Bench("reach_vision", "the vision controller's tubes against 1,000 rollouts a condition, KMWH x six"),
        Bench(
            "reach_vision_calibrated", "reach_vision's densest NRT calibrated by 300 rollouts, checked by 600"
        ),
        Bench("reach_day", "one NRT over a continuum of conditions, checked at held-out ones"),
    ),
)
_MITIGATION = replace(
    mitigation.STAGE,
    expected_s=150,
    headline=headlines.MITIGATION,
    tubes=(
        RecordedTube("pipeline_tube", "pipeline_tube", (255, 127, 14)),
        RecordedTube("speed_tube", "speed_tube", (44, 160, 44)),  # read at its 5 m/s start
    ),
    benches=(
        Bench("safety", "the control rate of the VBC alone and of the pipeline, one aircraft at 360x200"),
        Bench("mitigation", "both pipelines' tubes checked by 300 rollouts a condition, night and evening"),
    ),
)
_RETRAIN = replace(
    retrain.STAGE,
    expected_s=192,
    headline=headlines.RETRAIN,
    tubes=(RecordedTube("tube", "retrained_tube", (31, 119, 180)),),
    benches=(Bench("retrain", "every network's prediction error and failures on 125 shared paths a runway"),),
)

STAGES: tuple[Stage, ...] = (
    preview.STAGE,
    render.STAGE,
    controller.STAGE,
    rollouts.STAGE,
    _POLICY,
    _TUBE,
    explain.STAGE,
    detector.STAGE,
    _MITIGATION,
    _RETRAIN,
)

__all__ = ["STAGES", "Bench", "Context", "RecordedTube", "Stage", "StudyError", "stages"]


def stages() -> dict[str, Stage]:
    """Stage name -> stage, in run order (a stage runs after every stage it needs)."""
    return {s.name: s for s in STAGES}
