"""A run's horizon and the memory its record takes are checked before it starts, in one line naming the limit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from airsim.infra.errors import InputError
from airsim.loop import rollout
from airsim.loop.budget import GIB, MAX_HORIZON_S, check_record, record_limit_bytes
from airsim.loop.jobs import run_many
from airsim.taxinet import TrueStateController
from tests.cli_run import run_here


def _workbench(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], *args: str
) -> tuple[int, str]:
    """Run the `workbench` CLI in this process: (exit code, stderr)."""
    rc, _, err = run_here(monkeypatch, capsys, *args)
    return rc, err


@pytest.mark.parametrize("horizon", ["1e9", "100000", "1000.5"])
def test_a_horizon_past_the_limit_is_one_line_before_anything_runs(
    horizon: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "keep.txt").write_text("mine")
    code, err = _workbench(monkeypatch, capsys, "rollout", "--controller", "true", "--from", "0,150,0",
                           "--horizon", horizon, "--out", str(tmp_path / "o"))  # fmt: skip
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert "`horizon` must be at most 1000 s" in lines[0] and f"got {float(horizon):g}" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]  # nothing written
    with pytest.raises(InputError, match="at most 1000 s"):
        rollout.run(
            TrueStateController(), "KMWH", "morning-clear", np.array([[0.0, 150.0, 0.0]]), float(horizon)
        )


def test_the_longest_horizon_still_runs() -> None:
    tr = rollout.run(
        TrueStateController(), "KMWH", "morning-clear", np.array([[0.0, 150.0, 0.0]]), MAX_HORIZON_S
    )
    assert tr.states.shape == (1, 10_001, 3)


def test_a_record_larger_than_the_memory_limit_is_refused_naming_the_limit() -> None:
    limit = record_limit_bytes()
    assert 0 < limit <= 16 * GIB
    states = np.tile([0.0, 150.0, 0.0], (1000, 1))
    with pytest.raises(InputError) as err:  # 1000 aircraft x 1001 samples of 360 x 200 frames: 201 GiB
        run_many("true", "KMWH", "morning-clear", states, horizon=100.0, keep_frames=True)
    text = str(err.value)
    assert f"must fit in {limit / GIB:.1f} GiB (half this machine's memory, at most 16 GiB)" in text
    assert "need 201.4 GiB" in text and "no frames" in text and "\n" not in text
    assert check_record(1000, 100) == 1000 * 101 * 49  # the 10 s record of 1000 aircraft: 4.9 MB
