"""The `workbench` command as a user runs it: real subprocesses (the entry point), then its logic in this process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from tests.cli_run import cli_here
from tests.tools.test_cli_writers import one_line_here, workbench_here

WORKBENCH = [sys.executable, "-m", "tools.cli"]
ROOT = Path(__file__).resolve().parents[2]


def run(
    *args: str, env: dict[str, str] | None = None, process: bool = False
) -> subprocess.CompletedProcess[str]:
    """`workbench ARGS` in this process; a real ``python -m tools.cli`` with ``process`` or an ``env`` (read at import)."""
    if not process and env is None:
        return cli_here(*args)
    return subprocess.run(
        [*WORKBENCH, *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, **(env or {})},
        timeout=300,
    )


def test_scenes_lists_runways_and_conditions() -> None:
    res = run("scenes", process=True)  # the entry point itself
    assert res.returncode == 0, res.stderr
    for name in ("KMWH", "KATL", "PAEI", "KEWR", "KSFO", "morning-clear", "night-overcast"):
        assert name in res.stdout


def test_render_preview_writes_a_labelled_sheet_of_six_conditions(tmp_path: Path) -> None:
    res = run("render", "--preview", "KSFO", "--out", str(tmp_path), "--resolution", "120x64")
    assert res.returncode == 0, res.stderr
    sheet = cv2.imread(str(tmp_path / "KSFO.png"))
    assert sheet is not None
    assert sheet.shape[0] == 6 * (64 + 18 + 2)  # six condition rows, each with a label bar
    assert sheet.shape[1] == 4 * (120 + 2)  # four states


def _one_line_error(res: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    for n in needles:
        assert n in lines[0]


def test_unknown_runway_is_one_line_listing_the_valid_ones(tmp_path: Path) -> None:
    _one_line_error(run("render", "--preview", "KXYZ", "--out", str(tmp_path)), "KXYZ", "KMWH", "KSFO")


def test_bad_resolution_is_one_line(tmp_path: Path) -> None:
    _one_line_error(
        run("render", "--preview", "KMWH", "--resolution", "9000x200", "--out", str(tmp_path)), "9000x200"
    )
    _one_line_error(
        run("render", "--preview", "KMWH", "--resolution", "wide", "--out", str(tmp_path)), "'wide'"
    )


def test_malformed_runway_file_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "BAD.toml"
    bad.write_text(
        'name = "BAD"\nhalf_width_m = 10\ndomain_half_width_m = 15\n[markings]\nthreshold_bars = 99\n'
    )
    _one_line_error(
        run("render", "--preview", str(bad), "--out", str(tmp_path)), "markings.threshold_bars", "99"
    )


def test_unusable_gl_backend_is_one_line_naming_the_choices() -> None:
    _one_line_error(run("scenes", env={"MUJOCO_GL": "vulkan"}), "MUJOCO_GL", "egl, osmesa", "'vulkan'")


# --- in this process: no 4 s start-up a case --------------------------------------------------------
def test_version_prints_the_installed_version_and_exits_0(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from importlib.metadata import version

    code, out, _ = workbench_here(capsys, monkeypatch, "--version")
    assert code == 0 and out.strip() == f"runway-workbench {version('runway-workbench')}"


def test_a_shipped_study_is_found_by_name_and_a_dry_run_lists_its_stages(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    code, out, err = workbench_here(capsys, monkeypatch, "study", "quickstart", "--dry-run", cwd=tmp_path)
    assert code == 0, err
    assert "studies/quickstart.toml" in out and " 1. preview:" in out and "retrain:" in out
    assert not any(tmp_path.iterdir())  # a dry run writes nothing
    by_path = workbench_here(capsys, monkeypatch, "study", "studies/quickstart.toml", "--dry-run")
    assert by_path[0] == 0 and by_path[1].splitlines()[1:] == out.splitlines()[1:]  # the path still works


def test_an_unknown_study_name_lists_the_shipped_ones(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    code, _, err = workbench_here(capsys, monkeypatch, "study", "quikstart")
    one_line_here(code, err, "'quikstart'", "quickstart", "paper-cpu")


@pytest.mark.parametrize(
    ("args", "named"),
    [
        # each is refused before any file is read: the paths need not exist
        (("mitigation", "eval", "--verify-n", "0"), "`--verify-n` must be >= 1; got 0"),
        (("mitigation", "eval", "--decel", "-1"), "`--decel` must be > 0"),
        (("tube", "verify", "NO-TUBE", "--controller", "true", "--sampling", "everywhere"), "`--sampling`"),
        (("tube", "verify", "NO-TUBE", "--controller", "true", "--n", "0"), "`--n` must be >= 1"),
        (
            ("controller", "retrain", "--controller", "NO-CTRL", "--tube", "NO-TUBE", "--share", "1.5"),
            "`--share` must be in (0, 1); got 1.5",
        ),
    ],
)
def test_an_option_out_of_range_is_refused_before_any_work(
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    args: tuple[str, ...],
    named: str,
) -> None:
    required = {
        "mitigation": ["--fd", "F", "--controller", "C", "--tube", "T", "--samples", "S", "--out", "out"],
        "controller": ["--out", "out"],
    }.get(args[0], [])
    code, _, err = workbench_here(capsys, monkeypatch, *args, *required, cwd=tmp_path)
    one_line_here(code, err, named)
    assert not any(tmp_path.iterdir())  # nothing written


def test_a_save_folder_that_is_a_file_is_refused_before_any_rollout(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    (tmp_path / "kept").write_text("the user's own file")
    code, _, err = workbench_here(
        capsys,
        monkeypatch,
        "tube",
        "verify",
        "NO-TUBE",
        "--controller",
        "true",
        "--save",
        "kept",
        cwd=tmp_path,
    )
    one_line_here(code, err, "`--save`", "is a file")
    assert (tmp_path / "kept").read_text() == "the user's own file"
