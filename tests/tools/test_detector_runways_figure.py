"""The three-runway detector figure reads every seed of every protocol and detector from the benchmark's record."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tools.bench.detector_pretrained import UNSEEN
from tools.bench.detector_runways import TRAIN_RUNWAYS
from tools.figures.detector_runways import auroc_by_runway, draw

RUNWAYS = [*TRAIN_RUNWAYS, *UNSEEN]


def _record(base: float) -> dict[str, float]:
    return {r: base + 0.01 * i for i, r in enumerate(RUNWAYS)}


def test_the_figure_has_a_dot_per_seed_for_each_protocol_and_runway(tmp_path: Path) -> None:
    bench = {
        "per_detector": {
            "three runways/compact/seed0": _record(0.5),
            "three runways/compact/seed1": _record(0.6),
            "three runways/student/seed0": _record(0.8),
            "KMWH only/compact/seed0": _record(0.4),
        }
    }
    per = auroc_by_runway(bench, RUNWAYS)
    assert set(per) == {"three runways", "KMWH only"}
    assert np.allclose(per["three runways"]["compact"]["KSFO"], [0.54, 0.64])  # both seeds, in order
    assert per["KMWH only"]["compact"]["KMWH"] == [0.4]
    (tmp_path / "b.json").write_text(json.dumps(bench))
    assert draw(tmp_path / "b.json", tmp_path / "f.png").stat().st_size > 10_000
