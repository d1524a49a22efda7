"""`workbench safety eval` end to end at test size: the pipeline's tube, rollouts with both fallbacks, control rate."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from reachability import TrainConfig, train
from reachability.speed_nrt import SpeedTube
from reachability.vision_samples import sample_policy
from safety.detector import FDTrainConfig
from safety.fd_data import FDData
from safety.fd_fit import calibrate_fd, train_fd
from tests.cli_run import cli
from tests.safety.conftest import CONDITIONS


@pytest.fixture(scope="module")
def vbc(tiny_controller: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The tiny controller's policy samples on a 5 x 2 x 5 grid (with their renders) and a small tube of them."""
    root = tmp_path_factory.mktemp("vbc")
    samples = sample_policy(
        tiny_controller, "KMWH", list(CONDITIONS), root / "policy", grid=(5, 2, 5), resolution=(180, 100), workers=0,
        progress=False,
    )  # fmt: skip
    train(
        samples,
        TrainConfig(hidden=16, layers=2, iterations=40, points=512),
        out=root / "tube",
        progress=False,
    )
    return root / "policy", root / "tube"


def test_safety_eval_writes_the_pipeline_tube_rollouts_and_control_rate(
    vbc: tuple[Path, Path], tiny_controller: Path, fd_data: FDData, tmp_path: Path
) -> None:
    policy, tube = vbc
    det, _ = train_fd(fd_data.path, tmp_path / "fd", FDTrainConfig(epochs=2))
    calibrate_fd(det, fd_data.path, 0.2)
    out = tmp_path / "safety"
    res = cli(
        "safety", "eval", "--fd", str(det), "--controller", str(tiny_controller), "--tube", str(tube),
        "--samples", str(policy), "--out", str(out), "--iterations", "40",
        "--verify-n", "2", "--n", "3", "--rate-frames", "20", "--speed-verify-n", "4", "--speed-calibrate-n", "3", "--decel", "1.0", "--gps-draws", "1",
        "--calibrate-n", "2",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    for c in CONDITIONS:
        assert f"pipeline_tube_volume_pct[{c}]" in metrics
        assert 0 <= metrics[f"failures[pipeline, speed fallback][{c}]"] <= 3
    assert metrics["vbc_hz"] > 0 and metrics["pipeline_hz"] > 0
    for c in CONDITIONS:  # the speed pipeline's tube: speed a 4th state, checked by 4 rollouts of it
        assert 0 <= metrics[f"speed_tube_volume_pct[{c}]"] <= 100
        assert 0 <= metrics[f"speed_reference_volume_pct[{c}]"] <= 100
        assert metrics[f"speed_false_safe[{c}]"].endswith("/4")  # 4 fresh rollouts from {V > level}
        assert metrics[f"speed_tube_checked_volume_pct[{c}]"] >= metrics[f"speed_tube_volume_pct[{c}]"]
    stube = SpeedTube.load(out / "speed_tube")
    doc = json.loads((out / "speed_verification" / "verification.json").read_text())
    with np.load(out / "speed_verification" / "rollouts.npz") as z:
        fresh = {c: (z[f"states_{i}"], z[f"failed_{i}"]) for i, c in enumerate(doc["condition_order"])}
    for c in CONDITIONS:  # the 4 fresh starts: on the scored py range, above the reported level, counted
        x, failed = fresh[c]
        assert len(x) == 4 and (x[:, 1] >= 100).all() and (x[:, 1] <= 250).all()
        assert (stube.value(x, c) > metrics[f"speed_level_m[{c}]"] - 5e-4).all()
        assert metrics[f"speed_false_safe[{c}]"] == f"{int(failed.sum())}/4"
    card = json.loads((out / "speed_tube" / "card.json").read_text())
    assert card["schema"] == "speed-tube/1" and card["training"]["decel_mps2"] == 1.0
    assert (out / "speed_verification").is_dir()
    for c in CONDITIONS:  # the GPS pipeline over its noise, on the GPS pipeline's 2 rollouts
        assert metrics[f"gps_union_false_safe[{c}]"].endswith("/2")
    assert (out / "pipeline_tube" / "card.json").is_file() and (out / "pipeline_slices.png").is_file()
    report = (out / "report.md").read_text()
    assert "control rate" in report and "pipeline_slices.png" in report
    assert "25.75% -> 14.83% (-42%)" in report and "speed exact ref." in report  # the paper beside ours
    # the GPS tube calibrated too: 2 tube-safe rollouts chose its level, 2 fresh ones checked it
    for c in CONDITIONS:
        assert metrics[f"pipeline_calibrated_false_safe[{c}]"].endswith("/2")
        calibrated = metrics[f"pipeline_tube_calibrated_safe_start_pct[{c}]"]
        assert calibrated >= metrics[f"pipeline_tube_safe_start_pct[{c}]"]
        assert (
            metrics[f"speed_tube_calibrated_safe_start_pct[{c}]"]
            >= metrics[f"speed_tube_safe_start_pct[{c}]"]
        )
    assert "every tube raw and calibrated" in report and "not calibrated; raw NRTs" in report  # no VBC levels
