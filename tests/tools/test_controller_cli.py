"""Controller training, evaluation, rollouts and recordings from the command line, on a small real dataset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from airsim.datasets import DatasetConfig, StatesSpec, render_dataset
from airsim.loop.rollout import Trajectories
from tests.cli_run import cli


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("data") / "ds"
    cfg = DatasetConfig(
        runways=("KMWH",),
        conditions=("morning-clear", "night-clear"),
        states=StatesSpec(n=300),
        resolution=(180, 100),
        unit_size=50,
        seed=1,
    )
    render_dataset(cfg, out, workers=0, progress=False)
    return out


@pytest.fixture(scope="module")
def model(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("model") / "taxinet"
    res = cli(
        "controller",
        "train",
        "--data",
        str(dataset),
        "--out",
        str(out),
        "--epochs",
        "8",
        "--conditions",
        "morning-clear",
    )
    assert res.returncode == 0, res.stderr
    return out


def test_training_writes_weights_and_a_card_with_error_per_condition(model: Path) -> None:
    card = json.loads(model.with_suffix(".json").read_text())
    assert model.with_suffix(".pt").exists()
    val = card["val_per_condition"]
    assert [r["condition"] for r in val] == ["morning-clear"]  # only what it trained on
    m = card["metrics"]
    assert m["val_rmse"]["cte_m"] < m["baseline_rmse"]["cte_m"]
    assert card["recipe"]["conditions"] == ["morning-clear"]
    assert card["recipe"]["train"]["arch"] == "taxinet"  # the default architecture


def test_eval_reports_every_condition_and_writes_the_error_map(
    model: Path, dataset: Path, tmp_path: Path
) -> None:
    png = tmp_path / "err.png"
    res = cli("controller", "eval", str(model), "--data", str(dataset), "--png", str(png))
    assert res.returncode == 0, res.stderr
    assert "morning-clear" in res.stdout and "night-clear" in res.stdout
    assert png.stat().st_size > 10_000


def test_rollout_from_one_start_saves_trajectories_and_a_top_view(model: Path, tmp_path: Path) -> None:
    out = tmp_path / "traj"
    res = cli(
        "rollout",
        "--controller",
        str(model),
        "--runway",
        "KMWH",
        "--condition",
        "morning-clear",
        "--from",
        "1,120,0",
        "--horizon",
        "2",
        "--resolution",
        "180x100",
        "--out",
        str(out),
    )
    assert res.returncode == 0, res.stderr
    traj = Trajectories.load(out)
    assert traj.states.shape == (1, 21, 3) and np.isfinite(traj.controls[0, :-1]).all()
    assert (out / "top_view.png").exists()
    rec = cli("view", str(out), "--out", str(tmp_path / "t.rrd"))
    assert rec.returncode == 0, rec.stderr
    assert (tmp_path / "t.rrd").stat().st_size > 1000


def test_true_state_rollouts_on_two_workers_equal_one_process(tmp_path: Path) -> None:
    for w in ("0", "2"):
        res = cli(
            "rollout",
            "--controller",
            "true",
            "--n",
            "130",
            "--horizon",
            "3",
            "--workers",
            w,
            "--out",
            str(tmp_path / w),
        )
        assert res.returncode == 0, res.stderr
    a, b = Trajectories.load(tmp_path / "0"), Trajectories.load(tmp_path / "2")
    assert np.array_equal(a.states, b.states, equal_nan=True) and np.array_equal(a.failed, b.failed)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--controller", "true", "--from", "1,2", "--out", "x"], "`--from` must be px,py,theta"),
        (["--controller", "true", "--from", "0,120,0", "--n", "3", "--out", "x"], "exactly one of"),
        (
            ["--controller", "nope.pt", "--n", "2", "--out", "x"],
            "`controller` must be one of true, gps or a saved controller",
        ),
        (["--controller", "true", "--n", "2", "--condition", "dusk", "--out", "x"], "dusk"),
    ],
)
def test_bad_rollout_arguments_are_one_line_errors(tmp_path: Path, args: list[str], needle: str) -> None:
    res = cli("rollout", *[a if a != "x" else str(tmp_path / "x") for a in args])
    assert res.returncode == 2 and needle in res.stderr and len(res.stderr.strip().splitlines()) == 1, (
        res.stderr
    )
