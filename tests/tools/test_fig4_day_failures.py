"""Fig. 4 from the day-failures study: it needs the study's saved cells, and says how to make them."""

from __future__ import annotations

from pathlib import Path

import pytest

from airsim.infra.errors import MissingInput
from tools.figures import fig4_day_failures


def test_missing_cells_name_the_command_that_makes_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(fig4_day_failures, "CELLS", tmp_path)
    with pytest.raises(MissingInput, match=r"python -m tools.bench.day_failures KEWR"):
        fig4_day_failures.fig4("KEWR")
