"""User mistakes through the `workbench` command: one line naming the value, exit 2, nothing written.

Run by its own ``main`` in this process (``tests.cli_run``); the console script itself starts for the help and one
mistake.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from airsim.taxinet import storage
from airsim.taxinet.networks import build
from tests.cli_run import cli_here

ROOT = Path(__file__).resolve().parents[2]
WORKBENCH = Path(sys.executable).parent / "workbench"  # the console script pip installed


def workbench(*args: str, cwd: Path = ROOT, process: bool = False) -> subprocess.CompletedProcess[str]:
    """`workbench ARGS` in this process, or with ``process=True`` through the console script pip installed."""
    if not process:
        return cli_here(*args, cwd=cwd)
    assert WORKBENCH.exists(), f"the console script {WORKBENCH} is missing: run `make venv`"
    return subprocess.run(
        [str(WORKBENCH), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )


def snapshot(folder: Path) -> dict[str, str]:
    """Every file below ``folder`` -> its content hash."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def one_line(res: subprocess.CompletedProcess[str], *needles: str) -> str:
    assert res.returncode == 2, (res.returncode, res.stdout[-500:], res.stderr[-2000:])
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# --- files the cases read -------------------------------------------------------------------------
def _controller(tmp: Path) -> Path:
    torch.manual_seed(0)
    storage.save(build("tiny"), tmp / "ctrl")
    return tmp / "ctrl"


def _truncated_with_matching_hash(tmp: Path) -> Path:
    ctrl = _controller(tmp)
    pt = ctrl.with_suffix(".pt")
    pt.write_bytes(pt.read_bytes()[:200])
    _set_card(ctrl, weights_sha256=hashlib.sha256(pt.read_bytes()).hexdigest())
    return ctrl


def _set_card(ctrl: Path, **changes: object) -> None:

    card_path = ctrl.with_suffix(".json")
    card = json.loads(card_path.read_text())
    for k, v in changes.items():
        if v is None:
            card.pop(k, None)
        else:
            card[k] = v
    card_path.write_text(json.dumps(card))


def _not_a_state_dict(tmp: Path) -> Path:
    ctrl = _controller(tmp)
    pt = ctrl.with_suffix(".pt")
    torch.save([torch.zeros(3)], pt)
    _set_card(ctrl, weights_sha256=hashlib.sha256(pt.read_bytes()).hexdigest())
    return ctrl


def _other_architecture(tmp: Path) -> Path:
    ctrl = _controller(tmp)
    pt = ctrl.with_suffix(".pt")
    torch.save(build("cnn").state_dict(), pt)  # another architecture's weights
    _set_card(ctrl, weights_sha256=hashlib.sha256(pt.read_bytes()).hexdigest())
    return ctrl


def _unknown_arch_kwargs(tmp: Path) -> Path:
    ctrl = _controller(tmp)
    _set_card(ctrl, arch_kwargs={"wings": 3})
    return ctrl


def _no_weights_hash(tmp: Path) -> Path:
    ctrl = _controller(tmp)
    _set_card(ctrl, weights_sha256=None)
    return ctrl


def _corrupt_card(tmp: Path) -> Path:
    ctrl = _controller(tmp)
    ctrl.with_suffix(".json").write_text('{"schema": "taxinet-controller/1", ')
    return ctrl


def _npy_of_objects(tmp: Path) -> Path:
    np.save(tmp / "objects.npy", np.array([{"px": 1}, None], dtype=object), allow_pickle=True)
    return tmp / "objects.npy"


def _npy_of_bytes(tmp: Path) -> Path:
    (tmp / "bytes.npy").write_bytes(b"\x00\x01 not numpy at all" * 10)
    return tmp / "bytes.npy"


def _csv(text: str) -> Callable[[Path], Path]:
    def make(tmp: Path) -> Path:
        (tmp / "states.csv").write_text(text)
        return tmp / "states.csv"

    return make


def _a_file(tmp: Path) -> Path:
    (tmp / "a_file").write_text("mine")
    return tmp / "a_file"


def _corrupt_manifest(tmp: Path) -> Path:
    (tmp / "ds").mkdir()
    (tmp / "ds" / "manifest.json").write_text("{ not json")
    return tmp / "ds"


