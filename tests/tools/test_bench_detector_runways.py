"""The three-runway detector benchmark keeps its unseen runways unseen and pools AUROC over the right rows."""

from __future__ import annotations

import numpy as np
import pytest

from tools.bench import detector_runways as br
from tools.bench.detector_pretrained import UNSEEN


@pytest.mark.parametrize("quick", [False, True])
def test_no_split_but_the_test_holds_an_unseen_runway(quick: bool) -> None:
    cfg = br.data_config(quick)
    for name in ("train", "calib"):
        sp = cfg.split(name)
        assert set(sp.runways) == set(br.TRAIN_RUNWAYS)
        assert br.TEST_CONDITION not in sp.conditions  # the evening is the test's alone
    assert set(cfg.test.runways) == {*br.TRAIN_RUNWAYS, *UNSEEN}
    assert cfg.test.conditions == (br.TEST_CONDITION,)
    assert not set(br.TRAIN_RUNWAYS) & set(UNSEEN)


def test_pooled_auroc_ranks_only_the_rows_of_the_named_runways() -> None:
    # runway A: perfectly ranked; runway B: ranked backwards
    labels = np.array([0, 0, 1, 1, 0, 0, 1, 1])
    scores = np.array([0.1, 0.2, 0.8, 0.9, 0.9, 0.8, 0.2, 0.1])
    groups = [("A", "evening-clear", np.arange(4)), ("B", "evening-clear", np.arange(4, 8))]
    assert br.pooled_auroc(scores, labels, groups, ("A",)) == 1.0
    assert br.pooled_auroc(scores, labels, groups, ("B",)) == 0.0
    assert br.pooled_auroc(scores, labels, groups, ("A", "B")) == pytest.approx(0.5)


def test_each_protocol_trains_on_the_rows_of_its_runways_only() -> None:
    from types import SimpleNamespace

    ds = SimpleNamespace(runways=("KMWH", "KATL", "PAEI"), runway_index=np.array([0, 1, 2, 0, 2, 1, 0]))
    data = SimpleNamespace(split=lambda name: SimpleNamespace(dataset=ds))
    assert br.train_rows(data, ("KMWH",)).tolist() == [0, 3, 6]
    assert br.train_rows(data, br.PROTOCOLS["three runways"]).tolist() == list(range(7))


def test_a_summary_row_gives_the_mean_and_the_range_over_seeds() -> None:
    run = {"train_s": 10.0, "seen": 0.6, "unseen": 0.5, "unseen_recall": 0.9, "unseen_accuracy": 0.4}
    runways = {r: 0.5 for r in (*br.TRAIN_RUNWAYS, *UNSEEN)}
    runs = [{**run, **runways}, {**run, **runways, "unseen": 0.7}]
    row = br.summary_row("three runways", "compact", runs)
    assert len(row) == len(br.SUMMARY_COLUMNS)
    assert row[2] == 2 and row[5] == "0.600 [0.500, 0.700]"
    assert br.summary_row("KMWH only", "student", runs[:1])[5] == "0.500"  # one seed: no range


def test_a_protocols_threshold_comes_from_its_own_runways_failures() -> None:
    from types import SimpleNamespace

    from safety.detector.conformal import calibrate

    # calibration failures at rows 0..799 of a calib split: the even rows on KMWH, the odd ones on KATL;
    # KATL's failures score 0 (a detector that never saw KATL), KMWH's score high
    ds = SimpleNamespace(runways=("KMWH", "KATL"), runway_index=np.arange(800) % 2)
    rows = np.arange(800)
    scores = np.where(rows % 2 == 0, np.linspace(0.5, 1.0, 800), 0.0)
    data = SimpleNamespace(
        split=lambda name: SimpleNamespace(dataset=ds), calibration_rows=lambda: (rows, rows[:0])
    )
    ev = SimpleNamespace(scores=SimpleNamespace(calib_failures=scores))
    own = br.protocol_threshold(ev, data, ("KMWH",))
    assert own == calibrate(scores[::2], br.ALPHA).threshold and own > 0.5
    assert br.protocol_threshold(ev, data, ("KMWH", "KATL")) == 0.0  # KATL's zeros pull it to flag everything
