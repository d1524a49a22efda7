"""Disk-light policy samples: the in-memory path gives the image-keeping path's arrays, keeps what it is asked to."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from airsim.datasets import Dataset
from airsim.infra.errors import InputError
from airsim.taxinet import save
from airsim.taxinet.networks import build
from reachability import PolicySamples
from reachability.policy_blocks import PARTIAL, estimate_block
from reachability.vision_samples import images_option, resample_policy, sample_policy

CONDITIONS = ["morning-clear", "night-clear"]
GRID = (5, 3, 6)  # 90 states, 180 samples: the last block is partial (BLOCK = 512 is cut below)
SMALL = {"grid": GRID, "resolution": (180, 100), "progress": False}


@pytest.fixture(scope="module")
def controller(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An untrained, seeded TinyTaxiNet: its estimates differ from image to image, which is all the test needs."""
    torch.manual_seed(3)
    path = tmp_path_factory.mktemp("ctrl") / "tiny"
    save(build("tiny"), path)
    return path


@pytest.fixture(scope="module")
def kept(controller: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The image-keeping path's folder (today's: a stored dataset, the controller run over it)."""
    out = tmp_path_factory.mktemp("kept")
    sample_policy(controller, "KMWH", CONDITIONS, out, images="all", workers=0, **SMALL)  # type: ignore[arg-type]
    return out


def _same(a: PolicySamples, b: PolicySamples) -> None:
    for name in ("states", "condition", "condition_index", "estimates", "u"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.condition_names == b.condition_names and a.grid_shape == b.grid_shape


def test_disk_light_samples_equal_the_image_keeping_paths_bit_for_bit_and_store_no_image(
    controller: Path, kept: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("reachability.policy_blocks.BLOCK", 128)  # two blocks, the second partial
    light = sample_policy(controller, "KMWH", CONDITIONS, tmp_path, workers=1, **SMALL)  # type: ignore[arg-type]
    _same(light, PolicySamples.load(kept / "samples"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["samples"]  # no renders, no blocks left
    assert light.config["images"] is None and light.config["render"]["states"]["grid"] == list(GRID)
    assert light.config["images_digest"] == Dataset(kept / "images").manifest["digest"]  # the same renders


def test_a_killed_sampling_resumes_from_its_finished_blocks(
    controller: Path, kept: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("reachability.policy_blocks.BLOCK", 64)
    calls: list[int] = []
    dying = [True]

    def dies_on_block_two(job: tuple) -> np.ndarray:
        calls.append(job[0])
        if dying[0] and job[0] == 2:
            raise KeyboardInterrupt
        return estimate_block(job)

    monkeypatch.setattr("reachability.policy_blocks.estimate_block", dies_on_block_two)
    with pytest.raises(KeyboardInterrupt):
        sample_policy(controller, "KMWH", CONDITIONS, tmp_path, workers=0, **SMALL)  # type: ignore[arg-type]
    assert sorted(p.name for p in (tmp_path / PARTIAL).glob("*.npy")) == ["0.npy", "1.npy"]
    dying[0] = False
    calls.clear()
    again = sample_policy(controller, "KMWH", CONDITIONS, tmp_path, workers=0, **SMALL)  # type: ignore[arg-type]
    assert calls == [2]  # only the block the kill left undone
    _same(again, PolicySamples.load(kept / "samples"))
    assert not (tmp_path / PARTIAL).exists()


def test_a_kept_subset_is_the_seeded_states_under_every_condition(
    controller: Path, kept: Path, tmp_path: Path
) -> None:
    s = sample_policy(controller, "KMWH", CONDITIONS, tmp_path, images=7, seed=5, workers=0, **SMALL)  # type: ignore[arg-type]
    gallery, full = Dataset(tmp_path / "images"), Dataset(kept / "images")
    assert len(gallery) == 14 and s.config["images_kept"] == 7
    rows = [int(np.flatnonzero(np.abs(full.state[:90] - x).max(axis=1) < 1e-6)[0]) for x in gallery.state[:7]]
    assert rows == sorted(rows) and len(set(rows)) == 7  # distinct grid states, in grid order
    both = np.r_[rows, np.asarray(rows) + 90]  # the same states at night
    np.testing.assert_array_equal(np.asarray(gallery.images[:]), np.asarray(full.images[both]))


def test_another_controller_resampled_without_renders_equals_it_on_the_kept_renders(
    controller: Path, kept: Path, tmp_path: Path
) -> None:
    torch.manual_seed(4)
    other = tmp_path / "other"
    save(build("tiny"), other)
    light = sample_policy(controller, "KMWH", CONDITIONS, tmp_path / "light", workers=0, **SMALL)  # type: ignore[arg-type]
    again = resample_policy(other, light, tmp_path / "blocks", workers=0, progress=False)
    on_disk = resample_policy(other, PolicySamples.load(kept / "samples"), workers=0, progress=False)
    _same(again, on_disk)
    assert on_disk.config["images"] == str(kept / "images") and not (tmp_path / "blocks").exists()
    assert not np.array_equal(again.u, light.u)  # another controller: other estimates


@pytest.mark.parametrize("bad", ["some", 0, 91, -1, True])
def test_images_must_be_none_all_or_a_count_of_grid_states(bad: object) -> None:
    with pytest.raises(
        InputError, match=r"`images` must be 'none', 'all' or a number of grid states 1\.\.90"
    ):
        images_option(bad, 90)  # type: ignore[arg-type]
    assert images_option("12", 90) == 12 and images_option("none", 90) == "none"


def test_renders_read_back_without_a_dataset_equal_the_kept_ones(
    controller: Path, kept: Path, tmp_path: Path
) -> None:
    from reachability.policy_renders import PolicyRenders, policy_images

    sample_policy(controller, "KMWH", CONDITIONS, tmp_path, workers=0, **SMALL)  # type: ignore[arg-type]
    again, full = policy_images(tmp_path), policy_images(kept)
    assert isinstance(again, PolicyRenders) and isinstance(full, Dataset) and len(again) == len(full) == 180
    assert again.manifest["digest"] == full.manifest["digest"]
    for a, b in zip(again.batches(50), full.batches(50), strict=True):  # batches cross units (of 64 rows)
        np.testing.assert_array_equal(a.index, b.index)
        np.testing.assert_array_equal(a.images, b.images)
        np.testing.assert_array_equal(a.state, b.state)
