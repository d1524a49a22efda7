"""The detector stage's teacher and student: off by default, and without the extra a note, not a crash."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from tools.report import StageResult
from tools.stages import detector_student
from tools.stages.detector import DetectorStageConfig


def test_the_teacher_and_student_are_off_by_default() -> None:
    assert DetectorStageConfig().student is False and DetectorStageConfig().student_extra is None
    assert DetectorStageConfig(student=True).student is True


def test_the_students_unlabelled_frames_are_on_runway_states_of_the_asked_runways(tmp_path: Path) -> None:
    from airsim.world.runways import runway

    extra = {"runways": ["KATL"], "conditions": ["evening-clear", "night-clear"], "n": 6}
    cfg = DetectorStageConfig(student=True, student_extra=extra, workers=0)  # type: ignore[arg-type]
    ds = detector_student._extra_renders(cfg, SimpleNamespace(stage_dir=tmp_path))  # type: ignore[arg-type]  # noqa: SLF001
    assert (
        len(ds) == 12 and ds.runways == ["KATL"] and sorted(ds.conditions) == ["evening-clear", "night-clear"]
    )
    assert np.all(np.abs(ds.state[:, 0]) < runway("KATL").half_width_m)


def test_without_the_pretrained_extra_the_stage_notes_the_skip_and_goes_on(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(detector_student, "find_spec", lambda name: None)
    res = StageResult()
    run: Any = object()  # never read: the skip comes first
    detector_student.teacher_and_student(DetectorStageConfig(student=True), run, None, res)  # type: ignore[arg-type]
    assert res.tables == [] and "[pretrained]" in res.notes[0] and "pip install" in res.notes[0]
