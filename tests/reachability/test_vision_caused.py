"""Vision-caused failures: counted by hand, true-state outcomes from the same starts, the file's exact shape."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from airsim.infra.errors import InputError
from reachability.stats import clopper_pearson
from reachability.verdicts import Verification
from reachability.vision_caused import classify, load_json, save_json, true_state_failed, vision_caused


def _ver(states: dict[str, np.ndarray], failed: dict[str, np.ndarray]) -> Verification:
    return Verification(checks={}, states=states, values={}, failed=failed, runway="KMWH")


def test_vision_caused_are_the_safe_starts_vision_fails_and_the_true_state_holds() -> None:
    x = np.array([[0.0, 150, 0], [2.0, 150, 5], [9.0, 150, 30], [-3.0, 200, -10], [12.0, 150, 0]])
    vision = np.array([True, False, True, True, True])
    true = np.array([False, False, True, False, True])  # row 4 starts off the runway (|px| >= B = 10)
    s = classify("night-clear", x, vision, true, half_width_m=10.0)
    assert np.array_equal(s.starts, x[[0, 3]])
    assert (s.n_safe, s.n_vision_failed, s.n_true_failed, s.n_vision_caused) == (4, 3, 1, 2)
    assert s.share == 0.5 and s.ci == pytest.approx(clopper_pearson(2, 4))
    with pytest.raises(InputError, match="one row per start; got 5, 4, 5"):
        classify("night-clear", x, vision[:4], true, half_width_m=10.0)


def test_the_true_state_loop_fails_heading_hard_at_the_edge_and_holds_on_the_centreline() -> None:
    x = np.array([[0.0, 150.0, 0.0], [9.5, 150.0, 30.0], [-9.5, 150.0, -30.0], [-2.0, 120.0, 10.0]])
    ver = _ver({"morning-clear": x, "night-clear": x[:2]}, {})
    out = true_state_failed(ver, horizon_s=10.0)
    assert out["morning-clear"].tolist() == [False, True, True, False]
    assert out["night-clear"].tolist() == [False, True]


def test_a_loop_judged_against_itself_has_no_vision_caused_failure_and_the_file_keeps_its_shape(
    tmp_path: Path,
) -> None:
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(-10, 10, 30), rng.uniform(100, 250, 30), rng.uniform(-30, 30, 30)])
    ver = _ver({"morning-clear": x}, {})
    true = true_state_failed(ver, horizon_s=10.0)
    ver.failed["morning-clear"] = true["morning-clear"]  # the "vision" loop is the true-state loop
    same = vision_caused(ver, true, half_width_m=10.0)["morning-clear"]
    assert same.n_vision_caused == 0 and same.n_vision_failed == same.n_true_failed > 0
    ver.failed["morning-clear"] = np.ones(30, bool)  # a loop that fails everywhere: all the true state holds
    sets = vision_caused(ver, true, half_width_m=10.0)
    assert sets["morning-clear"].n_vision_caused == 30 - int(true["morning-clear"].sum())
    doc = json.loads(save_json(sets, tmp_path / "vision_caused.json").read_text())
    assert set(doc["morning-clear"]) == {
        "starts", "n_safe", "n_vision_failed", "n_true_failed", "n_vision_caused", "share", "ci"
    }  # fmt: skip
    back = load_json(tmp_path / "vision_caused.json")["morning-clear"]
    assert (
        np.allclose(back.starts, sets["morning-clear"].starts, atol=1e-4)
        and back.ci == sets["morning-clear"].ci
    )
    with pytest.raises(InputError, match="got none for night-clear"):
        vision_caused(_ver({"night-clear": x}, {"night-clear": true["morning-clear"]}), true, 10.0)
