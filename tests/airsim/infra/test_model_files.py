"""Saved weights: the same tensors give the same file, whatever file name or process wrote them."""

from __future__ import annotations

from pathlib import Path

import torch

from airsim.infra.model_files import write_weights


def test_equal_weights_written_twice_have_equal_digests(tmp_path: Path) -> None:
    w = {"w": torch.arange(6.0).reshape(2, 3), "b": torch.zeros(2)}
    first = write_weights(tmp_path / "a" / "model.pt", w)
    second = write_weights(tmp_path / "b" / "other.pt", {k: v.clone() for k, v in w.items()})
    assert first == second  # the digest is a stable key of the weights (caches, manifests)
    assert write_weights(tmp_path / "c" / "model.pt", {**w, "b": torch.ones(2)}) != first
    loaded = torch.load(tmp_path / "a" / "model.pt", weights_only=True)
    assert torch.equal(loaded["w"], w["w"])
