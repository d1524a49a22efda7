"""A study that extends another: the parent's settings under its own, and the parent's finished stages taken, not rerun."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.tools.test_study import TWO_STAGES
from tools import artifacts
from tools.study import StudyError, StudyRun, load_study, run_study

PARENT = TWO_STAGES  # preview, and a render of 2 conditions x 24 states


def _files(tmp_path: Path, child: str) -> tuple[Path, Path]:
    (tmp_path / "tiny.toml").write_text(PARENT)
    (tmp_path / "bench").mkdir(exist_ok=True)
    (tmp_path / "bench" / "bigger.toml").write_text(child)
    return tmp_path / "tiny.toml", tmp_path / "bench" / "bigger.toml"


CHILD = """
extends = "../tiny.toml"
name = "tiny-bigger"
description = "the tiny study with a larger render"

[render]
states = { mode = "uniform", n = 32 }
"""


def test_a_child_study_takes_the_parents_settings_under_its_own(tmp_path: Path) -> None:
    _, child = _files(tmp_path, CHILD)
    study = load_study(child)
    assert study.name == "tiny-bigger" and study.parent == "tiny"
    assert study.description == "the tiny study with a larger render"
    render = study.configs["render"].model_dump()
    assert render["states"]["n"] == 32 and list(render["resolution"]) == [64, 36]
    assert list(study.configs["preview"].model_dump()["runways"]) == ["KSFO"]


def test_a_child_without_a_name_runs_in_its_own_folder_not_the_parents(tmp_path: Path) -> None:
    _, child = _files(tmp_path, 'extends = "../tiny.toml"\n')
    assert load_study(child).name == "bigger"


def _inode_shared(a: Path, b: Path) -> bool:
    return a.stat().st_ino == b.stat().st_ino


@pytest.fixture
def linked(tmp_path: Path) -> tuple[Path, Path, StudyRun]:
    """The parent run, then the child's first run over it: (runs folder, the child's file, its result)."""
    parent, child = _files(tmp_path, CHILD)
    runs = tmp_path / "runs"
    run_study(parent, runs=runs)
    return runs, child, run_study(child, runs=runs)


def test_the_unchanged_stages_are_taken_from_the_parents_run_and_only_the_changed_one_runs(
    linked: tuple[Path, Path, StudyRun],
) -> None:
    runs, child, res = linked
    assert res.ran == ["render"] and res.skipped == ["preview"]
    parent_dir, taken = runs / "tiny" / "preview", runs / "tiny-bigger" / "preview"
    rec = json.loads((taken / "stage.json").read_text())
    assert rec["linked_from"] == str(parent_dir.resolve())
    some = next(p for p in parent_dir.rglob("*.png"))
    assert _inode_shared(some, taken / some.relative_to(parent_dir))
    assert "linked_from" not in json.loads((parent_dir / "stage.json").read_text())  # the parent's own record
    metrics = json.loads(res.metrics.read_text())
    assert metrics["render"]["metrics"]["images"] == 64 and "preview" in metrics
    again = run_study(child, runs=runs)
    assert again.ran == [] and again.skipped == ["preview", "render"]


def test_a_taken_stage_forced_to_rerun_writes_its_own_files_and_leaves_the_parents_whole(
    linked: tuple[Path, Path, StudyRun],
) -> None:
    runs, child, _ = linked
    res = run_study(child, runs=runs, force=["preview"])
    assert "preview" in res.ran
    parent_dir, taken = runs / "tiny" / "preview", runs / "tiny-bigger" / "preview"
    assert "linked_from" not in json.loads((taken / "stage.json").read_text())
    some = next(p for p in parent_dir.rglob("*.png"))
    assert not _inode_shared(some, taken / some.relative_to(parent_dir))
    rec = json.loads((parent_dir / "stage.json").read_text())
    assert artifacts.stale(runs / "tiny", parent_dir, rec) is None
    assert run_study(runs.parent / "tiny.toml", runs=runs).ran == []  # the parent's run is still whole


def test_without_the_parents_run_a_child_runs_every_stage_itself(tmp_path: Path) -> None:
    _, child = _files(tmp_path, CHILD)
    res = run_study(child, runs=tmp_path / "runs")
    assert res.ran == ["preview", "render"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("extends = 3\n", r"`extends` must name a study file \(a \.toml path relative to it\); got 3"),
        ('extends = "../none.toml"\n', r"`extends` = '../none.toml': .*none.toml does not exist"),
        ('extends = "bigger.toml"\n', r"makes a loop"),
    ],
)
def test_a_bad_extends_is_one_clear_error(tmp_path: Path, text: str, message: str) -> None:
    _, child = _files(tmp_path, text)
    with pytest.raises(StudyError, match=message) as err:
        load_study(child)
    assert "\n" not in str(err.value)
