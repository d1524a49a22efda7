"""A stage's meter: its peak memory counts the workers it starts, its disk the files it leaves."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tools.costs import StageMeter, disk_bytes, tree_rss_bytes

HOLD_300_MB = "import time; b = bytearray(300_000_000); b[::4096] = b'x' * len(b[::4096]); time.sleep(1.5)"


def test_the_peak_memory_counts_a_worker_process() -> None:
    before = tree_rss_bytes()
    with StageMeter(Path("/nonexistent")) as meter:
        subprocess.run([sys.executable, "-c", HOLD_300_MB], check=True)
    assert meter.peak - before > 250e6  # the child's 300 MB, which the parent never held
    assert meter.seconds >= 1.5 and meter.metrics()["disk_mb"] == 0.0


def test_the_disk_is_every_file_under_the_stage_folder(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "x.bin").write_bytes(b"0" * 1000)
    (tmp_path / "y.bin").write_bytes(b"0" * 234)
    with StageMeter(tmp_path) as meter:
        (tmp_path / "a" / "z.bin").write_bytes(b"0" * 766)
    assert meter.disk == disk_bytes(tmp_path) == 2000
