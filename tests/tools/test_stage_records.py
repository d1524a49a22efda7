"""The stage record is the one registry of per-stage facts: every stage carries its own, and readers find them there."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

from airsim.infra.outputs import CARD
from tools.bench.__main__ import ACROSS_STAGES, benches
from tools.rerun_log.study import UNLISTED_RGB, find_tubes, tube_rgb
from tools.stages import STAGES
from tools.summary import headlines

ROOT = Path(__file__).resolve().parents[2]
BENCH_DIR = ROOT / "tools" / "bench"


def _has_run(path: Path) -> bool:
    """Whether a module defines a top-level ``run`` (a benchmark; helpers such as ``common`` do not)."""
    return any(isinstance(n, ast.FunctionDef) and n.name == "run" for n in ast.parse(path.read_text()).body)


@pytest.mark.parametrize("st", STAGES, ids=lambda s: s.name)
def test_every_stage_states_its_time_at_the_quickstarts_size(st) -> None:  # type: ignore[no-untyped-def]
    assert st.expected_s is not None and st.expected_s > 0, f"{st.name}: no expected_s on its record"


def test_the_stages_with_no_headline_are_the_ones_that_only_make_data() -> None:
    assert [s.name for s in STAGES if s.headline is None] == ["preview", "render", "policy"]
    assert list(headlines()) == [s.name for s in STAGES if s.headline is not None]  # run order


def test_every_benchmark_file_is_on_one_stage_record_or_across_stages() -> None:
    listed = benches()
    assert len(listed) == len(set(listed)), "a benchmark is listed twice"
    studies = {b.module: b.study for s in STAGES for b in s.benches if b.study}
    assert set(listed) - set(studies) == {p.stem for p in BENCH_DIR.glob("*.py") if _has_run(p)}
    assert all((ROOT / "studies" / f"{name}.toml").is_file() for name in studies.values())
    assert set(ACROSS_STAGES).isdisjoint(b.module for s in STAGES for b in s.benches)
    assert all(b.size for s in STAGES for b in s.benches)


def test_the_recorded_tubes_have_one_name_and_colour_each() -> None:
    tubes = [t for s in STAGES for t in s.tubes]
    assert len({t.name for t in tubes}) == len(tubes)
    assert len({t.rgb for t in tubes} | {UNLISTED_RGB}) == len(tubes) + 1
    assert {tube_rgb(t.name) for t in tubes} == {t.rgb for t in tubes}
    assert tube_rgb("not-a-tube") == UNLISTED_RGB


def test_the_study_recording_finds_each_tube_by_its_stages_artifact(tmp_path: Path) -> None:
    for st in STAGES:
        arts = {t.artifact: f"{st.name}/{t.artifact}" for t in st.tubes}
        if not arts:
            continue
        (tmp_path / st.name).mkdir()
        (tmp_path / st.name / "stage.json").write_text(json.dumps({"result": {"artifacts": arts}}))
        for rel in arts.values():
            (tmp_path / rel).mkdir()
            (tmp_path / rel / CARD).write_text("{}")
    found = find_tubes(tmp_path)
    assert found == {t.name: tmp_path / s.name / t.artifact for s in STAGES for t in s.tubes}


@pytest.mark.skipif(not (ROOT / "runs" / "quickstart").is_dir(), reason="no quickstart run here")
def test_the_quickstarts_stages_write_the_tube_artifacts_their_records_name() -> None:
    for st in STAGES:
        record = ROOT / "runs" / "quickstart" / st.name / "stage.json"
        if st.tubes and record.is_file():
            artifacts = json.loads(record.read_text())["result"]["artifacts"]
            assert {t.artifact for t in st.tubes} <= set(artifacts), st.name
