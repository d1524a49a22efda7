"""The `workbench` command as a user runs it: real subprocesses, exit codes and one-line errors."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2

from tests.cli_run import cli_here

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
