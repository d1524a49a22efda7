"""Benchmark caches are keyed on a controller's weights, not its path: retrained in place, it is run again."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from tools.bench.common import made_from, stamp_weights


def test_a_cache_stamped_with_weights_is_stale_once_the_same_path_holds_other_weights(tmp_path: Path) -> None:
    model = tmp_path / "ctrl" / "model"
    model.parent.mkdir()
    model.with_suffix(".pt").write_bytes(b"weights, first training")
    cache = tmp_path / "cache"
    assert not made_from(cache, model)  # nothing stamped yet
    stamp_weights(cache, model)
    assert made_from(cache, model)
    model.with_suffix(".pt").write_bytes(b"weights, retrained")  # same path, other bytes
    assert not made_from(cache, model)


def test_truth_rollouts_are_rolled_again_for_retrained_weights_at_the_same_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import reachability
    from reachability.verify import Verification
    from tools.bench import tube_vision

    model = tmp_path / "model"
    model.with_suffix(".pt").write_bytes(b"weights, first training")
    rolled: list[int] = []

    class Rolled:
        def save(self, folder: Path) -> None:
            folder.mkdir(parents=True, exist_ok=True)
            meta = {"policy": str(model), "n_per_condition": 5}
            (folder / "verification.json").write_text(json.dumps({"meta": meta}))

    def fake_verify(*args: Any, **kwargs: Any) -> Rolled:
        rolled.append(1)
        return Rolled()

    monkeypatch.setattr(reachability, "verify", fake_verify)
    monkeypatch.setattr(Verification, "load", classmethod(lambda cls, folder, tube: "loaded"))
    folder = tmp_path / "truth"
    tube_vision.truth_rollouts(None, model, 5, folder)
    assert len(rolled) == 1
    assert tube_vision.truth_rollouts(None, model, 5, folder) == "loaded" and len(rolled) == 1  # reused
    model.with_suffix(".pt").write_bytes(b"weights, retrained")  # the same path, other weights
    assert isinstance(tube_vision.truth_rollouts(None, model, 5, folder), Rolled) and len(rolled) == 2
