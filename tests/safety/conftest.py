"""Shared fixtures: a small tube of a sluggish state P-controller on KMWH and a failure-detector dataset labelled by it."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from airsim.taxinet.controller import StateController
from reachability import TrainConfig, sample_state_policy, train
from safety.detector.data import DetectorData, DetectorDataConfig, SplitSpec, build_detector_data

CONDITIONS = ("morning-clear", "night-overcast")
TINY_TUBE = TrainConfig(hidden=32, layers=2, iterations=300, points=2048, lr=2e-3, seed=0)
# 180x100 renders: 600 training, 300 calibration and 300 test images (~5 s on this machine); states over
# the whole domain (the true-state controller fails from few on-runway starts): both classes in number
SMALL_DATA = DetectorDataConfig(
    train=SplitSpec(runways=("KMWH",), conditions=CONDITIONS, n=300),
    calib=SplitSpec(runways=("KMWH",), conditions=CONDITIONS, n=150),
    test=SplitSpec(runways=("KMWH",), conditions=CONDITIONS, n=150),
    resolution=(180, 100),
    states="domain",
    confirm_band_m=0.0,  # the NRT's sign: the sluggish controller is neither saved nor named (test_edge_labels rolls out)
    seed=0,
)


class SluggishController(StateController):
    """The P-controller on 0.4x the true (px, theta): it fails from ~13% of on-runway starts (the true
    one from ~4%), so small splits hold enough on-runway failures to calibrate on."""

    def estimate(self, states: np.ndarray, images: np.ndarray | None = None) -> np.ndarray:
        return 0.4 * super().estimate(states)


@pytest.fixture(autouse=True, scope="session")
def _one_thread() -> Iterator[None]:
    """One torch thread: the machine's two cores are shared, and the networks here are small."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def tube_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tube of the sluggish P-controller (the failure set and the states that drift into it)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        samples = sample_state_policy(SluggishController(), "KMWH", list(CONDITIONS), grid=(31, 3, 31))
        out = tmp_path_factory.mktemp("tube")
        train(samples, TINY_TUBE, out=out, progress=False)
    finally:
        torch.set_num_threads(before)
    return out


@pytest.fixture(scope="session")
def tiny_controller(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A TinyTaxiNet trained on 200 renders of KMWH (100 states x 2 conditions at 180x100)."""
    from airsim.datasets import DatasetConfig, StatesSpec, render_dataset
    from airsim.taxinet.recipe import recipe, train_from_dataset

    root = tmp_path_factory.mktemp("controller")
    cfg = DatasetConfig(conditions=CONDITIONS, states=StatesSpec(n=100), resolution=(180, 100), seed=0)
    render_dataset(cfg, root / "data", workers=0, progress=False)
    path, _ = train_from_dataset(root / "data", root / "ctrl0", recipe("tiny", epochs=40), progress=False)
    return path


@pytest.fixture(scope="session")
def fd_data(tube_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[DetectorData]:
    yield build_detector_data(
        [tube_dir], tmp_path_factory.mktemp("fd") / "data", SMALL_DATA, workers=0, progress=False
    )
