"""Rollout workers: one torch thread each, one pool for every condition, and none for a small batch."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from airsim.infra import executors
from airsim.infra.executors import InProcess, LocalPool
from airsim.loop import jobs as rollout_jobs


def torch_threads(item: tuple[int]) -> int:
    """A work unit reporting its worker's torch thread count."""
    import torch

    return int(torch.get_num_threads())


def test_a_pool_worker_runs_torch_on_one_thread() -> None:
    got: list[int] = []
    LocalPool(1).run(torch_threads, [(0,)], lambda item, n: got.append(n))
    assert got == [1]


def _starts(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-5, 5, n), rng.uniform(100, 250, n), rng.uniform(-10, 10, n)])


def test_conditions_share_one_pool_and_a_batch_of_one_chunk_runs_here(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    asked: list[int] = []

    def recording(kind: str = "local", workers: int = 1, address: Any = None) -> InProcess:
        asked.append(workers)
        return InProcess()

    monkeypatch.setattr(executors, "make_executor", recording)
    states = {"morning-clear": _starts(rollout_jobs.CHUNK + 1, 0), "night-clear": _starts(3, 1)}
    both = rollout_jobs.run_conditions("true", "KMWH", states, horizon=1.0, workers=2)
    assert asked == [2]  # three chunks over two conditions: one pool
    for c, x in states.items():
        alone = rollout_jobs.run_many("true", "KMWH", c, x, horizon=1.0, workers=2)
        assert np.array_equal(alone.states, both[c].states) and alone.meta["policy"] == "true"
    assert asked == [2, 2, 0]  # the one-chunk condition alone runs in this process
