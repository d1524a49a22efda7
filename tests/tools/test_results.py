"""The results page and the README's headline table, written from a study run's metrics.json, never typed."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest

from airsim.infra.errors import InputError, MissingInput
from tools.results import (
    BEGIN,
    END,
    RUN_KEY,
    commit,
    load_run,
    readme_table,
    replace_between_markers,
    results_markdown,
    run_record,
)
from tools.study import run_study
from tools.summary import headlines

HEADLINES = headlines()  # the stage records' headlines, in run order

ROOT = Path(__file__).resolve().parents[2]
CONDITIONS = ("morning-clear", "night-clear")


def _instances(name: str) -> list[str]:
    """A headline metric's names in a run: ``x[c]`` once per condition."""
    return [name.replace("[c]", f"[{c}]") for c in CONDITIONS] if "[c]" in name else [name]


def _headline_metrics(stage: str) -> dict[str, Any]:
    """Every metric the summary's headline of ``stage`` reads, built from its own list of them."""
    return {n: v for name, v in HEADLINES[stage].reads.items() for n in _instances(name)}


def _run_folder(tmp_path: Path, metrics: dict[str, dict[str, Any]], record: dict[str, Any] | None) -> Path:
    """A run folder whose metrics.json is laid out as a study writes it: each stage's metrics and tables."""
    folder = tmp_path / "runs" / "quickstart"
    folder.mkdir(parents=True)
    body: dict[str, Any] = {s: {"metrics": m, "tables": {}} for s, m in metrics.items()}
    if record is not None:
        body[RUN_KEY] = record
    (folder / "metrics.json").write_text(json.dumps(body, indent=2, sort_keys=True))
    return folder


def _full_run(tmp_path: Path) -> Path:
    metrics = {s: {**_headline_metrics(s), "seconds": 12.0, "peak_rss_mb": 800.0} for s in HEADLINES}
    return _run_folder(tmp_path, metrics, run_record("quickstart", "every stage, small", list(HEADLINES)))


def test_every_headline_the_summary_defines_is_on_the_page_and_in_the_readme_table(tmp_path: Path) -> None:
    run = load_run(_full_run(tmp_path))
    page, table = results_markdown(run), "\n".join(readme_table(run))
    for stage, headline in HEADLINES.items():
        rows = headline.rows(_headline_metrics(stage))
        assert rows, f"the headline of {stage} makes no row from the metrics it lists"
        for finding, ours, paper in rows:
            for text in (page, table):
                assert f"| {finding} | {ours} | {paper} |" in text
        for name in headline.reads:
            for n in _instances(name):
                assert f"| {n} |" in page  # the stage's every-metric table
        assert f"\n## {stage}\n" in page and f"[{stage}](docs/results.md#{stage})" in table
    assert "## Cost of each stage" in page and "| retrain | 12 s | 800 MB | - |" in page


def test_every_metric_a_headline_lists_is_one_it_reads() -> None:
    for stage, headline in HEADLINES.items():
        full = _headline_metrics(stage)
        rows = headline.rows(full)
        for name in headline.reads:
            less = {k: v for k, v in full.items() if k not in _instances(name)}
            try:
                changed = headline.rows(less) != rows
            except KeyError:  # a metric the headline cannot go without
                changed = True
            assert changed, f"{stage}: the headline does not read {name}"


def test_a_studys_page_names_its_date_commit_machine_and_packages(tmp_path: Path) -> None:
    study = tmp_path / "tiny.toml"
    study.write_text('name = "tiny"\n[preview]\nrunways = ["KSFO"]\nresolution = [96, 54]\n')
    res = run_study(study, runs=tmp_path / "runs")
    rec = json.loads(res.metrics.read_text())[RUN_KEY]
    assert rec["study"] == "tiny" and rec["stages"] == ["preview"] and rec["commit"] == commit()
    assert rec["machine"]["memory_gb"] > 0 and rec["machine"]["cpus"] >= 1
    page = results_markdown(load_run(res.run_dir))
    assert f"- date: {rec['written']}" in page and rec["written"][:4].isdigit()
    assert f"- commit: {rec['commit']} (runway-workbench {rec['workbench']})" in page
    m = rec["machine"]
    assert (
        f"- machine: {m['cpu']}, {m['cpus']} CPUs, {m['memory_gb']:g} GB memory, Python {m['python']}" in page
    )
    assert f"- packages: mujoco {rec['packages']['mujoco']}, numpy {rec['packages']['numpy']}" in page
    assert "\n## preview\n" in page and "| preview |" in page  # its section and its cost
    figures = load_run(res.run_dir).results["preview"].figures  # from its stage.json
    assert figures and all(f"- {title}: `{res.run_dir / rel}`" in page for title, rel in figures)


