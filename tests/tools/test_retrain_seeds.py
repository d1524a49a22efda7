"""The retrain stage's table over seeds: each seed's tube against the same seed's baseline, errors on common frames."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from reachability import Domain
from reachability.domain import ConditionTable
from reachability.sets import ReachableSet
from safety.retrain_eval import FrameErrors
from tools.report import StageResult
from tools.stages.retrain import RetrainStageConfig, _Retrained, _seeds_table

CONDS = ["morning-clear", "evening-clear", "night-clear"]


class Edge(ReachableSet):
    """A tube of the starts with ``|px| >= w`` for condition-dependent widths ``w`` [m] (volumes known exactly)."""

    def __init__(self, widths: list[float]) -> None:
        self.domain = Domain.of_runway("KMWH")
        self.table = ConditionTable.of(CONDS)
        self.widths = widths

    def _values(self, states: np.ndarray, row: int) -> np.ndarray:
        return self.widths[row] - np.abs(states[:, 0])


def _run(seed: int, widths: list[float], rnd: int = 1) -> _Retrained:
    return _Retrained(seed, rnd, Path("m"), {}, None, Edge(widths), Path("."), 0.0)  # type: ignore[arg-type]


def _flown(failed: list[int], n: int = 10) -> dict[tuple[str, str], list[Any]]:
    return {("KATL", "night-clear"): [SimpleNamespace(failed=np.arange(n) < f) for f in failed]}


def _frames(errors: list[float]) -> dict[tuple[str, str], FrameErrors]:
    e = tuple(errors)
    return {("KATL", "night-clear"): FrameErrors("KATL", "night-clear", 5, 420, e, e, 0)}


def test_each_seeds_tube_is_compared_with_the_same_seeds_baseline() -> None:
    # the original's NRT with seeds 0, 1, 2: night 80%, 40%, 60% of the safe starts |px| < 10
    baselines = {0: Edge([8.0, 8.0, 2.0]), 1: Edge([8.0, 8.0, 6.0]), 2: Edge([8.0, 8.0, 4.0])}
    runs = [_run(0, [8.0, 7.0, 6.0]), _run(1, [8.0, 6.0, 8.0]), _run(2, [8.0, 8.0, 7.0])]
    res = StageResult()
    cfg = RetrainStageConfig(conditions=("night-clear",))
    _seeds_table(res, cfg, baselines, runs, CONDS, _frames([2.0, 1.0, 2.0, 3.0]), _flown([7, 1, 2, 3]))  # type: ignore[arg-type]
    m: dict[str, Any] = res.metrics
    # night: 80% -> 40% (-50), 40% -> 20% (-50), 60% -> 30% (-50): one seed-0 baseline would give -50, -75, -62.5
    assert m["tube_change_pct_mean[night-clear]"] == -50.0 and m["tube_change_pct_std[night-clear]"] == 0.0
    assert m["baseline_tube_safe_start_pct_mean[night-clear]"] == 60.0
    # evening: 20% -> 30%, 40%, 20%: +50, +100, 0 %
    assert (
        m["tube_change_pct_mean[evening-clear]"] == 50.0 and m["tube_change_pct_std[evening-clear]"] == 50.0
    )
    assert m["tube_change_pct_mean[morning-clear]"] == 0.0
    assert m["prediction_error_change_pct_mean[KATL][night-clear]"] == 0.0  # -50, 0, +50 %
    assert m["prediction_error_change_pct_std[KATL][night-clear]"] == 50.0
    assert m["prediction_error_cte_m[original][KATL][night-clear]"] == 2.0
    assert (
        m["failures[original][KATL][night-clear]"] == 7
        and m["failures_retrained_mean[KATL][night-clear]"] == 2.0
    )
    title, header, rows = res.tables[0]
    assert "3 seeds (0, 1, 2" in title and header[-1].startswith("change % over seeds")
    night = next(r for r in rows if r[1] == "night-clear")
    assert night[2] == "mined" and night[3] == "60.00 ± 20.00" and night[4] == "-50.0 ± 0.0 (-50.0 to -50.0)"
    assert next(r for r in rows if r[1] == "evening-clear")[2] == "unmined"
    err = next(r for r in rows if r[0].startswith("|CTE error|"))
    assert "5 true-state trajectories (420 frames)" in err[0] and err[4] == "+0.0 ± 50.0 (-50.0 to +50.0)"
    fails = next(r for r in rows if r[0].startswith("closed-loop failures"))
    assert fails[2] == "test runway" and fails[3] == 7 and fails[4] == "1, 2, 3"


def test_a_second_round_is_reported_apart_against_the_original() -> None:
    baselines = {0: Edge([8.0, 8.0, 2.0]), 1: Edge([8.0, 8.0, 2.0])}
    runs = [
        _run(0, [8.0, 7.0, 6.0]),
        _run(1, [8.0, 6.0, 4.0]),
        _run(0, [8.0, 8.0, 8.0], 2),
        _run(1, [8.0, 8.0, 6.0], 2),
    ]
    res = StageResult()
    cfg = RetrainStageConfig(conditions=("night-clear",))
    _seeds_table(
        res, cfg, baselines, runs, CONDS, _frames([2.0, 1.0, 2.0, 3.0, 4.0]), _flown([5, 1, 2, 3, 4])
    )  # type: ignore[arg-type]
    m = res.metrics
    assert m["tube_change_pct_mean[night-clear]"] == -37.5  # round 1: -25, -50
    assert m["tube_change_pct_mean_round2[night-clear]"] == -62.5  # round 2: -75, -50
    assert m["prediction_error_change_pct_mean_round2[KATL][night-clear]"] == 75.0  # +50, +100
    labels = [r[0] for r in res.tables[0][2]]
    assert labels[0].startswith("round 1: ") and any(x.startswith("round 2: ") for x in labels)
