"""The card's file name has one home, ``airsim.infra.outputs.CARD``: no other module of the packages spells it."""

from __future__ import annotations

from pathlib import Path

from airsim.infra.outputs import CARD

ROOT = Path(__file__).resolve().parents[3]


def test_only_airsim_outputs_spells_the_card_file_name() -> None:
    spelled = [
        str(f.relative_to(ROOT))
        for pkg in ("airsim", "reachability", "safety", "tools")
        for f in sorted((ROOT / pkg).rglob("*.py"))
        if f'"{CARD}"' in f.read_text() or f"'{CARD}'" in f.read_text()
    ]
    assert spelled == ["airsim/infra/outputs.py"]
