"""Render inputs: bad arguments and states files are one-line errors; a states file renders in its order."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from airsim.datasets import Dataset, DatasetConfig, StatesSpec, render_dataset
from tests.airsim.datasets.test_datasets import _cli


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--n", "0"], "`n` Input should be greater than or equal to 1; got 0"),
        (["--resolution", "10x9000"], "10x9000"),
        (["--grid", "3,4", "--states", "grid"], "`--grid` must be three counts"),
        (["--conditions", "noon-clear"], "noon-clear"),
        (["--workers", "-1"], "`--workers` must be >= 0"),
    ],
)
def test_bad_render_arguments_are_one_line_errors(tmp_path: Path, args: list[str], needle: str) -> None:
    proc = _cli("render", "--runway", "KMWH", "--out", str(tmp_path / "x"), *args)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "Traceback" not in err and needle in err, err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("1,2\n3,4\n", "(N, 3) rows of px,py,theta; got shape (2, 2)"),
        ("px,py,theta\n0,120,0\n1,nan,2\n", "rows [1] hold NaN"),
    ],
)
def test_bad_states_files_are_one_line_errors(tmp_path: Path, content: str, needle: str) -> None:
    f = tmp_path / "states.csv"
    f.write_text(content)
    proc = _cli("render", "--runway", "KMWH", "--states", str(f), "--out", str(tmp_path / "x"))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and needle in err, err


def test_states_from_a_file_are_rendered_in_order(tmp_path: Path) -> None:
    f = tmp_path / "states.npy"
    np.save(f, np.array([[0.0, 120.0, 0.0], [3.0, 200.0, -10.0]]))
    cfg = DatasetConfig(
        runways=("KEWR",),
        conditions=("morning-clear",),
        states=StatesSpec(mode="file", file=str(f)),
        resolution=(48, 27),
        unit_size=4,
    )
    render_dataset(cfg, tmp_path / "ds", workers=0, progress=False)
    d = Dataset(tmp_path / "ds")
    assert np.allclose(d.state, np.load(f)) and len(d) == 2
