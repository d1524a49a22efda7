"""Verification by rollouts: verdict counts and exact bounds; a correct tube has no false safes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from airsim.taxinet import TrueStateController
from reachability import GridBRT, Tube, calibrated_levels, verify
from reachability.stats import clopper_pearson, clopper_pearson_upper
from reachability.verify import Verification, check, rescore


def test_check_counts_by_hand() -> None:
    values = np.array([1.0, 2.0, -0.5, -1.0, 0.3, -2.0])
    failed = np.array([False, True, True, False, False, True])
    on_runway = np.array([True, True, True, True, True, False])
    c = check(values, failed, on_runway, "morning-clear")
    assert (c.n_tube_safe, c.false_safe, c.n_tube_unsafe_on_runway, c.false_unsafe) == (3, 1, 2, 1)
    assert c.false_safe_rate == pytest.approx(1 / 3) and c.false_unsafe_rate == 0.5
    assert c.false_safe_upper == pytest.approx(clopper_pearson_upper(1, 3))
    assert c.delta == 2.0  # {V > 2} held no failure


def test_check_scores_the_iou_with_the_failed_starts_on_the_runway_only() -> None:
    values = np.array([-1.0, -1.0, -1.0, 2.0, 2.0, -3.0])  # tube: rows 0, 1, 2 (and 5, off the runway)
    failed = np.array([True, True, False, True, False, True])
    on_runway = np.array([True, True, True, True, True, False])
    c = check(values, failed, on_runway, "morning-clear")
    assert c.iou == pytest.approx(2 / 4)  # A & F = {0, 1}; A | F = {0, 1, 2, 3}
    assert c.iou_interval == pytest.approx(clopper_pearson(2, 4))
    assert c.false_safe_interval == pytest.approx(clopper_pearson(1, 2))
    assert (c.n_on_runway, c.n_failed_on_runway) == (5, 3)


def test_grid_reference_has_no_false_safes(grid: GridBRT) -> None:
    result = verify(grid, TrueStateController(), "KMWH", ["night-overcast"], n=400, seed=0)
    c = result.checks["night-overcast"]
    x = result.states["night-overcast"]
    assert np.abs(x[:, 0]).max() < 10 and x[:, 1].min() >= 100 and x[:, 1].max() <= 250  # the paper's starts
    assert c.n == c.n_on_runway == 400 and 10 <= c.n_failed <= 60  # a few heading out near an edge fail
    assert c.false_safe == 0 and c.false_safe_upper == pytest.approx(1 - 0.05 ** (1 / c.n_tube_safe))
    assert c.iou >= 0.85 and c.iou_interval[0] < c.iou <= c.iou_interval[1]
    assert c.delta is not None and c.delta <= 0.05
    assert result.to_json()["bound"].startswith("one-sided Clopper-Pearson upper")


def test_rollouts_saved_once_score_other_tubes_and_load_back(
    grid: GridBRT, nrt: Tube, tmp_path: Path
) -> None:
    ver = verify(grid, TrueStateController(), conditions=["morning-clear"], n=200, seed=5)
    other = rescore(nrt, ver)
    assert np.array_equal(other.failed["morning-clear"], ver.failed["morning-clear"])  # the same rollouts ...
    assert np.allclose(other.values["morning-clear"], nrt.value(ver.states["morning-clear"], "morning-clear"))
    ver.save(tmp_path / "truth")
    back = Verification.load(tmp_path / "truth", nrt)  # ... and scored again from disk, by another tube
    assert back.checks["morning-clear"] == other.checks["morning-clear"]
    assert back.meta["n_per_condition"] == 200 and back.rollouts_per_second() > 0
    with pytest.raises(ValueError, match="holds no saved rollouts"):
        Verification.load(tmp_path, nrt)


def test_a_named_policy_on_worker_processes_gives_the_outcomes_of_this_process(grid: GridBRT) -> None:
    here = verify(grid, TrueStateController(), conditions=["morning-clear"], n=150, seed=6)
    there = verify(grid, "true", conditions=["morning-clear"], n=150, seed=6, workers=2)
    assert np.array_equal(here.failed["morning-clear"], there.failed["morning-clear"])
    assert there.meta["workers"] == 2


def test_nrt_false_safe_rate_is_small(nrt: Tube) -> None:
    result = verify(nrt, TrueStateController(), conditions=["morning-clear"], n=400, seed=1)
    c = result.checks["morning-clear"]
    assert c.false_safe_rate <= 0.02 and c.false_safe_upper < 0.05
    assert result.values["morning-clear"].shape == (400,)


def test_verify_rejects_another_runway_and_unknown_conditions(grid: GridBRT) -> None:
    with pytest.raises(ValueError, match="`runway` must be the tube's runway 'KMWH'; got 'KATL'"):
        verify(grid, TrueStateController(), "KATL", n=5)
    with pytest.raises(ValueError, match="one of this tube's conditions"):
        verify(grid, TrueStateController(), conditions=["evening-clear"], n=5)


def test_tube_safe_sampling_starts_every_rollout_where_the_tube_says_safe(grid: GridBRT) -> None:
    result = verify(
        grid, TrueStateController(), conditions=["night-overcast"], n=150, seed=0, sampling="tube-safe"
    )
    c = result.checks["night-overcast"]
    assert c.n == c.n_tube_safe == 150 and c.n_tube_unsafe_on_runway == 0
    assert (result.values["night-overcast"] > 0).all()
    assert c.false_safe == 0 and c.false_safe_upper < 0.02  # 150 tube-safe starts: the 2% bound is reachable


@pytest.mark.parametrize("sampling", ["tube-safe", "domain"])
def test_every_sampling_starts_rollouts_on_the_scored_down_track_range(grid: GridBRT, sampling: str) -> None:
    """The tube's domain runs to py = 300 m; calibration and verification starts stay in the scored [100, 250]."""
    assert grid.domain.py_range_m[1] > 250
    result = verify(
        grid, TrueStateController(), conditions=["morning-clear"], n=300, seed=1, sampling=sampling
    )  # type: ignore[arg-type]
    py = result.states["morning-clear"][:, 1]
    assert py.min() >= 100 and py.max() <= 250 and py.max() > 240  # the whole scored range, no further
    assert "py in [100, 250] m" in result.meta["starts"]


