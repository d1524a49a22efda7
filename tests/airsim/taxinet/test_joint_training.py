"""Members trained side by side equal members trained one after another."""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np
import pytest
import torch

from airsim.infra.errors import InputError
from airsim.taxinet.joint_training import train_together
from airsim.taxinet.recipe import recipe
from airsim.taxinet.training import train


def _data(n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    x = rng.random((n, 1, 8, 16)).astype(np.float32)
    y = np.stack([x[:, 0, :, :8].mean((1, 2)) * 10, x[:, 0, :4].mean((1, 2)) * 5], 1) + rng.normal(
        0, 0.1, (n, 2)
    )
    return x, y


def test_members_trained_together_predict_as_members_trained_apart() -> None:
    x, y = _data()
    cfgs = [recipe("taxinet", seed=s, epochs=2) for s in (3, 4)]
    apart = [train(x, y, **asdict(c), progress=False)[0] for c in cfgs]
    together = [m for m, _ in train_together(x, y, cfgs)]
    probe = torch.from_numpy(x[:100])
    with torch.no_grad():
        for a, b in zip(apart, together, strict=True):
            assert torch.allclose(a(probe), b(probe), atol=2e-3)
        assert not torch.allclose(together[0](probe), together[1](probe), atol=1e-2)  # seeds differ


def test_configs_that_differ_beyond_the_seed_are_refused() -> None:
    x, y = _data(50)
    c = recipe("taxinet", seed=0, epochs=1)
    with pytest.raises(InputError, match="differ only"):
        train_together(x, y, [c, replace(c, seed=1, lr=1e-4)])
