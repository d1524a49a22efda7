"""The benchmarks' inputs: the GPU one steps aside without a device, the detector one resumes its steps and folders."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def test_the_gpu_bench_steps_aside_in_one_line_without_a_cuda_device(
    capsys: pytest.CaptureFixture[str],
) -> None:
    import torch

    from tools.bench import gpu

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present: the benchmark would run")
    assert gpu.run(quick=True) == {}
    out = capsys.readouterr().out.strip()
    assert len(out.splitlines()) == 1 and "no CUDA device" in out


def test_the_detector_bench_clock_keeps_a_killed_steps_time_and_adds_the_rerun(tmp_path: Path) -> None:
    import time

    from tools.bench.detector import _Clock

    clock = _Clock(tmp_path)
    with pytest.raises(KeyboardInterrupt), clock.step("data"):
        time.sleep(0.2)
        raise KeyboardInterrupt  # killed part-way: the time so far is kept, the step is not done
    first = json.loads((tmp_path / "timings.json").read_text())["data"]
    assert first >= 0.2 and clock.done == []
    again = _Clock(tmp_path)  # the next run reads it back and adds its own part
    with again.step("data"):
        pass
    assert again.timings["data"] >= first and again.done == ["data"]
    with _Clock(tmp_path).step("data"):  # a finished step is not timed again
        pass
    assert json.loads((tmp_path / "timings.json").read_text())["data"] == again.timings["data"]
    clock = _Clock(tmp_path)
    with pytest.raises(KeyboardInterrupt), clock.step("training", resumes=False):
        time.sleep(0.2)
        raise KeyboardInterrupt
    with clock.step("training", resumes=False):  # it starts over: only this run's time counts
        pass
    assert clock.timings["training"] < 0.2 and "training" in clock.done


def test_the_detector_bench_reads_its_fd_folder_and_step_names_until_the_new_folder_exists(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from tools.bench import common
    from tools.bench.detector import _Clock, bench_root

    monkeypatch.setattr(common, "RESULTS", tmp_path)
    assert bench_root(quick=False) == tmp_path / "detector"
    (tmp_path / "fd-quick").mkdir()
    (tmp_path / "fd-quick" / "timings.json").write_text(
        json.dumps({"fd_data_s": 5.0, "baselines_fit_s": 2.0})
    )
    (tmp_path / "fd-quick" / "done.json").write_text(json.dumps(["fd_data_s"]))
    old = bench_root(quick=True)
    assert old == tmp_path / "fd-quick"  # the benchmark's old name, read while the new folder is absent
    clock = _Clock(old)
    assert clock.timings == {"detector_data_s": 5.0, "baselines_fit_s": 2.0} and clock.done == [
        "detector_data_s"
    ]
    (tmp_path / "detector-quick").mkdir()
    assert bench_root(quick=True) == tmp_path / "detector-quick"


@pytest.mark.parametrize(
    ("old", "new"), [("fd", "detector"), ("reach_vision", "tube_vision"), ("reach", "tube")]
)
def test_an_old_bench_name_is_refused_in_one_line_naming_the_new_one(
    old: str, new: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from tools.bench.__main__ import benches, main

    with pytest.raises(SystemExit):
        main([old])
    assert f"benchmark {old!r} is now {new!r}" in capsys.readouterr().err and new in benches()


def test_a_tube_bench_reads_its_cache_under_the_old_name_until_the_new_folder_exists(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from tools.bench import common

    monkeypatch.setattr(common, "RESULTS", tmp_path)
    (tmp_path / "reach_vision").mkdir()
    assert common.work_folder("tube_vision", "reach_vision") == tmp_path / "reach_vision"
    (tmp_path / "tube_vision").mkdir()
    assert common.work_folder("tube_vision", "reach_vision") == tmp_path / "tube_vision"
