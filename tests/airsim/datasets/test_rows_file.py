"""A ``rows`` dataset renders exactly the rows its file lists, each under its own runway and condition."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from airsim import Sensor
from airsim.datasets import Dataset, DatasetConfig, StatesSpec, render_dataset
from airsim.infra.errors import InputError

RUNWAYS = ("KMWH", "KEWR")
CONDITIONS = ("morning-clear", "night-clear")


def _config(f: Path) -> DatasetConfig:
    return DatasetConfig(
        runways=RUNWAYS,
        conditions=CONDITIONS,
        states=StatesSpec(mode="rows", file=str(f)),
        resolution=(48, 27),
        unit_size=2,
    )


def test_a_rows_dataset_renders_each_listed_row_under_its_runway_and_condition(tmp_path: Path) -> None:
    table = np.array(
        [
            [1, 0, 0.0, 120.0, 0.0],  # KEWR, morning
            [0, 1, 3.0, 200.0, -10.0],  # KMWH, night
            [0, 0, -2.0, 150.0, 5.0],  # KMWH, morning
        ]
    )
    f = tmp_path / "rows.npy"
    np.save(f, table)
    render_dataset(_config(f), tmp_path / "ds", workers=0, progress=False)
    d = Dataset(tmp_path / "ds")
    assert len(d) == 3
    np.testing.assert_array_equal(d.runway_index, [1, 0, 0])
    np.testing.assert_array_equal(d.condition_index, [0, 1, 0])
    np.testing.assert_allclose(d.state, table[:, 2:], atol=1e-5)
    sensor = Sensor("KMWH", resolution=(48, 27))
    try:
        night = sensor.render_batch(table[1:2, 2:], "night-clear")[0]
        morning = sensor.render_batch(table[1:2, 2:], "morning-clear")[0]
    finally:
        sensor.close()
    got = d[np.array([1])].images[0].astype(int)
    # the frame is the night one of its state (noise apart), not the morning one
    assert np.abs(got - night.astype(int)).mean() < np.abs(got - morning.astype(int)).mean() / 3


@pytest.mark.parametrize(
    ("table", "message"),
    [
        (np.zeros((2, 3)), r"must hold \(N >= 1, 5\) numbers"),
        (np.array([[2, 0, 0.0, 120.0, 0.0]]), r"must index runways 0..1 and conditions 0..1"),
        (np.array([[0, 0.5, 0.0, 120.0, 0.0]]), r"with whole numbers"),
    ],
)
def test_a_malformed_rows_file_is_one_clear_error_before_anything_renders(
    tmp_path: Path, table: np.ndarray, message: str
) -> None:
    f = tmp_path / "rows.npy"
    np.save(f, table)
    with pytest.raises(InputError, match=message) as err:
        render_dataset(_config(f), tmp_path / "ds", workers=0, progress=False)
    assert "\n" not in str(err.value) and not (tmp_path / "ds" / "images").exists()