def test_a_run_made_before_the_record_is_dated_from_its_report(tmp_path: Path) -> None:
    folder = _run_folder(tmp_path, {"tube": _headline_metrics("tube")}, record=None)
    (folder / "report.md").write_text(
        "# Study `quickstart`\n\n- written 2026-12-17T20:01:02+00:00 by runway-workbench 0.1.0+422d2f4\n"
        "- machine: AMD EPYC 7B13, 2 CPUs, Python 3.12.3\n\n## Summary\n\n## tube\n"
    )
    page = results_markdown(load_run(folder))
    assert "- date: 2026-12-17T20:01:02+00:00" in page
    assert "- commit: 422d2f4 (runway-workbench 0.1.0+422d2f4)" in page
    assert "- machine: AMD EPYC 7B13, 2 CPUs, memory not recorded, Python 3.12.3" in page
    assert "- packages: not recorded" in page


def _readme_with_markers(tmp_path: Path, newline: str = "\n") -> tuple[Path, bytes, bytes]:
    """A copy of the README with the markers (and an old table) in it; the bytes before and after them."""
    text = (ROOT / "README.md").read_text()
    if BEGIN in text:  # the README's own table: left out, so the copy holds the markers once
        text = text[: text.index(BEGIN)] + text[text.index(END) + len(END) :]
    lines = text.splitlines()
    head = newline.join(lines[:20]) + newline + "Results:" + newline + BEGIN
    tail = END + newline + newline.join(lines[20:]) + newline
    path = tmp_path / "README.md"
    path.write_bytes((head + newline + "| old | table |" + newline + tail).encode())
    return path, head.encode(), tail.encode()


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_the_readme_table_replaces_only_what_lies_between_the_markers(tmp_path: Path, newline: str) -> None:
    readme, head, tail = _readme_with_markers(tmp_path, newline)
    run = load_run(_full_run(tmp_path))
    replace_between_markers(readme, readme_table(run))
    after = readme.read_bytes()
    assert after.startswith(head) and after.endswith(tail)
    middle = after[len(head) : len(after) - len(tail)].decode()
    assert "| old | table |" not in middle and middle.startswith(
        newline + "| stage | finding | ours | paper |"
    )
    assert (
        middle.count(newline) == len(readme_table(run)) + 1 and "Measured by the `quickstart` study" in middle
    )
    replace_between_markers(readme, readme_table(run))
    assert readme.read_bytes() == after  # regenerating changes nothing


@pytest.mark.parametrize(
    "text", ["no markers at all\n", f"{END}\nreversed\n{BEGIN}\n", f"{BEGIN}\n{BEGIN}\n{END}\n", f"{BEGIN}\n"]
)
def test_a_file_without_the_markers_once_each_in_order_is_refused_and_left_as_it_was(
    tmp_path: Path, text: str
) -> None:
    path = tmp_path / "README.md"
    path.write_text(text)
    with pytest.raises(InputError, match="once each"):
        replace_between_markers(path, ["| a |"])
    assert path.read_text() == text


def _workbench(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], *args: str
) -> tuple[int, str]:
    """Run `workbench ARGS` in this process: its exit code and stderr."""
    from tools.cli.app import commands, main

    commands()
    monkeypatch.setattr(sys, "argv", ["workbench", *args])
    try:
        main()
        rc = 0
    except SystemExit as err:
        rc = int(err.code or 0)
    return rc, capsys.readouterr().err


def test_the_command_replaces_a_page_only_with_overwrite(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    run, out = _full_run(tmp_path), tmp_path / "docs" / "results.md"
    out.parent.mkdir()
    assert _workbench(monkeypatch, capsys, "results", str(run), "--out", str(out)) == (0, "")
    page = out.read_text()
    assert page.startswith("# Results of the `quickstart` study")
    assert f"`workbench results {run} --out {out} --overwrite`" in page  # how to regenerate it
    out.write_text("edited by hand")
    rc, err = _workbench(monkeypatch, capsys, "results", str(run), "--out", str(out))
    assert rc == 2 and err.count("\n") == 1 and "--overwrite" in err and out.read_text() == "edited by hand"
    assert _workbench(monkeypatch, capsys, "results", str(run), "--out", str(out), "--overwrite")[0] == 0
    assert out.read_text() == page


def test_the_command_checks_every_input_before_writing_anything(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    run, out, readme = _full_run(tmp_path), tmp_path / "results.md", tmp_path / "README.md"
    readme.write_text("no markers\n")
    rc, err = _workbench(monkeypatch, capsys, "results", str(run), "--out", str(out), "--into", str(readme))
    assert rc == 2 and BEGIN in err and not out.exists()
    rc, err = _workbench(monkeypatch, capsys, "results", str(tmp_path), "--out", str(out))
    assert rc == 2 and "metrics.json" in err and "workbench study" in err and not out.exists()
    with pytest.raises(MissingInput):
        load_run(tmp_path / "nowhere")


def test_the_readme_table_is_printed_without_an_output(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from tools.cli.app import commands, main

    commands()
    monkeypatch.setattr(sys, "argv", ["workbench", "results", str(_full_run(tmp_path)), "--readme-table"])
    main()
    printed = capsys.readouterr().out
    assert (
        printed.startswith("| stage | finding | ours | paper |") and "[tube](docs/results.md#tube)" in printed
    )
