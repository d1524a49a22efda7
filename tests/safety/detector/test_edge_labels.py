"""Rows near the tube's boundary are labelled by their own closed loop; the rest keep the NRT's sign."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from airsim.infra.errors import InputError
from airsim.loop.rollout import run
from airsim.taxinet.controller import TrueStateController
from safety.detector.data import DetectorDataConfig, SplitSpec, build_detector_data, load_tubes
from safety.detector.edge_labels import confirm_edge_labels, near_boundary
from tests.safety.conftest import CONDITIONS, SMALL_DATA

BAND_M = 0.5  # wide, so that a small split holds rows on both sides of the boundary


def test_rows_near_the_boundary_take_their_rollouts_verdict(fd_data, tube_dir: Path) -> None:  # type: ignore[no-untyped-def]
    split = fd_data.split("calib")
    ds, values, labels = split.dataset, split.values, split.labels
    tubes = load_tubes([tube_dir])
    # the true-state P-controller is not the tube's (sluggish) one: its rollouts disagree with the tube somewhere
    (out,) = confirm_edge_labels([(ds, values, labels)], tubes, BAND_M, "true", resolution=(180, 100))
    near = near_boundary(ds, values, BAND_M)
    assert near.sum() >= 5 and np.array_equal(out.confirmed, near)
    np.testing.assert_array_equal(out.labels[~near], labels[~near])
    for ci, c in enumerate(ds.conditions):
        rows = np.flatnonzero(near & (ds.condition_index == ci))
        truth = run(TrueStateController(), "KMWH", c, ds.state[rows].astype(np.float64), 10.0).failed
        np.testing.assert_array_equal(out.labels[rows], truth.astype(np.int8))
    changed = out.labels != labels
    assert out.to_safe == int((changed & (labels == 1)).sum()) and out.to_safe > 0
    assert out.to_failure == int((changed & (labels == 0)).sum())


def test_the_data_builder_records_the_rolled_out_rows(tube_dir: Path, tmp_path: Path) -> None:
    small = SplitSpec(runways=("KMWH",), conditions=CONDITIONS, n=40)
    cfg = SMALL_DATA.model_copy(
        update={"train": small, "calib": small, "test": small, "states": "runway", "confirm_band_m": BAND_M}
    )
    d = build_detector_data([tube_dir], tmp_path / "d", cfg, workers=0, progress=False, controller="true")
    for name in ("train", "calib", "test"):
        counts, split = d.manifest["counts"][name], d.split(name)
        confirmed = d._arrays[f"{name}_confirmed"]  # noqa: SLF001
        drawn = d._arrays["calib_drawn_confirmed"] if name == "calib" else confirmed  # noqa: SLF001
        assert counts["rolled_out"] == int(drawn.sum())  # the calib split's counts are of its drawn rows
        np.testing.assert_array_equal(confirmed, near_boundary(split.dataset, split.values, BAND_M))
        far = ~confirmed
        np.testing.assert_array_equal(split.labels[far], (split.values[far] <= 0).astype(np.int8))
        ds = split.dataset  # the splits' rows were rolled out together: each still gets its own verdict
        for ci, c in enumerate(ds.conditions):
            rows = np.flatnonzero(confirmed & (ds.condition_index == ci))
            truth = run(TrueStateController(), "KMWH", c, ds.state[rows].astype(np.float64), 10.0).failed
            np.testing.assert_array_equal(split.labels[rows], truth.astype(np.int8))
    assert sum(d.manifest["counts"][n]["rolled_out"] for n in ("train", "calib", "test")) > 0


def test_a_band_without_the_controller_is_refused_before_anything_renders(
    tube_dir: Path, tmp_path: Path
) -> None:
    cfg = DetectorDataConfig(
        train=SMALL_DATA.train, calib=SMALL_DATA.calib, test=SMALL_DATA.test, confirm_band_m=0.1
    )
    with pytest.raises(InputError, match=r"`confirm_band_m` = 0.1 needs the controller"):
        build_detector_data([tube_dir], tmp_path / "d", cfg, workers=0, progress=False)
    assert not (tmp_path / "d").exists()
