"""`workbench detector dataset/train/calibrate/eval` end to end at test size, and their one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from safety.detector import DetectorTrainConfig, FailureDetector
from safety.detector.data import DetectorData
from safety.detector.fit import train_from_data
from tests.cli_run import cli, run_here


def test_detector_commands_build_train_calibrate_and_report(tube_dir: Path, tmp_path: Path) -> None:
    data, det = tmp_path / "data", tmp_path / "det"
    conds = "morning-clear,night-overcast"
    res = cli(
        "detector", "dataset", "--tubes", str(tube_dir), "--out", str(data), "--train", f"KMWH:{conds}:120",
        "--calib", f"KMWH:{conds}:60", "--test", f"KMWH:{conds}:60", "--resolution", "180x100", "--workers", "0",
        "--confirm-band", "0",  # the tube's sluggish controller is not a saved one
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "failure-detector data" in res.stdout
    res = cli("detector", "train", "--data", str(data), "--out", str(det), "--epochs", "2")
    assert res.returncode == 0, res.stderr
    res = cli("detector", "calibrate", str(det), "--data", str(data), "--alpha", "0.001")
    assert res.returncode == 2
    assert res.stderr.startswith("error: alpha = 0.001 needs at least 999 calibration failures; got ")
    assert len(res.stderr.strip().splitlines()) == 1
    card = json.loads(det.with_suffix(".json").read_text())
    assert card["calibration"] is None  # the refused calibration wrote nothing
    res = cli(
        "fd", "calibrate", str(det), "--data", str(data), "--alpha", "0.2"
    )  # the old name, for a release
    assert res.returncode == 0, res.stderr
    assert (
        res.stderr.strip()
        == "warning: `workbench fd` is deprecated; use `workbench detector` (same commands)."
    )
    card = json.loads(det.with_suffix(".json").read_text())
    assert {"n", "k", "qhat", "alpha"} <= set(card["calibration"]) and card["calibration"]["alpha"] == 0.2
    res = cli("detector", "eval", str(det), "--data", str(data), "--out", str(tmp_path / "eval"))
    assert res.returncode == 0, res.stderr
    report = (tmp_path / "eval" / "report.md").read_text()
    assert "Table I" in report and "qhat_alpha.png" in report
    assert (tmp_path / "eval" / "roc.png").stat().st_size > 10_000


def test_detector_split_of_the_wrong_form_is_one_line(tube_dir: Path, tmp_path: Path) -> None:
    res = cli(
        "detector", "dataset", "--tubes", str(tube_dir), "--out", str(tmp_path / "d"), "--train", "KMWH:100"
    )
    assert res.returncode == 2
    assert "a split must be RUNWAYS:CONDITIONS:N" in res.stderr


# --- the output rule for detectors and the baselines' models (issue 31): in-process CLI calls --------
def _snapshot(folder: Path) -> dict[str, str]:
    """Every file below ``folder`` -> its content hash."""
    import hashlib

    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _workbench(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], *args: str
) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``workbench ARGS`` run in this process, as the console script runs it."""
    return run_here(monkeypatch, capsys, *args)


