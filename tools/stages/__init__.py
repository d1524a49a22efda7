"""The study stages, one module each, and their registry in run order (``STAGES``).

Each stage module defines ``STAGE``: its name, config schema, the stages it reads and a
plain ``run_<stage>(config, ctx) -> StageResult`` that the CLI can call too.
"""

from __future__ import annotations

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

STAGES: tuple[Stage, ...] = (
    preview.STAGE,
    render.STAGE,
    controller.STAGE,
    rollouts.STAGE,
    policy.STAGE,
    tube.STAGE,
    explain.STAGE,
    detector.STAGE,
    mitigation.STAGE,
    retrain.STAGE,
)

__all__ = ["STAGES", "Bench", "Context", "RecordedTube", "Stage", "StudyError", "stages"]


def stages() -> dict[str, Stage]:
    """Stage name -> stage, in run order (a stage runs after every stage it needs)."""
    return {s.name: s for s in STAGES}
