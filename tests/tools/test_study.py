"""Studies: stages run in order, are skipped when unchanged, resume after a kill, rerun on change."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.cli_run import run_here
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


# --- what a skip verifies, and study-file mistakes ----------------------------------------------
WITH_CONTROLLER = (
    TWO_STAGES + '\n[controller]\narch = "tiny"\nepochs = 1\ntrain_conditions = ["morning-clear"]\n'
)


def _snapshot(folder: Path, skip: tuple[str, ...] = ()) -> dict[str, bytes]:
    """Every file below ``folder`` (but ``skip``) -> its bytes."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not any(str(p.relative_to(folder)).startswith(s) for s in skip)
    }


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run of preview, render and controller (copied by each test that damages it)."""
    base = tmp_path_factory.mktemp("finished")
    run_study(_write(base, WITH_CONTROLLER), runs=base / "runs")
    return base


def _copy(finished: Path, tmp_path: Path) -> tuple[Path, Path]:
    import shutil

    shutil.copytree(finished / "runs", tmp_path / "runs")
    return _write(tmp_path, WITH_CONTROLLER), tmp_path / "runs" / "tiny"


def _rerun(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[list[str], list[str], str]:
    capsys.readouterr()
    res = run_study(path, runs=path.parent / "runs")
    return res.ran, res.skipped, capsys.readouterr().out


@pytest.mark.parametrize("old_record", [False, True], ids=["hashes recorded", "recorded before hashes"])
def test_a_stage_whose_model_is_missing_runs_again_saying_why(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], old_record: bool
) -> None:
    path, run = _copy(finished, tmp_path)
    if old_record:  # a stage.json written before artifacts were hashed: the files must still be there
        for rec in run.glob("*/stage.json"):
            body = json.loads(rec.read_text())
            body.pop("artifact_hashes")
            body.pop("inputs")
            rec.write_text(json.dumps(body))
    render_before = _snapshot(run / "render", skip=("stage.json", "dataset/run.json"))
    (run / "controller" / "model.pt").unlink()
    ran, skipped, out = _rerun(path, capsys)
    assert ran == ["controller"] and skipped == ["preview", "render"], out
    assert "controller: model.pt is missing; running it again" in " ".join(out.split())
    assert (run / "controller" / "model.pt").is_file()
    assert _snapshot(run / "render", skip=("stage.json", "dataset/run.json")) == render_before
    assert _rerun(path, capsys)[0] == []  # whole again: and now every record holds the hashes
    assert all("artifact_hashes" in json.loads(r.read_text()) for r in run.glob("*/stage.json"))


def test_a_changed_model_runs_its_stage_again(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, run = _copy(finished, tmp_path)
    pt = run / "controller" / "model.pt"
    data = bytearray(pt.read_bytes())
    data[-40] ^= 0xFF
    pt.write_bytes(bytes(data))
    ran, _, out = _rerun(path, capsys)
    assert ran == ["controller"] and "model.pt changed after the stage wrote it" in out


def test_a_deleted_chunk_of_a_stage_dataset_runs_the_stage_again_and_restores_it(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, run = _copy(finished, tmp_path)
    chunk = run / "render" / "dataset" / "images" / "c" / "1" / "0" / "0" / "0"
    before = chunk.read_bytes()
    controller_before = _snapshot(run / "controller")
    chunk.unlink()
    ran, skipped, out = _rerun(path, capsys)
    assert "render: dataset/images/c/1/0/0/0 is missing or cut short; running it again" in " ".join(
        out.split()
    )
    assert ran == ["render"] and skipped == [
        "preview",
        "controller",
    ]  # the same rows again: its input is unchanged
    assert chunk.read_bytes() == before and _snapshot(run / "controller") == controller_before


@pytest.mark.parametrize("damage", ["{ not json", "[]", "\x00\xff", '{"key": 3}'])
def test_a_corrupt_stage_record_runs_that_stage_again(
    finished: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], damage: str
) -> None:
    path, run = _copy(finished, tmp_path)
    (run / "render" / "stage.json").write_text(damage)
    ran, skipped, out = _rerun(path, capsys)
    assert ran == ["render"] and skipped == ["preview", "controller"]  # it resumes: nothing to render
    assert "render: stage.json" in out and "running it again" in out and "Traceback" not in out


def _cli(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    """The `workbench` CLI in this process: (exit code, stderr)."""
    rc, _, err = run_here(monkeypatch, capsys, *args)
    return rc, err


def _png(tmp: Path) -> list[str]:
    import cv2
    import numpy as np

    cv2.imwrite(str(tmp / "KMWH.png"), np.zeros((4, 4, 3), np.uint8))
    return [str(tmp / "KMWH.png"), "--runs", str(tmp / "runs")]


def _table_of_wrong_shape(tmp: Path) -> list[str]:
    return [str(_write(tmp, 'name = "tiny"\nrender = 3\n')), "--runs", str(tmp / "runs")]


def _runs_is_a_file(tmp: Path) -> list[str]:
    (tmp / "runs.txt").write_text("mine")
    return [str(_write(tmp)), "--runs", str(tmp / "runs.txt")]


def _a_file_where_a_stage_folder_goes(tmp: Path) -> list[str]:
    (tmp / "runs" / "tiny").mkdir(parents=True)
    (tmp / "runs" / "tiny" / "render").write_text("my notes")
    return [str(_write(tmp)), "--runs", str(tmp / "runs")]


def _a_folder_as_the_study_file(tmp: Path) -> list[str]:
    (tmp / "study").mkdir()
    return [str(tmp / "study"), "--runs", str(tmp / "runs")]


@pytest.mark.parametrize(
    ("make", "needles"),
    [
        (_table_of_wrong_shape, ["`render` must be a table", "got 3"]),
        (_png, ["KMWH.png is not text"]),
        (_runs_is_a_file, ["`--runs` must be a folder", "runs.txt is a file"]),
        (_a_file_where_a_stage_folder_goes, ["render must be the `render` stage's folder; it is a file"]),
        (_a_folder_as_the_study_file, ["must be a TOML file; got the folder"]),
    ],
    ids=[
        "table of wrong shape",
        "png as study file",
        "runs is a file",
        "file as stage folder",
        "folder as file",
    ],
)
def test_a_study_mistake_is_one_line_exit_2_and_touches_nothing(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    make: Callable[[Path], list[str]],
    needles: list[str],
) -> None:
    args = make(tmp_path)
    before = _snapshot(tmp_path)
    code, err = _cli(monkeypatch, capsys, "study", *args)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert _snapshot(tmp_path) == before and not (tmp_path / "runs" / "tiny" / "preview").exists()


def test_only_refuses_to_build_on_a_stage_that_is_no_longer_whole(finished: Path, tmp_path: Path) -> None:
    path, run = _copy(finished, tmp_path)
    (run / "render" / "dataset" / "images" / "c" / "0" / "0" / "0" / "0").unlink()
    before = _snapshot(run)
    with pytest.raises(
        StudyError, match=r"needs stage `render` done and whole \(dataset/images/c/0/0/0/0 is"
    ):
        run_study(path, runs=tmp_path / "runs", only=["controller"])
    assert _snapshot(run) == before


def test_only_refuses_before_any_work_when_a_later_stage_is_not_done(finished: Path, tmp_path: Path) -> None:
    path, run = _copy(finished, tmp_path)
    (
        run / "controller" / "stage.json"
    ).unlink()  # the last stage: --only render would run render, then refuse
    before = _snapshot(run)
    with pytest.raises(StudyError, match=r"needs stage `controller` done and whole \(it is not done\)"):
        run_study(path, runs=tmp_path / "runs", only=["render"], force=["render"])
    assert _snapshot(run) == before  # render was not run again


def test_each_stage_prints_its_place_its_expected_time_and_its_elapsed_time(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(tmp_path, TWO_STAGES.replace('runways = ["KSFO"]', 'runways = ["KSFO"]\nexpected_s = 5'))
    run_study(path, runs=tmp_path / "runs")
    first = " ".join(capsys.readouterr().out.split())  # rich wraps long lines
    assert "[1/2] preview: Preview sheets" in first and "[2/2] render: Render the image dataset" in first
    assert "(expected ~5 s, the study file's estimate)" in first  # no earlier run: the stated estimate
    # render's file states no estimate: the stage's own
    assert "(~12 s at the quickstart's size on 2 cores)" in first
    assert "[1/2] preview done in " in first and "[2/2] render done in " in first
    assert "(the study so far: " in first
    run_study(path, runs=tmp_path / "runs", force=["render"])
    again = " ".join(capsys.readouterr().out.split())
    assert "[1/2] preview: unchanged, skipped" in again
    assert "[2/2] render: Render the image dataset (resumes a partial one). (expected ~" in again
    assert "the last run's)" in again and "[2/2] render done in " in again


def test_a_stated_expected_time_must_be_seconds(tmp_path: Path) -> None:
    path = _write(
        tmp_path, TWO_STAGES.replace('runways = ["KSFO"]', 'runways = ["KSFO"]\nexpected_s = "soon"')
    )
    with pytest.raises(StudyError, match=r"\[preview\] `expected_s` must be seconds > 0; got 'soon'"):
        load_study(path)
