"""Ensemble variance: zero for clones, analytic for known disagreement; training and storage."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import torch

from airsim.taxinet import build, tiny_features, train
from airsim.taxinet.networks import TaxiNetwork
from safety.detector.ensemble import Ensemble, train_ensemble

EPOCHS, BATCH = 2, 16


@pytest.fixture(scope="module")
def data() -> tuple[np.ndarray, np.ndarray]:
    """64 random TinyTaxiNet feature rows and (CTE [m], HE [deg]) targets."""
    rng = np.random.default_rng(0)
    return rng.random((64, 128), dtype=np.float32), rng.normal(0, [3.0, 8.0], (64, 2))


@pytest.fixture(scope="module")
def members(data: tuple[np.ndarray, np.ndarray]) -> list[TaxiNetwork]:
    return train_ensemble(*data, n=5, arch="tiny", epochs=EPOCHS, batch_size=BATCH)


def _weights(net: TaxiNetwork) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in net.parameters()])


def test_identical_members_have_zero_variance(data: tuple[np.ndarray, np.ndarray]) -> None:
    torch.manual_seed(0)
    net = build("tiny")
    ens = Ensemble([copy.deepcopy(net) for _ in range(5)])
    assert np.array_equal(ens.variance(data[0]), np.zeros(len(data[0])))


def test_variance_is_the_members_spread_in_normalised_units(data: tuple[np.ndarray, np.ndarray]) -> None:
    """Members offset by m * delta in CTE (m = 0..4): Var = 2 delta^2, score = delta^2 / s_cte^2."""
    torch.manual_seed(0)
    net = build("tiny")
    net.set_output_normalisation([0.0, 0.0], [2.0, 5.0])
    scores = []
    for delta in (0.1, 0.5, 1.0):
        nets = [copy.deepcopy(net) for _ in range(5)]
        for m, n in enumerate(nets):
            n.set_output_normalisation([m * delta, 0.0], [2.0, 5.0])
        s = Ensemble(nets).variance(data[0])
        assert np.allclose(s, delta**2 / 2.0**2, rtol=1e-5), (delta, s[:3])
        scores.append(s.mean())
    assert scores[0] < scores[1] < scores[2]


def test_train_ensemble_gives_one_member_per_seed(
    data: tuple[np.ndarray, np.ndarray], members: list[TaxiNetwork]
) -> None:
    assert len(members) == 5 and all(isinstance(m, TaxiNetwork) for m in members)
    w = [_weights(m) for m in members]
    assert all(not torch.equal(w[i], w[j]) for i in range(5) for j in range(i + 1, 5))
    again, _ = train(*data, arch="tiny", seed=3, epochs=EPOCHS, batch_size=BATCH, progress=False)
    assert torch.allclose(
        w[3], _weights(again), atol=1e-3
    )  # member i is the controller of seed i (to rounding)
    other = train_ensemble(*data, n=2, arch="tiny", seeds=(10, 3), epochs=EPOCHS, batch_size=BATCH)
    assert torch.allclose(_weights(other[1]), w[3], atol=1e-3)
    assert not torch.allclose(_weights(other[0]), w[0], atol=1e-2)
    apart = train_ensemble(
        *data, n=2, arch="tiny", seeds=(10, 3), epochs=EPOCHS, batch_size=BATCH, together=False
    )
    assert torch.equal(_weights(apart[1]), _weights(again))  # one after another: bit for bit the controller
    assert (Ensemble(members).variance(data[0]) > 0).all()


def test_images_and_features_give_the_same_variance(members: list[TaxiNetwork]) -> None:
    images = np.random.default_rng(1).integers(0, 256, (3, 200, 360, 3), dtype=np.uint8)
    ens = Ensemble(members)
    assert np.allclose(ens.variance(images), ens.variance(tiny_features(images)))


def test_save_load_round_trip(tmp_path: Path, data: tuple[np.ndarray, np.ndarray], members: list) -> None:
    ens = Ensemble(members, card={"seeds": [0, 1, 2, 3, 4]})
    card = ens.save(tmp_path / "ens")
    assert card.name == "ensemble.json" and len(list((tmp_path / "ens").glob("member_*.pt"))) == 5
    back = Ensemble.load(tmp_path / "ens")
    assert back.card == {"seeds": [0, 1, 2, 3, 4]} and len(back) == 5
    assert np.array_equal(back.variance(data[0]), ens.variance(data[0]))
    with pytest.raises(FileNotFoundError, match="must hold a saved ensemble"):
        Ensemble.load(tmp_path / "missing")


def test_bad_inputs_say_what_is_accepted(data: tuple[np.ndarray, np.ndarray]) -> None:
    x, y = data
    with pytest.raises(ValueError, match=r"`n` must be >= 1; got 0"):
        train_ensemble(x, y, n=0, arch="tiny")
    with pytest.raises(ValueError, match=r"`seeds` must be 3 distinct integers.*got \[1, 1, 2\]"):
        train_ensemble(x, y, n=3, arch="tiny", seeds=[1, 1, 2])
    with pytest.raises(ValueError, match=r"`inputs` must be images .* or tiny features"):
        train_ensemble(x[:, :100], y, n=2, arch="tiny")
    with pytest.raises(ValueError, match=r"`members` must hold at least 2.*got 1"):
        Ensemble([build("tiny")])
    with pytest.raises(ValueError, match=r"`members` must share one architecture.*\['cnn', 'tiny'\]"):
        Ensemble([build("tiny"), build("cnn")])


def test_members_on_worker_processes_are_the_one_thread_controllers_of_their_seeds(
    data: tuple[np.ndarray, np.ndarray],
) -> None:
    pooled = train_ensemble(
        *data, n=2, arch="tiny", seeds=(10, 3), epochs=EPOCHS, batch_size=BATCH, workers=2
    )
    for net, seed in zip(pooled, (10, 3), strict=True):
        alone, _ = train(
            *data, arch="tiny", seed=seed, epochs=EPOCHS, batch_size=BATCH, threads=1, progress=False
        )
        assert torch.equal(_weights(net), _weights(alone))  # in seed order, bit for bit
