"""Distillation: a compact student fits a teacher's scores, soft targets and all, and says what it was fitted to."""

from __future__ import annotations

import numpy as np
import pytest

from safety.detector import detector_inputs
from safety.detector.distil import distil
from safety.detector.metrics import auroc
from safety.detector.training import DetectorTrainConfig


def test_student_ranks_frames_as_its_teacher_and_refuses_a_score_per_other_frame() -> None:
    rng = np.random.default_rng(0)
    level = rng.uniform(40, 220, 160)  # brightness; the teacher: darker frames fail, smoothly
    frames = np.clip(level[:, None, None, None] + rng.normal(0, 6, (160, 32, 64, 3)), 0, 255).astype(np.uint8)
    sigma = 1 / (1 + np.exp((level - 130) / 15))  # (160,) in (0, 1)
    cfg = DetectorTrainConfig(input_size=(32, 16), channels=(4, 8), hidden=8, epochs=20, val_fraction=0.0)
    x = detector_inputs(frames, cfg.input_size)
    det, _ = distil(sigma, x, cfg, progress=False)
    s = det.score(frames)
    assert auroc(s, sigma >= 0.5) > 0.95 and det.card["distilled"]["frames"] == 160
    with pytest.raises(ValueError, match="`teacher_sigma` must be \\(160,\\)"):
        distil(sigma[:-1], x, cfg, progress=False)
