"""What a study stage is: its config schema, the stages it reads, and the function that runs it.

A stage module defines ``STAGE = Stage(...)`` around a plain ``run_<stage>(config, ctx)``;
``tools.stages.STAGES`` lists them in run order. The record is the one registry of what is known
per stage: the summary reads its headline, the study recording its tubes, the progress line its
expected time, and ``python -m tools.bench`` its benchmarks, so a new stage is added in one place.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel

from airsim.infra.errors import InputError
from tools.report import StageResult

if TYPE_CHECKING:
    from tools.headlines import Headline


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
class RecordedTube:
    """A tube a stage leaves as an artifact, drawn in the study recording under ``name`` in colour ``rgb``."""

    artifact: str  # the stage's artifact name (its folder holds the tube's card)
    name: str  # the tube's name in the recording (``state/<condition>/tube/<name>``)
    rgb: tuple[int, int, int]


@dataclass(frozen=True)
class Bench:
    """A benchmark that measures a stage at a larger size: ``python -m tools.bench <module>``.

    One that only runs the stage at that size is a study file (``study``, shipped in ``studies/``,
    extending the quickstart), run by ``tools.bench.study_bench``; ``quick`` is the settings its
    ``--quick`` run lays over it. Any other is a module of ``tools.bench`` with ``run(quick=False)``.
    """

    module: str  # the benchmark's name; a module of ``tools.bench`` unless ``study`` is given
    size: str  # what it runs, in a line (its docstring or study file has the detail)
    study: str | None = None  # a shipped study file's name: the stage at the benchmark's size
    quick: dict[str, Any] = field(default_factory=dict)  # ``--quick``: stage tables laid over the study


@dataclass(frozen=True)
class Stage:
    """A stage: its config schema, the stages it reads, the function that runs it, and what else is known of it.

    ``expected_s`` is its wall time at the quickstart's size on 2 cores: the progress line's
    estimate where neither an earlier run nor the study file times it.
    """

    name: str
    config: type[BaseModel]
    needs: tuple[str, ...]
    run: Callable[[Any, Context], StageResult]
    expected_s: float | None = None
    headline: Headline | None = None  # the rows the report's summary opens with (None: the stage has none)
    tubes: tuple[RecordedTube, ...] = ()  # the tubes the study recording draws
    benches: tuple[Bench, ...] = ()  # the benchmarks that measure it at a larger size
    doc: str = ""

    def __post_init__(self) -> None:
        if not self.doc:  # the run function's first docstring line
            object.__setattr__(self, "doc", (self.run.__doc__ or "").strip().splitlines()[0])