def test_tube_safe_sampling_of_a_tube_with_no_safe_state_is_an_error() -> None:
    from reachability import grid_brt, sample_state_policy
    from tests.reachability.test_grid import Constant

    doomed = grid_brt(
        sample_state_policy(Constant(0.6), "KMWH", ["morning-clear"], grid=(3, 2, 3)), (31, 3, 31)
    )
    with pytest.raises(
        ValueError, match=r"the 'morning-clear' tube called 0 of .* uniform states safe, short of n = 5"
    ):
        verify(doomed, TrueStateController(), n=5, sampling="tube-safe")
    with pytest.raises(
        ValueError, match="`sampling` must be one of safe-start, domain, tube-safe; got 'inside'"
    ):
        verify(doomed, TrueStateController(), n=5, sampling="inside")  # type: ignore[arg-type]


def test_at_level_shifts_values_per_condition_and_grows_the_tube(grid: GridBRT) -> None:
    x = np.random.default_rng(0).uniform(grid.domain.lower, grid.domain.upper, (500, 3))
    grown = grid.at_level({"night-overcast": 0.5})
    assert np.allclose(grown.value(x, "night-overcast"), grid.value(x, "night-overcast") - 0.5)
    assert grown.volume("night-overcast") > grid.volume("night-overcast")
    assert np.allclose(grid.at_level(-1.0).value(x, "night-overcast"), grid.value(x, "night-overcast") + 1.0)
    with pytest.raises(ValueError, match="`levels` names unknown condition 'dusk'; the tube has"):
        grid.at_level({"dusk": 1.0})
    with pytest.raises(ValueError, match="`levels` must be finite metres"):
        grid.at_level(float("nan"))


def test_calibrated_level_removes_the_false_safes_of_an_optimistic_tube(grid: GridBRT) -> None:
    optimistic = grid.at_level(-1.5)  # calls safe the states within 1.5 m of leaving the runway
    cal = verify(
        optimistic, TrueStateController(), conditions=["night-overcast"], n=150, seed=2, sampling="tube-safe"
    )
    assert cal.checks["night-overcast"].false_safe >= 5
    level = calibrated_levels(cal)
    assert 1.0 < level["night-overcast"] <= 1.6  # back to about the true tube
    fresh = verify(
        optimistic.at_level(level),
        TrueStateController(),
        conditions=["night-overcast"],
        n=150,
        seed=3,
        sampling="tube-safe",
    )
    assert fresh.checks["night-overcast"].false_safe <= 1
    assert calibrated_levels(fresh)["night-overcast"] < 0.2
    exact = verify(
        grid, TrueStateController(), conditions=["night-overcast"], n=50, seed=4, sampling="tube-safe"
    )
    assert calibrated_levels(exact) == {"night-overcast": 0.0}  # nothing failed: the level stays
