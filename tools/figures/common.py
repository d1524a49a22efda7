"""What every figure shares: matplotlib without a display, and saving a figure as a PNG."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from airsim.infra.outputs import claim_file


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def figure_path(out: str | Path) -> Path:
    """``out`` checked by the output rule for one file (``claim_file``: no folder, a figure's suffix).

    A figure writer replaces its own figures in a folder its caller claimed; a command that takes
    a figure's name from the user claims it first, with the user's ``--overwrite``.
    """
    claim_file(out, overwrite=True, option="out", suffixes=FIGURE_SUFFIXES)
    return Path(out)


def _save(fig: Any, out: str | Path, dpi: float | str = 110) -> Path:
    out = figure_path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    _plt().close(fig)
    return out


def save_figure(fig: Any, out: str | Path) -> Path:
    """Save ``fig`` as ``out`` at the resolution it was made with, and close it."""
    return _save(fig, out, dpi="figure")


def bench_figure_main(
    name: str, doc: str | None, draw: Callable[[str, str], Path], argv: list[str] | None
) -> None:
    """The command line of a figure drawn from one benchmark's record: ``--bench`` (``runs/bench/NAME.json``)
    and ``--out`` (``docs/figures/NAME.png``)."""
    import argparse

    parser = argparse.ArgumentParser(prog=f"python -m tools.figures.{name}", description=doc)
    parser.add_argument("--bench", default=f"runs/bench/{name}.json")
    parser.add_argument("--out", default=f"docs/figures/{name}.png")
    args = parser.parse_args(argv)
    print(draw(args.bench, args.out))
