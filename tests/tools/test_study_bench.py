"""The benchmarks that run one stage at a larger size are study files that extend the quickstart."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tools.stages import STAGES
from tools.stages.base import Bench
from tools.study import load_study
from tools.study_files import study_file

STUDY_BENCHES = [(s.name, b) for s in STAGES for b in s.benches if b.study]


def test_some_benchmarks_are_study_files() -> None:
    assert {b.module for _, b in STUDY_BENCHES} >= {"mitigation", "retrain"}


@pytest.mark.parametrize(("stage", "bench"), STUDY_BENCHES, ids=[b.module for _, b in STUDY_BENCHES])
@pytest.mark.parametrize("quick", [False, True], ids=["full", "quick"])
def test_a_study_benchmark_changes_only_its_own_stage_of_the_quickstart(
    stage: str, bench: Bench, quick: bool
) -> None:
    assert bench.study is not None
    changes = {**bench.quick, "name": "x"} if quick else {}
    child, base = load_study(study_file(bench.study), changes), load_study(study_file("quickstart"))
    assert child.parent == "quickstart" and child.name != "quickstart"
    assert list(child.configs) == list(base.configs)
    differ = [n for n in base.configs if child.configs[n] != base.configs[n]]
    assert differ == [stage]  # every other stage is the quickstart's, so it is taken from its run


def test_a_study_benchmark_runs_its_stage_and_writes_its_tables(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from tools.bench import common, study_bench

    (tmp_path / "tiny.toml").write_text(
        'name = "tiny"\n[preview]\nrunways = ["KSFO"]\nresolution = [96, 54]\n'
        '[render]\nrunways = ["KMWH"]\nconditions = ["morning-clear"]\n'
        'states = { mode = "uniform", n = 8 }\nresolution = [64, 36]\nunit_size = 8\nworkers = 0\n'
    )
    (tmp_path / "big.toml").write_text(
        'extends = "tiny.toml"\nname = "big"\n[render]\nstates = { mode = "uniform", n = 16 }\n'
    )
    monkeypatch.setenv("WORKBENCH_RUNS", str(tmp_path / "runs"))
    monkeypatch.setattr(common, "RESULTS", tmp_path / "bench")
    from tools.study import run_study

    run_study(tmp_path / "tiny.toml", runs=tmp_path / "runs")
    bench = Bench("big", "a larger render", study=str(tmp_path / "big.toml"), quick={"render": {"seed": 3}})
    out = study_bench.measure(bench, quick=True, stage="render")
    assert out["ran"] == ["render"] and out["taken"] == ["preview"] and out["quick"]
    assert (tmp_path / "runs" / "big-quick" / "render" / "stage.json").is_file()
    written = json.loads((tmp_path / "bench" / "big-quick.json").read_text())
    assert written["metrics"]["images"] == 16 and written["columns"] and written["rows"]