RENDER = ["render", "--runway", "KMWH", "--conditions", "morning-clear", "--resolution", "48x27"]
MISTAKES: list[tuple[str, Callable[[Path], Path] | None, list[str], list[str]]] = [
    # (id, makes the file the command reads (as {f}), the arguments, fragments of the one line)
    ("unknown option", None, ["render", "--runwy", "KMWH"], ["--runwy", "--runway"]),
    ("bad option type", None, [*RENDER, "--n", "ten", "--out", "{tmp}/o"], ["--n", "'ten'"]),
    ("unknown command", None, ["rendr"], ["rendr", "render"]),
    ("unknown runway", None, ["render", "--runway", "KXYZ", "--out", "{tmp}/o"], ["KXYZ", "KMWH"]),
    ("unknown condition", None, [*RENDER[:3], "--conditions", "dusk", "--out", "{tmp}/o"], ["'dusk'"]),
    ("out is a file", _a_file, [*RENDER, "--n", "2", "--out", "{f}"], ["is a file"]),
    ("preview out is a file", _a_file, ["render", "--preview", "KMWH", "--out", "{f}"], ["is a file"]),
    ("out is the working directory", None, [*RENDER, "--n", "2", "--out", ".", "--overwrite"], ["'.'"]),
    (
        "grid too large",
        None,
        [*RENDER, "--states", "grid", "--grid", "2000,2000,2000", "--out", "{tmp}/o"],
        ["2000,2000,2000", "at most"],
    ),
    ("grid malformed", None, [*RENDER, "--states", "grid", "--grid", "3,3", "--out", "{tmp}/o"], ["'3,3'"]),
    ("npy of objects", _npy_of_objects, [*RENDER, "--states", "{f}", "--out", "{tmp}/o"], ["objects.npy"]),
    ("npy of bytes", _npy_of_bytes, [*RENDER, "--states", "{f}", "--out", "{tmp}/o"], ["bytes.npy"]),
    ("empty csv", _csv(""), [*RENDER, "--states", "{f}", "--out", "{tmp}/o"], ["states.csv", "no states"]),
    (
        "header-only csv",
        _csv("px,py,theta\n"),
        [*RENDER, "--states", "{f}", "--out", "{tmp}/o"],
        ["states.csv", "no states"],
    ),
    (
        "csv of words",
        _csv("a,b,c\nx,y,z\n"),
        [*RENDER, "--states", "{f}", "--out", "{tmp}/o"],
        ["states.csv"],
    ),
    ("bad executor", None, [*RENDER, "--n", "2", "--out", "{tmp}/o", "--executor", "bogus"], ["'bogus'"]),
    ("corrupt manifest", _corrupt_manifest, ["dataset", "info", "{f}"], ["manifest.json", "not valid JSON"]),
    (
        "truncated weights",
        _truncated_with_matching_hash,
        ["controller", "eval", "{f}", "--data", "x"],
        ["ctrl.pt"],
    ),
    ("not a state_dict", _not_a_state_dict, ["controller", "eval", "{f}", "--data", "x"], ["state_dict"]),
    (
        "other architecture",
        _other_architecture,
        ["controller", "eval", "{f}", "--data", "x"],
        ["architecture"],
    ),
    ("unknown arch_kwargs", _unknown_arch_kwargs, ["controller", "eval", "{f}", "--data", "x"], ["wings"]),
    ("card without hash", _no_weights_hash, ["controller", "eval", "{f}", "--data", "x"], ["weights_sha256"]),
    ("corrupt card", _corrupt_card, ["controller", "eval", "{f}", "--data", "x"], ["ctrl.json", "JSON"]),
]


@pytest.mark.parametrize(("make", "args", "needles"), [m[1:] for m in MISTAKES], ids=[m[0] for m in MISTAKES])
def test_a_user_mistake_is_one_line_and_exit_2(
    tmp_path: Path, make: Callable[[Path], Path] | None, args: list[str], needles: list[str]
) -> None:
    f = make(tmp_path) if make else tmp_path
    before = snapshot(tmp_path)
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    (cwd / "keep.txt").write_text("mine")
    process = args == MISTAKES[0][2]  # one mistake through the console script: its own process says it too
    res = workbench(
        *(a.format(tmp=tmp_path, f=f) for a in args), cwd=cwd if "." in args else ROOT, process=process
    )
    one_line(res, *needles)
    after = snapshot(tmp_path)
    assert after == {**before, "cwd/keep.txt": after["cwd/keep.txt"]}  # nothing written or lost
    assert not (tmp_path / "o").exists()