def _one_line(rc: int, err: str, *needles: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, (rc, err)
    for n in needles:
        assert n in lines[0], (n, lines[0])


def _no_training(*args: object, **kwargs: object) -> None:
    raise AssertionError("training started before the output was checked")


def test_detector_train_over_a_detector_refuses_before_training_and_replaces_it_only_with_overwrite(
    fd_data: DetectorData, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    train_from_data(fd_data.path, tmp_path / "det", DetectorTrainConfig(epochs=1))
    before = _snapshot(tmp_path)
    with monkeypatch.context() as m:
        m.setattr("safety.detector.fit.train_detector", _no_training)
        rc, _, err = _workbench(
            m,
            capsys,
            "detector",
            "train",
            "--data",
            str(fd_data.path),
            "--out",
            str(tmp_path / "det"),
            "--epochs",
            "1",
        )
    _one_line(rc, err, "det.pt exists; pass --overwrite")
    assert _snapshot(tmp_path) == before  # the earlier detector, byte for byte
    rc, out, err = _workbench(
        monkeypatch, capsys, "detector", "train", "--data", str(fd_data.path), "--out", str(tmp_path / "det"),
        "--epochs", "1", "--seed", "1", "--overwrite",
    )  # fmt: skip
    assert rc == 0 and "trained on" in out, err
    after = _snapshot(tmp_path)
    assert after.keys() == before.keys() and after["det.pt"] != before["det.pt"]
    assert FailureDetector.load(tmp_path / "det").card["training"]["config"]["seed"] == 1


def test_a_detector_scod_sketch_or_ensemble_saved_over_one_is_refused_and_kept(tmp_path: Path) -> None:
    from airsim.infra.outputs import OutputRefused
    from airsim.taxinet import VisionController, build, tiny_features
    from safety.detector import DetectorNet
    from safety.detector.ensemble import Ensemble
    from safety.detector.scod import SCOD

    torch.manual_seed(0)
    det = FailureDetector(DetectorNet())
    det.save(tmp_path / "det")
    feats = tiny_features(np.random.default_rng(0).integers(0, 256, (8, 200, 360, 3), dtype=np.uint8))
    scod = SCOD(VisionController(build("tiny")), k=2, oversample=2).fit(feats)
    scod.save(tmp_path / "scod")
    ens = Ensemble([build("tiny"), build("tiny")])
    ens.save(tmp_path / "ens")
    before = _snapshot(tmp_path)
    for save, name in ((det.save, "det"), (scod.save, "scod"), (ens.save, "ens")):
        with pytest.raises(OutputRefused, match=r"pass overwrite=True to replace it"):
            save(tmp_path / name)
    assert _snapshot(tmp_path) == before
    (tmp_path / "mine.json").write_text("{}")  # a user's file: kept even with overwrite=True
    with pytest.raises(OutputRefused, match="must be a saved failure-detector/1 to be replaced"):
        det.save(tmp_path / "mine", overwrite=True)
    torch.manual_seed(1)
    other = FailureDetector(DetectorNet())
    other.save(tmp_path / "det", overwrite=True)
    Ensemble([build("tiny"), build("tiny")]).save(tmp_path / "ens", overwrite=True)
    after = _snapshot(tmp_path)
    assert after["det.pt"] != before["det.pt"] and after["ens/member_0.pt"] != before["ens/member_0.pt"]


def test_baselines_fitted_for_other_settings_are_replaced_only_with_overwrite(
    tiny_controller: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from airsim.infra.outputs import OutputRefused
    from safety.detector.baselines import fit_baselines

    out = tmp_path / "baselines"
    fit_baselines(tiny_controller, out, ensemble=False, scod_k=3)
    before = _snapshot(out)
    fit_baselines(tiny_controller, out, ensemble=False, scod_k=3)  # the same settings: loaded, not refitted
    assert _snapshot(out) == before
    with monkeypatch.context() as m:
        m.setattr("safety.detector.scod.SCOD.fit", _no_training)
        with pytest.raises(OutputRefused, match=r"`--out` .*scod.pt exists; pass --overwrite"):
            fit_baselines(tiny_controller, out, ensemble=False, scod_k=4, option="--out")
    assert _snapshot(out) == before
    found = fit_baselines(tiny_controller, out, ensemble=False, scod_k=4, overwrite=True)
    assert found.scod is not None and found.scod.k == 4 and _snapshot(out)["scod.pt"] != before["scod.pt"]


def test_an_ensemble_fitted_in_one_process_is_not_taken_for_one_fitted_on_workers(
    tiny_controller: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from airsim.infra.outputs import OutputRefused
    from safety.detector.baselines import fit_baselines

    out = tmp_path / "baselines"
    fit_baselines(tiny_controller, out, ensemble_epochs=1, scod=False)
    before = _snapshot(out)
    with monkeypatch.context() as m:
        m.setattr("safety.detector.ensemble.train_ensemble", _no_training)
        fit_baselines(tiny_controller, out, ensemble_epochs=1, scod=False)  # the same way: loaded
        with pytest.raises(OutputRefused, match="pass --overwrite"):
            fit_baselines(tiny_controller, out, ensemble_epochs=1, scod=False, workers=2, option="--out")
    assert _snapshot(out) == before


def test_detector_eval_label_map_of_a_runway_the_data_lacks_is_refused_before_the_baselines(
    fd_data: DetectorData,
    tiny_controller: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    det = tmp_path / "det"
    train_from_data(fd_data.path, det, DetectorTrainConfig(epochs=1))
    with monkeypatch.context() as m:
        m.setattr("safety.detector.baselines.fit_baselines", _no_training)
        rc, _, err = _workbench(
            m, capsys, "detector", "eval", str(det), "--data", str(fd_data.path), "--out", str(tmp_path / "eval"),
            "--controller", str(tiny_controller), "--scod", "--label-map", "KATL:evening-clear",
        )  # fmt: skip
    _one_line(rc, err, "--label-map runway must have a tube in the data (KMWH); got 'KATL'")
    assert not (tmp_path / "eval" / "baselines").exists()


def test_detector_history_refuses_a_long_preroll_in_one_line_and_writes_nothing(
    tube_dir: Path, tiny_controller: Path, tmp_path: Path
) -> None:
    out = tmp_path / "hist"
    res = cli(
        "detector", "history", "--tubes", str(tube_dir), "--controller", str(tiny_controller), "--out", str(out),
        "--steps", "25", "--workers", "0",
    )  # fmt: skip
    assert res.returncode == 2
    assert res.stderr.startswith("error: `steps` must be in [1, 20] control periods; got 25.")
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (out / "data").exists()
