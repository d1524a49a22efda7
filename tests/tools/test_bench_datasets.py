"""The datasets benchmark's steady rate: images past the first unit over the time between the first and last markers."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from tools.bench.datasets import _steady_rate


def _mark(root: Path, index: int, rows: tuple[int, int], t: float) -> None:
    p = root / "done" / f"{index:08d}.json"
    p.write_text(json.dumps({"crc32c": "0" * 16, "rows": list(rows), "chunk_bytes": 1}))
    os.utime(p, (t, t))


def test_steady_rate_leaves_out_the_start_up_and_the_first_unit(tmp_path: Path) -> None:
    (tmp_path / "done").mkdir()
    t0 = 1_000_000.0
    _mark(tmp_path, 0, (0, 64), t0 + 5.0)  # 5 s of start-up before the first unit lands
    for i in range(1, 11):  # then 64 rows every 0.25 s: 256 img/s
        _mark(tmp_path, i, (64 * i, 64 * (i + 1)), t0 + 5.0 + 0.25 * i)
    assert _steady_rate(tmp_path) == pytest.approx(256.0)


def test_steady_rate_counts_a_short_last_unit_by_its_rows(tmp_path: Path) -> None:
    (tmp_path / "done").mkdir()
    _mark(tmp_path, 0, (0, 64), 10.0)
    _mark(tmp_path, 1, (64, 128), 10.5)
    _mark(tmp_path, 2, (128, 160), 11.0)  # 32 rows
    assert _steady_rate(tmp_path) == pytest.approx(96 / 1.0)
