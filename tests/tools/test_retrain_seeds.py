"""The retrain stage's table over seeds: the mean, the spread and forgetting, from each seed's tube."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from reachability import Domain
from reachability.domain import ConditionTable
from reachability.sets import ReachableSet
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


def test_the_table_over_seeds_gives_each_conditions_mean_change_and_spread() -> None:
    old = Edge([8.0, 8.0, 2.0])  # safe starts |px| < 10: volumes 20%, 20%, 80%
    runs = [_run(0, [8.0, 7.0, 6.0]), _run(1, [8.0, 6.0, 4.0]), _run(2, [8.0, 8.0, 8.0])]
    res = StageResult()
    cfg = RetrainStageConfig(conditions=("night-clear",))
    errors: dict[tuple[str, str], tuple[float, list[float]]] = {
        ("KATL", "night-clear"): (2.0, [1.0, 2.0, 3.0])
    }
    _seeds_table(res, cfg, old, runs, CONDS, errors)  # type: ignore[arg-type]
    m: dict[str, Any] = res.metrics
    # night: 80% -> 40%, 60%, 20%: -50, -25, -75 %; evening: 20% -> 30%, 40%, 20%: +50, +100, 0 %
    assert m["tube_change_pct_mean[night-clear]"] == -50.0 and m["tube_change_pct_std[night-clear]"] == 25.0
    assert (
        m["tube_change_pct_mean[evening-clear]"] == 50.0 and m["tube_change_pct_std[evening-clear]"] == 50.0
    )
    assert m["tube_change_pct_mean[morning-clear]"] == 0.0
    assert m["cte_error_change_pct_mean[KATL][night-clear]"] == 0.0  # -50, 0, +50 %
    title, header, rows = res.tables[0]
    assert "3 seeds (0, 1, 2" in title and header[-1] == "change % over seeds"
    night = next(r for r in rows if r[1] == "night-clear")
    assert night[2] == "mined" and night[4] == "-50.0 ± 25.0 (-75.0 to -25.0)"
    assert next(r for r in rows if r[1] == "evening-clear")[2] == "unmined"
    assert rows[-1][2] == "test runway" and rows[-1][4] == "+0.0 ± 50.0 (-50.0 to +50.0)"


def test_a_second_round_is_reported_apart_against_the_original() -> None:
    old = Edge([8.0, 8.0, 2.0])
    runs = [
        _run(0, [8.0, 7.0, 6.0]),
        _run(1, [8.0, 6.0, 4.0]),
        _run(0, [8.0, 8.0, 8.0], 2),
        _run(1, [8.0, 8.0, 6.0], 2),
    ]
    res = StageResult()
    errors = {("KATL", "night-clear"): (2.0, [1.0, 2.0, 3.0, 4.0])}
    _seeds_table(res, RetrainStageConfig(conditions=("night-clear",)), old, runs, CONDS, errors)  # type: ignore[arg-type]
    m = res.metrics
    assert m["tube_change_pct_mean[night-clear]"] == -37.5  # round 1: -25, -50
    assert m["tube_change_pct_mean_round2[night-clear]"] == -62.5  # round 2: -75, -50
    assert m["cte_error_change_pct_mean_round2[KATL][night-clear]"] == 75.0  # +50, +100
    labels = [r[0] for r in res.tables[0][2]]
    assert labels[0].startswith("round 1: ") and any(x.startswith("round 2: ") for x in labels)
