"""The output rule through the `workbench` command: a writer never replaces what it was not asked to, in one line.

Run in this process (``tests.cli_run``): no 4 s start-up a case.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from tests.tools.test_cli_mistakes import RENDER, ROOT, _controller, snapshot


# --- the output rule for every writer (in this process: no 4 s start-up a case) --------------------
def workbench_here(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, *args: str, cwd: Path = ROOT
) -> tuple[int, str, str]:
    """`workbench ARGS` run by its own ``main`` in this process: (exit code, stdout, stderr)."""
    import signal

    from tools.cli import main

    monkeypatch.chdir(cwd)
    monkeypatch.setattr(sys, "argv", ["workbench", *args])
    sigterm = signal.getsignal(signal.SIGTERM)
    capsys.readouterr()
    try:
        main()
        code = 0
    except SystemExit as done:
        code = done.code if isinstance(done.code, int) else 1
    finally:
        signal.signal(signal.SIGTERM, sigterm)
    res = capsys.readouterr()
    return code, res.out, res.err


def one_line_here(code: int, err: str, *needles: str) -> str:
    assert code == 2 and "Traceback" not in err, (code, err[-2000:])
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def _users_file(name: str) -> Callable[[Path], Path]:
    def make(tmp: Path) -> Path:
        (tmp / name).write_bytes(b"the user's own " + name.encode())
        return tmp / name

    return make


def _users_sheet(tmp: Path) -> Path:
    (tmp / "sheets").mkdir()
    (tmp / "sheets" / "KMWH.png").write_bytes(b"the user's own sheet")
    return tmp / "sheets"


def _trajectories(tmp: Path) -> Path:
    from airsim.loop import rollout

    traj = rollout.run(rollout_policy(), "KMWH", "morning-clear", np.array([[1.0, 120.0, 0.0]]), horizon=0.2)
    (tmp / "mine.rrd").write_bytes(b"the user's own recording")
    return traj.save(tmp / "traj")


def rollout_policy() -> Callable[[np.ndarray, object], np.ndarray]:
    """The true-state controller, without images: a rollout that renders nothing."""

    def true_state(states: np.ndarray, images: object) -> np.ndarray:
        return np.tan(np.deg2rad(-0.74 * states[:, 0] - 0.44 * states[:, 2]))

    true_state.needs_images = False  # type: ignore[attr-defined]
    return true_state


TRAIN = ["controller", "train", "--data", "x", "--arch", "tiny"]
WRITERS: list[tuple[str, Callable[[Path], Path] | None, list[str], list[str]]] = [
    # (id, makes what is there before (as {f}), the arguments, fragments of the one line)
    ("train over a model", _controller, [*TRAIN, "--out", "{f}"], ["ctrl.pt exists", "--overwrite"]),
    ("train out is the working directory", None, [*TRAIN, "--out", "."], ["'.'", "is a folder"]),
    (
        "train --overwrite over a user's file",
        _users_file("notes.json"),
        [*TRAIN, "--out", "{tmp}/notes", "--overwrite"],
        ["notes.json", "no saved model"],
    ),
    (
        "preview over a user's sheet",
        _users_sheet,
        ["render", "--preview", "KMWH", "--out", "{f}"],
        ["KMWH.png exists"],
    ),
    (
        "view --out over a user's recording",
        _trajectories,
        ["view", "{f}", "--out", "{tmp}/mine.rrd"],
        ["mine.rrd exists", "--overwrite"],
    ),
    (
        "eval --png over a user's figure",
        _users_file("fig.png"),
        ["controller", "eval", "{tmp}/ctrl", "--data", "x", "--png", "{f}"],
        ["fig.png exists", "--overwrite"],
    ),
    (
        "eval --png of no image format",
        None,
        ["controller", "eval", "{tmp}/ctrl", "--data", "x", "--png", "{tmp}/fig.bogus"],
        ["fig.bogus", "must end in .png"],
    ),
    (
        "eval --png a folder",
        None,
        ["controller", "eval", "{tmp}/ctrl", "--data", "x", "--png", "{tmp}"],
        ["is a folder"],
    ),
    (
        "rollout over trajectories",
        _trajectories,
        ["rollout", "--controller", "true", "--n", "1", "--out", "{f}"],
        ["already holds trajectories", "--overwrite"],
    ),
]


@pytest.mark.parametrize(("make", "args", "needles"), [w[1:] for w in WRITERS], ids=[w[0] for w in WRITERS])
def test_a_writer_refuses_to_replace_what_it_was_not_asked_to_in_one_line(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    make: Callable[[Path], Path] | None,
    args: list[str],
    needles: list[str],
) -> None:
    f = make(tmp_path) if make else tmp_path
    before = snapshot(tmp_path)
    code, _, err = workbench_here(
        capsys, monkeypatch, *(a.format(tmp=tmp_path, f=f) for a in args), cwd=tmp_path
    )
    one_line_here(code, err, *needles)
    assert snapshot(tmp_path) == before  # nothing written, nothing replaced


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from airsim.datasets import DatasetConfig, StatesSpec, render_dataset

    cfg = DatasetConfig(
        runways=("KMWH",),
        conditions=("morning-clear",),
        states=StatesSpec(n=4),
        resolution=(48, 27),
        unit_size=2,
    )
    out = tmp_path_factory.mktemp("mistakes") / "ds"
    render_dataset(cfg, out, workers=0, progress=False)
    return out


def test_render_overwrite_keeps_a_users_file_inside_images_and_deletes_nothing(
    tiny_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(tiny_dataset, ds)
    (ds / "images" / "mine.png").write_bytes(b"the user's own picture")
    before = snapshot(tmp_path)
    code, _, err = workbench_here(
        capsys,
        monkeypatch,
        *RENDER,
        "--n",
        "4",
        "--seed",
        "9",
        "--workers",
        "0",
        "--out",
        str(ds),
        "--overwrite",
    )
    one_line_here(code, err, "images/mine.png", "did not write", "nothing was removed")
    assert snapshot(tmp_path) == before


def test_controller_train_replaces_a_model_only_with_overwrite_and_says_it_cannot_resume(
    tiny_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    ctrl = _controller(tmp_path)
    args = ["controller", "train", "--data", str(tiny_dataset), "--out", str(ctrl), "--arch", "tiny"]
    code, _, err = workbench_here(capsys, monkeypatch, *args, "--epochs", "1", "--overwrite")
    assert code == 0, err
    card = json.loads(ctrl.with_suffix(".json").read_text())
    assert card["recipe"]["train"]["epochs"] == 1  # the trained one replaced the saved one

    import airsim.taxinet.recipe as recipe

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(recipe, "train_from_dataset", interrupted)
    before = snapshot(tmp_path)
    code, _, err = workbench_here(capsys, monkeypatch, *args, "--overwrite")
    assert code == 130
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines == [
        f"interrupted; nothing was saved to {ctrl}: training cannot resume, so the same command starts it over."
    ]
    assert snapshot(tmp_path) == before
