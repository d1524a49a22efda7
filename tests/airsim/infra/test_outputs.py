"""The output rule through the Python API: trajectories, models and dataset overwrites never lose a file."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import torch

from airsim.datasets import Dataset, DatasetConfig, StatesSpec, render_dataset
from airsim.infra.outputs import OutputRefused, claim_file
from airsim.loop import rollout
from airsim.taxinet import storage
from airsim.taxinet.networks import build

TINY = DatasetConfig(
    runways=("KMWH",),
    conditions=("morning-clear",),
    states=StatesSpec(n=4),
    resolution=(48, 27),
    unit_size=2,
    seed=1,
)


def snapshot(folder: Path) -> dict[str, str]:
    """Every file below ``folder`` -> its content hash."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("outputs") / "ds"
    render_dataset(TINY, out, workers=0, progress=False)
    return out


@pytest.fixture(scope="module")
def traj() -> rollout.Trajectories:
    """Two aircraft flown by the true-state controller (no images), 0.3 s."""

    def true_state(states: np.ndarray, images: object) -> np.ndarray:
        return np.tan(np.deg2rad(-0.74 * states[:, 0] - 0.44 * states[:, 2]))

    true_state.needs_images = False  # type: ignore[attr-defined]
    return rollout.run(
        true_state, "KMWH", "morning-clear", np.array([[1.0, 120, 0], [-2, 130, 5]]), horizon=0.3
    )


def test_trajectories_saved_into_a_dataset_are_refused_and_its_manifest_is_kept(
    dataset: Path, traj: rollout.Trajectories
) -> None:
    before = snapshot(dataset)
    with pytest.raises(OutputRefused, match="another kind of artifact \\(image-dataset\\)"):
        traj.save(dataset)
    assert snapshot(dataset) == before
    assert Dataset(dataset).complete


def test_trajectories_refuse_the_working_directory_and_a_folder_of_the_users_files(
    tmp_path: Path, traj: rollout.Trajectories, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "manifest.txt").write_text("mine too")
    before = snapshot(tmp_path)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OutputRefused, match="working directory"):
        traj.save(".")
    with pytest.raises(OutputRefused, match="not empty"):
        traj.save(tmp_path / "mine")
    assert snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["manifest.txt", "mine", "notes.txt"]


def test_earlier_trajectories_are_replaced_only_with_overwrite(
    tmp_path: Path, traj: rollout.Trajectories
) -> None:
    out = traj.save(tmp_path / "t")
    before = snapshot(out)
    with pytest.raises(OutputRefused, match="already holds trajectories; pass overwrite=True"):
        traj.save(out)
    assert snapshot(out) == before
    traj.save(out, overwrite=True)
    back = rollout.Trajectories.load(out)
    assert np.array_equal(back.states, traj.states, equal_nan=True)


def test_a_saved_controller_is_replaced_only_with_overwrite_and_a_users_file_never(tmp_path: Path) -> None:
    torch.manual_seed(0)
    net = build("tiny")
    storage.save(net, tmp_path / "ctrl")
    before = snapshot(tmp_path)
    with pytest.raises(OutputRefused, match=r"ctrl\.pt exists; pass overwrite=True"):
        storage.save(net, tmp_path / "ctrl")
    assert snapshot(tmp_path) == before
    storage.save(net, tmp_path / "ctrl.pt", overwrite=True)  # a controller replaces a controller
    (tmp_path / "notes.json").write_text('{"mine": 1}')
    kept = snapshot(tmp_path)
    with pytest.raises(OutputRefused, match="no saved model"):
        storage.save(net, tmp_path / "notes", overwrite=True)
    with pytest.raises(OutputRefused, match="is a folder"):
        storage.save(net, tmp_path)
    assert snapshot(tmp_path) == kept


def test_an_overwrite_removes_only_what_the_dataset_wrote(dataset: Path, tmp_path: Path) -> None:
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(dataset, ds)
    (ds / "images" / "mine.png").write_bytes(b"a user's picture")
    (ds / "images" / "c" / "notes.txt").write_text("mine")
    before = snapshot(ds)
    other = TINY.model_copy(update={"seed": 2})
    with pytest.raises(OutputRefused, match=r"did not write \(images/"):
        render_dataset(other, ds, workers=0, progress=False, overwrite=True)
    assert snapshot(ds) == before  # nothing removed, nothing written
    (ds / "images" / "mine.png").unlink()
    (ds / "images" / "c" / "notes.txt").unlink()
    (ds / "keep.txt").write_text("beside the store")
    render_dataset(other, ds, workers=0, progress=False, overwrite=True)
    assert Dataset(ds).complete and Dataset(ds).manifest["config"]["seed"] == 2
    assert (ds / "keep.txt").read_text() == "beside the store"


def test_claim_file_refuses_a_folder_a_wrong_suffix_and_an_existing_file(tmp_path: Path) -> None:
    (tmp_path / "fig.png").write_bytes(b"mine")
    with pytest.raises(OutputRefused, match="is a folder"):
        claim_file(tmp_path, option="--png", suffixes=(".png",))
    with pytest.raises(OutputRefused, match=r"must end in \.png; got '.*fig\.bogus'"):
        claim_file(tmp_path / "fig.bogus", option="--png", suffixes=(".png",))
    with pytest.raises(OutputRefused, match=r"fig\.png exists; pass --overwrite"):
        claim_file(tmp_path / "fig.png", option="--png")
    assert claim_file(tmp_path / "fig.png", overwrite=True) == (tmp_path / "fig.png").resolve()
    assert claim_file(tmp_path / "new" / "fig.png") == (tmp_path / "new" / "fig.png").resolve()
    assert (tmp_path / "fig.png").read_bytes() == b"mine" and not (tmp_path / "new").exists()
