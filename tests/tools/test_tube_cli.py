"""The reachability commands end to end on the true-state controller (no rendering): sample, train, query, verify."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.cli_run import cli


def test_sample_train_slice_volume_verify(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "200")  # rich tables on one line each
    res = cli(
        "policy",
        "sample",
        "--controller",
        "true",
        "--runway",
        "KMWH",
        "--conditions",
        "morning-clear",
        "--grid",
        "41,3,41",
        "--out",
        str(tmp_path / "ps"),
    )
    assert res.returncode == 0, res.stderr
    assert "5043 policy samples" in res.stdout
    res = cli(
        "tube",
        "train",
        "--samples",
        str(tmp_path / "ps" / "samples"),
        "--out",
        str(tmp_path / "tube"),
        "--hidden",
        "64",
        "--layers",
        "2",
        "--iterations",
        "150",
        "--points",
        "2048",
        "--supervise",
        "1024",
    )
    assert res.returncode == 0, res.stderr
    card = json.loads((tmp_path / "tube" / "card.json").read_text())
    assert card["training"]["config"]["supervise_points"] == 1024
    assert card["metrics"]["loss_sup"] > 0
    res = cli("tube", "volume", str(tmp_path / "tube"))
    assert res.returncode == 0 and "morning-clear" in res.stdout, res.stderr
    res = cli("tube", "compare", str(tmp_path / "tube"), "--samples", str(tmp_path / "ps" / "samples"))
    assert res.returncode == 0 and "IoU vs exact" in res.stdout, res.stderr
    row = next(ln for ln in res.stdout.splitlines() if "morning" in ln)
    iou_exact = float(row.split("│")[4])
    assert 0.5 < iou_exact <= 1.0  # a rough 150-step tube, but the exact tube of its own samples
    res = cli("tube", "slice", str(tmp_path / "tube"), "--py", "110", "--png", str(tmp_path / "s.png"))
    assert res.returncode == 0 and (tmp_path / "s.png").stat().st_size > 5000, res.stderr
    verify = ("tube", "verify", str(tmp_path / "tube"), "--controller", "true")
    res = cli(
        *verify,
        "--n",
        "100",
        "--samples",
        str(tmp_path / "ps" / "samples"),
        "--save",
        str(tmp_path / "truth"),
    )
    assert res.returncode == 0 and "Clopper-Pearson" in " ".join(res.stdout.split()), res.stderr
    assert "exact" in res.stdout and "rollouts/s" in res.stdout
    assert (tmp_path / "truth" / "rollouts.npz").exists()
    res = cli(
        *verify,
        "--n",
        "50",
        "--sampling",
        "tube-safe",
        "--calibrate",
        "30",
    )
    assert res.returncode == 0 and "levels from 30 other tube-safe rollouts" in res.stdout, res.stderr
    assert "levels (m) from 30 tube-safe rollouts (seed 1): morning-clear" in " ".join(res.stdout.split())
    res = cli(*verify, "--n", "5", "--sampling", "inside")
    assert (
        res.returncode != 0
        and "`--sampling` must be one of safe-start, domain, tube-safe; got 'inside'" in res.stderr
    )
    res = cli(*verify, "--n", "5", "--calibrate", "-1")
    assert (
        res.returncode == 2 and "`--calibrate` must be >= 0 rollouts per condition; got -1" in res.stderr
    ), res.stderr
    res = cli("view", str(tmp_path / "tube"), "--out", str(tmp_path / "tube.rrd"))
    assert res.returncode == 0, res.stderr
    import rerun as rr

    paths = {str(p) for p in rr.chunk.RrdReader(str(tmp_path / "tube.rrd")).store().schema().entity_paths()}
    assert any("morning-clear" in p and "slices" in p for p in paths), paths


def test_tube_bad_inputs_are_one_line_errors(tmp_path: Path) -> None:
    res = cli("tube", "volume", str(tmp_path / "missing"))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    res = cli("policy", "sample", "--controller", "true", "--grid", "1,3,3", "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "`grid` counts must all be >= 2" in res.stderr, res.stderr


def test_the_old_reach_group_still_runs_its_commands_and_says_it_is_deprecated(tmp_path: Path) -> None:
    old, new = (
        cli("reach", "volume", str(tmp_path / "missing")),
        cli("tube", "volume", str(tmp_path / "missing")),
    )
    lines = old.stderr.strip().splitlines()
    assert old.returncode == new.returncode == 2
    assert lines[0] == "warning: `workbench reach` is deprecated; use `workbench tube` (same commands)."
    assert lines[1:] == new.stderr.strip().splitlines()  # the same command, the same error after the warning
