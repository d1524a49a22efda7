"""The CLI tour (docs/cli.md): its commands as `make tour` reads them, the runner's stop at a failure, and the README's coverage."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tools.tour import DOC, Step, run_tour, shell_commands, tour_block, tour_steps

ROOT = Path(__file__).resolve().parents[2]


def test_continuations_are_joined_and_comments_dropped() -> None:
    body = "# a heading\nworkbench a --x 1 \\\n    --y 2   # what it does\n\n   # more\nworkbench b  # end\n"
    assert shell_commands(body, first_line=10) == [
        Step(11, "workbench a --x 1 --y 2"),
        Step(15, "workbench b"),
    ]


def test_the_tour_is_one_block_of_workbench_commands_each_writing_under_runs_tour() -> None:
    steps = tour_steps()
    assert len(steps) >= 25
    assert all(s.command.startswith("workbench ") for s in steps), [s.command for s in steps]
    named = {" ".join(s.command.split()[1:3]) for s in steps}
    for cmd in ("render --preview", "dataset info", "dataset check", "controller train", "tube verify",
                "detector eval", "mitigation eval", "controller retrain", "study tour"):  # fmt: skip
        assert cmd in named or any(s.command.startswith(f"workbench {cmd}") for s in steps), cmd
    paths = {p for s in steps for p in re.findall(r"runs/\S+", s.command)}
    assert paths and all(p.startswith("runs/tour") for p in paths), sorted(paths)


def test_a_doc_without_one_bash_block_is_refused() -> None:
    with pytest.raises(ValueError, match="exactly one ```bash block; got 2"):
        tour_block("```bash\ntrue\n```\n\n```bash\ntrue\n```\n")


def test_the_runner_stops_at_the_first_failing_command_and_names_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    steps = [Step(3, "touch first"), Step(4, "exit 7"), Step(5, "touch never")]
    assert run_tour(steps, tmp_path) == 7
    err = capsys.readouterr().err
    assert "command 2 of 3 (docs/cli.md line 4) exited 7" in err and err.rstrip().endswith("exit 7")
    assert (tmp_path / "first").exists() and not (tmp_path / "never").exists()
    assert run_tour(steps[:1], tmp_path) == 0


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"^```bash\s*$\n(.*?)^```\s*$", text, flags=re.MULTILINE | re.DOTALL)
    return [s.command for b in blocks for s in shell_commands(b) if s.command.startswith("workbench ")]


def test_every_workbench_command_of_the_readme_runs_in_the_tour() -> None:
    tour = {" ".join(s.command.split()) for s in tour_steps(DOC)}
    missing = [c for c in _readme_commands() if " ".join(c.split()) not in tour]
    assert _readme_commands() and not missing, missing