def test_workbench_alone_prints_its_help_without_a_traceback() -> None:
    res = workbench(process=True)  # the entry point itself
    assert res.returncode == 0 and "Traceback" not in res.stderr + res.stdout
    assert "render" in res.stdout and "study" in res.stdout


def test_a_custom_condition_with_cloud_is_accepted_in_a_list(tmp_path: Path) -> None:
    res = workbench(
        "render", "--runway", "KMWH", "--conditions", "morning-clear,hour=17.2,cloud=0.4",
        "--n", "2", "--resolution", "48x27", "--workers", "0", "--out", str(tmp_path / "ds"),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    from airsim.datasets import Dataset

    assert Dataset(tmp_path / "ds").conditions == ["morning-clear", "hour=17.2,cloud=0.4"]


def test_an_unwritable_output_folder_is_refused_before_anything_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # as root (CI) every folder is writable, so the refusal is exercised through os.access
    from airsim.infra.errors import InputError
    from airsim.infra.outputs import claim_output

    (tmp_path / "ro").mkdir()
    monkeypatch.setattr(os, "access", lambda path, mode: Path(path) != tmp_path / "ro")
    with pytest.raises(InputError, match="not writable"):
        claim_output(tmp_path / "ro", "image-dataset")
    with pytest.raises(InputError, match="cannot be created"):
        claim_output(tmp_path / "ro" / "new", "image-dataset")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders; covered through os.access")
def test_a_read_only_output_folder_is_one_line(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    one_line(workbench(*RENDER, "--n", "2", "--out", str(ro / "ds")), "writable")


def test_doubtful_input_warns_in_one_line_and_the_run_goes_on(tmp_path: Path) -> None:
    far = tmp_path / "far.csv"
    far.write_text("px,py,theta\n1e6,120,0\n0,120,0\n")
    res = workbench(
        "render", "--runway", "KMWH", "--runway", "KMWH", "--conditions", "morning-clear", "--states", str(far),
        "--resolution", "48x27", "--workers", "0", "--out", str(tmp_path / "ds"),
    )  # fmt: skip
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    assert "--runway KMWH is given twice" in res.stderr
    assert "1 of 2 states lie far outside KMWH's domain" in res.stderr


def test_calibration_warns_of_scores_that_are_no_probabilities(caplog: pytest.LogCaptureFixture) -> None:
    import logging

    from safety.detector.conformal import calibrate

    with caplog.at_level(logging.WARNING, logger="safety.detector.conformal"):
        calibrate(np.linspace(0.2, 0.9, 40).reshape(4, 10), 0.1)
        calibrate(np.linspace(-3.0, 4.0, 40), 0.1)
        calibrate(np.linspace(-3.0, 4.0, 40), 0.1, probabilities=False)  # a baseline's raw score: no warning
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 2
    assert "shape (4, 10)" in messages[0] and "outside [0, 1]" in messages[1]


def test_a_study_value_of_the_wrong_type_warns_that_it_is_converted(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    import logging

    from tools.study import load_study

    f = tmp_path / "s.toml"
    f.write_text('name = "s"\n[render]\nruns = 1\n'.replace("runs = 1", 'seed = "3"'))
    with caplog.at_level(logging.WARNING, logger="tools.study"):
        study = load_study(f)
    assert study.configs["render"].seed == 3  # type: ignore[attr-defined]
    assert any("`seed` = '3' is of the wrong type" in r.getMessage() for r in caplog.records)


def test_a_bug_keeps_its_traceback_while_a_user_mistake_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    """Only the project's own error types are user mistakes: a plain ValueError (a bug) is not swallowed."""
    import typer

    from airsim.infra.errors import InputError
    from tools.cli import app as cli_app

    def raise_bug() -> None:
        raise ValueError("a numpy-style failure deep inside")

    def raise_mistake() -> None:
        raise InputError("`--thing` must be positive; got -1.")

    test_app = typer.Typer()
    test_app.command("bug")(raise_bug)
    test_app.command("mistake")(raise_mistake)
    monkeypatch.setattr(cli_app, "app", test_app)
    monkeypatch.setattr(sys, "argv", ["workbench", "bug"])
    with pytest.raises(ValueError, match="numpy-style"):
        cli_app.main()
    monkeypatch.setattr(sys, "argv", ["workbench", "mistake"])
    with pytest.raises(SystemExit) as exit_info:
        cli_app.main()
    assert exit_info.value.code == 2
