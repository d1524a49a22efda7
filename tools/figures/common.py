"""What every figure shares: matplotlib without a display, and saving a figure as a PNG."""

from __future__ import annotations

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


def _save(fig: Any, out: str | Path) -> Path:
    out = figure_path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    _plt().close(fig)
    return out
