"""The day-failures gallery and the evening measure's input transforms."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tools.figures.day_failures import caption, day_failures_png, gallery
from tools.figures.day_failures_evening import contrast_matched, shifted


def test_the_gallery_shows_reproduced_failures_only_with_what_saves_each(tmp_path: Path) -> None:
    starts = [
        {"start": [1.0, 150.0, 5.0], "failed": True, "saved_by": ["side_stripes"],
         "error_state": [2.0, 160.0, 9.0], "error_estimate": [-8.5, 3.0]},
        {"start": [0.0, 120.0, 0.0], "failed": False, "saved_by": []},
        {"start": [-1.0, 130.0, 2.0], "failed": True, "saved_by": []},
    ]  # fmt: skip
    cell = {"runway": "KATL", "condition": "morning-clear", "attribution": {"starts": starts}}
    (tmp_path / "KATL.json").write_text(json.dumps({"cells": [cell]}))
    frames = np.arange(3)[:, None, None, None] * np.ones((3, 4, 6, 3), np.uint8)
    np.savez(tmp_path / "KATL.npz", **{"morning-clear": frames})  # type: ignore[arg-type]
    images, captions = gallery(tmp_path, per_cell=5)
    assert [int(im[0, 0, 0]) for im in images] == [0, 2]
    assert "px +2.0 m, th +9 deg; read -8.5, +3" in captions[0] and "saved by: side_stripes" in captions[0]
    assert captions[1].endswith("saved by: unexplained")
    assert day_failures_png(tmp_path, tmp_path / "g.png").stat().st_size > 0
    assert caption("KEWR", "evening-clear", starts[2]).startswith("KEWR evening-clear\npx -1.0 m")


def test_the_shift_gives_mean_one_half_and_contrast_matching_the_target_std() -> None:
    raw = np.random.default_rng(0).uniform(0.1, 0.3, (5, 128))
    f = shifted(raw)
    assert f.mean(axis=1) == pytest.approx(np.full(5, 0.5), abs=1e-6)
    m = contrast_matched(f, 0.1)
    assert m.std(axis=1) == pytest.approx(np.full(5, 0.1), rel=1e-3)
    assert m.mean(axis=1) == pytest.approx(np.full(5, 0.5), abs=1e-6)
