"""`workbench study --config FILE --set key=value`: changes read into the same stage configs as the study file's text."""

from __future__ import annotations

from pathlib import Path

import pytest

from airsim.infra.errors import InputError
from tests.cli_run import cli
from tools.study import StudyError, load_study
from tools.study_overrides import apply, overrides, parse_set

STUDY = '[preview]\nrunways = ["KSFO"]\nresolution = [96, 54]\n[render]\nrunways = ["KSFO"]\n'


def _study(tmp_path: Path, text: str = STUDY, name: str = "tiny.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_set_value_is_read_as_toml_else_as_text() -> None:
    assert parse_set("tube.iterations=500") == {"tube": {"iterations": 500}}
    assert parse_set("mitigation.decel_mps2 = 0.5") == {"mitigation": {"decel_mps2": 0.5}}
    assert parse_set('render.runways=["KMWH", "KATL"]') == {"render": {"runways": ["KMWH", "KATL"]}}
    assert parse_set("detector.train.n=100") == {"detector": {"train": {"n": 100}}}
    assert parse_set("tube.preset=fast") == {"tube": {"preset": "fast"}}
    assert parse_set("render.keep=true") == {"render": {"keep": True}}


@pytest.mark.parametrize("bad", ["tube", "tube.iterations", "iterations=5", "tube..n=1", ".n=1"])
def test_a_set_without_stage_key_and_value_is_one_line(bad: str) -> None:
    with pytest.raises(InputError, match=r"`--set` must be STAGE.KEY=VALUE, e.g. tube.iterations=500; got"):
        parse_set(bad)


def test_changes_merge_table_by_table_and_the_later_wins(tmp_path: Path) -> None:
    assert apply({"a": {"x": 1, "y": 2}, "b": 3}, {"a": {"y": 5}}) == {"a": {"x": 1, "y": 5}, "b": 3}
    cfg = tmp_path / "more.toml"
    cfg.write_text("[render]\nseed = 3\nunit_size = 16\n")
    assert overrides([cfg], ["render.seed=4"]) == {"render": {"seed": 4, "unit_size": 16}}


def test_a_change_gives_the_config_the_study_file_would(tmp_path: Path) -> None:
    cfg = tmp_path / "more.toml"
    cfg.write_text("[render]\nseed = 3\n")
    changed = load_study(_study(tmp_path), overrides([cfg], ["preview.resolution=[128, 72]"]))
    written = load_study(
        _study(tmp_path, STUDY.replace("[96, 54]", "[128, 72]") + "seed = 3\n", "written.toml")
    )
    assert changed.configs == written.configs
    assert changed.configs["render"].seed == 3  # type: ignore[attr-defined]


def test_a_change_to_a_stage_the_study_does_not_run_is_refused(tmp_path: Path) -> None:
    with pytest.raises(
        StudyError, match=r"names the stage `tube`, which tiny.toml does not run; its stages: preview, render"
    ):
        load_study(_study(tmp_path), parse_set("tube.iterations=5"))


def test_the_command_checks_a_set_value_as_the_config_does(tmp_path: Path) -> None:
    path = _study(tmp_path)
    ok = cli("study", str(path), "--dry-run", "--set", "render.seed=2")
    assert ok.returncode == 0 and "2 stages" in ok.stdout
    bad = cli("study", str(path), "--dry-run", "--set", "render.seed=minus")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert "seed" in bad.stderr and "'minus'" in bad.stderr
    missing = cli("study", str(path), "--dry-run", "--config", str(tmp_path / "none.toml"))
    assert missing.returncode == 2 and "`--config`" in missing.stderr and "cannot be read" in missing.stderr
