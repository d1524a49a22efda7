"""The detector stage's teacher and student: off by default, and without the extra a note, not a crash."""

from __future__ import annotations

from typing import Any

import pytest

from tools.report import StageResult
from tools.stages import detector_student
from tools.stages.detector import DetectorStageConfig


def test_the_teacher_and_student_are_off_by_default() -> None:
    assert DetectorStageConfig().student is False
    assert DetectorStageConfig(student=True).student is True


def test_without_the_pretrained_extra_the_stage_notes_the_skip_and_goes_on(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(detector_student, "find_spec", lambda name: None)
    res = StageResult()
    run: Any = object()  # never read: the skip comes first
    detector_student.teacher_and_student(DetectorStageConfig(student=True), run, None, res)  # type: ignore[arg-type]
    assert res.tables == [] and "[pretrained]" in res.notes[0] and "pip install" in res.notes[0]
