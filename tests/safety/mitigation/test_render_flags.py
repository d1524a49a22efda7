"""Renders made again from the policy samples' states: bit for bit the kept ones, so flags and retrained samples agree."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from airsim.datasets import Dataset
from airsim.taxinet import save
from airsim.taxinet.networks import build
from reachability import PolicySamples
from reachability.policy_renders import PolicyRenders, policy_images
from reachability.vision_samples import sample_policy
from safety.detector import FailureDetector
from safety.detector.conformal import Threshold
from safety.detector.network import DetectorNet
from safety.mitigation import flag_dataset, policy_flags
from safety.retraining.seeds import retrained_samples

CONDITIONS = ["morning-clear", "night-clear"]
SMALL = {"grid": (5, 2, 5), "resolution": (180, 100), "progress": False}  # 50 states, 100 samples


def _controller(seed: int, path: Path) -> Path:
    torch.manual_seed(seed)
    save(build("tiny"), path)
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One seeded untrained controller sampled twice: keeping every render, and keeping none; a seeded detector."""
    root = tmp_path_factory.mktemp("renders")
    ctrl = _controller(3, root / "ctrl")
    for kept in ("all", "none"):
        sample_policy(ctrl, "KMWH", CONDITIONS, root / kept, images=kept, workers=0, **SMALL)  # type: ignore[arg-type]
    torch.manual_seed(5)
    FailureDetector(DetectorNet()).save(root / "det")
    return {"ctrl": ctrl, "all": root / "all", "none": root / "none", "det": root / "det", "root": root}


def test_renders_made_again_from_the_states_equal_the_kept_ones_bit_for_bit(runs: dict[str, Path]) -> None:
    again, kept = policy_images(runs["none"]), policy_images(runs["all"])
    assert isinstance(again, PolicyRenders) and isinstance(kept, Dataset)
    assert again.manifest["digest"] == kept.manifest["digest"] and len(again) == len(kept) == 100
    for a, b in zip(again.batches(48), kept.batches(48), strict=True):  # batches that straddle units
        np.testing.assert_array_equal(a.index, b.index)
        np.testing.assert_array_equal(a.images, b.images)
        np.testing.assert_array_equal(a.state, b.state)


def test_flags_on_renders_made_again_equal_the_flags_on_the_kept_renders(runs: dict[str, Path]) -> None:
    det = FailureDetector.load(runs["det"])
    scores = det.score(np.asarray(Dataset(runs["all"] / "images").images[:]))  # (100,)
    # flagging at the median score: half the frames flagged, so a flag that moved would show
    calibrated = det.calibrated(Threshold(alpha=0.1, n=10, k=9, qhat=1.0 - float(np.median(scores))))
    calibrated.save(runs["root"] / "det_mid", overwrite=True)
    kept_flags = flag_dataset(Dataset(runs["all"] / "images"), calibrated)
    again, digest = policy_flags(runs["none"], runs["root"] / "det_mid", workers=0, progress=False)
    assert 30 <= kept_flags.sum() <= 70
    np.testing.assert_array_equal(again, kept_flags)
    assert digest == Dataset(runs["all"] / "images").manifest["digest"]


def test_retrained_controllers_sampled_without_renders_equal_them_on_the_kept_renders(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    models = [_controller(7, tmp_path / "a"), _controller(8, tmp_path / "b")]
    outs = [tmp_path / "out_a", tmp_path / "out_b"]
    light = retrained_samples(models, PolicySamples.load(runs["none"] / "samples"), None, outs, workers=0)
    kept = retrained_samples(
        models, PolicySamples.load(runs["all"] / "samples"), None, [tmp_path / "k_a", tmp_path / "k_b"], 0
    )
    assert light[0].config["images_kept"] == "none" and kept[0].config["images_kept"] == "all"
    for a, b, out in zip(light, kept, outs, strict=True):
        for name in ("states", "condition", "condition_index", "estimates", "u"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        np.testing.assert_array_equal(PolicySamples.load(out / "samples").u, a.u)
    assert not np.array_equal(light[0].u, light[1].u)  # two controllers, two answers from one render
