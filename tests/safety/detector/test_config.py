"""The detector workflow's one config: the study files' [detector] sections load as it, its parts are the
parts' own defaults, and every `workbench detector` option named after a config field defaults to that field."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
import typer

from safety.detector import DetectorConfig, DetectorDataConfig, DetectorTrainConfig
from tools.stages.detector import DetectorStageConfig

ROOT = Path(__file__).resolve().parents[3]
STUDY_ONLY = ("expected_s", "sweep")  # keys the study loader reads before the stage's config


def _detector_sections() -> list[tuple[str, dict[str, object]]]:
    found = []
    for path in sorted((ROOT / "studies").glob("*.toml")):
        section = tomllib.loads(path.read_text()).get("detector")
        if section is not None:
            found.append((path.name, {k: v for k, v in section.items() if k not in STUDY_ONLY}))
    return found


def test_every_study_files_detector_section_is_the_workflow_config() -> None:
    sections = _detector_sections()
    assert {name for name, _ in sections} >= {"quickstart.toml", "paper.toml"}
    for name, body in sections:
        cfg = DetectorStageConfig.model_validate(body)
        assert isinstance(cfg, DetectorConfig), name
        assert cfg.model_dump(include=set(body)) == DetectorStageConfig.model_validate(body).model_dump(
            include=set(body)
        )
        assert cfg.data_config().train == cfg.train and cfg.train_config().epochs == cfg.epochs, name


def test_the_workflow_defaults_are_its_parts_defaults() -> None:
    cfg = DetectorConfig()
    assert cfg.data_config() == DetectorDataConfig()
    assert cfg.train_config() == DetectorTrainConfig()
    with pytest.raises(ValueError, match="extra"):
        DetectorConfig(epoch=3)  # type: ignore[call-arg]


def _options() -> list[tuple[str, str, object]]:
    """(command, parameter name, default) of every option of the `workbench detector` commands."""
    from tools.cli.app import commands

    group = typer.main.get_command(commands()).commands["detector"]  # type: ignore[attr-defined]
    out = []
    for name, cmd in group.commands.items():
        for p in cmd.params:
            if p.name is not None:
                out.append((name, p.name, p.default() if callable(p.default) else p.default))
    return out


def test_an_option_named_after_a_config_field_defaults_to_that_field() -> None:
    models = {
        "dataset": (DetectorDataConfig(), DetectorConfig()),
        "train": (DetectorTrainConfig(),),
        "calibrate": (DetectorConfig(),),
        "eval": (DetectorConfig(),),
        "history": (DetectorDataConfig(), DetectorConfig(), DetectorTrainConfig()),
    }
    checked = 0
    for command, name, default in _options():
        if default is None:  # chosen by another option (--paper) or by the input (the detector's alpha)
            continue
        for model in models[command]:
            if name in type(model).model_fields:
                want = getattr(model, name)
                want = "x".join(map(str, want)) if isinstance(want, tuple) else want
                assert default == want, (command, name, default, want)
                checked += 1
                break
    assert checked >= 12  # resolution, states, seed, workers; epochs ... device; alpha; ensemble, scod
