"""`workbench mitigation eval`: end to end at test size (the pipeline's tube, rollouts with both fallbacks, control
rate), its options equal to the config's fields, and the deprecated `workbench safety` alias."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from reachability import TrainConfig, train
from reachability.speed.nrt import SpeedTube
from reachability.vision_samples import sample_policy
from safety.detector import DetectorData, DetectorTrainConfig, calibrate_from_data, train_from_data
from tests.cli_run import cli
from tests.safety.conftest import CONDITIONS


@pytest.fixture(scope="module")
def vbc(tiny_controller: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The tiny controller's policy samples on a 5 x 2 x 5 grid (with their renders) and a small tube of them."""
    root = tmp_path_factory.mktemp("vbc")
    samples = sample_policy(
        tiny_controller, "KMWH", list(CONDITIONS), root / "policy", grid=(5, 2, 5), resolution=(180, 100), workers=0,
        images="all", progress=False,  # `mitigation eval` reads the renders
    )  # fmt: skip
    train(
        samples,
        TrainConfig(hidden=16, layers=2, iterations=40, points=512),
        out=root / "tube",
        progress=False,
    )
    return root / "policy", root / "tube"


def test_mitigation_eval_writes_the_pipeline_tube_rollouts_and_control_rate(
    vbc: tuple[Path, Path], tiny_controller: Path, fd_data: DetectorData, tmp_path: Path
) -> None:
    policy, tube = vbc
    det, _ = train_from_data(fd_data.path, tmp_path / "fd", DetectorTrainConfig(epochs=2))
    calibrate_from_data(det, fd_data.path, 0.2)
    out = tmp_path / "mitigation"
    res = cli(
        "mitigation", "eval", "--fd", str(det), "--controller", str(tiny_controller), "--tube", str(tube),
        "--samples", str(policy), "--out", str(out), "--iterations", "40",
        "--verify-n", "2", "--n", "3", "--rate-frames", "20", "--speed-verify-n", "4", "--speed-calibrate-n", "3", "--decel", "1.0", "--gps-draws", "1",
        "--calibrate-n", "2",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    for c in CONDITIONS:
        assert f"pipeline_tube_volume_pct[{c}]" in metrics
        assert 0 <= metrics[f"failures[pipeline, speed fallback][{c}]"] <= 3
    assert metrics["vbc_hz"] > 0 and metrics["pipeline_hz"] > 0
    for c in CONDITIONS:  # the speed pipeline's tube: speed a 4th state, checked by 4 rollouts of it
        assert 0 <= metrics[f"speed_tube_volume_pct[{c}]"] <= 100
        assert 0 <= metrics[f"speed_reference_volume_pct[{c}]"] <= 100
        assert metrics[f"speed_false_safe[{c}]"].endswith("/4")  # 4 fresh rollouts from {V > level}
        assert metrics[f"speed_tube_checked_volume_pct[{c}]"] >= metrics[f"speed_tube_volume_pct[{c}]"]
    stube = SpeedTube.load(out / "speed_tube")
    doc = json.loads((out / "speed_verification" / "verification.json").read_text())
    with np.load(out / "speed_verification" / "rollouts.npz") as z:
        fresh = {c: (z[f"states_{i}"], z[f"failed_{i}"]) for i, c in enumerate(doc["condition_order"])}
    for c in CONDITIONS:  # the 4 fresh starts: on the scored py range, above the reported level, counted
        x, failed = fresh[c]
        assert len(x) == 4 and (x[:, 1] >= 100).all() and (x[:, 1] <= 250).all()
        assert (stube.value(x, c) > metrics[f"speed_level_m[{c}]"] - 5e-4).all()
        assert metrics[f"speed_false_safe[{c}]"] == f"{int(failed.sum())}/4"
    card = json.loads((out / "speed_tube" / "card.json").read_text())
    assert card["schema"] == "speed-tube/1" and card["training"]["decel_mps2"] == 1.0
    assert (out / "speed_verification").is_dir()
    for c in CONDITIONS:  # the GPS pipeline over its noise, on the GPS pipeline's 2 rollouts
        assert metrics[f"gps_union_false_safe[{c}]"].endswith("/2")
    assert (out / "pipeline_tube" / "card.json").is_file() and (out / "pipeline_slices.png").is_file()
    report = (out / "report.md").read_text()
    assert "control rate" in report and "pipeline_slices.png" in report
    assert "25.75% -> 14.83% (-42%)" in report and "speed exact ref." in report  # the paper beside ours
    # the GPS tube calibrated too: 2 tube-safe rollouts chose its level, 2 fresh ones checked it
    for c in CONDITIONS:
        assert metrics[f"pipeline_calibrated_false_safe[{c}]"].endswith("/2")
        calibrated = metrics[f"pipeline_tube_calibrated_safe_start_pct[{c}]"]
        assert calibrated >= metrics[f"pipeline_tube_safe_start_pct[{c}]"]
        assert (
            metrics[f"speed_tube_calibrated_safe_start_pct[{c}]"]
            >= metrics[f"speed_tube_safe_start_pct[{c}]"]
        )
    assert "every tube raw and calibrated" in report and "not calibrated; raw NRTs" in report  # no VBC levels


def _eval_options() -> dict[str, Any]:
    """Config field -> the click option of `workbench mitigation eval` that sets it."""
    import typer

    from tools.cli.app import commands

    group = typer.main.get_command(commands())
    cmd = group.commands["mitigation"].commands["eval"]  # type: ignore[attr-defined]
    return {p.name: p for p in cmd.params if p.name not in ("fd", "controller", "tube", "samples", "out")}


def test_every_option_of_mitigation_eval_is_a_config_field_with_its_default_and_description() -> None:
    from safety.mitigation import PipelineEvalConfig
    from tools.cli.mitigation import flag

    options = _eval_options()
    fields = PipelineEvalConfig.model_fields
    assert set(options) == set(fields)
    for name, opt in options.items():
        default = opt.default() if callable(opt.default) else opt.default
        assert default == fields[name].default, name
        assert opt.help == fields[name].description, name
        assert flag(name) in opt.opts, (name, opt.opts)
    assert options["iterations"].default is None  # the VBC tube's steps, as the stage (not a CLI-only 1000)
    assert PipelineEvalConfig().decel_mps2 == 0.25  # DECEL_MPS2, the paper's 0.01 m/s per frame at 25 Hz


def test_the_stage_config_is_the_workflow_config_and_every_study_file_table_reads_as_it() -> None:
    import tomllib

    from safety.mitigation import PipelineEvalConfig
    from tools.stages import stages

    assert stages()["mitigation"].config is PipelineEvalConfig
    root = Path(__file__).resolve().parents[3] / "studies"
    tables = [tomllib.loads(f.read_text()).get("mitigation") for f in sorted(root.glob("*.toml"))]
    assert len([t for t in tables if t is not None]) >= 2
    for t in filter(None, tables):
        PipelineEvalConfig(**{k: v for k, v in t.items() if k != "expected_s"})


def test_the_safety_alias_still_runs_the_command_and_says_once_to_use_mitigation(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from tests.tools.test_cli_writers import workbench_here

    paths = ["--fd", "F", "--controller", "C", "--tube", "T", "--samples", "S", "--out", "out"]
    for group in ("safety", "mitigation"):
        code, _, err = workbench_here(
            capsys, monkeypatch, group, "eval", "--verify-n", "0", *paths, cwd=tmp_path
        )
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert code == 2 and lines[-1] == "error: `--verify-n` must be >= 1; got 0.", err
        deprecated = [ln for ln in lines if "deprecated" in ln]
        if group == "safety":
            assert deprecated == [lines[0]] and "use `workbench mitigation`" in lines[0] and len(lines) == 2
        else:
            assert not deprecated and len(lines) == 1
    assert not any(tmp_path.iterdir())  # refused before anything is written


def test_the_shared_starts_are_seeded_and_span_the_runway() -> None:
    from safety.mitigation import shared_starts

    x = shared_starts(10.0, 500, seed=3)
    assert x.shape == (500, 3) and np.array_equal(x, shared_starts(10.0, 500, seed=3))
    assert not np.array_equal(x, shared_starts(10.0, 500, seed=4))
    lo, hi = x.min(axis=0), x.max(axis=0)
    assert (lo >= [-10, 100, -30]).all() and (hi <= [10, 250, 30]).all()
    assert (lo < [-9, 110, -27]).all() and (hi > [9, 240, 27]).all()  # the whole box, not a corner


def test_policy_samples_with_no_renders_nor_their_render_config_are_refused_before_anything_is_written(
    tmp_path: Path,
) -> None:
    from airsim.infra.errors import InputError
    from airsim.taxinet import TrueStateController
    from reachability import sample_state_policy
    from safety.mitigation import evaluate_pipeline

    sample_state_policy(TrueStateController(), "KMWH", ["morning-clear"], grid=(3, 2, 3)).save(
        tmp_path / "samples"
    )
    with pytest.raises(InputError, match=r"must keep their renders or the config that renders them"):
        evaluate_pipeline("NO-CTRL", "NO-FD", "NO-TUBE", tmp_path, tmp_path / "out")
    assert not (tmp_path / "out").exists()  # refused before anything is written
