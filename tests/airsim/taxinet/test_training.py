"""Training on real renders beats the constant predictor, repeatably."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from airsim.loop import rollout
from airsim.taxinet import VisionController, tiny_features, train
from airsim.taxinet.preprocess import taxinet_features
from airsim.taxinet.training import VAL_EVERY


@pytest.fixture(scope="module")
def renders(sensors: dict) -> tuple[np.ndarray, np.ndarray]:
    """800 small real renders of KMWH over the runway, with their (CTE, HE) labels."""
    rng = np.random.default_rng(0)
    n = 800
    states = np.c_[rng.uniform(-10, 10, n), rng.uniform(100, 250, n), rng.uniform(-20, 20, n)]
    return sensors["KMWH"].render_batch(states, "morning-clear"), states[:, [0, 2]]


def test_tiny_taxinet_beats_the_constant_predictor_and_repeats_with_its_seed(renders: tuple) -> None:
    images, targets = renders
    feats = tiny_features(images)
    model, metrics = train(feats, targets, arch="tiny", seed=1, epochs=150, threads=1, progress=False)
    val, base = metrics["val_rmse"], metrics["baseline_rmse"]
    assert val["cte_m"] < 0.75 * base["cte_m"] and val["he_deg"] < 0.9 * base["he_deg"], metrics
    assert (metrics["n_train"], metrics["n_val"]) == (640, 160)
    _, again = train(feats, targets, arch="tiny", seed=1, epochs=150, threads=1, progress=False)
    assert again["val_rmse"] == val
    est = VisionController(model).estimate(images[:5])  # images and features give the same network input
    assert np.allclose(est, model(torch.from_numpy(feats[:5])).detach().numpy(), atol=1e-6)


@pytest.fixture(scope="module")
def cnn(renders: tuple) -> tuple:
    images, targets = renders
    return train(images, targets, arch="cnn", seed=0, epochs=24, threads=1, progress=True)


def test_cnn_trained_on_images_beats_the_constant_predictor(cnn: tuple) -> None:
    _, metrics = cnn
    val, base = metrics["val_rmse"], metrics["baseline_rmse"]
    assert val["cte_m"] < 0.5 * base["cte_m"] and val["he_deg"] < 0.5 * base["he_deg"], metrics


def test_the_trained_cnn_keeps_near_centre_starts_on_the_runway_with_vision_in_the_loop(
    sensors: dict, cnn: tuple
) -> None:
    model, metrics = cnn
    starts = np.array([[2.0, 110.0, 0.0], [-2.0, 130.0, 5.0], [0.0, 150.0, -5.0]])
    traj = rollout.run(
        VisionController(model), "KMWH", "morning-clear", starts, horizon=10.0, sensor=sensors["KMWH"]
    )
    assert not traj.failed.any(), (traj.final_states, metrics["val_rmse"])
    assert np.abs(traj.final_states[:, 0]).max() < 5.0  # it ends near the centreline


def test_the_default_taxinet_beats_the_constant_predictor_and_records_its_validation_curve(
    renders: tuple,
) -> None:
    images, targets = renders
    feats = taxinet_features(images)  # (N, 1, 8, 16)
    model, metrics = train(
        feats, targets, arch="taxinet", seed=0, epochs=23, lr=5e-3, schedule="cosine", progress=False
    )
    val, base = metrics["val_rmse"], metrics["baseline_rmse"]
    assert val["cte_m"] < 0.5 * base["cte_m"] and val["he_deg"] < 0.6 * base["he_deg"], metrics
    curve = metrics["val_curve"]
    assert [row[0] for row in curve] == [*range(VAL_EVERY, 23, VAL_EVERY), 23]  # every 5 epochs, and the last
    assert curve[-1][1:] == [round(val["cte_m"], 4), round(val["he_deg"], 4)]
    assert curve[-1][1] < curve[0][1]  # it learned over the epochs
    assert metrics["config"]["schedule"] == "cosine"
    est = VisionController(model).estimate(images[:5])  # the controller computes the same inputs from images
    assert np.allclose(est, model(torch.from_numpy(feats[:5])).detach().numpy(), atol=1e-6)


def test_bad_training_arguments_are_one_line_errors(renders: tuple) -> None:
    images, targets = renders
    with pytest.raises(ValueError, match="`val_fraction` must be in"):
        train(images[:10], targets[:10], val_fraction=1.0)
    with pytest.raises(ValueError, match=r"`targets` must be finite \(CTE, HE\) rows of shape \(10, 2\)"):
        train(images[:10], targets[:9])
    with pytest.raises(ValueError, match="`schedule` must be one of constant, cosine; got 'step'"):
        train(images[:10], targets[:10], schedule="step")
    with pytest.raises(ValueError, match="`inputs` must be images"):
        train(np.zeros((10, 64)), targets[:10])
    with pytest.raises(ValueError, match=r"`device` must be 'cpu' or 'cuda\[:i\]'; got 'gpu'"):
        train(images[:10], targets[:10], device="gpu")
    if not torch.cuda.is_available():  # a GPU is used only where present: no silent CPU run
        with pytest.raises(ValueError, match="no CUDA device is available"):
            train(images[:10], targets[:10], epochs=1, device="cuda", progress=False)
