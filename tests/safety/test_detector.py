"""The failure detector end to end at test size: tube labels, training, calibration, storage, Table I."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from reachability import Tube
from safety.conformal import TooFewFailures, calibrate
from safety.detector import FailureDetector, FDTrainConfig, fd_inputs, train_detector
from safety.fd_data import FDData, FDDataConfig, SplitSpec, build_fd_data, dataset_inputs
from safety.fd_eval import online_threshold, table_one
from safety.metrics import auroc, rates
from tests.safety.conftest import SMALL_DATA


@pytest.fixture(scope="module")
def detector(fd_data: FDData) -> FailureDetector:
    tr = fd_data.split("train")
    det, _ = train_detector(dataset_inputs(tr.dataset), tr.labels, FDTrainConfig(epochs=15), progress=False)
    return det


def test_labels_are_tube_membership_of_each_rows_state_and_condition(fd_data: FDData, tube_dir: Path) -> None:
    tube = Tube.load(tube_dir)
    for name in ("train", "calib", "test"):
        sp = fd_data.split(name)
        for _, cond, rows in sp.groups():
            want = tube.contains(sp.dataset.state[rows].astype(np.float64), cond)
            assert (sp.labels[rows] == want).all()
        assert fd_data.manifest["counts"][name]["failures"] == int(sp.labels.sum())
        assert 0 < sp.labels.mean() < 1  # both classes present


def test_detector_trained_on_a_small_rendered_set_beats_chance_on_held_out_images(
    fd_data: FDData, detector: FailureDetector
) -> None:
    te = fd_data.split("test")
    s = detector.score_inputs(dataset_inputs(te.dataset))
    assert auroc(s, te.labels) > 0.8
    acc = ((s >= 0.5) == (te.labels == 1)).mean()
    assert acc > max(te.labels.mean(), 1 - te.labels.mean()) + 0.05  # better than the majority class


def test_calibrated_detector_round_trips_with_its_threshold(
    fd_data: FDData, detector: FailureDetector, tmp_path: Path
) -> None:
    ca = fd_data.split("calib")
    rows = np.flatnonzero(ca.labels == 1)
    th = calibrate(detector.score_inputs(dataset_inputs(ca.dataset, rows)), 0.1)
    det = detector.calibrated(th)
    det.save(tmp_path / "fd")
    back = FailureDetector.load(tmp_path / "fd.pt")
    assert back.calibration == th and back.threshold == pytest.approx(1 - th.qhat)
    imgs = ca.dataset[rows[:16]].images
    np.testing.assert_array_equal(back.score(imgs), det.score(imgs))
    np.testing.assert_array_equal(back.flag(imgs), det.score(imgs) >= th.threshold)
    # the calibration promise holds on the set it was calibrated on: at least k of n flagged
    assert det.flag(ca.dataset[rows].images).sum() >= th.k


def test_table_one_scores_the_whole_group_and_the_online_column_without_its_privileged_rows() -> None:
    rng = np.random.default_rng(0)
    labels = (rng.random(900) < 0.2).astype(np.int8)
    scores = np.clip(0.35 * labels + rng.beta(2, 5, 900), 0, 1)  # failures score higher, with overlap
    groups = [("KMWH", "evening-clear", np.arange(0, 400)), ("KMWH", "evening-overcast", np.arange(400, 800))]
    calib = np.clip(0.35 + rng.beta(2, 5, 120), 0, 1)  # in-distribution failures
    t1 = table_one(scores, labels, groups, calib, 0.1, all_rows=np.arange(900), repeats=100)
    assert [r["condition"] for r in t1.rows] == ["evening-clear", "evening-overcast"]
    assert t1.offline.n == 120 and t1.summary["threshold"] == pytest.approx(1 - t1.offline.qhat)
    assert t1.summary["test_images"] == 800 and t1.summary["all_frames_images"] == 900  # the rest apart
    for gi, (r, (_, _, rows)) in enumerate(zip(t1.rows, groups, strict=True)):
        th, keep = online_threshold(scores[rows], labels[rows], calib, 0.1, seed=gi)
        s, y = scores[rows], labels[rows]
        assert r["images"] == len(rows) and r["online_images"] == len(rows) - r["privileged"] > 0
        assert (labels[rows][~keep] == 1).all() and r["privileged"] > 0  # only failures are privileged
        assert r["online_n"] == 120 + r["privileged"]  # the in-distribution set plus privileged samples
        assert r["recall_nocp"] == rates(s >= 0.5, y)["recall"]  # the whole group
        assert r["accuracy_offline"] == rates(s >= t1.offline.threshold, y)["accuracy"]
        assert th is not None and r["accuracy_online"] == rates(s[keep] >= th.threshold, y[keep])["accuracy"]
        assert r["auroc"] == auroc(s, y) and 0.6 < r["auroc"] < 1  # each group's own ranking
    assert t1.summary["mean_recall_offline"] == pytest.approx(np.mean([r["recall_offline"] for r in t1.rows]))
    with pytest.raises(TooFewFailures, match="calibration failures"):
        table_one(scores, labels, groups, calib[:5], 0.1)
    safe_only = table_one(scores, np.zeros_like(labels), groups, calib, 0.1, repeats=10)
    assert all(np.isnan(r["auroc"]) for r in safe_only.rows)  # no failures: no ranking to score


def test_on_runway_rows_and_failures_follow_the_runway_edge(fd_data: FDData) -> None:
    te = fd_data.split("test")
    B = 10.0  # KMWH
    on = te.on_runway
    assert np.array_equal(on, np.abs(te.dataset.state[:, 0]) < B) and 0 < on.mean() < 1
    assert all(on[rows].all() for _, _, rows in te.groups())
    assert sum(len(rows) for _, _, rows in te.groups(on_runway=False)) == len(te.labels)
    assert np.array_equal(te.failures(), np.flatnonzero((te.labels == 1) & on))
    counts = fd_data.manifest["counts"]["test"]
    assert counts["on_runway_rows"] == on.sum() and counts["on_runway_failures"] == len(te.failures())


def test_a_split_needing_a_condition_the_tube_lacks_is_one_clear_error(
    tube_dir: Path, tmp_path: Path
) -> None:
    cfg = SMALL_DATA.model_copy(
        update={"test": SplitSpec(runways=("KMWH",), conditions=("evening-clear",), n=10)}
    )
    with pytest.raises(ValueError, match="needs condition 'evening-clear' on KMWH; its tube has"):
        build_fd_data([tube_dir], tmp_path / "d", cfg, workers=0, progress=False)
    cfg = FDDataConfig()  # the paper's split needs KATL and PAEI tubes too
    with pytest.raises(ValueError, match="needs a tube of runway KATL"):
        build_fd_data([tube_dir], tmp_path / "d", cfg, workers=0, progress=False)
    assert not (tmp_path / "d").exists()  # nothing rendered before the check


def test_detector_inputs_of_a_bad_array_are_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"`images` must be \(N, H, W, 3\) uint8"):
        fd_inputs(np.zeros((2, 10, 10), np.uint8))
    with pytest.raises(ValueError, match="both classes"):
        train_detector(np.zeros((4, 3, 50, 90), np.uint8), np.zeros(4, int), progress=False)
