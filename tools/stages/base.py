"""What a study stage is: its config schema, the stages it reads, and the function that runs it.

A stage module defines ``STAGE = Stage(...)`` around a plain ``run_<stage>(config, ctx)``;
``tools.stages.STAGES`` lists them in run order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from airsim.errors import InputError
from tools.report import StageResult


class StudyError(InputError):
    """A malformed study file, an unknown stage, or a stage that cannot run."""


@dataclass
class Context:
    """What a stage sees: the run folder, its own folder, and the results of the stages before it."""

    run_dir: Path
    stage_dir: Path
    upstream: dict[str, StageResult]

    def artifact(self, stage: str, name: str) -> Path:
        """An upstream stage's artifact path (absolute)."""
        if stage not in self.upstream:
            raise StudyError(f"this stage needs the `{stage}` stage before it in the study file.")
        return self.run_dir / self.upstream[stage].artifacts[name]


@dataclass(frozen=True)
class Stage:
    """A stage: its config schema, the stages it reads, and the function that runs it."""

    name: str
    config: type[BaseModel]
    needs: tuple[str, ...]
    run: Callable[[Any, Context], StageResult]
    doc: str = ""

    def __post_init__(self) -> None:
        if not self.doc:  # the run function's first docstring line
            object.__setattr__(self, "doc", (self.run.__doc__ or "").strip().splitlines()[0])
