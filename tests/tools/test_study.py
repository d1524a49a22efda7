"""Studies: stages run in order, are skipped when unchanged, resume after a kill, rerun on change."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tools.costs import disk_bytes
from tools.study import StudyError, load_study, run_study

ROOT = Path(__file__).resolve().parents[2]

TWO_STAGES = """
name = "tiny"
description = "two stages at tiny size"

[preview]
runways = ["KSFO"]
resolution = [96, 54]

[render]
runways = ["KMWH"]
conditions = ["morning-clear", "night-clear"]
states = { mode = "uniform", n = 24 }
resolution = [64, 36]
unit_size = 8
workers = 0
"""


def _write(tmp_path: Path, text: str = TWO_STAGES) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(text)
    return p


def test_a_two_stage_study_runs_and_reports_every_number(tmp_path: Path) -> None:
    res = run_study(_write(tmp_path), runs=tmp_path / "runs")
    assert res.ran == ["preview", "render"] and res.skipped == []
    report = res.report.read_text()
    assert "## preview" in report and "## render" in report and "![sample images" in report
    # top-down: the summary (with a link to each stage's first figure) before any stage
    assert report.index("## Summary") < report.index("## preview")
    assert "- render: [sample images per runway and condition](render/samples.png)" in report
    metrics = json.loads(res.metrics.read_text())
    assert metrics["render"]["metrics"]["images"] == 48
    # every stage's cost: wall time, peak memory with its workers, and the disk its folder holds
    assert "## Cost of each stage" in report and report.index("## Cost of each stage") < report.index(
        "## preview"
    )
    cost = metrics["render"]["metrics"]
    assert cost["seconds"] > 0 and cost["peak_rss_mb"] > 50
    assert cost["disk_mb"] == round(disk_bytes(res.run_dir / "render") / 1e6, 1) > 0
    for line in report.splitlines():  # every figure the report shows exists
        if line.startswith("!["):
            assert (res.run_dir / line.split("](")[1].rstrip(")")).exists()


def test_rerunning_an_unchanged_study_skips_every_stage(tmp_path: Path) -> None:
    path = _write(tmp_path)
    run_study(path, runs=tmp_path / "runs")
    again = run_study(path, runs=tmp_path / "runs")
    assert again.ran == [] and again.skipped == ["preview", "render"]


def test_a_changed_stage_config_reruns_that_stage_only(tmp_path: Path) -> None:
    path = _write(tmp_path)
    run_study(path, runs=tmp_path / "runs")
    path.write_text(TWO_STAGES.replace("n = 24", "n = 16"))
    res = run_study(path, runs=tmp_path / "runs", force=None)
    assert res.ran == ["render"] and res.skipped == ["preview"]
    assert json.loads(res.metrics.read_text())["render"]["metrics"]["images"] == 32


def test_force_reruns_a_stage(tmp_path: Path) -> None:
    path = _write(tmp_path)
    run_study(path, runs=tmp_path / "runs")
    assert run_study(path, runs=tmp_path / "runs", force=["preview"]).ran == ["preview"]


def test_a_study_killed_between_stages_resumes_with_the_next_stage(tmp_path: Path) -> None:
    path = _write(tmp_path, TWO_STAGES.replace("n = 24", "n = 400"))
    runs = tmp_path / "runs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "study", str(path), "--runs", str(runs)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    record = runs / "tiny" / "preview" / "stage.json"
    deadline = time.time() + 120
    while not record.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert record.exists() and not (runs / "tiny" / "render" / "stage.json").exists()
    res = subprocess.run(
        [sys.executable, "-m", "tools.cli", "study", str(path), "--runs", str(runs)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert "preview: unchanged, skipped" in res.stdout and "ran: render" in res.stdout


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('name = "x"\n[rendr]\nrunways = ["KMWH"]\n', "unknown stage 'rendr'"),
        ('name = "x"\n[render]\nrunways = ["KMWH"]\nresolution = [0, 10]\n', r"\[render\] `resolution`"),
        ('name = "x"\n[render\n', "tiny.toml"),
        ('name = "x"\n', "names no stage"),
        ('name = "x y"\n[preview]\n', "`name` must be letters"),
    ],
)
def test_a_malformed_study_file_is_one_clear_error(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(StudyError, match=message):
        load_study(_write(tmp_path, text))


def test_cli_reports_a_bad_study_in_one_line(tmp_path: Path) -> None:
    path = _write(tmp_path, 'name = "x"\n[rendr]\n')
    res = subprocess.run(
        [sys.executable, "-m", "tools.cli", "study", str(path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and "rendr" in res.stderr


def test_the_quickstart_and_paper_studies_parse() -> None:
    for name in ("quickstart", "paper", "paper-cpu", "controller"):
        study = load_study(ROOT / "studies" / f"{name}.toml")
        assert "render" in study.configs
    quick, paper, cpu = (
        load_study(ROOT / "studies" / f"{n}.toml") for n in ("quickstart", "paper", "paper-cpu")
    )
    assert set(quick.configs) <= set(paper.configs)  # the paper's scale runs every stage the quickstart does
    assert set(cpu.configs) == set(paper.configs)  # and so does its CPU-sized variant
    for split in ("train", "calib", "test"):  # with the paper's detector data: 240K / 40K / 120K images
        spec = getattr(cpu.configs["detector"], split)
        assert (
            len(spec.runways) * len(spec.conditions) * spec.n
            == {"train": 240_000, "calib": 40_000, "test": 120_000}[split]
        )


def test_a_swept_parameter_runs_once_per_value_with_a_comparison_table(tmp_path: Path) -> None:
    text = TWO_STAGES.replace("workers = 0\n", "workers = 0\nsweep = { seed = [1, 2] }\n")
    res = run_study(_write(tmp_path, text), runs=tmp_path / "runs")
    sdir = res.run_dir / "render"
    assert (sdir / "seed=1" / "dataset" / "manifest.json").exists() and (sdir / "seed=2" / "dataset").exists()
    metrics = json.loads(res.metrics.read_text())["render"]
    table = metrics["tables"]["sweep over seed (later stages use seed=1)"]
    assert [r[0] for r in table["rows"]] == ["seed=1", "seed=2"]
    assert "sweep over seed" in res.report.read_text()


def test_a_malformed_sweep_is_one_clear_error(tmp_path: Path) -> None:
    text = TWO_STAGES.replace("workers = 0\n", "workers = 0\nsweep = { seed = 3 }\n")
    with pytest.raises(StudyError, match=r"\[render.sweep\] must name one parameter with a list"):
        load_study(_write(tmp_path, text))
