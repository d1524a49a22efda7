"""Every `--help` page of the `workbench` command tree, rendered in this process: values, never constant names."""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import typer
from typer.testing import CliRunner

from tools.cli.app import commands

# a Python dotted constant (`safety.conformal.DEFAULT_ALPHA`), or a bare one after "default"
DOTTED_CONSTANT = re.compile(r"\b[a-z_][a-z0-9_]*(?:\.[a-z_][a-z0-9_]*)*\.[A-Z][A-Z0-9_]{2,}\b")
NAMED_DEFAULT = re.compile(r"default:?\s*[A-Z][A-Z0-9]*_[A-Z0-9_]+\b")


def _command_paths(cmd: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    """Every command and group of the click tree under ``cmd``, as the words that invoke it."""
    yield path
    for name, sub in getattr(cmd, "commands", {}).items():
        yield from _command_paths(sub, (*path, name))


def _help_pages() -> dict[str, str]:
    app = commands()
    runner = CliRunner()
    pages = {}
    for path in _command_paths(typer.main.get_command(app)):
        res = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "200"})
        assert res.exit_code == 0, (path, res.output)
        pages[" ".join(("workbench", *path))] = " ".join(res.output.split())  # unwrapped
    return pages


def test_every_help_page_shows_default_values_not_the_names_of_constants() -> None:
    pages = _help_pages()
    assert len(pages) > 25  # every group and command, the aliases included
    for where, text in pages.items():
        for pattern in (DOTTED_CONSTANT, NAMED_DEFAULT):
            hit = pattern.search(text)
            assert hit is None, f"`{where} --help` shows {hit.group(0)!r} where a value belongs"
    assert "[default: 0.005]" in pages["workbench detector calibrate"]  # DetectorConfig.alpha's value
    assert "[default: 110.0]" in pages["workbench tube slice"]  # reachability.domain.SLICE_PY_M's
    assert "by --preset: fast 128, cpu 256, paper-cpu 128, paper 512" in pages["workbench tube train"]
    assert "[m/s^2]" in pages["workbench mitigation eval"]  # a unit in brackets is text, not rich markup
    assert "quickstart" in pages["workbench study"]  # the shipped studies, by name
